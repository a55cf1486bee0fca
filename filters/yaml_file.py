"""Reading one YAML document from a file, with errors that name the file: a missing file and
text that is not YAML raise the caller's own error class (a map, scenario or hyper-parameter
error), so each loader reports in its own terms."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


def read_yaml(path: Path, error: type[Exception], what: str) -> Any:
    """The YAML document in ``path``; ``error`` naming the path when there is no such file
    (``what`` says which file was expected, e.g. ``"map YAML file"``) or it is not valid YAML."""
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML ({exc})") from exc
