"""Occupancy mapping with known poses: a synthetic room mapped from its own log (fast), the shipped
Intel lab map checked against the log's corrected-pose scans (slow; skipped without the log)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_carmen import INTEL_LOG, needs_intel_log, room_grid, write_synthetic_log

from filters.logs.carmen import CarmenReader, FLaserRecord, laser_scan
from filters.mapping import (
    MappingParams,
    beam_endpoints,
    build_occupancy_grid,
    endpoint_agreement,
    map_from_carmen_log,
    save_derived_map,
)
from filters.maps import OccupancyGrid, load_map
from filters.messages import LaserScan

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "coopmcl_env/data/maps/intel-lab/intel-lab.yaml"


def test_a_single_beam_clears_its_cells_and_marks_its_end():
    scan = LaserScan(0.0, 0.0, 1.0, 10.0, np.array([2.0]))
    grid, logodds = build_occupancy_grid([[0.02, 0.02, 0.0]], [scan], MappingParams(resolution=0.1, margin=0.5))
    row = grid.world_to_cell([[1.0, 0.02]])[0, 0]
    cols = grid.world_to_cell([[0.02 + 0.1 * k, 0.02] for k in range(20)])[:, 1]
    assert np.all(logodds[row, cols] == pytest.approx(-0.4))
    end = grid.world_to_cell([[2.02, 0.02]])[0]
    assert logodds[end[0], end[1]] == pytest.approx(0.85)
    assert grid.data[end[0], end[1]] == round(100 / (1 + math.exp(-0.85)))
    assert np.count_nonzero(grid.data >= 0) == 21  # the rest was never touched: unknown


def test_max_range_beams_change_nothing():
    scan = LaserScan(0.0, 0.0, 1.0, 10.0, np.array([2.0, 10.0]))
    _, _, hits = beam_endpoints([[0.0, 0.0, 0.0]], [scan])
    assert hits.tolist() == [True, False]
    grid, logodds = build_occupancy_grid(
        [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        [scan, LaserScan(0.0, 1.3, 1.0, 10.0, np.array([9.0]))],
        MappingParams(resolution=0.1),
    )  # a hit makes the grid cover it
    along_second = grid.world_to_cell([[math.cos(1.0) * d, math.sin(1.0) * d] for d in (1.0, 3.0, 6.0)])
    assert np.all(logodds[along_second[:, 0], along_second[:, 1]] == 0.0)


def test_log_odds_are_clamped():
    scan = LaserScan(0.0, 0.0, 1.0, 10.0, np.array([1.0]))
    params = MappingParams(resolution=0.1, l_max=2.0, l_min=-1.0)
    _, logodds = build_occupancy_grid(np.zeros((50, 3)), [scan] * 50, params)
    assert logodds.max() == pytest.approx(2.0) and logodds.min() == pytest.approx(-1.0)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="l_miss"):
        MappingParams(l_miss=0.4)
    with pytest.raises(ValueError, match="resolution"):
        MappingParams(resolution=0.0)
    with pytest.raises(ValueError, match="2 poses for 1 scans"):
        build_occupancy_grid(np.zeros((2, 3)), [LaserScan(0.0, 0.0, 1.0, 10.0, np.array([1.0]))])


def test_the_synthetic_room_is_mapped_where_its_walls_are(tmp_path):
    truth = write_synthetic_log(tmp_path / "room.log.gz", n_scans=40)
    grid, summary = map_from_carmen_log(tmp_path / "room.log.gz", max_range=20.0)
    assert summary["scans"] == 40 and summary["agreement"] > 0.95
    room = truth["grid"]
    occupied_xy = grid.cell_to_world(np.argwhere(grid.occupied))
    # Every mapped obstacle lies on (within 2 cells of) a true one ...
    assert np.mean(room.clearance(occupied_xy) <= 0.1 + 1e-6) > 0.97
    # ... and the mapped free space is truly free.
    free_xy = grid.cell_to_world(np.argwhere(grid.free))
    assert np.mean(~room.is_blocked(free_xy)) > 0.99
    assert grid.free.sum() * grid.resolution**2 > 0.6 * room.free.sum() * room.resolution**2


def map_synthetic_log(log: Path, map_yaml: Path) -> tuple[OccupancyGrid, Path]:
    """The map of a synthetic room log (default mapping parameters), saved as a derived map at
    ``map_yaml``: the grid and the saved YAML's path."""
    params = MappingParams()
    grid, summary = map_from_carmen_log(log, params)
    path = save_derived_map(
        grid,
        map_yaml,
        title="Room",
        attribution="a synthetic log",
        command="test",
        params=params,
        max_range=20.0,
        n_scans=summary["scans"],
        n_beams=summary["beams"],
        n_hits=summary["hits"],
        agreement=summary["agreement"],
    )
    return grid, path


def test_the_saved_map_says_it_is_derived_and_reads_back(tmp_path):
    write_synthetic_log(tmp_path / "room.log", n_scans=20)
    grid, path = map_synthetic_log(tmp_path / "room.log", tmp_path / "map/room.yaml")
    text = path.read_text()
    assert text.startswith("# Room: derived by coopmcl") and yaml.safe_load(text)["resolution"] == 0.05
    assert "own derivation" in (path.parent / "SOURCE.md").read_text()
    loaded = load_map(path)
    np.testing.assert_array_equal(loaded.occupied, grid.occupied)
    np.testing.assert_array_equal(loaded.free, grid.free)


def test_endpoint_agreement_of_a_map_with_its_own_walls():
    room = room_grid()
    xs = np.linspace(0.5, 6.5, 50)
    on_wall = np.stack([xs, np.full_like(xs, 0.07)], axis=1)
    in_room = np.stack([xs, np.full_like(xs, 2.5)], axis=1)
    assert endpoint_agreement(room, on_wall) == 1.0
    assert endpoint_agreement(room, in_room) == 0.0


# ---------------------------------------------------------------------- the Intel lab
@pytest.mark.slow
def test_the_shipped_intel_map_has_its_size_and_says_where_it_comes_from():
    grid = load_map(SHIPPED)
    assert grid.resolution == 0.05 and grid.shape == (761, 814)
    rows, cols = np.nonzero(grid.occupied)
    # The building: walls spanning about 28 m × 29 m (the corrected path spans 25.8 m × 26.0 m).
    span_x = (np.percentile(cols, 99.5) - np.percentile(cols, 0.5)) * grid.resolution
    span_y = (np.percentile(rows, 99.5) - np.percentile(rows, 0.5)) * grid.resolution
    assert 26.0 < span_x < 32.0 and 26.0 < span_y < 32.0
    assert 0.2 < grid.free.mean() < 0.6
    source = (SHIPPED.parent / "SOURCE.md").read_text()
    assert "own derivation" in source and "Dirk Hähnel" in source and "Schaefer et al., IROS 2018" in source
    assert "derived by coopmcl" in SHIPPED.read_text()


@pytest.mark.slow
@needs_intel_log
def test_the_corrected_pose_scans_agree_with_the_shipped_intel_map():
    grid = load_map(SHIPPED)
    scans = [r for r in CarmenReader(INTEL_LOG) if isinstance(r, FLaserRecord)]
    poses = np.array([r.pose for r in scans])
    _, ends, hits = beam_endpoints(poses, [laser_scan(r) for r in scans])
    assert endpoint_agreement(grid, ends[hits], cells=2) > 0.9


@pytest.mark.slow
@needs_intel_log
def test_rebuilding_the_intel_map_reproduces_the_shipped_one():
    rebuilt, summary = map_from_carmen_log(INTEL_LOG)
    shipped = load_map(SHIPPED)
    assert rebuilt.shape == shipped.shape and rebuilt.origin == pytest.approx(shipped.origin)
    np.testing.assert_array_equal(rebuilt.occupied, shipped.occupied)
    np.testing.assert_array_equal(rebuilt.free, shipped.free)
    assert summary["agreement"] > 0.9
