"""The classic Tsai calibration data file: one point a line, ``xw yw zw Xf Yf``.

Why this format: it is what Willson's reference implementation and its published data sets
(``cd*``, ``ncd*``) use, so files from it, or for it, calibrate here unchanged. World
coordinates are in whatever unit the file uses (often mm); ``Xf, Yf`` are frame-buffer pixels.
Blank lines and ``#`` comments (whole-line or trailing) are allowed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

FIELDS = "xw yw zw Xf Yf"


class PointsFileError(ValueError):
    """A points file that cannot be read; the message starts with ``file:line:``."""


@dataclass(frozen=True, eq=False)
class PointsData:
    """The points of a file: ``world`` (N, 3), ``pixels`` (N, 2), and for each point the 1-based
    ``line_numbers`` it came from (so later errors can point at the file)."""

    world: NDArray[np.float64]
    pixels: NDArray[np.float64]
    line_numbers: NDArray[np.int_]


def read_points(path: str | Path) -> PointsData:
    """Read a classic Tsai data file. Steps: for each line, strip the comment; skip it if blank;
    otherwise demand exactly five finite numbers. Any failure names the file and line."""
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise PointsFileError(f"{name}: cannot read the file ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise PointsFileError(f"{name}: not a text file (expected lines of '{FIELDS}')") from None

    rows: list[list[float]] = []
    line_numbers: list[int] = []
    for line_number, line in enumerate(text.splitlines(), start=1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) != 5:
            raise PointsFileError(f"{name}:{line_number}: expected 5 numbers '{FIELDS}', got {len(fields)}")
        values = []
        for column, (label, field) in enumerate(zip(FIELDS.split(), fields, strict=True), start=1):
            try:
                value = float(field)
            except ValueError:
                raise PointsFileError(
                    f"{name}:{line_number}: field {column} ({label}) is not a number: {field!r}"
                ) from None
            if not math.isfinite(value):
                raise PointsFileError(f"{name}:{line_number}: field {column} ({label}) is not finite: {field!r}")
            values.append(value)
        rows.append(values)
        line_numbers.append(line_number)
    if not rows:
        raise PointsFileError(f"{name}: no points (only blank lines and comments); expected lines of '{FIELDS}'")
    data = np.array(rows, dtype=np.float64)
    return PointsData(world=data[:, :3], pixels=data[:, 3:], line_numbers=np.array(line_numbers))


def write_points(
    path: str | Path,
    world: ArrayLike,
    pixels: ArrayLike,
    comments: Iterable[str] = (),
    precision: int = 6,
) -> None:
    """Write points in the classic format: ``# comment`` lines first, then one
    ``xw yw zw Xf Yf`` line a point (fixed-point, ``precision`` decimals). (N, 2) world points
    get zw = 0."""
    world_arr = np.asarray(world, dtype=np.float64)
    image = np.asarray(pixels, dtype=np.float64)
    if world_arr.ndim != 2 or world_arr.shape[1] not in (2, 3):
        raise ValueError(f"world points must have shape (N, 2) or (N, 3), got {world_arr.shape}")
    if image.shape != (len(world_arr), 2):
        raise ValueError(f"pixels must have shape ({len(world_arr)}, 2), got {image.shape}")
    if world_arr.shape[1] == 2:
        world_arr = np.concatenate([world_arr, np.zeros((len(world_arr), 1))], axis=1)
    if not (np.all(np.isfinite(world_arr)) and np.all(np.isfinite(image))):
        raise ValueError("points to write contain NaN or inf")
    lines = [f"# {comment}".rstrip() for text in comments for comment in str(text).splitlines()]
    lines += [" ".join(f"{v:.{precision}f}" for v in row) for row in np.concatenate([world_arr, image], axis=1)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
