"""Environmental cameras, the truth side: projection, rendered images and the truths for scoring.

The scenes are small synthetic rooms drawn into a numpy grid, so these tests depend on no
shipped map. Reference computations are written here independently of the code under test.
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from coopmcl_env.world import appearance as look
from coopmcl_env.world import render_camera as kernels
from coopmcl_env.world.camera import DEFAULT_INTRINSICS, CameraSpec, SimCamera
from filters.camera_model import TsaiIntrinsics
from filters.maps import OccupancyGrid

RESOLUTION = 0.05
# Inner wall: x in [7.0, 7.15), everywhere except a door y in [3.0, 4.0).
INNER_WALL_X = (7.0, 7.15)


def room_grid() -> OccupancyGrid:
    """12 m × 8 m room, 15 cm outer walls, an inner wall with a door at x = 7 m."""
    data = np.zeros((160, 240), dtype=np.int8)
    data[:3, :] = 100
    data[-3:, :] = 100
    data[:, :3] = 100
    data[:, -3:] = 100
    data[:, 140:143] = 100
    data[60:80, 140:143] = 0
    return OccupancyGrid(data=data, resolution=RESOLUTION, name="test-room")


@pytest.fixture(scope="module")
def grid() -> OccupancyGrid:
    return room_grid()


@pytest.fixture(scope="module")
def spec() -> CameraSpec:
    # On the west wall, looking east-north-east and down: floor only, no horizon in view.
    return CameraSpec("cam1", (0.25, 1.0, 2.8), yaw=math.radians(20.0), pitch=math.radians(40.0))


@pytest.fixture(scope="module")
def camera(spec: CameraSpec, grid: OccupancyGrid) -> SimCamera:
    return SimCamera(spec, grid)


def marker_segment(image: np.ndarray) -> np.ndarray:
    """Marker pixels by colour, as a simple detector would find them: saturated magenta hue."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    return cv2.inRange(hsv, (140, 150, 80), (160, 255, 255)) > 0


# ------------------------------------------------------------------------------- projection
def reference_project(
    points: np.ndarray,
    intr: TsaiIntrinsics,
    position: tuple[float, float, float],
    yaw: float,
    pitch: float,
    roll: float,
) -> np.ndarray:
    """Pinhole plus Tsai's κ1, built from elementary rotations; the distortion cubic
    κ1·Rd³ + Rd − Ru = 0 solved with numpy.roots (the model uses Newton's method)."""

    def rot_z(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    def rot_y(a: float) -> np.ndarray:
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    # Camera axes (columns right, down, forward) for a level camera looking along +x, then
    # pitched down about the world y axis and turned to the heading.
    level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    axes = rot_z(yaw) @ rot_y(pitch) @ level
    roll_in_camera = np.array(
        [[math.cos(roll), math.sin(roll), 0], [-math.sin(roll), math.cos(roll), 0], [0, 0, 1]]
    )
    world_to_camera = roll_in_camera @ axes.T
    out = []
    for p in points:
        xc, yc, zc = world_to_camera @ (p - np.asarray(position))
        xu, yu = intr.f * xc / zc, intr.f * yc / zc
        ru = math.hypot(xu, yu)
        roots = np.roots([intr.kappa1, 0.0, 1.0, -ru])
        real = roots[np.abs(roots.imag) < 1e-9].real
        rd = real[np.argmin(np.abs(real - ru))]
        xd, yd = xu * rd / ru, yu * rd / ru
        dpx = intr.dx * intr.ncx / intr.nfx
        out.append([intr.sx * xd / dpx + intr.cx, yd / intr.dy + intr.cy])
    return np.array(out)


@pytest.mark.parametrize("roll", [0.0, 0.05])
def test_projection_matches_independent_reference(grid: OccupancyGrid, roll: float) -> None:
    spec = CameraSpec("cam-ref", (0.3, 0.4, 2.7), yaw=math.radians(35.0), pitch=math.radians(42.0), roll=roll)
    camera = spec.camera()
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(1.5, 6.0, 40), rng.uniform(0.5, 5.0, 40), rng.uniform(0.0, 1.8, 40)])
    expected = reference_project(points, spec.intrinsics, spec.position, spec.yaw, spec.pitch, spec.roll)
    assert np.nanmax(np.abs(camera.project(points) - expected)) < 1e-6
    # The renderer's kernel-side projection (its bounding boxes) is the same model.
    vector = SimCamera(spec, grid, supersample=1)._camera_vector()
    inside = [kernels._project(vector, *p) for p in points]
    assert all(ok for _, _, ok in inside)
    assert np.max(np.abs(np.array([[u, v] for u, v, _ in inside]) - expected)) < 1e-6


def test_pixel_rays_round_trip(camera: SimCamera) -> None:
    rays = camera.pixel_rays
    rng = np.random.default_rng(5)
    v = rng.integers(0, camera.height, 50)
    u = rng.integers(0, camera.width, 50)
    points = camera.true_camera.centre + 3.0 * rays[v, u]
    assert np.max(np.abs(camera.true_camera.project(points) - np.column_stack([u, v]))) < 1e-6


# ------------------------------------------------------------------------------- images
POSES = [(2.5, 2.2, 0.0), (3.5, 3.0, 1.2), (4.5, 2.0, -2.5), (5.5, 4.0, 3.0), (3.0, 4.2, -0.7)]


def test_image_dtype_shape_and_bgr_order(camera: SimCamera) -> None:
    people = [[4.0, 4.5]]
    image = camera.render((2.5, 2.2, 0.0), people, people_colours=[(30, 30, 220)])  # a red shirt
    assert image.dtype == np.uint8 and image.shape == (240, 320, 3)
    shirt = (camera.labels((2.5, 2.2, 0.0), people) == kernels.LABEL_PERSON0) & (
        camera.labels(None, people) == kernels.LABEL_PERSON0
    )
    pixels = image[shirt].astype(int)
    assert pixels.shape[0] > 50
    # OpenCV order: red lives in channel 2.
    assert np.median(pixels[:, 2] - pixels[:, 0]) > 100


@pytest.mark.parametrize("pose", POSES)
def test_marker_centroid_at_projected_centre(camera: SimCamera, pose: tuple[float, float, float]) -> None:
    image = camera.render(pose)
    mask = marker_segment(image)
    assert np.array_equal(mask, camera.marker_mask(pose)), "the colour segmentation finds exactly the marker"
    v, u = np.nonzero(mask)
    assert u.size >= 20
    centroid = np.array([u.mean(), v.mean()])
    assert np.linalg.norm(centroid - camera.marker_pixel(pose)) < 0.5
    assert camera.marker_in_view(pose)


def test_marker_looks_the_same_for_any_heading(camera: SimCamera) -> None:
    x, y = 3.5, 3.0
    reference = camera.render((x, y, 0.0))
    reference_mask = marker_segment(reference)
    assert reference_mask.sum() > 20
    for theta in np.linspace(-math.pi, math.pi, 9):
        image = camera.render((x, y, theta))
        mask = marker_segment(image)
        assert np.array_equal(mask, reference_mask)
        assert np.array_equal(image[mask], reference[mask])


def test_person_between_camera_and_robot_hides_marker(camera: SimCamera) -> None:
    pose = (4.5, 2.6, 0.3)
    assert camera.marker_in_view(pose)
    centre = camera.true_camera.centre
    # A person on the line of sight, 1.2 m in front of the robot (seen from the camera).
    direction = np.array(pose[:2]) - centre[:2]
    person = np.array(pose[:2]) - 1.2 * direction / np.linalg.norm(direction)
    assert not camera.marker_in_view(pose, [person])
    assert not marker_segment(camera.render(pose, [person])).any()
    assert not camera.marker_mask(pose, [person]).any()
    # Moved aside, the same person no longer hides it.
    aside = person + 1.0 * np.array([-direction[1], direction[0]]) / np.linalg.norm(direction)
    assert camera.marker_in_view(pose, [aside])


def test_walls_occlude(grid: OccupancyGrid) -> None:
    # A camera that looks through the inner wall's door: a robot beside the door, behind the
    # wall, projects into the image but is hidden; one in the doorway is seen.
    spec = CameraSpec("cam-door", (3.0, 3.5, 2.8), yaw=0.0, pitch=math.radians(35.0))
    camera = SimCamera(spec, grid, supersample=1)
    hidden = (8.2, 1.9, 0.0)
    seen = (8.2, 3.5, 0.0)
    assert camera.true_camera.in_image(camera.marker_pixel(hidden))
    assert not camera.marker_in_view(hidden)
    assert not marker_segment(camera.render(hidden)).any()
    assert camera.marker_in_view(seen)
    assert marker_segment(camera.render(seen)).sum() > 5
    # The wall face is in the static scene.
    assert (camera.static_kind == kernels.KIND_WALL).sum() > 1000


def test_depth_order_between_people_and_robot(camera: SimCamera) -> None:
    pose = (4.0, 3.0, 0.0)
    centre = camera.true_camera.centre
    direction = np.array(pose[:2]) - centre[:2]
    direction /= np.linalg.norm(direction)
    behind = np.array(pose[:2]) + 1.0 * direction
    labels = camera.labels(pose, [behind])
    assert (labels == kernels.LABEL_MARKER).sum() > 20  # the robot is in front of the person
    robot_pixels = camera.labels(pose) >= kernels.LABEL_ROBOT
    assert not np.any(labels[robot_pixels] >= kernels.LABEL_PERSON0)


def test_same_seed_same_frames_and_noise_varies(camera: SimCamera, spec: CameraSpec, grid: OccupancyGrid) -> None:
    people = [[4.0, 4.5], [5.0, 2.0]]

    def frames(seed: int) -> list[np.ndarray]:
        rng = np.random.default_rng(seed)
        return [camera.render((3.0, 3.0, 0.2 * k), people, stamp=0.1 * k, rng=rng, lighting=0.9) for k in range(3)]

    a, b = frames(11), frames(11)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], frames(12)[0])
    clean = camera.render((3.0, 3.0, 0.0), people, lighting=0.9)
    residual = a[0].astype(float) - clean
    assert 1.0 < residual.std() < 4.0  # sensor noise of about noise_sigma grey levels
    # The static texture is a function of texture_seed alone.
    again = SimCamera(spec, grid)
    assert np.array_equal(again.render(None), camera.render(None))
    other = SimCamera(spec, grid, texture_seed=1)
    assert not np.array_equal(other.render(None), camera.render(None))


def test_lighting_scales_the_image(camera: SimCamera) -> None:
    bright = camera.render(None, lighting=1.0).astype(float)
    dim = camera.render(None, lighting=0.6).astype(float)
    ratio = dim.mean() / bright.mean()
    assert 0.55 < ratio < 0.65


def test_floor_texture_has_contrast(camera: SimCamera) -> None:
    """Background subtraction needs something to model: tiles and joints, not a flat floor."""
    image = camera.render(None)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    floor = camera.static_kind == kernels.KIND_FLOOR
    assert floor.mean() > 0.8
    assert grey[floor].std() > 8.0


def test_foreground_mask_is_where_people_change_the_image(camera: SimCamera) -> None:
    pose = (3.0, 2.2, 0.0)
    people = [[4.2, 3.8], [2.4, 3.4]]
    with_people = camera.render(pose, people).astype(int)
    without = camera.render(pose).astype(int)
    changed = np.any(with_people != without, axis=-1)
    mask = camera.foreground_mask(pose, people)
    assert mask.sum() > 500
    assert np.array_equal(changed, mask)


def test_per_person_sizes_and_a_scene_without_the_robot(camera: SimCamera) -> None:
    people = [[3.5, 3.0], [5.0, 2.2]]
    labels = camera.labels(None, people, people_radius=[0.15, 0.30], people_height=[1.2, 1.9])
    assert not np.any(labels == kernels.LABEL_MARKER) and not np.any(labels == kernels.LABEL_ROBOT)
    small, large = (labels == kernels.LABEL_PERSON0).sum(), (labels == kernels.LABEL_PERSON0 + 1).sum()
    assert small > 100 and large > 100
    shared = camera.labels(None, people)
    assert (shared == kernels.LABEL_PERSON0).sum() > small  # a 0.15 m × 1.2 m child is smaller
    assert not marker_segment(camera.render(None, people)).any()


# ------------------------------------------------------------------------------- floor region
def border_polygon(camera: SimCamera) -> np.ndarray:
    w, h = camera.width, camera.height
    s = np.linspace(0.0, 1.0, 80)
    top = np.column_stack([-0.5 + s * w, np.full_like(s, -0.5)])
    right = np.column_stack([np.full_like(s, w - 0.5), -0.5 + s * h])
    bottom = np.column_stack([w - 0.5 - s * w, np.full_like(s, h - 0.5)])
    left = np.column_stack([np.full_like(s, -0.5), h - 0.5 - s * h])
    floor = camera.true_camera.pixels_to_plane(np.concatenate([top, right, bottom, left]))
    assert np.all(np.isfinite(floor)), "every border ray meets the floor in this set-up"
    return floor.astype(np.float32)


def line_of_sight_free(grid: OccupancyGrid, a: np.ndarray, b: np.ndarray) -> bool:
    """Brute force: sample the segment every 1 cm and look for a blocked cell, skipping the
    blocked cells the camera itself sits in."""
    n = int(np.linalg.norm(b - a) / 0.01) + 2
    points = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    blocked = grid.is_blocked(points)
    start = int(np.argmax(~blocked))
    return not blocked[start:].any()


def test_visible_floor_region_inside_border_polygon_and_line_of_sight(grid: OccupancyGrid) -> None:
    # Looking past the inner wall's end at the door: part of the polygon lies behind the wall.
    spec = CameraSpec("cam-vis", (4.0, 0.5, 2.8), yaw=math.radians(45.0), pitch=math.radians(45.0))
    camera = SimCamera(spec, grid, supersample=1)
    region = camera.visible_floor_region
    assert region.dtype == bool and region.shape == grid.shape and not region.flags.writeable
    assert not np.any(region & grid.blocked)
    polygon = border_polygon(camera)
    rows, cols = np.nonzero(grid.free)
    centres = grid.cell_to_world(np.column_stack([rows, cols]))
    signed = np.array([cv2.pointPolygonTest(polygon, (float(x), float(y)), True) for x, y in centres])
    # Every visible cell lies inside the polygon (within a hair of its sampled border).
    assert np.all(signed[region[rows, cols]] > -0.02)
    # Cells well inside the polygon: visible exactly when the line of sight is free.
    well_inside = signed > 0.05
    rng = np.random.default_rng(0)
    sample = rng.choice(np.flatnonzero(well_inside), size=600, replace=False)
    eye = camera.true_camera.centre[:2]
    expected = np.array([line_of_sight_free(grid, eye, centres[i]) for i in sample])
    assert expected.sum() > 100 and (~expected).sum() > 50, "the sample covers both sides of the wall"
    assert np.array_equal(region[rows[sample], cols[sample]], expected)
    # Behind the inner wall (beyond x = 7.15 m, away from the door) nothing is visible.
    behind = (centres[:, 0] > INNER_WALL_X[1] + 0.3) & (centres[:, 1] < 2.5)
    assert np.any(well_inside & behind)
    assert not np.any(region[rows[behind], cols[behind]])


def test_rendered_floor_agrees_with_visible_region(camera: SimCamera, grid: OccupancyGrid) -> None:
    """The image and the scoring truth describe the same floor: visible cells' centres project
    onto floor pixels, and floor pixels' ground points fall in visible cells."""
    region = camera.visible_floor_region
    rows, cols = np.nonzero(region)
    centres = grid.cell_to_world(np.column_stack([rows, cols]))
    pixels = np.rint(camera.true_camera.project(np.column_stack([centres, np.zeros(len(centres))]))).astype(int)
    pixels[:, 0] = np.clip(pixels[:, 0], 0, camera.width - 1)
    pixels[:, 1] = np.clip(pixels[:, 1], 0, camera.height - 1)
    assert (camera.static_kind[pixels[:, 1], pixels[:, 0]] == kernels.KIND_FLOOR).mean() > 0.99
    v, u = np.nonzero(camera.static_kind == kernels.KIND_FLOOR)
    ground = camera.true_camera.pixels_to_plane(np.column_stack([u, v]).astype(float))
    cells = grid.world_to_cell(ground)
    assert region[cells[:, 0], cells[:, 1]].mean() > 0.99


def test_camera_whose_position_rounds_into_its_wall(grid: OccupancyGrid) -> None:
    """A camera on the wall's face (3 cm into the wall's last cell) still sees the room: its own
    cell is see-through, as in ``visible_floor_mask``."""
    spec = CameraSpec("cam-face", (0.12, 4.025, 2.8), yaw=0.0, pitch=math.radians(40.0))
    assert grid.is_blocked(np.array([0.12, 4.025]))
    camera = SimCamera(spec, grid, supersample=1)
    assert (camera.static_kind == kernels.KIND_FLOOR).mean() > 0.8
    assert camera.visible_floor_region.sum() > 5000
    assert camera.marker_in_view((3.0, 4.0, 0.0))


def test_occluded_floor_region_is_behind_the_person(camera: SimCamera, grid: OccupancyGrid) -> None:
    person = np.array([3.5, 3.0])
    occluded = camera.occluded_floor_region([person])
    assert occluded.sum() > 20
    assert not np.any(occluded & ~camera.visible_floor_region)
    rows, cols = np.nonzero(occluded)
    centres = grid.cell_to_world(np.column_stack([rows, cols]))
    eye = camera.true_camera.centre[:2]
    # Occluded floor lies on the far side of the person (or under them), seen from the camera.
    along = (centres - eye) @ (person - eye) / np.linalg.norm(person - eye)
    assert np.all(along > np.linalg.norm(person - eye) - look.PERSON_RADIUS - 0.05)
    # Its cells project onto the person's pixels in the image.
    pixels = np.rint(camera.true_camera.project(np.column_stack([centres, np.zeros(len(centres))]))).astype(int)
    pixels[:, 0] = np.clip(pixels[:, 0], 0, camera.width - 1)
    pixels[:, 1] = np.clip(pixels[:, 1], 0, camera.height - 1)
    mask = camera.foreground_mask(None, [person])
    assert mask[pixels[:, 1], pixels[:, 0]].mean() > 0.9
    assert not camera.occluded_floor_region(None).any()


# ------------------------------------------------------------------------------- timing
def test_frame_times_partition_ticks_without_drift() -> None:
    spec = CameraSpec("cam-t", (1.0, 1.0, 2.8), yaw=0.0, pitch=0.7, rate_hz=15.0, latency_s=0.12, phase_s=0.01)
    ticks = np.arange(0, 1001) * 0.1
    stamps = np.concatenate([spec.frame_times(t0, t1) for t0, t1 in itertools.pairwise(ticks)])
    counts = [spec.frame_count(t0, t1) for t0, t1 in itertools.pairwise(ticks)]
    assert counts == [spec.frame_times(t0, t1).size for t0, t1 in itertools.pairwise(ticks)]
    assert set(counts) == {1, 2}  # 15 Hz on 10 Hz ticks
    expected = 0.01 + np.arange(0, 1500) / 15.0
    assert stamps.size == expected.size and np.allclose(stamps, expected, atol=1e-9)
    schedule = spec.capture_schedule(0.0, 0.2)
    assert [round(s, 6) for s, _ in schedule] == [0.01, round(0.01 + 1 / 15, 6), round(0.01 + 2 / 15, 6)]
    assert all(abs(a - s - 0.12) < 1e-12 for s, a in schedule)


def test_capture_stamps_the_frame(camera: SimCamera) -> None:
    frame = camera.capture(1.5, (3.0, 3.0, 0.0), rng=np.random.default_rng(0))
    assert frame.camera_id == "cam1" and frame.stamp == 1.5
    assert frame.arrival_stamp == pytest.approx(1.6)
    assert frame.image.shape == (240, 320, 3) and not frame.image.flags.writeable


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"latency_s": -0.1}, "latency_s"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"rate_hz": float("nan")}, "rate_hz"),
        ({"pitch": 2.0}, "pitch"),
        ({"yaw": float("inf")}, "yaw"),
        ({"roll": "a"}, "roll"),
        ({"position": (1.0, 2.0)}, "position"),
        ({"position": (1.0, 2.0, -1.0)}, "position"),
        ({"phase_s": 0.5}, "phase_s"),
        ({"intrinsics": None}, "intrinsics"),
        ({"id": ""}, "id"),
    ],
)
def test_invalid_spec_fields_name_the_field(changes: dict, field: str) -> None:
    fields = {"id": "cam9", "position": (1.0, 1.0, 2.8), "yaw": 0.0, "pitch": 0.7, **changes}
    with pytest.raises(ValueError, match=field):
        CameraSpec(**fields)


def test_latency_message_names_the_camera() -> None:
    with pytest.raises(ValueError, match=r"camera 'cam1': latency_s must be >= 0"):
        CameraSpec("cam1", (1.0, 1.0, 2.8), 0.0, 0.7, latency_s=-1.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"wall_height": 0.0}, "wall_height"),
        ({"noise_sigma": -1.0}, "noise_sigma"),
        ({"supersample": 0}, "supersample"),
        ({"gradient_amplitude": 1.5}, "gradient_amplitude"),
    ],
)
def test_invalid_camera_settings(spec: CameraSpec, grid: OccupancyGrid, kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SimCamera(spec, grid, **kwargs)


def test_camera_outside_map_and_bad_frame_inputs(grid: OccupancyGrid, camera: SimCamera) -> None:
    with pytest.raises(ValueError, match="outside the map"):
        SimCamera(CameraSpec("cam-out", (-1.0, 1.0, 2.8), 0.0, 0.7), grid)
    with pytest.raises(ValueError, match="robot_pose"):
        camera.render((1.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="people_colours"):
        camera.render(None, [[3.0, 3.0]], people_colours=[(1, 2, 3), (4, 5, 6)])
    with pytest.raises(ValueError, match="lighting"):
        camera.render(None, lighting=-1.0)


def test_default_intrinsics_have_a_few_pixels_of_distortion() -> None:
    intr = DEFAULT_INTRINSICS
    xd, yd = intr.pixels_to_distorted(np.array([[-0.5, -0.5]]))
    xu, yu = intr.undistort(xd, yd)
    shift = np.hypot(xu - xd, yu - yd)[0] / intr.dpx
    assert 2.0 < shift < 8.0


def _brute_force_people_mask(camera: SimCamera, people: np.ndarray) -> np.ndarray:
    """Every pixel's ray tested against every person (no bounding boxes, no early outs)."""
    ox, oy, oz = camera.true_camera.centre
    rays, depth = camera.pixel_rays, camera.static_depth
    mask = np.zeros(depth.shape, dtype=bool)
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            d = rays[v, u]
            mask[v, u] = kernels.ray_blocked_by_people(
                ox, oy, oz, d[0], d[1], d[2], float(depth[v, u]), people, camera._person_params
            )
    return mask


def test_people_boxes_and_their_early_outs_miss_no_pixel(camera):
    # The labels come from bounding boxes, and bodies outside the pyramid of the pixels' rays
    # (behind the camera, beside its view) or behind the static scene are skipped: compare
    # with testing every pixel against every person, people placed all around the camera.
    from coopmcl_env.world.camera import people_geometry

    rng = np.random.default_rng(4)
    for xy in ([[0.4, 1.0]], [[-0.5, 0.2], [0.3, 2.5]], [[2.0, -0.5], [6.5, 5.0]], rng.uniform(-1, 9, (3, 2))):
        people = people_geometry(xy)
        labels = camera.labels(None, xy)
        np.testing.assert_array_equal(labels >= kernels.LABEL_PERSON0, _brute_force_people_mask(camera, people))


def test_geometric_truth_answers_as_marker_in_view_and_foreground_mask(camera):
    # The geometric detector's one-pass truth equals the label-image queries it replaces.
    from coopmcl_env.world.camera import people_geometry

    rng = np.random.default_rng(7)
    agree = 0
    for _ in range(150):
        pose = np.array([rng.uniform(0.5, 6.8), rng.uniform(0.5, 7.5), rng.uniform(-math.pi, math.pi)])
        xy = rng.uniform([0.3, 0.3], [11.7, 7.7], (int(rng.integers(0, 4)), 2))
        for min_pixels, defer in ((1, False), (6, False), (1, True), (6, True)):
            pixel, foreground = camera.geometric_truth(pose, people_geometry(xy), min_pixels, defer_foreground=defer)
            in_view = camera.marker_in_view(pose, xy, min_pixels=min_pixels)
            assert (pixel is not None) == in_view
            if in_view:
                np.testing.assert_array_equal(pixel, camera.marker_pixel(pose))
                agree += 1
            if defer and len(xy):
                assert callable(foreground)  # the people pass waits for a reader
                foreground = foreground()
            np.testing.assert_array_equal(foreground, camera.foreground_mask(pose, xy))
            assert not foreground.flags.writeable
    assert agree > 20
