"""``coopmcl calibrate-points FILE``: Tsai's coplanar calibration of a classic points file.

Why a command: to calibrate a camera (or check the calibration code) on a file of
``xw yw zw Xf Yf`` points — Willson's format — without writing Python. The camera constants are
options; their defaults describe a 320×240 camera with 0.01 mm square pixels:

=========  ========  ==============================================================
option     default   meaning
=========  ========  ==============================================================
--ncx      320       sensor elements in x (Willson's Ncx)
--nfx      320       pixels in a frame-buffer row (Nfx)
--dx       0.01      sensor element x size, mm
--dy       0.01      sensor element y size, mm
--dpx      derived   effective pixel x size, mm: dx·Ncx/Nfx
--dpy      derived   effective pixel y size, mm: dy
--cx/--cy  centre    image centre, pixels ((W−1)/2, (H−1)/2: pixel centres at integers)
--sx       1.0       horizontal scale factor (uncertainty) sx
=========  ========  ==============================================================

``--dpx``/``--dpy`` override the derived sizes *consistently*: the camera model always derives
``dpx = dx·Ncx/Nfx`` and ``dpy = dy``, so ``--dpx`` sets ``dx = dpx·Nfx/Ncx`` (Ncx, Nfx kept)
and ``--dpy`` sets ``dy = dpy``; an explicit ``--dx``/``--dy`` that disagrees is overridden
(with a note on stderr). Exit codes: 0 success, 2 bad input (file, options or calibration).

Refused as bad input, by file and line: a pixel more than :data:`PIXEL_MARGIN` px outside the
``--width`` × ``--height`` image (a point the camera cannot have seen, or the wrong image size);
and a degenerate fit — a non-finite parameter, a focal length that is not positive or above
:data:`MAX_FOCAL_MM`, or a reprojection RMS larger than the image's diagonal — that the points
cannot determine (an almost affine view, points bunched in a small part of the image).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from filters.calibration import CalibrationInputError, CameraConstants, TsaiCalibration, calibrate_coplanar
from filters.calibration.points_file import PointsData, PointsFileError, read_points

JSON_KEYS = ("f", "kappa1", "Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Cx", "Cy", "rms_px", "mean_px", "max_px")
EXIT_BAD_INPUT = 2
#: Pixels further than this outside the image are refused (a detection cannot lie there).
PIXEL_MARGIN = 1.0
#: Focal lengths above this (mm) are a degenerate fit, not a lens (a 1,000 mm lens is a telescope).
MAX_FOCAL_MM = 1e5
#: File lines named in one message, at most.
LINES_SHOWN = 10


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``calibrate-points`` on an argparse subparsers object; sets ``run``."""
    parser = subparsers.add_parser(
        "calibrate-points",
        help="Tsai coplanar calibration from a file of 'xw yw zw Xf Yf' points",
        description="Calibrate a camera with Tsai's coplanar method (z = 0 for every point) from a classic "
        "Tsai data file: one point a line, 'xw yw zw Xf Yf' (world units as given, e.g. mm; pixels); "
        "blank lines and # comments allowed. Prints f, kappa1, T, R (radians), Cx, Cy and the reprojection "
        "error in pixels.",
    )
    parser.add_argument("file", metavar="FILE", help="points file, one 'xw yw zw Xf Yf' a line")
    parser.add_argument("--ncx", type=float, default=320.0, help="sensor elements in x, Ncx (default 320)")
    parser.add_argument("--nfx", type=float, default=320.0, help="frame-buffer pixels in x, Nfx (default 320)")
    parser.add_argument("--dx", type=float, default=None, help="sensor element x size in mm (default 0.01)")
    parser.add_argument("--dy", type=float, default=None, help="sensor element y size in mm (default 0.01)")
    parser.add_argument(
        "--dpx", type=float, default=None, help="effective pixel x size in mm (default dx*Ncx/Nfx); sets dx=dpx*Nfx/Ncx"
    )
    parser.add_argument("--dpy", type=float, default=None, help="effective pixel y size in mm (default dy); sets dy")
    parser.add_argument("--width", type=int, default=320, help="image width in pixels (default 320)")
    parser.add_argument("--height", type=int, default=240, help="image height in pixels (default 240)")
    parser.add_argument("--cx", type=float, default=None, help="image centre x in pixels (default (width-1)/2)")
    parser.add_argument("--cy", type=float, default=None, help="image centre y in pixels (default (height-1)/2)")
    parser.add_argument("--sx", type=float, default=1.0, help="horizontal scale factor sx (default 1)")
    parser.add_argument("--full", action="store_true", help="full optimisation: also refine R, T and Cx, Cy")
    parser.add_argument(
        "--outlier-threshold",
        type=float,
        default=None,
        metavar="PX",
        help="drop points with reprojection error above PX pixels (default: automatic, max(4 sigma, 1 px))",
    )
    parser.add_argument("--keep-outliers", action="store_true", help="do not drop outliers")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Read the file, calibrate, print. Bad input → message on stderr, exit code 2."""
    try:
        constants = constants_from_args(args)
        points = read_points(args.file)
        check_pixels_in_image(points, args.width, args.height, args.file)
        try:
            calibration = calibrate_coplanar(
                points.world,
                points.pixels,
                constants,
                full=args.full,
                reject_outliers=not args.keep_outliers,
                outlier_threshold_px=args.outlier_threshold,
            )
        except CalibrationInputError as err:
            # Name the file's lines rather than array rows.
            if err.rows:
                lines = ", ".join(str(points.line_numbers[r]) for r in err.rows[:10])
                more = f", … ({len(err.rows)} in all)" if len(err.rows) > 10 else ""
                raise ValueError(f"{args.file}:{lines}{more}: {err.reason}") from None
            raise ValueError(f"{args.file}: {err.reason}") from None
        check_fit(calibration, points, args.width, args.height, args.file)
    except (PointsFileError, ValueError) as err:
        print(f"calibrate-points: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT

    if args.json:
        print(json.dumps(result_json(calibration)))
    else:
        print(format_table(calibration, args.file))
    return 0


def _lines(points: PointsData, rows: Any) -> str:
    rows = [int(r) for r in rows]
    shown = ", ".join(str(points.line_numbers[r]) for r in rows[:LINES_SHOWN])
    return shown + (f", … ({len(rows)} in all)" if len(rows) > LINES_SHOWN else "")


def check_pixels_in_image(points: PointsData, width: int, height: int, source: str) -> None:
    """Refuse pixels more than :data:`PIXEL_MARGIN` outside the ``width`` × ``height`` image:
    a ``ValueError`` naming the file's lines."""
    x, y = points.pixels[:, 0], points.pixels[:, 1]
    low = -0.5 - PIXEL_MARGIN
    outside = ~((x >= low) & (x <= width - 0.5 + PIXEL_MARGIN) & (y >= low) & (y <= height - 0.5 + PIXEL_MARGIN))
    if outside.any():
        rows = np.flatnonzero(outside)
        first = points.pixels[rows[0]]
        raise ValueError(
            f"{source}:{_lines(points, rows)}: pixel outside the {width}x{height} image (the first: Xf {first[0]:g}, "
            f"Yf {first[1]:g}); is it the camera's image size (--width, --height)?"
        )


def check_fit(calibration: TsaiCalibration, points: PointsData, width: int, height: int, source: str) -> None:
    """Refuse a degenerate fit (non-finite, f not in (0, :data:`MAX_FOCAL_MM`] mm, or an RMS
    error beyond the image's diagonal): a ``ValueError`` naming the file and, when some points
    fit far worse than the rest, their lines."""
    values = {key: float(getattr(calibration, key)) for key in JSON_KEYS}
    diagonal = math.hypot(width, height)
    problem = None
    bad = [key for key, value in values.items() if not math.isfinite(value)]
    if bad:
        problem = f"{', '.join(bad)} not finite"
    elif not 0.0 < values["f"] <= MAX_FOCAL_MM:
        problem = f"f = {values['f']:.4g} mm (a lens has 0 < f <= {MAX_FOCAL_MM:g} mm)"
    elif values["rms_px"] > diagonal:
        problem = f"a reprojection RMS of {values['rms_px']:.4g} px, more than the image's diagonal"
    if problem is None:
        return
    where = source
    with np.errstate(all="ignore"):
        world = np.asarray(points.world, dtype=np.float64)
        error = np.hypot(*(calibration.camera.project(world) - points.pixels).T)
    if np.all(np.isfinite(error)) and error.max() > 10.0:
        worst = np.argsort(error)[::-1][: min(LINES_SHOWN, int(np.sum(error > 10.0)))]
        where = f"{source}:{_lines(points, worst)}"
        problem += f"; the worst-fitting points are {max(error):.4g} px off"
    raise ValueError(
        f"{where}: degenerate fit: {problem}. The points do not determine the camera: an almost affine view "
        "(a far camera, a narrow field), points bunched in a small part of the image, or wrong pixel sizes "
        "(--dx, --dy, --ncx, --nfx)"
    )


def constants_from_args(args: argparse.Namespace) -> CameraConstants:
    """The camera constants, with ``--dpx``/``--dpy`` turned into the dx, dy they imply."""
    dx = 0.01 if args.dx is None else args.dx
    dy = 0.01 if args.dy is None else args.dy
    if args.dpx is not None:
        implied_dx = args.dpx * args.nfx / args.ncx
        if args.dx is not None and not math.isclose(args.dx, implied_dx, rel_tol=1e-9):
            print(
                f"calibrate-points: note: --dpx {args.dpx:g} overrides --dx {args.dx:g} "
                f"(dx = dpx*Nfx/Ncx = {implied_dx:g})",
                file=sys.stderr,
            )
        dx = implied_dx
    if args.dpy is not None:
        if args.dy is not None and not math.isclose(args.dy, args.dpy, rel_tol=1e-9):
            print(f"calibrate-points: note: --dpy {args.dpy:g} overrides --dy {args.dy:g}", file=sys.stderr)
        dy = args.dpy
    cx = (args.width - 1) / 2.0 if args.cx is None else args.cx
    cy = (args.height - 1) / 2.0 if args.cy is None else args.cy
    return CameraConstants(
        ncx=args.ncx, nfx=args.nfx, dx=dx, dy=dy, cx=cx, cy=cy, sx=args.sx, width=args.width, height=args.height
    )


def result_json(calibration: TsaiCalibration) -> dict[str, float]:
    """Exactly :data:`JSON_KEYS`."""
    return {key: float(getattr(calibration, key)) for key in JSON_KEYS}


def format_table(calibration: TsaiCalibration, source: str) -> str:
    c = calibration
    mode = "full optimisation (R, T, f, kappa1, Cx, Cy)" if c.full else "basic (f, Tz, kappa1 refined)"
    centre_note = "refined" if c.full else "fixed"
    rows = [
        ("f", f"{c.f:.6f}", "mm"),
        ("kappa1", f"{c.kappa1:.6e}", "1/mm^2"),
        ("Tx", f"{c.Tx:.6f}", "world units"),
        ("Ty", f"{c.Ty:.6f}", "world units"),
        ("Tz", f"{c.Tz:.6f}", "world units"),
        ("Rx", f"{c.Rx:.6f}", f"rad ({math.degrees(c.Rx):.3f} deg)"),
        ("Ry", f"{c.Ry:.6f}", f"rad ({math.degrees(c.Ry):.3f} deg)"),
        ("Rz", f"{c.Rz:.6f}", f"rad ({math.degrees(c.Rz):.3f} deg)"),
        ("Cx", f"{c.Cx:.3f}", f"px ({centre_note})"),
        ("Cy", f"{c.Cy:.3f}", f"px ({centre_note})"),
    ]
    dropped = f", {c.n_dropped} dropped as outliers" if c.n_dropped else ", none dropped"
    lines = [f"Tsai coplanar calibration of {source}: {c.n_used} of {c.n_points} points used{dropped}", f"  {mode}"]
    lines += [f"  {name:<7} {value:>16}  {unit}" for name, value, unit in rows]
    lines.append(f"  reprojection error (px): mean {c.mean_px:.4f}  rms {c.rms_px:.4f}  max {c.max_px:.4f}")
    return "\n".join(lines)
