"""Plain JSON values from what the project's records hold (numpy scalars and arrays, paths,
non-finite floats), for files and reports that strict JSON parsers read."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def strict_json(value: Any) -> Any:
    """Plain JSON values: numpy scalars and arrays as numbers and lists, paths as strings, ``inf``
    (a run that never settled) and NaN as ``null`` — strict parsers reject ``Infinity``."""
    if isinstance(value, Mapping):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
