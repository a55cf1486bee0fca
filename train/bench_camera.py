"""Benchmark of the environmental cameras' renderer, for ``coopmcl bench sensors``.

Frames per second at the camera's resolution (320×240 by default) with the robot and three people
in view, sensor noise and lighting on; the same without moving bodies; the truth queries a
scorer calls per frame; and the one-off precompute per camera (rays, static scene, visible
floor). All single-threaded; each figure is the median of ``repeats`` repetitions after a warm-up
(no numba compilation timed) — the machine is shared.

``python -m train.bench_camera`` prints a table; ``--example PATH`` also writes one rendered frame.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from coopmcl_env.world.appearance import PERSON_HEIGHT
from coopmcl_env.world.camera import CameraSpec, PrecomputeTimes, SimCamera
from coopmcl_env.world.office import OFFICE_MAP_PATH, OFFICE_SCENARIO_PATH
from filters.maps import OccupancyGrid
from train.timing import median_seconds, row

FRAME_TARGET_PER_S = 500.0
EXAMPLE_PATH = Path("/tmp/coopmcl_camera_example.png")


def bench_scene() -> tuple[OccupancyGrid, CameraSpec]:
    """The built-in office and its camera 1 when they are there, else a synthetic 10 m × 8 m
    room with a camera in a corner (so the benchmark never depends on another module's data)."""
    if OFFICE_MAP_PATH.is_file() and OFFICE_SCENARIO_PATH.is_file():
        from coopmcl_env.world.scenario import load_scenario

        scenario = load_scenario(OFFICE_SCENARIO_PATH)
        if scenario.cameras:
            return scenario.grid, scenario.cameras[0]
    data = np.zeros((160, 200), dtype=np.int8)
    data[:3, :] = data[-3:, :] = data[:, :3] = data[:, -3:] = 100
    grid = OccupancyGrid(data=data, resolution=0.05, name="bench-room")
    return grid, CameraSpec("bench", (0.2, 0.2, 2.8), yaw=math.radians(38.0), pitch=math.radians(38.0))


def bodies_in_view(
    camera: SimCamera, rng: np.random.Generator, n_people: int = 3
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A robot pose whose marker the camera sees and ``n_people`` people wholly in view beside it
    (feet and head inside the image, at least 0.8 m from the robot and each other, not hiding
    the marker)."""
    grid = camera.grid
    rows, cols = np.nonzero(camera.visible_floor_region & (grid.distance >= 0.5))
    if rows.size == 0:
        raise ValueError(f"camera {camera.spec.id!r} sees no floor with 0.5 m clearance")
    cells = grid.cell_to_world(np.stack([rows, cols], axis=-1))
    for _ in range(1000):
        robot_xy = cells[rng.integers(cells.shape[0])]
        pose = np.array([robot_xy[0], robot_xy[1], rng.uniform(-math.pi, math.pi)])
        people: list[NDArray[np.float64]] = []
        for _ in range(200):
            if len(people) == n_people:
                break
            candidate = cells[rng.integers(cells.shape[0])]
            ends = camera.true_camera.project([[*candidate, 0.0], [*candidate, PERSON_HEIGHT]])
            if not np.all(camera.true_camera.in_image(ends)):
                continue
            if all(np.linalg.norm(candidate - p) >= 0.8 for p in [robot_xy, *people]):
                people.append(candidate)
        if len(people) == n_people and camera.marker_in_view(pose, people, min_pixels=20):
            return pose, np.array(people)
    raise ValueError(f"camera {camera.spec.id!r}: found no scene with the robot and {n_people} people in view")


def bench_camera(
    repeats: int = 7,
    frames: int = 200,
    build_repeats: int = 3,
    seed: int = 0,
    example_path: Path | None = None,
) -> list[dict[str, Any]]:
    """Rows ``{name, value, unit, comparison}``: frames/s with and without moving bodies, truth
    queries per second, and the per-camera precompute time. With ``example_path``, writes the
    benchmarked scene as a PNG there."""
    if repeats < 1 or frames < 1 or build_repeats < 1:
        raise ValueError(f"repeats, frames and build_repeats must be >= 1, got {repeats}, {frames}, {build_repeats}")
    grid, spec = bench_scene()
    camera, builds = _time_camera_builds(spec, grid, build_repeats)
    pose, people = bodies_in_view(camera, np.random.default_rng(seed))
    rows = _render_rows(camera, pose, people, frames, repeats, seed, where=f"camera {spec.id!r} on map {grid.name}")
    rows.append(_body_pixels_row(camera, pose, people))
    rows.append(_truth_queries_row(camera, pose, people, frames, repeats))
    rows.extend(_precompute_rows(camera, builds))
    if example_path is not None:
        write_example(camera, pose, people, example_path, seed)
    return rows


def _time_camera_builds(
    spec: CameraSpec, grid: OccupancyGrid, build_repeats: int
) -> tuple[SimCamera, list[tuple[float, PrecomputeTimes]]]:
    """Build the camera ``build_repeats`` times: the last camera, and each build's wall time with
    the camera's own split of its precompute."""
    builds = []
    for _ in range(build_repeats):
        started = time.perf_counter()
        camera = SimCamera(spec, grid)
        builds.append((time.perf_counter() - started, camera.precompute_times))
    return camera, builds


def _render_rows(
    camera: SimCamera,
    pose: NDArray[np.float64],
    people: NDArray[np.float64],
    frames: int,
    repeats: int,
    seed: int,
    where: str,
) -> list[dict[str, Any]]:
    """Frames/s of the scene with its moving bodies (wall and CPU time) and of the empty scene,
    lighting varying from frame to frame and noise on."""
    frame_rng = np.random.default_rng(seed + 1)
    lighting = 1.0 + 0.1 * np.sin(np.arange(frames) * 0.3)
    intr = camera.spec.intrinsics
    size = f"{intr.width}x{intr.height}"

    def render_full() -> None:
        for k in range(frames):
            camera.render(pose, people, stamp=0.1 * k, rng=frame_rng, lighting=float(lighting[k]))

    def render_static() -> None:
        for k in range(frames):
            camera.render(None, stamp=0.1 * k, rng=frame_rng, lighting=float(lighting[k]))

    full = frames / median_seconds(render_full, repeats)
    verdict = "meets" if full >= FRAME_TARGET_PER_S else "MISSES"
    # CPU time of this process: what one core delivers when other jobs share the machine.
    full_cpu = frames / median_seconds(render_full, repeats, clock=time.process_time)
    static = frames / median_seconds(render_static, repeats)
    return [
        row(
            f"camera frames {size}, robot + {len(people)} people in view ({where})",
            full,
            "frames/s",
            f"{verdict} target >= {FRAME_TARGET_PER_S:,.0f}; 1 thread, noise and lighting on",
        ),
        row(
            f"camera frames {size}, same scene, per CPU second",
            full_cpu,
            "frames/CPU-s",
            "process CPU time: insensitive to other jobs on a shared machine",
        ),
        row(f"camera frames {size}, empty scene", static, "frames/s", "lighting + noise pass only"),
    ]


def _body_pixels_row(camera: SimCamera, pose: NDArray[np.float64], people: NDArray[np.float64]) -> dict[str, Any]:
    """How much of the benchmarked frame the robot and the people cover (what the renderer draws)."""
    intr = camera.spec.intrinsics
    body_pixels = int(np.count_nonzero(camera.labels(pose, people)))
    return row(
        "pixels showing moving bodies in the benchmarked frame",
        body_pixels,
        "px",
        f"{100.0 * body_pixels / (intr.width * intr.height):.1f} % of the image",
    )


def _truth_queries_row(
    camera: SimCamera, pose: NDArray[np.float64], people: NDArray[np.float64], frames: int, repeats: int
) -> dict[str, Any]:
    """Pairs of the truth queries a scorer makes per frame, per second."""
    pairs = frames // 4

    def truth_queries() -> None:
        for _ in range(pairs):
            camera.marker_in_view(pose, people)
            camera.foreground_mask(pose, people)

    return row(
        "truth queries (marker_in_view + foreground_mask)",
        pairs / median_seconds(truth_queries, repeats),
        "pairs/s",
        "scoring side",
    )


def _precompute_rows(camera: SimCamera, builds: list[tuple[float, PrecomputeTimes]]) -> list[dict[str, Any]]:
    """The per-camera precompute (median over the builds) and its two largest parts."""
    total = statistics.median(seconds for seconds, _ in builds)
    static = statistics.median(times.static_scene_s for _, times in builds)
    visible = statistics.median(times.visible_floor_s for _, times in builds)
    return [
        row(
            "camera precompute (rays, static scene, visible floor, noise)",
            total,
            "s",
            f"once per camera; median of {len(builds)}",
        ),
        row(
            "  of which static scene (2x2 supersampled ray march)",
            static,
            "s",
            f"{camera.width * camera.height * 5 / static:,.0f} rays/s",
        ),
        row(
            "  of which visible floor region", visible, "s", f"{int(camera.visible_floor_region.sum()):,} visible cells"
        ),
    ]


def write_example(
    camera: SimCamera, pose: NDArray[np.float64], people: NDArray[np.float64], path: Path, seed: int = 0
) -> Path:
    """Write one noisy frame of the scene (BGR PNG), for a human to look at."""
    image = camera.render(pose, people, stamp=12.0, rng=np.random.default_rng(seed))
    path = Path(path)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")
    return path


def main(argv: list[str] | None = None) -> None:
    from train.reporting import format_table

    parser = argparse.ArgumentParser(description="Benchmark the environmental cameras' renderer.")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument(
        "--example",
        type=Path,
        nargs="?",
        const=EXAMPLE_PATH,
        default=None,
        metavar="PNG",
        help=f"also write the benchmarked frame (default path {EXAMPLE_PATH})",
    )
    args = parser.parse_args(argv)
    rows = bench_camera(repeats=args.repeats, frames=args.frames, example_path=args.example)
    print(format_table(rows, ("name", "value", "unit", "comparison")))
    if args.example:
        print(f"example frame: {args.example}")


if __name__ == "__main__":
    main()
