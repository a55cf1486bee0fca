"""Occupancy mapping with known poses (Probabilistic Robotics Table 9.1, inverse sensor model).

Each beam of each scan, cast from its known pose, lowers the log-odds of every cell it crosses
by ``l_miss`` and raises the cell of its end point by ``l_hit``; max-range beams ("no return")
change nothing — they are as often glass or a dark surface as open space, and clearing along
them would erase such walls. The accumulators are clamped to ``[l_min, l_max]`` so that a cell
seen free a thousand times can still become occupied when a door closes. The grid covers the
poses and hit end points with a margin; cells no beam touched are unknown (-1), the others carry
their occupancy probability as 0..100.

The known poses here are the SLAM-corrected poses of a log — ground truth, legitimately used to
*build* the map the robot is then given (the usual way to make a map for localization); the map is of this
project's own derivation and :func:`save_derived_map` says so beside it.

The traversal is Amanatides & Woo's voxel walk, one compiled loop over all beams of a log.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.maps import OccupancyGrid, save_map
from filters.messages import LaserScan
from filters.raycast import traversal_start
from filters.validation import check_positive


@dataclass(frozen=True)
class MappingParams:
    """Inverse-sensor-model log-odds and the grid's geometry.

    ``l_hit`` = log(0.7/0.3) and ``l_miss`` = log(0.4/0.6) are the textbook's values; the clamp
    ``[l_min, l_max]`` bounds how long a cell takes to flip. ``occupied_thresh`` and
    ``free_thresh`` are those of the saved trinary map (map_saver's 0.65 and 0.196).
    """

    resolution: float = 0.05
    l_hit: float = 0.85
    l_miss: float = -0.4
    l_min: float = -2.0
    l_max: float = 3.5
    margin: float = 1.0
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196

    def __post_init__(self) -> None:
        check_positive(self, ("resolution", "l_hit", "margin"))
        if not (math.isfinite(self.l_miss) and self.l_miss < 0):
            raise ValueError(f"MappingParams.l_miss must be negative, got {self.l_miss!r}")
        if not (self.l_min < 0 < self.l_max):
            raise ValueError(f"MappingParams needs l_min < 0 < l_max, got {self.l_min!r}, {self.l_max!r}")
        if not 0.0 <= self.free_thresh < self.occupied_thresh <= 1.0:
            raise ValueError("MappingParams needs 0 <= free_thresh < occupied_thresh <= 1")


@numba.njit(cache=True)
def _integrate_beams(logodds, touched, origin_x, origin_y, inv_res, sx, sy, ex, ey, hit, l_hit, l_miss, l_min, l_max):
    """Walk each beam with ``hit`` from (sx, sy) to (ex, ey): l_miss on the cells before the end
    cell, l_hit on the end cell; other beams are left out. Beams are applied in order."""
    height, width = logodds.shape
    for b in range(sx.shape[0]):
        if not hit[b]:
            continue
        x0 = (sx[b] - origin_x) * inv_res
        y0 = (sy[b] - origin_y) * inv_res
        x1 = (ex[b] - origin_x) * inv_res
        y1 = (ey[b] - origin_y) * inv_res
        cx = math.floor(x0)
        cy = math.floor(y0)
        tx = math.floor(x1)
        ty = math.floor(y1)
        dx = x1 - x0
        dy = y1 - y0
        step_x, t_max_x, t_delta_x = traversal_start(x0, cx, dx)
        step_y, t_max_y, t_delta_y = traversal_start(y0, cy, dy)
        for _ in range(abs(tx - cx) + abs(ty - cy)):
            if 0 <= cx < width and 0 <= cy < height:
                v = logodds[cy, cx] + l_miss
                logodds[cy, cx] = v if v > l_min else l_min
                touched[cy, cx] = True
            if t_max_x < t_max_y:
                cx += step_x
                t_max_x += t_delta_x
            else:
                cy += step_y
                t_max_y += t_delta_y
        if 0 <= tx < width and 0 <= ty < height:
            v = logodds[ty, tx] + l_hit
            logodds[ty, tx] = v if v < l_max else l_max
            touched[ty, tx] = True


def beam_endpoints(
    poses: ArrayLike, scans: Sequence[LaserScan], laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """World (M, 2) beam origins, (M, 2) end points and (M,) hit flags (not max-range) of all
    beams of all scans, scan by scan."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] != len(scans):
        raise ValueError(f"{p.shape[0]} poses for {len(scans)} scans")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must be finite")
    origins, ends, hits = [], [], []
    lx, ly, lt = (float(v) for v in laser_pose)
    for pose, scan in zip(p, scans, strict=True):
        z = np.asarray(scan.ranges, dtype=np.float64)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ox, oy = pose[0] + c * lx - s * ly, pose[1] + s * lx + c * ly
        a = pose[2] + lt + scan.angles
        hit = np.isfinite(z) & (z < scan.range_max) & (z > 0)
        zc = np.where(np.isfinite(z), np.minimum(z, scan.range_max), scan.range_max)
        origins.append(np.broadcast_to([ox, oy], (z.size, 2)))
        ends.append(np.stack([ox + zc * np.cos(a), oy + zc * np.sin(a)], axis=1))
        hits.append(hit)
    if not origins:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=bool)
    return np.concatenate(origins), np.concatenate(ends), np.concatenate(hits)


def build_occupancy_grid(
    poses: ArrayLike,
    scans: Sequence[LaserScan],
    params: MappingParams | None = None,
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    name: str = "map",
) -> tuple[OccupancyGrid, NDArray[np.float32]]:
    """The occupancy grid of ``scans`` taken at the known ``poses``, and its log-odds array."""
    params = MappingParams() if params is None else params
    origins, ends, hits = beam_endpoints(poses, scans, laser_pose)
    if not np.any(hits):
        raise ValueError("no beam returned a hit: nothing to map")
    points = np.concatenate([origins, ends[hits]])
    res = params.resolution
    low = np.floor((points.min(axis=0) - params.margin) / res) * res
    high = np.ceil((points.max(axis=0) + params.margin) / res) * res
    width, height = (round(float(v)) for v in (high - low) / res)
    logodds = np.zeros((height, width), dtype=np.float32)
    touched = np.zeros((height, width), dtype=bool)
    _integrate_beams(
        logodds,
        touched,
        float(low[0]),
        float(low[1]),
        1.0 / res,
        np.ascontiguousarray(origins[:, 0]),
        np.ascontiguousarray(origins[:, 1]),
        np.ascontiguousarray(ends[:, 0]),
        np.ascontiguousarray(ends[:, 1]),
        np.ascontiguousarray(hits),
        np.float32(params.l_hit),
        np.float32(params.l_miss),
        np.float32(params.l_min),
        np.float32(params.l_max),
    )
    probability = 1.0 - 1.0 / (1.0 + np.exp(logodds.astype(np.float64)))
    data = np.where(touched, np.round(100.0 * probability), -1).astype(np.int8)
    grid = OccupancyGrid(
        data, res, (float(low[0]), float(low[1])), params.occupied_thresh, params.free_thresh, name=name
    )
    logodds.flags.writeable = False
    return grid, logodds


def endpoint_agreement(grid: OccupancyGrid, endpoints: ArrayLike, cells: int = 2) -> float:
    """Fraction of world points within ``cells`` cells (centre to centre) of an occupied cell:
    how well scans agree with a map."""
    import cv2

    pts = np.asarray(endpoints, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return float("nan")
    not_occupied = np.pad(~grid.occupied, 1, constant_values=True).astype(np.uint8)
    dist = cv2.distanceTransform(not_occupied, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    rc = grid.world_to_cell(pts)
    inside = grid.in_bounds(rc)
    near = np.zeros(pts.shape[0], dtype=bool)
    near[inside] = dist[rc[inside, 0], rc[inside, 1]] <= cells + 1e-6
    return float(near.mean())


SOURCE_TEMPLATE = """# {title}

An occupancy-grid map **of this project's own derivation** (coopmcl, `filters/mapping.py`), in the
ROS `map_server` format: `{yaml}` + `{pgm}`.

- Data: {attribution}
- Made by occupancy mapping with known poses: every `FLASER` scan of the log, cast from the log's
  SLAM-corrected pose, log-odds ray casting (hit {l_hit:+.2f}, miss {l_miss:+.2f}, clamped to
  [{l_min:.1f}, {l_max:.1f}]); max-range readings (no return, or beyond {max_range:g} m) left out; cells no beam
  touched are unknown. Resolution {resolution:g} m, {width} × {height} cells ({width_m:.2f} m × {height_m:.2f} m),
  origin ({origin_x:.2f}, {origin_y:.2f}).
- Command: `{command}`
- {scans} scans, {beams} beams, {hits} hits; {agreement:.1%} of the hit end points lie within two cells of an
  occupied cell.
- Licence: the map is ours (derived data, shipped with coopmcl under its licence); the source log is
  not shipped — it carries no explicit licence (attribution-required at best), see the log's SOURCE.md.
"""


def save_derived_map(
    grid: OccupancyGrid,
    yaml_path: str | Path,
    *,
    title: str,
    attribution: str,
    command: str,
    params: MappingParams,
    max_range: float,
    n_scans: int,
    n_beams: int,
    n_hits: int,
    agreement: float,
) -> Path:
    """Save the map (YAML + PGM) with a header comment and a SOURCE.md saying it is derived."""
    path = save_map(grid, yaml_path, mode="trinary")
    header = f"# {title}: derived by coopmcl (filters/mapping.py) from {attribution}. See SOURCE.md.\n"
    path.write_text(header + path.read_text())
    text = SOURCE_TEMPLATE.format(
        title=title,
        yaml=path.name,
        pgm=path.with_suffix(".pgm").name,
        attribution=attribution,
        l_hit=params.l_hit,
        l_miss=params.l_miss,
        l_min=params.l_min,
        l_max=params.l_max,
        max_range=max_range,
        resolution=grid.resolution,
        width=grid.shape[1],
        height=grid.shape[0],
        width_m=grid.width_m,
        height_m=grid.height_m,
        origin_x=grid.origin[0],
        origin_y=grid.origin[1],
        command=command,
        scans=n_scans,
        beams=n_beams,
        hits=n_hits,
        agreement=agreement,
    )
    (path.parent / "SOURCE.md").write_text(text)
    return path


INTEL_ATTRIBUTION = (
    "Intel Research Lab dataset, Dirk Hähnel, via Radish; SLAM-corrected copy from Schaefer et al., IROS 2018 (PLE) "
    "(github.com/acschaefer/ple, data/carmen/intel-corrected.log.gz)"
)


def map_from_carmen_log(
    log_path: str | Path, params: MappingParams | None = None, max_range: float | None = None, skip_bad: bool = False
) -> tuple[OccupancyGrid, dict[str, float]]:
    """Map a CARMEN log's scans at its corrected poses; returns the grid and a summary."""
    from filters.logs.carmen import USABLE_RANGE, CarmenReader, FLaserRecord, laser_scan

    params = MappingParams() if params is None else params
    max_range = USABLE_RANGE if max_range is None else max_range
    records: Iterable[object] = CarmenReader(log_path, skip_bad=skip_bad)
    flasers = [r for r in records if isinstance(r, FLaserRecord)]
    if not flasers:
        raise ValueError(f"{log_path}: no FLASER scan in the log")
    scans = [laser_scan(r, max_range=max_range) for r in flasers]
    poses = np.array([r.pose for r in flasers])
    grid, _ = build_occupancy_grid(poses, scans, params, name=Path(log_path).name.split(".")[0])
    _, ends, hits = beam_endpoints(poses, scans)
    summary = {
        "scans": len(scans),
        "beams": int(hits.size),
        "hits": int(hits.sum()),
        "agreement": endpoint_agreement(grid, ends[hits]),
    }
    return grid, summary


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m filters.mapping LOG OUT.yaml``: build and save a map of a corrected CARMEN log."""
    parser = argparse.ArgumentParser(prog="python -m filters.mapping", description=main.__doc__)
    parser.add_argument("log", type=Path)
    parser.add_argument("out", type=Path, help="the map's YAML path (PGM and SOURCE.md beside it)")
    parser.add_argument("--resolution", type=float, default=MappingParams.resolution)
    parser.add_argument("--max-range", type=float, default=None, help="usable range (m); default 20")
    parser.add_argument("--title", default="Intel Research Lab (Seattle), occupancy grid")
    parser.add_argument("--attribution", default=INTEL_ATTRIBUTION)
    parser.add_argument("--skip-bad", action="store_true")
    args = parser.parse_args(argv)
    from filters.logs.carmen import USABLE_RANGE

    params = MappingParams(resolution=args.resolution)
    max_range = USABLE_RANGE if args.max_range is None else args.max_range
    grid, summary = map_from_carmen_log(args.log, params, max_range, args.skip_bad)
    command = "python -m filters.mapping " + " ".join([args.log.name, str(args.out), *(argv or sys.argv[1:])[2:]])
    path = save_derived_map(
        grid,
        args.out,
        title=args.title,
        attribution=args.attribution,
        command=command.strip(),
        params=params,
        max_range=max_range,
        n_scans=summary["scans"],
        n_beams=summary["beams"],
        n_hits=summary["hits"],
        agreement=summary["agreement"],
    )
    print(
        f"{path}: {grid.shape[1]} x {grid.shape[0]} cells at {grid.resolution} m; "
        f"{summary['agreement']:.1%} of the end points within two cells of an occupied cell"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
