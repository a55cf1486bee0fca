"""Numba kernels behind :mod:`coopmcl_env.world.camera`: ray marching of the static scene and
analytic ray casting of the moving bodies.

The static scene (floor, walls extruded from the blocked cells of the 2-D grid, ceiling) does not
change, so each camera marches one ray per (sub)pixel through the grid *once* and keeps the
colour and the depth. A frame then costs one pass that applies lighting and sensor noise to the
stored colours, plus exact ray–cylinder/sphere tests for the few pixels inside each moving
body's projected bounding box, depth-tested against the stored depth and against each other.

Depths are distances along unit rays from the optical centre (metres). Pixel labels, shared with
the truth queries: :data:`LABEL_STATIC`, :data:`LABEL_ROBOT`, :data:`LABEL_MARKER`, and
``LABEL_PERSON0 + i`` for person ``i``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

KIND_NONE = 0
KIND_FLOOR = 1
KIND_WALL = 2
KIND_WALL_TOP = 3
KIND_CEILING = 4

LABEL_STATIC = 0
LABEL_ROBOT = 1
LABEL_MARKER = 2
LABEL_PERSON0 = 3

# Layout of the packed parameter vectors (kept as plain float arrays so one compiled signature
# serves every call).
# camera: R (9, row-major), T (3), centre (3), f, kappa1, cx, cy, sx, dpx, dpy, width, height, then
# the pyramid holding every pixel-centre ray: min and max of xc/zc, min and max of yc/zc (camera frame)
CAMERA_PARAMS_SIZE = 28
# robot: present, x, y, theta, body_radius, body_height, marker_radius, then 4 BGR colours
# (body, top, bumper, marker)
ROBOT_PARAMS_SIZE = 19
# static: origin_x, origin_y, resolution, wall_height, has_ceiling, tile_size, joint_width,
# baseboard_height, frame_width, floor_noise_amp, wall_noise_amp, noise_cell, ambient, light (3)
STATIC_PARAMS_SIZE = 16
# static colours (rows): joint, wall, baseboard, wall_top, ceiling, sky, frame
STATIC_COLOURS = ("joint", "wall", "baseboard", "wall_top", "ceiling", "sky", "frame")
# person geometry fractions: leg_top, leg_radius, head_radius, neck_gap, then ambient, light (3)
PERSON_PARAMS_SIZE = 8

_EPS = 1e-9
_INF = np.inf


# ============================================================================ static scene
@njit(cache=True)
def _blocked_at(blocked: NDArray[np.uint8], row: int, col: int) -> bool:
    """Cells outside the map count as walls, as :meth:`OccupancyGrid.is_blocked` says."""
    if row < 0 or col < 0 or row >= blocked.shape[0] or col >= blocked.shape[1]:
        return True
    return blocked[row, col] != 0


@njit(cache=True, inline="always")
def _first_boundary(o: float, d: float, origin: float, cell: int, resolution: float) -> tuple[float, float]:
    """Along one grid axis, for a ray at world coordinate ``o`` (in cell ``cell``) moving ``d``
    per metre: the distance to the first cell boundary it crosses and between two (∞ for a ray
    parallel to the axis)."""
    if abs(d) > _EPS:
        next_boundary = origin + (cell + (1 if d > 0 else 0)) * resolution
        return (next_boundary - o) / d, resolution / abs(d)
    return _INF, _INF


@njit(cache=True)
def march_static(
    ox: float,
    oy: float,
    oz: float,
    dx: float,
    dy: float,
    dz: float,
    blocked: NDArray[np.uint8],
    origin_x: float,
    origin_y: float,
    resolution: float,
    wall_height: float,
    has_ceiling: bool,
) -> tuple[float, int, int, int, int, int]:
    """First static surface along a ray: (distance, kind, row, col, axis, step).

    A 2-D DDA over the grid's cells; inside each free cell the ray may meet the floor (z = 0) or
    the ceiling (z = wall_height); entering a blocked cell it meets that cell's vertical face (or
    its top, for a camera above the walls). ``axis`` (0: x, 1: y) and ``step`` (±1) say which face
    was crossed, so the face normal is ``-step`` along ``axis``. The cell holding the camera is
    see-through (a camera is screwed onto a wall, its position may round into the wall cell), the
    same rule as :func:`coopmcl_env.world.visibility.visible_floor_mask`, so that the image and
    the true visible floor agree.
    """
    col = math.floor((ox - origin_x) / resolution)
    row = math.floor((oy - origin_y) / resolution)
    step_x = 1 if dx > 0 else -1
    step_y = 1 if dy > 0 else -1
    t_max_x, t_delta_x = _first_boundary(ox, dx, origin_x, col, resolution)
    t_max_y, t_delta_y = _first_boundary(oy, dy, origin_y, row, resolution)
    t_floor = -oz / dz if dz < -_EPS else _INF
    t_ceiling = (wall_height - oz) / dz if (has_ceiling and dz > _EPS) else _INF
    t_enter = 0.0
    axis = -1
    step = 0
    start_row = row
    start_col = col
    max_steps = 4 * (blocked.shape[0] + blocked.shape[1]) + 8
    for _ in range(max_steps):
        t_exit = min(t_max_x, t_max_y)
        if _blocked_at(blocked, row, col) and not (row == start_row and col == start_col):
            z_enter = oz + dz * t_enter
            if 0.0 <= z_enter <= wall_height:
                return t_enter, KIND_WALL, row, col, axis, step
            if z_enter > wall_height and dz < 0:
                t_top = (wall_height - oz) / dz
                if t_top <= t_exit:
                    return t_top, KIND_WALL_TOP, row, col, 2, 1
            if row < -1 or col < -1 or row > blocked.shape[0] or col > blocked.shape[1]:
                return _INF, KIND_NONE, row, col, -1, 0
        else:
            if t_floor <= t_exit or t_ceiling <= t_exit:
                if t_floor <= t_ceiling:
                    return t_floor, KIND_FLOOR, row, col, 2, 1
                return t_ceiling, KIND_CEILING, row, col, 2, -1
        if t_max_x < t_max_y:
            col += step_x
            t_enter = t_max_x
            t_max_x += t_delta_x
            axis = 0
            step = step_x
        else:
            row += step_y
            t_enter = t_max_y
            t_max_y += t_delta_y
            axis = 1
            step = step_y
        if t_enter == _INF:
            break
    return _INF, KIND_NONE, row, col, -1, 0


@njit(cache=True, inline="always")
def _half_lambert(nx: float, ny: float, nz: float, light: NDArray[np.float64], ambient: float) -> float:
    """Soft shading (half-Lambert): surfaces facing away from the light are dim, not black, as
    under an office's diffuse ceiling lights."""
    dot = nx * light[0] + ny * light[1] + nz * light[2]
    return ambient + (1.0 - ambient) * (0.5 + 0.5 * dot)


@njit(cache=True)
def _noise_at(noise: NDArray[np.float32], a: float, b: float) -> float:
    n = noise.shape[0]
    i = math.floor(a) % n
    j = math.floor(b) % n
    return noise[i, j]


@njit(cache=True)
def _static_colour(
    kind: int,
    t: float,
    row: int,
    col: int,
    axis: int,
    step: int,
    ox: float,
    oy: float,
    oz: float,
    dx: float,
    dy: float,
    dz: float,
    blocked: NDArray[np.uint8],
    params: NDArray[np.float64],
    colours: NDArray[np.float64],
    tile_index: NDArray[np.int64],
    tile_colours: NDArray[np.float64],
    tile_offset: NDArray[np.float64],
    noise: NDArray[np.float32],
    out: NDArray[np.float64],
) -> None:
    """Colour (BGR, 0..255, before lighting gain) of a static hit, written into ``out``."""
    origin_x, origin_y, resolution = params[0], params[1], params[2]
    tile_size, joint_width, baseboard, frame_width = params[5], params[6], params[7], params[8]
    floor_amp, wall_amp, noise_cell, ambient = params[9], params[10], params[11], params[12]
    light = params[13:16]
    joint_bgr, wall_bgr, baseboard_bgr, top_bgr = colours[0], colours[1], colours[2], colours[3]
    ceiling_bgr, sky_bgr, frame_bgr = colours[4], colours[5], colours[6]
    x = ox + dx * t
    y = oy + dy * t
    z = oz + dz * t
    if kind == KIND_FLOOR:
        shade = _half_lambert(0.0, 0.0, 1.0, light, ambient)
        gx = x / tile_size
        gy = y / tile_size
        ix = math.floor(gx)
        iy = math.floor(gy)
        fx = (gx - ix) * tile_size
        fy = (gy - iy) * tile_size
        half = 0.5 * joint_width
        fine = floor_amp * _noise_at(noise, x / noise_cell, y / noise_cell)
        if fx < half or fx > tile_size - half or fy < half or fy > tile_size - half:
            for c in range(3):
                out[c] = (joint_bgr[c] + 0.3 * fine) * shade
        else:
            n = tile_index.shape[0]
            k = tile_index[ix % n, iy % n]
            offset = tile_offset[ix % n, iy % n]
            for c in range(3):
                out[c] = (tile_colours[k, c] + offset + fine) * shade
    elif kind == KIND_WALL:
        nx = -float(step) if axis == 0 else 0.0
        ny = -float(step) if axis == 1 else 0.0
        shade = _half_lambert(nx, ny, 0.0, light, ambient)
        along = y if axis == 0 else x
        fine = wall_amp * _noise_at(noise, along / noise_cell, z / noise_cell)
        # A wall's free end (door jamb, outer corner) gets a darker frame strip.
        cell_lo = (origin_y + row * resolution) if axis == 0 else (origin_x + col * resolution)
        offset_in_cell = along - cell_lo
        front_row = row - step if axis == 1 else row
        front_col = col - step if axis == 0 else col
        framed = False
        if offset_in_cell < frame_width:
            if axis == 0:
                framed = not _blocked_at(blocked, row - 1, col) and not _blocked_at(blocked, row - 1, front_col)
            else:
                framed = not _blocked_at(blocked, row, col - 1) and not _blocked_at(blocked, front_row, col - 1)
        elif offset_in_cell > resolution - frame_width:
            if axis == 0:
                framed = not _blocked_at(blocked, row + 1, col) and not _blocked_at(blocked, row + 1, front_col)
            else:
                framed = not _blocked_at(blocked, row, col + 1) and not _blocked_at(blocked, front_row, col + 1)
        if z < baseboard:
            base = baseboard_bgr
        elif framed:
            base = frame_bgr
        else:
            base = wall_bgr
        for c in range(3):
            out[c] = (base[c] + fine) * shade
    elif kind == KIND_WALL_TOP:
        shade = _half_lambert(0.0, 0.0, 1.0, light, ambient)
        for c in range(3):
            out[c] = top_bgr[c] * shade
    elif kind == KIND_CEILING:
        for c in range(3):
            out[c] = ceiling_bgr[c]
    else:
        for c in range(3):
            out[c] = sky_bgr[c]


@njit(cache=True)
def render_static(
    centre: NDArray[np.float64],
    rays: NDArray[np.float64],
    sub_rays: NDArray[np.float64],
    blocked: NDArray[np.uint8],
    params: NDArray[np.float64],
    colours: NDArray[np.float64],
    tile_index: NDArray[np.int64],
    tile_colours: NDArray[np.float64],
    tile_offset: NDArray[np.float64],
    noise: NDArray[np.float32],
    colour: NDArray[np.float32],
    depth: NDArray[np.float32],
    kind: NDArray[np.int8],
) -> None:
    """Colour (averaged over the ``sub_rays`` samples of each pixel, to tame texture aliasing),
    depth and surface kind (of the pixel-centre ray) of the static scene."""
    height, width = rays.shape[0], rays.shape[1]
    origin_x, origin_y, resolution = params[0], params[1], params[2]
    wall_height = params[3]
    has_ceiling = params[4] > 0.5
    ox, oy, oz = centre[0], centre[1], centre[2]
    sample = np.empty(3)
    n_sub = sub_rays.shape[0]
    for v in range(height):
        for u in range(width):
            dx, dy, dz = rays[v, u, 0], rays[v, u, 1], rays[v, u, 2]
            t, k, _, _, _, _ = march_static(
                ox, oy, oz, dx, dy, dz, blocked, origin_x, origin_y, resolution, wall_height, has_ceiling
            )
            depth[v, u] = t
            kind[v, u] = k
            acc0 = 0.0
            acc1 = 0.0
            acc2 = 0.0
            for s in range(n_sub):
                sx, sy, sz = sub_rays[s, v, u, 0], sub_rays[s, v, u, 1], sub_rays[s, v, u, 2]
                ts, ks, row, col, axis, step = march_static(
                    ox, oy, oz, sx, sy, sz, blocked, origin_x, origin_y, resolution, wall_height, has_ceiling
                )
                _static_colour(
                    ks, ts, row, col, axis, step, ox, oy, oz, sx, sy, sz, blocked, params,
                    colours, tile_index, tile_colours, tile_offset, noise, sample,
                )
                acc0 += sample[0]
                acc1 += sample[1]
                acc2 += sample[2]
            colour[v, u, 0] = acc0 / n_sub
            colour[v, u, 1] = acc1 / n_sub
            colour[v, u, 2] = acc2 / n_sub


# ============================================================================ moving bodies
@njit(cache=True, inline="always")
def _ray_upright_cylinder(
    oz: float, dz: float, inv_dz: float, a: float, inv_a: float, b: float, c0: float,
    radius: float, z0: float, z1: float, t_limit: float,
) -> tuple[float, int]:
    """Nearest hit (t, part) of a ray with a closed upright cylinder, nearer than ``t_limit``;
    part 0: miss, 1: side, 2: top cap, 3: bottom cap.

    The ray is given relative to the cylinder's axis by its horizontal quadratic: the squared
    horizontal distance from the axis at ``t`` is ``c0 + 2·b·t + a·t²`` (``a = dx² + dy²``,
    ``b = p·d``, ``c0 = |p|²`` for the horizontal offset ``p`` of the origin from the axis), so
    several coaxial cylinders share one set-up. Only the cap facing the origin can be hit first.
    """
    best = t_limit
    part = 0
    r2 = radius * radius
    if a > 1e-14:
        disc = b * b - a * (c0 - r2)
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) * inv_a
            if _EPS < t < best:
                z = oz + t * dz
                if z0 <= z <= z1:
                    best = t
                    part = 1
    if oz > z1 and dz < 0.0:
        t = (z1 - oz) * inv_dz
        if _EPS < t < best and c0 + t * (2.0 * b + a * t) <= r2:
            best = t
            part = 2
    elif oz < z0 and dz > 0.0:
        t = (z0 - oz) * inv_dz
        if _EPS < t < best and c0 + t * (2.0 * b + a * t) <= r2:
            best = t
            part = 3
    return best, part


@njit(cache=True, inline="always")
def _misses_bound(
    oz: float, dz: float, a: float, b: float, c0: float, radius: float, z_top: float, t_limit: float
) -> bool:
    """Cheap rejection: the ray cannot touch the upright cylinder (radius, 0..z_top) bounding a
    body before ``t_limit`` — most pixels of a bounding box miss the body itself."""
    c = c0 - radius * radius
    if a < 1e-14:
        return c > 0.0
    disc = b * b - a * c
    if disc < 0.0:
        return True
    root = math.sqrt(disc)
    t_in = max((-b - root) / a, 0.0)
    t_out = min((-b + root) / a, t_limit)
    if t_out <= t_in:
        return True
    z_in = oz + dz * t_in
    z_out = oz + dz * t_out
    return min(z_in, z_out) > z_top or max(z_in, z_out) < 0.0


@njit(cache=True, inline="always")
def _hit_robot(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float,
    robot: NDArray[np.float64], t_limit: float,
) -> tuple[float, int, float, float, float, int]:
    """Nearest hit with the robot: (t, label, nx, ny, nz, colour slot 0 body/1 top/2 bumper/3
    marker); label 0 for a miss."""
    x, y, theta = robot[1], robot[2], robot[3]
    radius, height, marker_radius = robot[4], robot[5], robot[6]
    px = ox - x
    py = oy - y
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c0 = px * px + py * py
    if _misses_bound(oz, dz, a, b, c0, radius, height, t_limit):
        return t_limit, LABEL_STATIC, 0.0, 0.0, 0.0, 0
    inv_a = 1.0 / a if a > 1e-14 else 0.0
    inv_dz = 1.0 / dz if dz != 0.0 else 0.0
    t, part = _ray_upright_cylinder(oz, dz, inv_dz, a, inv_a, b, c0, radius, 0.0, height, t_limit)
    if part == 0:
        return t_limit, LABEL_STATIC, 0.0, 0.0, 0.0, 0
    qx = px + t * dx
    qy = py + t * dy
    if part == 2:
        if qx * qx + qy * qy <= marker_radius * marker_radius:
            return t, LABEL_MARKER, 0.0, 0.0, 1.0, 3
        return t, LABEL_ROBOT, 0.0, 0.0, 1.0, 1
    if part == 3:
        return t, LABEL_ROBOT, 0.0, 0.0, -1.0, 0
    nx = qx / radius
    ny = qy / radius
    z = oz + t * dz
    # The front bumper shows the heading to a human viewer; it never touches the marker.
    facing = nx * math.cos(theta) + ny * math.sin(theta)
    slot = 2 if (facing > 0.77 and 0.08 * height < z < 0.33 * height) else 0
    return t, LABEL_ROBOT, nx, ny, 0.0, slot


@njit(cache=True, inline="always")
def _hit_person(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float,
    x: float, y: float, radius: float, height: float,
    geometry: NDArray[np.float64], t_limit: float,
) -> tuple[float, float, float, float, int]:
    """Nearest hit with an upright person (head sphere, torso and legs cylinders, all on one
    axis): (t, nx, ny, nz, colour slot 0 shirt/1 trousers/2 skin/3 hair), slot −1 for a miss.

    Parts are tested top down. For a ray descending from above the person (a wall camera's
    usual view) height falls along the ray, so the first part hit is the nearest and the rest
    are skipped.
    """
    leg_top = geometry[0] * height
    leg_radius = geometry[1] * radius
    head_radius = geometry[2] * height
    torso_top = height - 2.0 * head_radius - geometry[3] * height
    best = t_limit
    slot = -1
    nx = 0.0
    ny = 0.0
    nz = 0.0
    px = ox - x
    py = oy - y
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c0 = px * px + py * py
    if _misses_bound(oz, dz, a, b, c0, max(radius, leg_radius, head_radius), height, t_limit):
        return best, nx, ny, nz, slot
    from_above = oz >= height and dz < 0.0
    # Head: a sphere on the axis (unit ray, so the quadratic's leading term is 1).
    pz = oz - (height - head_radius)
    b3 = b + pz * dz
    disc = b3 * b3 - (c0 + pz * pz - head_radius * head_radius)
    if disc >= 0.0:
        t = -b3 - math.sqrt(disc)
        if _EPS < t < best:
            best = t
            nx = (px + t * dx) / head_radius
            ny = (py + t * dy) / head_radius
            nz = (pz + t * dz) / head_radius
            slot = 3 if nz > 0.35 else 2
            if from_above:
                return best, nx, ny, nz, slot
    inv_a = 1.0 / a if a > 1e-14 else 0.0
    inv_dz = 1.0 / dz if dz != 0.0 else 0.0
    t, part = _ray_upright_cylinder(oz, dz, inv_dz, a, inv_a, b, c0, radius, leg_top, torso_top, best)
    if part != 0:
        best = t
        slot = 0
        if part == 1:
            nx = (px + t * dx) / radius
            ny = (py + t * dy) / radius
            nz = 0.0
        else:
            nx = 0.0
            ny = 0.0
            nz = 1.0 if part == 2 else -1.0
        if from_above:
            return best, nx, ny, nz, slot
    t, part = _ray_upright_cylinder(oz, dz, inv_dz, a, inv_a, b, c0, leg_radius, 0.0, leg_top, best)
    if part != 0:
        best = t
        slot = 1
        if part == 1:
            nx = (px + t * dx) / leg_radius
            ny = (py + t * dy) / leg_radius
            nz = 0.0
        else:
            nx = 0.0
            ny = 0.0
            nz = 1.0 if part == 2 else -1.0
    return best, nx, ny, nz, slot


@njit(cache=True)
def _project(cam: NDArray[np.float64], x: float, y: float, z: float) -> tuple[float, float, bool]:
    """Tsai projection of one world point (the model of ``filters.camera_model``, repeated here
    so the bounding boxes are computed inside the kernel); ``ok`` False behind the camera or
    where the distortion cubic has no root."""
    xc = cam[0] * x + cam[1] * y + cam[2] * z + cam[9]
    yc = cam[3] * x + cam[4] * y + cam[5] * z + cam[10]
    zc = cam[6] * x + cam[7] * y + cam[8] * z + cam[11]
    if zc <= 1e-6:
        return 0.0, 0.0, False
    f, kappa1 = cam[15], cam[16]
    xu = f * xc / zc
    yu = f * yc / zc
    ru = math.sqrt(xu * xu + yu * yu)
    rd = ru
    for _ in range(30):
        step = (kappa1 * rd * rd * rd + rd - ru) / (3.0 * kappa1 * rd * rd + 1.0)
        rd -= step
        if abs(step) < 1e-13:
            break
    if not (rd >= 0.0) or abs(kappa1 * rd * rd * rd + rd - ru) > 1e-6 * max(ru, 1.0):
        return 0.0, 0.0, False
    scale = rd / ru if ru > 0.0 else 1.0
    u = cam[19] * xu * scale / cam[20] + cam[17]
    v = yu * scale / cam[21] + cam[18]
    return u, v, True


@njit(cache=True)
def _cylinder_bbox(
    cam: NDArray[np.float64], x: float, y: float, radius: float, z1: float, width: int, height: int
) -> tuple[int, int, int, int]:
    """Pixel bounding box (u0, u1, v0, v1, inclusive) of an upright cylinder (a polygon
    circumscribing it at three heights, padded by 3 px for the curvature of distorted edges);
    the whole image if part of it is behind the camera, an empty box if none of it is seen —
    in particular when the whole polygon prism lies outside the pyramid of the pixels' rays
    (behind the image plane, or beyond one side of the view: a person walking under, beside or
    behind a wall camera), where no pixel's ray can reach it."""
    n_sides = 12
    r_out = radius / math.cos(math.pi / n_sides)
    a_min, a_max, b_min, b_max = cam[24], cam[25], cam[26], cam[27]
    # Bit k of `inside` stays set while some vertex lies on the pyramid's side of plane k
    # (planes through the optical centre: zc = 0 and the four sides); a plane with every
    # vertex beyond it separates the convex prism from every ray.
    inside = 0
    for level in range(3):
        z = z1 * level / 2.0
        for i in range(n_sides):
            a = 2.0 * math.pi * i / n_sides
            px = x + r_out * math.cos(a)
            py = y + r_out * math.sin(a)
            xc = cam[0] * px + cam[1] * py + cam[2] * z + cam[9]
            yc = cam[3] * px + cam[4] * py + cam[5] * z + cam[10]
            zc = cam[6] * px + cam[7] * py + cam[8] * z + cam[11]
            inside |= (
                (1 if zc > 0.0 else 0) | (2 if xc >= a_min * zc else 0) | (4 if xc <= a_max * zc else 0)
                | (8 if yc >= b_min * zc else 0) | (16 if yc <= b_max * zc else 0)
            )
    if inside != 31:
        return 0, -1, 0, -1
    u_lo = 1e18
    u_hi = -1e18
    v_lo = 1e18
    v_hi = -1e18
    for level in range(3):
        z = z1 * level / 2.0
        for i in range(n_sides):
            a = 2.0 * math.pi * i / n_sides
            u, v, ok = _project(cam, x + r_out * math.cos(a), y + r_out * math.sin(a), z)
            if not ok:
                return 0, width - 1, 0, height - 1
            u_lo = min(u_lo, u)
            u_hi = max(u_hi, u)
            v_lo = min(v_lo, v)
            v_hi = max(v_hi, v)
    pad = 3.0
    u0 = max(0, math.floor(u_lo - pad))
    u1 = min(width - 1, math.ceil(u_hi + pad))
    v0 = max(0, math.floor(v_lo - pad))
    v1 = min(height - 1, math.ceil(v_hi + pad))
    return u0, u1, v0, v1


@njit(cache=True)
def _body_near_bounds(
    ox: float, oy: float, oz: float, robot: NDArray[np.float64], people: NDArray[np.float64],
    geometry: NDArray[np.float64], n_bodies: int,
) -> NDArray[np.float64]:
    """Per body (people, then the robot), a lower bound of the distance from the optical centre
    to any point of it: the distance to the upright cylinder bounding it, shrunk by a
    rounding margin. A pixel whose nearest surface so far is no farther cannot show that body
    (every hit is nearer than ``t_limit``), so the ray tests are skipped — for a person behind a
    wall that is every pixel of the box. Skipping only rays that would miss changes no pixel."""
    n_people = people.shape[0]
    near = np.empty(n_bodies)
    for b in range(n_bodies):
        if b < n_people:
            x, y, height = people[b, 0], people[b, 1], people[b, 3]
            radius = max(people[b, 2], geometry[1] * people[b, 2], geometry[2] * height)
        else:
            x, y, radius, height = robot[1], robot[2], robot[4], robot[5]
        horizontal = max(math.sqrt((ox - x) ** 2 + (oy - y) ** 2) - radius, 0.0)
        vertical = max(oz - height, -oz, 0.0)
        near[b] = math.sqrt(horizontal * horizontal + vertical * vertical) * (1.0 - 1e-6) - 1e-6
    return near


@njit(cache=True, inline="always")
def _to_uint8(value: float) -> np.uint8:
    """Round half up and saturate, as a sensor's ADC does."""
    value += 0.5
    if value <= 0.0:
        return np.uint8(0)
    if value >= 255.0:
        return np.uint8(255)
    return np.uint8(int(value))


@njit(cache=True)
def _compose_static(
    static_colour: NDArray[np.float32],
    lighting: NDArray[np.float64],
    noise: NDArray[np.float32],
    row_offsets: NDArray[np.int64],
    use_noise: bool,
    out: NDArray[np.uint8],
) -> None:
    """Static colours × gain (global gain, linear gradient) + sensor noise: row ``v`` takes its
    noise from the precomputed sequence ``noise`` starting at ``row_offsets[v]``. Flat rows and
    contiguous runs so that the compiler vectorises the loops; the sequence (1 MB) stays in
    cache, unlike a bank of whole noise frames."""
    height, width = static_colour.shape[0], static_colour.shape[1]
    row_len = 3 * width
    colour = static_colour.reshape((height, row_len))
    image = out.reshape((height, row_len))
    g0, gx, gy = lighting[0], lighting[1], lighting[2]
    column_gain = np.empty(row_len, dtype=np.float32)
    for j in range(row_len):
        column_gain[j] = g0 * gx * ((j // 3) / (width - 1.0) - 0.5)
    for v in range(height):
        row_gain = np.float32(g0 * (1.0 + gy * (v / (height - 1.0) - 0.5)))
        src = colour[v]
        dst = image[v]
        if use_noise:
            grain = noise[row_offsets[v] : row_offsets[v] + row_len]
            for j in range(row_len):
                x = src[j] * (row_gain + column_gain[j]) + grain[j] + np.float32(0.5)
                dst[j] = np.uint8(min(max(x, np.float32(0.0)), np.float32(255.0)))
        else:
            for j in range(row_len):
                x = src[j] * (row_gain + column_gain[j]) + np.float32(0.5)
                dst[j] = np.uint8(min(max(x, np.float32(0.0)), np.float32(255.0)))


@njit(cache=True)
def render_frame(
    cam: NDArray[np.float64],
    rays: NDArray[np.float64],
    static_colour: NDArray[np.float32],
    static_depth: NDArray[np.float32],
    robot: NDArray[np.float64],
    people: NDArray[np.float64],
    people_bgr: NDArray[np.float64],
    person_params: NDArray[np.float64],
    lighting: NDArray[np.float64],
    noise: NDArray[np.float32],
    row_offsets: NDArray[np.int64],
    use_noise: bool,
    write_image: bool,
    out: NDArray[np.uint8],
    label: NDArray[np.int16],
) -> None:
    """One frame: static colours with lighting and noise, then the moving bodies, each pixel
    tested only against the bodies whose projected bounding box contains it, nearest surface
    wins (against the static depth too). ``label`` (zeroed by the caller) receives which body
    each pixel shows. With ``write_image`` False only labels are computed (truth queries).

    ``people`` rows: x, y, radius, height; ``people_bgr`` (N, 4, 3): shirt, trousers, skin, hair;
    ``lighting``: global gain, gradient across x and across y; ``row_offsets``: where each
    image row's noise starts in the sequence ``noise``.
    """
    height, width = rays.shape[0], rays.shape[1]
    ox, oy, oz = cam[12], cam[13], cam[14]
    if write_image:
        _compose_static(static_colour, lighting, noise, row_offsets, use_noise, out)
    g0, gx, gy = lighting[0], lighting[1], lighting[2]
    ambient = person_params[4]
    light = person_params[5:8]
    n_people = people.shape[0]
    has_robot = robot[0] > 0.5
    n_bodies = n_people + (1 if has_robot else 0)
    # Body b < n_people is person b; body n_people is the robot.
    boxes = np.empty((n_bodies, 4), dtype=np.int64)
    for b in range(n_bodies):
        if b < n_people:
            u0, u1, v0, v1 = _cylinder_bbox(cam, people[b, 0], people[b, 1], people[b, 2], people[b, 3], width, height)
        else:
            u0, u1, v0, v1 = _cylinder_bbox(cam, robot[1], robot[2], robot[4], robot[5], width, height)
        boxes[b, 0] = u0
        boxes[b, 1] = u1
        boxes[b, 2] = v0
        boxes[b, 3] = v1
    near = _body_near_bounds(ox, oy, oz, robot, people, person_params, n_bodies)
    for b in range(n_bodies):
        for v in range(boxes[b, 2], boxes[b, 3] + 1):
            for u in range(boxes[b, 0], boxes[b, 1] + 1):
                seen_before = False
                for e in range(b):
                    if boxes[e, 0] <= u <= boxes[e, 1] and boxes[e, 2] <= v <= boxes[e, 3]:
                        seen_before = True
                        break
                if seen_before:
                    continue
                dx, dy, dz = rays[v, u, 0], rays[v, u, 1], rays[v, u, 2]
                best = float(static_depth[v, u])
                best_label = LABEL_STATIC
                cb = 0.0
                cg = 0.0
                cr = 0.0
                for i in range(b, n_bodies):
                    if best <= near[i] or not (boxes[i, 0] <= u <= boxes[i, 1] and boxes[i, 2] <= v <= boxes[i, 3]):
                        continue
                    if i == n_people:
                        t, lab, nx, ny, nz, slot = _hit_robot(ox, oy, oz, dx, dy, dz, robot, best)
                        if lab != LABEL_STATIC:
                            best = t
                            best_label = lab
                            shade = _half_lambert(nx, ny, nz, light, ambient)
                            base = 7 + 3 * slot
                            cb = robot[base] * shade
                            cg = robot[base + 1] * shade
                            cr = robot[base + 2] * shade
                    else:
                        t, nx, ny, nz, slot = _hit_person(
                            ox, oy, oz, dx, dy, dz, people[i, 0], people[i, 1], people[i, 2], people[i, 3],
                            person_params, best,
                        )
                        if slot >= 0:
                            best = t
                            best_label = LABEL_PERSON0 + i
                            shade = _half_lambert(nx, ny, nz, light, ambient)
                            cb = people_bgr[i, slot, 0] * shade
                            cg = people_bgr[i, slot, 1] * shade
                            cr = people_bgr[i, slot, 2] * shade
                if best_label == LABEL_STATIC:
                    continue
                label[v, u] = best_label
                if write_image:
                    gain = g0 * (1.0 + gx * (u / (width - 1.0) - 0.5) + gy * (v / (height - 1.0) - 0.5))
                    if use_noise:
                        at = row_offsets[v] + 3 * u
                        out[v, u, 0] = _to_uint8(cb * gain + noise[at])
                        out[v, u, 1] = _to_uint8(cg * gain + noise[at + 1])
                        out[v, u, 2] = _to_uint8(cr * gain + noise[at + 2])
                    else:
                        out[v, u, 0] = _to_uint8(cb * gain)
                        out[v, u, 1] = _to_uint8(cg * gain)
                        out[v, u, 2] = _to_uint8(cr * gain)


@njit(cache=True)
def truth_view(
    cam: NDArray[np.float64],
    rays: NDArray[np.float64],
    static_depth: NDArray[np.float32],
    robot: NDArray[np.float64],
    people: NDArray[np.float64],
    person_params: NDArray[np.float64],
    foreground: NDArray[np.bool_],
    marker_only: bool = False,
) -> tuple[int, int]:
    """The two truth figures the geometric detector needs, without a label image: marks the
    pixels that show a person in ``foreground`` (all False on entry) and returns (marker pixels,
    person pixels) — exactly the pixels whose label :func:`render_frame` sets to
    ``LABEL_MARKER`` / ``LABEL_PERSON0 + i``. The same boxes and the same per-pixel nearest-hit
    test as there (keep the two loops in step), minus the shading; only the bodies' bounding
    boxes are visited, so a frame with no body in view costs the boxes alone.

    ``marker_only``: visit the robot's box alone — the marker count, exactly, without the
    people pass (person pixels are then neither counted nor marked, ``foreground`` untouched)."""
    height, width = rays.shape[0], rays.shape[1]
    ox, oy, oz = cam[12], cam[13], cam[14]
    n_people = people.shape[0]
    has_robot = robot[0] > 0.5
    n_bodies = n_people + (1 if has_robot else 0)
    boxes = np.empty((n_bodies, 4), dtype=np.int64)
    for b in range(n_bodies):
        if b < n_people:
            u0, u1, v0, v1 = _cylinder_bbox(cam, people[b, 0], people[b, 1], people[b, 2], people[b, 3], width, height)
        else:
            u0, u1, v0, v1 = _cylinder_bbox(cam, robot[1], robot[2], robot[4], robot[5], width, height)
        boxes[b, 0] = u0
        boxes[b, 1] = u1
        boxes[b, 2] = v0
        boxes[b, 3] = v1
    near = _body_near_bounds(ox, oy, oz, robot, people, person_params, n_bodies)
    n_marker = 0
    n_person = 0
    first = n_people if marker_only else 0
    for b in range(first, n_bodies):
        for v in range(boxes[b, 2], boxes[b, 3] + 1):
            for u in range(boxes[b, 0], boxes[b, 1] + 1):
                seen_before = False
                for e in range(first, b):
                    if boxes[e, 0] <= u <= boxes[e, 1] and boxes[e, 2] <= v <= boxes[e, 3]:
                        seen_before = True
                        break
                if seen_before:
                    continue
                dx, dy, dz = rays[v, u, 0], rays[v, u, 1], rays[v, u, 2]
                best = float(static_depth[v, u])
                best_label = LABEL_STATIC
                # Bodies before b cannot contain this pixel in the full pass (it would have been
                # seen in their box); in the robot's pass alone they may, and are tested.
                for i in range(0 if marker_only else b, n_bodies):
                    if best <= near[i] or not (boxes[i, 0] <= u <= boxes[i, 1] and boxes[i, 2] <= v <= boxes[i, 3]):
                        continue
                    if i == n_people:
                        t, lab, _, _, _, _ = _hit_robot(ox, oy, oz, dx, dy, dz, robot, best)
                        if lab != LABEL_STATIC:
                            best = t
                            best_label = lab
                    else:
                        t, _, _, _, slot = _hit_person(
                            ox, oy, oz, dx, dy, dz, people[i, 0], people[i, 1], people[i, 2], people[i, 3],
                            person_params, best,
                        )
                        if slot >= 0:
                            best = t
                            best_label = LABEL_PERSON0 + i
                if best_label >= LABEL_PERSON0:
                    if not marker_only:
                        foreground[v, u] = True
                        n_person += 1
                elif best_label == LABEL_MARKER:
                    n_marker += 1
    return n_marker, n_person


@njit(cache=True)
def ray_blocked_by_people(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, t_max: float,
    people: NDArray[np.float64], person_params: NDArray[np.float64],
) -> bool:
    """Whether any person's body crosses the ray before distance ``t_max``."""
    for i in range(people.shape[0]):
        _, _, _, _, slot = _hit_person(
            ox, oy, oz, dx, dy, dz, people[i, 0], people[i, 1], people[i, 2], people[i, 3], person_params, t_max
        )
        if slot >= 0:
            return True
    return False


@njit(cache=True)
def floor_cells_behind_people(
    centre: NDArray[np.float64],
    visible: NDArray[np.bool_],
    origin_x: float,
    origin_y: float,
    resolution: float,
    people: NDArray[np.float64],
    person_params: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Visible floor cells whose centre the camera cannot see because a person is in the way
    (including the floor under the person)."""
    rows, cols = visible.shape
    out = np.zeros((rows, cols), dtype=np.bool_)
    if people.shape[0] == 0:
        return out
    ox, oy, oz = centre[0], centre[1], centre[2]
    for r in range(rows):
        for c in range(cols):
            if not visible[r, c]:
                continue
            px = origin_x + (c + 0.5) * resolution - ox
            py = origin_y + (r + 0.5) * resolution - oy
            pz = -oz
            dist = math.sqrt(px * px + py * py + pz * pz)
            out[r, c] = ray_blocked_by_people(
                ox, oy, oz, px / dist, py / dist, pz / dist, dist * (1.0 - 1e-9), people, person_params
            )
    return out
