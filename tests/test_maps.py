"""map_server maps: reading, writing, the shipped real maps, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from coopmcl_env.assets import BUILTIN_MAPS, REAL_MAPS
from filters.maps import MapFileError, OccupancyGrid, load_map, pixels_to_occupancy, save_map


def _random_grid(rng: np.random.Generator, shape=(37, 53)) -> OccupancyGrid:
    data = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=shape, p=[0.2, 0.6, 0.2])
    return OccupancyGrid(data=data, resolution=0.05, origin=(-1.25, 3.5), name="random")


def test_trinary_round_trip(tmp_path):
    grid = _random_grid(np.random.default_rng(0))
    path = save_map(grid, tmp_path / "m.yaml")
    back = load_map(path)
    assert np.array_equal(back.data, grid.data)
    assert back.resolution == grid.resolution and back.origin == grid.origin
    assert np.array_equal(back.blocked, grid.blocked)


def test_scale_round_trip_keeps_graded_values(tmp_path):
    rng = np.random.default_rng(1)
    # every value an 8-bit scale-mode image can hold
    pixels = rng.integers(0, 256, size=(20, 30)).astype(np.uint8)
    data = pixels_to_occupancy(pixels, "scale", False, 0.65, 0.196)
    assert len(np.unique(data)) > 50
    grid = OccupancyGrid(data=data, resolution=0.1, occupied_thresh=0.65, free_thresh=0.196)
    back = load_map(save_map(grid, tmp_path / "s.yaml", mode="scale"))
    assert np.array_equal(back.data, grid.data)


def test_image_rows_are_flipped_so_row_zero_is_the_origin(tmp_path):
    image = np.full((4, 6), 254, np.uint8)
    image[0, 5] = 0  # top-right pixel of the image = highest y, highest x
    import cv2

    cv2.imwrite(str(tmp_path / "m.pgm"), image)
    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    grid = load_map(tmp_path / "m.yaml")
    assert grid.occupied[3, 5] and grid.occupied.sum() == 1
    assert grid.is_blocked(np.array([[1.0 + 5.75 * 0.5 / 0.5 * 0.5, 2.0 + 3.5 * 0.5]]))[0]
    assert np.allclose(grid.cell_to_world([3, 5]), [1.0 + 5.5 * 0.5, 2.0 + 3.5 * 0.5])


def test_world_cell_transforms_are_inverse():
    grid = _random_grid(np.random.default_rng(2))
    rc = np.stack(np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij"), -1).reshape(-1, 2)
    assert np.array_equal(grid.world_to_cell(grid.cell_to_world(rc)), rc)


def test_distance_field_matches_brute_force():
    grid = _random_grid(np.random.default_rng(3), shape=(25, 31))
    rows, cols = np.nonzero(grid.blocked)
    blocked_xy = grid.cell_to_world(np.stack([rows, cols], -1))
    fr, fc = np.nonzero(grid.free)
    free_xy = grid.cell_to_world(np.stack([fr, fc], -1))
    d = np.sqrt(((free_xy[:, None, :] - blocked_xy[None, :, :]) ** 2).sum(-1)).min(1)
    # the border counts as blocked: distance to the nearest outside cell centre
    border = np.minimum.reduce([fr + 1, fc + 1, grid.shape[0] - fr, grid.shape[1] - fc]) * grid.resolution
    assert np.allclose(grid.distance[fr, fc], np.minimum(d, border), atol=1e-4)
    assert np.all(grid.distance[grid.blocked] == 0)


def test_sample_free_poses_respects_clearance():
    grid = load_map(BUILTIN_MAPS["willow-garage-office"])
    poses = grid.sample_free_poses(np.random.default_rng(4), 5000, clearance=0.3)
    rc = grid.world_to_cell(poses[:, :2])
    assert np.all(grid.free[rc[:, 0], rc[:, 1]])
    assert np.all(grid.distance[rc[:, 0], rc[:, 1]] >= 0.3)
    assert np.all((poses[:, 2] > -np.pi) & (poses[:, 2] <= np.pi))
    # uniform in heading
    assert abs(np.mean(np.cos(poses[:, 2]))) < 0.05


def test_derived_arrays_are_read_only():
    grid = _random_grid(np.random.default_rng(5))
    for array in (grid.data, grid.free, grid.blocked, grid.occupied, grid.distance):
        with pytest.raises(ValueError):
            array[0, 0] = 1


@pytest.mark.parametrize("name", REAL_MAPS)
def test_every_shipped_real_map_loads_plausibly(name):
    grid = load_map(BUILTIN_MAPS[name])
    n = grid.data.size
    assert 0.02 * n < grid.free.sum() < 0.95 * n
    assert grid.occupied.sum() > 100
    # free space is enclosed: free cells are next to something that blocks
    assert grid.distance[grid.free].max() < 6.0
    assert (BUILTIN_MAPS[name].parent / "SOURCE.md").is_file()


def test_willow_mid_grey_walls_block():
    grid = load_map(BUILTIN_MAPS["willow-garage-office"])
    import cv2

    image = cv2.imread(str(BUILTIN_MAPS["willow-garage-office"].with_suffix(".pgm")), cv2.IMREAD_UNCHANGED)
    mid_grey = np.flipud((image >= 89) & (image <= 204))
    assert mid_grey.sum() > 5000
    assert grid.occupied.sum() < 1000  # strict thresholds keep almost none of them...
    assert np.all(grid.blocked[mid_grey])  # ...but every mid-grey wall pixel blocks
    assert not np.any(grid.free[mid_grey])


def test_depot_unknown_pixels_stay_unknown_despite_free_thresh():
    grid = load_map(BUILTIN_MAPS["nav2-depot"])
    assert grid.free_thresh == 0.25
    assert grid.unknown.sum() == 8894 and grid.free.sum() == 170587


def test_pixel_semantics_negate_and_raw():
    pixels = np.array([[0, 100, 205, 254, 255]], dtype=np.uint8)
    trinary = pixels_to_occupancy(pixels, "trinary", False, 0.65, 0.196)
    assert trinary.tolist() == [[100, -1, -1, 0, 0]]
    negated = pixels_to_occupancy(pixels, "trinary", True, 0.65, 0.196)
    assert negated.tolist() == [[0, -1, -1, 100, 100]]
    raw = pixels_to_occupancy(np.array([[0, 50, 100, 101, 255]], np.uint8), "raw", False, 0.65, 0.196)
    assert raw.tolist() == [[0, 50, 100, -1, -1]]


# ---------------------------------------------------------------------- bad input
def _write_map(tmp_path, **overrides):
    import cv2

    cv2.imwrite(str(tmp_path / "m.pgm"), np.full((5, 5), 254, np.uint8))
    meta = {
        "image": "m.pgm",
        "resolution": 0.05,
        "origin": [0.0, 0.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    for key, value in overrides.items():
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(meta))
    return path


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"resolution": -0.05}, "resolution"),
        ({"resolution": "fine"}, "resolution"),
        ({"mode": "fuzzy"}, "mode"),
        ({"image": None}, "image"),
        ({"image": "absent.pgm"}, "image"),
        ({"negate": 2}, "negate"),
        ({"origin": [0, 0]}, "origin"),
        ({"origin": [0, 0, 0.5]}, "origin"),
        ({"free_thresh": 0.9}, "free_thresh"),
        ({"occupied_thresh": 1.5}, "occupied_thresh"),
    ],
)
def test_bad_yaml_fields_name_file_and_field(tmp_path, overrides, field):
    path = _write_map(tmp_path, **overrides)
    with pytest.raises(MapFileError) as info:
        load_map(path)
    assert str(path) in str(info.value) and field in str(info.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(MapFileError, match="not found"):
        load_map(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [unclosed\n")
    with pytest.raises(MapFileError, match="not valid YAML"):
        load_map(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(MapFileError, match="mapping"):
        load_map(bad)


def test_image_that_does_not_match_its_yaml(tmp_path):
    path = _write_map(tmp_path)
    (tmp_path / "m.pgm").write_bytes(b"this is not an image")
    with pytest.raises(MapFileError, match="image"):
        load_map(path)
    import cv2

    cv2.imwrite(str(tmp_path / "m16.png"), np.full((4, 4), 60000, np.uint16))
    path16 = _write_map(tmp_path, image="m16.png")
    with pytest.raises(MapFileError, match="8-bit"):
        load_map(path16)


def test_invalid_grid_construction():
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(data=np.zeros((3, 3), np.int8), resolution=0.0)
    with pytest.raises(ValueError, match="values"):
        OccupancyGrid(data=np.full((3, 3), 101), resolution=0.1)


def test_surface_distance_grows_behind_walls():
    data = np.zeros((20, 20), np.int8)
    data[:, 10:] = -1  # unknown beyond x = 10 cells
    data[:, 10] = 100  # a wall at column 10
    grid = OccupancyGrid(data=data, resolution=0.1)
    assert grid.surface[:, 10].all() and not grid.surface[:, 15].any()
    # on the free side both fields agree; behind the wall only the surface distance grows
    assert grid.surface_distance[5, 5] == pytest.approx(grid.distance[5, 5], abs=1e-3)
    assert grid.distance[5, 15] == 0.0 and grid.surface_distance[5, 15] == pytest.approx(0.5, abs=1e-3)
