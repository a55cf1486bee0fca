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
	$(BIN)/coopmcl bench video

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache

# Ray RLlib in an environment of its own (ray pins its gymnasium; see docs/rllib.md):
# `make ray-setup` builds .venv-ray from requirements-ray.txt, `make test-ray` runs the example's test.
RAY_VENV  := .venv-ray
RAY_STAMP := $(RAY_VENV)/.installed

.PHONY: ray-setup test-ray ray-clean

$(RAY_STAMP): pyproject.toml constraints.txt requirements-ray.txt
	$(PYTHON) -m venv $(RAY_VENV)
	$(RAY_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(RAY_VENV)/bin/python -m pip install --quiet -c constraints.txt -r requirements-ray.txt -e .
	touch $(RAY_STAMP)

ray-setup: $(RAY_STAMP)

test-ray: setup ray-setup
	COOPMCL_RAY_PYTHON=$(abspath $(RAY_VENV))/bin/python COOPMCL_REQUIRE_RAY=1 $(BIN)/python -m pytest -rs tests/test_rllib_example.py

ray-clean:
	rm -rf $(RAY_VENV)
