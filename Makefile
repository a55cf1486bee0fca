# Two commands on a fresh clone: `make reproduce` (set up, then the main job) and `make test`.
# Set-up is a virtual environment in .venv; constraints.txt pins the CPU build of torch.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PYTEST := $(BIN)/python -m pytest -n 2 --dist loadfile

.PHONY: setup reproduce demo test test-slow test-all bench clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

reproduce: setup
	$(BIN)/coopmcl reproduce

demo: setup
	$(BIN)/coopmcl demo

test: setup
	$(BIN)/ruff check .
	$(PYTEST) -m "not slow"

test-slow: setup
	$(PYTEST) -m slow

test-all: setup
	$(PYTEST)

bench: setup
	$(BIN)/coopmcl bench sensors
	$(BIN)/coopmcl bench filter
	$(BIN)/coopmcl bench env

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
