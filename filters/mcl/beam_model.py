"""The beam model of range finders (Probabilistic Robotics 6.3, the paper's Figure 1), normalised.

For one beam with expected range z* (ray cast on the map) and measurement z ∈ [0, z_max_range]:

    p(z | z*) = z_hit·p_hit + z_short·p_short + z_max·p_max + z_rand·p_rand

* p_hit   = N(z; z*, σ_hit²) / η(z*),  η(z*) = Φ((z_max_range − z*)/σ) − Φ(−z*/σ):
  the Gaussian renormalised over [0, z_max_range] (nav2 leaves it un-normalised);
* p_short = λ·e^{−λz} / (1 − e^{−λz*}) on [0, z*], 0 beyond: the truncated exponential of
  unexpected obstacles (people) in front of the map's wall; z* is floored at
  :data:`MIN_EXPECTED_RANGE` so that the normaliser exists;
* p_max   = 1 / w on [z_max_range − w, z_max_range], 0 elsewhere: the point mass of "no return"
  readings, spread over a narrow bin of width w = ``max_range_bin`` so that p is an ordinary
  density (a reading of exactly z_max_range falls in the bin);
* p_rand  = 1 / z_max_range.

Each component integrates to 1 over [0, z_max_range] and the weights sum to 1, so p does too
(tested numerically). Readings above the maximum are clipped to it.

A scan's log-likelihood is τ·Σ_b log p(z_b | z*_b) over the subsampled beams: the beams are not
independent (the same unmapped person, the same pose error affect neighbours), and τ < 1
(``laser_effective_beams``) tempers the over-confidence of the plain product; τ = 1 is the
textbook product. No ``p += p³`` heuristics.

Fast path. log p(z | z*) is tabulated once per set of parameters on a square (z, z*) grid of
spacing ``range_quantum`` (:class:`SensorModelTable`, ~400 × 400 at 8 m, exact at the grid
points, each reading row computed the first time a scan needs it). A scan turns into one row per
beam over z* (interpolated in z between grid readings), and one compiled loop over the
particles finds each particle's cell in the ray-cast :class:`~filters.raycast.RangeTable` once
(``raycast.lookup_cell``), and for each beam decodes the expected range
(``raycast.range_in_row``), reads the beam's row with linear interpolation in z* and sums — no
(N, B) intermediate and, once the table's rows exist, no transcendental function at all. Any
other :class:`ExpectedRanges` backend goes through two passes per chunk of particles (fill the
chunk's (n, B) expected ranges, then interpolate and sum).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple, Protocol

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.raycast import RANGE_LEVELS, RangeTable, lookup_cell, range_in_row

CHUNK_PARTICLES = 2048
"""Particles per pass of the two compiled loops (2048 × 60 float64 = 1 MB, cache-sized)."""

TOUCH_BLOCK = 32
"""Particles the fused kernel takes at a time. It first touches their range-table rows (one read
per cache line): independent loads that the processor overlaps, where the beam loop would wait
for one row at a time — this pays when the particles are spread over the map (a 20,000-candidate
global start: about a quarter less time, with :data:`SORT_MIN_PARTICLES`). It then reads their
expected ranges, and last looks them up in the scan's rows one beam at a time across the block,
so that a beam's row (3 KB) stays in the first-level cache, where particle by particle every
lookup went to a different beam's row (the gain: ``docs/speed.md``)."""

SORT_MIN_PARTICLES = 4096
"""Pose sets at least this large are weighed in the order of their range-table rows (then put
back): the 77 MiB office table is read front to back instead of at random (about a fifth less
time for the global start's 20,000 candidates). Smaller sets are not worth the sort."""

MIN_EXPECTED_RANGE = 1e-3
"""Expected ranges below this (m) are treated as this, so that p_short's normaliser exists."""


class BeamModelParams(NamedTuple):
    """Parameters of :func:`beam_range_finder_model` (weights sum to 1)."""

    z_hit: float
    z_short: float
    z_max: float
    z_rand: float
    sigma_hit: float
    lambda_short: float
    max_range: float
    max_range_bin: float


class ExpectedRanges(Protocol):
    """Anything that gives expected ranges: (N, 3) poses × (B,) beam angles → (N, B) metres,
    written into ``out`` when given — :class:`filters.raycast.RangeTable` is one."""

    def ranges(
        self, poses: ArrayLike, beam_angles: ArrayLike, out: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]: ...


# ---------------------------------------------------------------------- the density
@numba.njit(cache=True, inline="always")
def _beam_density(
    z: float, z_exp: float, z_hit: float, z_short: float, z_max: float, z_rand: float,
    sigma: float, lam: float, max_range: float, bin_width: float,
) -> float:
    z = min(max(z, 0.0), max_range)
    z_exp = min(max(z_exp, MIN_EXPECTED_RANGE), max_range)
    root2_sigma = math.sqrt(2.0) * sigma
    eta = 0.5 * (math.erf((max_range - z_exp) / root2_sigma) - math.erf(-z_exp / root2_sigma))
    u = (z - z_exp) / sigma
    p_hit = math.exp(-0.5 * u * u) / (math.sqrt(2.0 * math.pi) * sigma * eta)
    p_short = lam * math.exp(-lam * z) / (1.0 - math.exp(-lam * z_exp)) if z <= z_exp else 0.0
    p_max = 1.0 / bin_width if z >= max_range - bin_width else 0.0
    return z_hit * p_hit + z_short * p_short + z_max * p_max + z_rand / max_range


@numba.njit(cache=True)
def _beam_density_many(z, z_exp, z_hit, z_short, z_max, z_rand, sigma, lam, max_range, bin_width, out):
    for i in range(z.shape[0]):
        out[i] = _beam_density(z[i], z_exp[i], z_hit, z_short, z_max, z_rand, sigma, lam, max_range, bin_width)


def beam_range_finder_model(z: ArrayLike, z_expected: ArrayLike, params: BeamModelParams) -> NDArray[np.float64]:
    """p(z | z*) of the module docstring, elementwise over broadcast ``z`` and ``z_expected``.

    The reference form of the density (tests integrate it); the filter's hot path uses
    :func:`beam_log_likelihoods`, which evaluates the same function through a table.
    """
    zb, eb = np.broadcast_arrays(np.asarray(z, dtype=np.float64), np.asarray(z_expected, dtype=np.float64))
    flat_z, flat_e = np.ascontiguousarray(zb).reshape(-1), np.ascontiguousarray(eb).reshape(-1)
    out = np.empty(flat_z.shape[0])
    _beam_density_many(flat_z, flat_e, *params, out)
    return out.reshape(zb.shape)


# ---------------------------------------------------------------------- the (z, z*) table
@lru_cache(maxsize=32)
def _expected_grid(params: BeamModelParams, quantum: float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                                     NDArray[np.float64], float]:
    """z* grid over [0, max_range] and its per-z* normalisers (built once per parameters)."""
    n = max(2, math.ceil(params.max_range / quantum) + 1)
    z_exp = np.linspace(0.0, params.max_range, n)
    e = np.clip(z_exp, MIN_EXPECTED_RANGE, params.max_range)
    erf = np.vectorize(math.erf)
    r2s = math.sqrt(2.0) * params.sigma_hit
    eta = 0.5 * (erf((params.max_range - e) / r2s) - erf(-e / r2s))
    hit_norm = params.z_hit / (math.sqrt(2.0 * math.pi) * params.sigma_hit * eta)
    short_norm = params.z_short * params.lambda_short / (1.0 - np.exp(-params.lambda_short * e))
    for a in (e, hit_norm, short_norm):
        a.flags.writeable = False
    return e, hit_norm, short_norm, (n - 1) / params.max_range


@numba.njit(cache=True, inline="always")
def _beam_constants(z, lam, z_max, z_rand, max_range, bin_width):
    """Per reading: the clipped reading z, the part of p that does not depend on z* (p_max and
    p_rand, weighted) and e^{−λz}, the reading's factor of p_short."""
    zb = min(max(z, 0.0), max_range)
    constant = z_rand / max_range + (z_max / bin_width if zb >= max_range - bin_width else 0.0)
    return zb, constant, math.exp(-lam * zb)


@numba.njit(cache=True, inline="always")
def _log_entry(zb, constant, short_shape, z_exp, hit_norm, short_norm, inv_sigma):
    """log p(z | z*) at one grid point z* (``hit_norm``, ``short_norm``: its normalisers)."""
    u = (zb - z_exp) * inv_sigma
    p = constant
    if u * u < 100.0:  # exp(-50) ≈ 2e-22: below every other term's floor
        p += hit_norm * math.exp(-0.5 * u * u)
    if zb <= z_exp:
        p += short_norm * short_shape
    return math.log(p) if p > 0.0 else -math.inf


@numba.njit(cache=True, inline="always")
def _fill_log_row(z, z_exp, hit_norm, short_norm, inv_sigma, lam, z_max, z_rand, max_range, bin_width, row):
    """``row[k]`` = log p(z | z*_k) for one reading ``z`` over the z* grid."""
    zb, constant, short_shape = _beam_constants(z, lam, z_max, z_rand, max_range, bin_width)
    for k in range(z_exp.shape[0]):
        row[k] = _log_entry(zb, constant, short_shape, z_exp[k], hit_norm[k], short_norm[k], inv_sigma)


@numba.njit(cache=True)
def _fill_log_table(z, z_exp, hit_norm, short_norm, sigma, lam, z_max, z_rand, max_range, bin_width, table):
    inv_sigma = 1.0 / sigma
    for b in range(z.shape[0]):
        _fill_log_row(z[b], z_exp, hit_norm, short_norm, inv_sigma, lam, z_max, z_rand, max_range, bin_width, table[b])


def beam_log_density_table(
    z: NDArray[np.float64], params: BeamModelParams, quantum: float
) -> tuple[NDArray[np.float64], float]:
    """(B, K) table of log p(z_b | z*_k) for the readings ``z`` on the z* grid, and 1 / grid
    spacing — the density's formula, evaluated in full (the reference the fast path is tested
    against)."""
    z_exp, hit_norm, short_norm, inv_spacing = _expected_grid(params, float(quantum))
    table = np.empty((z.shape[0], z_exp.shape[0]))
    _fill_log_table(
        np.ascontiguousarray(z, dtype=np.float64), z_exp, hit_norm, short_norm, params.sigma_hit,
        params.lambda_short, params.z_max, params.z_rand, params.max_range, params.max_range_bin, table,
    )
    return table, inv_spacing


@numba.njit(cache=True)
def _scan_rows(z, log_density, ready, z_grid, z_exp, hit_norm, short_norm, sigma, lam, z_max, z_rand, max_range,
               bin_width, inv_spacing, rows):
    """``rows[b]`` = log p(z_b | z*) on the z* grid, interpolated linearly between the two grid
    readings either side of z_b; the sensor table's rows are computed the first time a reading
    needs them (``ready``)."""
    last = z_grid.shape[0] - 1
    inv_sigma = 1.0 / sigma
    for b in range(z.shape[0]):
        i, s = _grid_position(min(max(z[b], 0.0), max_range) * inv_spacing, last)
        if s == 0.0:
            s = -1.0  # exactly on a grid reading: its row alone (no 0 · −inf)
        for j in range(i, i + (1 if s < 0.0 else 2)):
            if not ready[j]:
                _fill_log_row(z_grid[j], z_exp, hit_norm, short_norm, inv_sigma, lam, z_max, z_rand, max_range,
                              bin_width, log_density[j])
                ready[j] = True
        if s < 0.0:
            rows[b, :] = log_density[i, :]
        else:
            for k in range(z_exp.shape[0]):
                rows[b, k] = log_density[i, k] * (1.0 - s) + log_density[i + 1, k] * s


class SensorModelTable:
    """log p(z_i | z*_k) of one set of :class:`BeamModelParams` on a square grid: readings z_i and
    expected ranges z*_k both every ``quantum`` metres over [0, max_range] (K × K, K ≈ 400 at
    8 m and 2 cm: 1.3 MB).

    A row (one grid reading against every z*) is computed by the density's formula the first
    time a scan has a reading next to it, and kept: readings recur from scan to scan, so after
    the first scans weighing a scan costs no exp and no log at all, however spread the belief
    is. (A per-scan table filled entry by entry, the previous design, paid for every entry read
    for the first time, which dominated while the belief was spread over the office.)
    Rows are allocated up front and written on first use, so a long-range laser's table (30 m:
    18 MB) only occupies the rows its readings touch.

    :meth:`scan_rows` turns one scan's readings into per-beam rows over z*, interpolating
    linearly in z between the two grid readings around each; the likelihood kernels then
    interpolate those rows linearly in z*. The scan's log-likelihood is thus the bilinear
    interpolation of log p on the grid: exact at the grid points, and within h²/(3σ²) of the
    density (h = ``quantum``, σ = ``sigma_hit``: 3e-3 nats per beam at 2 cm and 0.2 m; tested)
    more than one grid step away from its two jumps — at z = z*, where p_short ends, and at the
    maximum-range bin's edge — which the interpolation spreads over that step, as the
    interpolation in z* alone did before.
    """

    def __init__(self, params: BeamModelParams, quantum: float) -> None:
        self.params = params
        self.quantum = float(quantum)
        self.z_exp, self.hit_norm, self.short_norm, self.inv_spacing = _expected_grid(params, self.quantum)
        size = self.z_exp.shape[0]
        self.z_grid = np.linspace(0.0, params.max_range, size)
        self.log_density = np.empty((size, size))
        self.ready = np.zeros(size, dtype=np.bool_)

    @property
    def rows_computed(self) -> int:
        """How many of the K reading rows have been computed so far."""
        return int(np.count_nonzero(self.ready))

    def scan_rows(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(B, K) rows log p(z_b | z*_k) for the scan's readings ``z`` (see the class docstring)."""
        p = self.params
        z = np.ascontiguousarray(z, dtype=np.float64)
        rows = np.empty((z.shape[0], self.z_exp.shape[0]))
        _scan_rows(z, self.log_density, self.ready, self.z_grid, self.z_exp, self.hit_norm, self.short_norm,
                   p.sigma_hit, p.lambda_short, p.z_max, p.z_rand, p.max_range, p.max_range_bin, self.inv_spacing,
                   rows)
        return rows


@lru_cache(maxsize=32)
def sensor_model_table(params: BeamModelParams, quantum: float) -> SensorModelTable:
    """The :class:`SensorModelTable` of these parameters, shared by every filter that uses them."""
    return SensorModelTable(params, quantum)


_LAST_SCAN: list[tuple[tuple, NDArray[np.float64]]] = []


def scan_log_rows(z: NDArray[np.float64], sensor: SensorModelTable) -> NDArray[np.float64]:
    """One scan's (B, K) rows (:meth:`SensorModelTable.scan_rows`). The last scan's are kept:
    the filter may weigh several pose sets with one scan (its particles and the recovery's
    candidates)."""
    z = np.ascontiguousarray(z, dtype=np.float64)
    key = (sensor.params, sensor.quantum, z.tobytes())
    if _LAST_SCAN and _LAST_SCAN[0][0] == key:
        return _LAST_SCAN[0][1]
    rows = sensor.scan_rows(z)
    rows.flags.writeable = False
    _LAST_SCAN[:] = [(key, rows)]
    return rows


# ---------------------------------------------------------------------- scan likelihood
@numba.njit(cache=True, inline="always")
def _grid_position(f, last):
    """Where a fractional grid index ``f`` = z*/spacing falls: (k, t) to interpolate between
    entries k and k + 1 with weight t, or (k, −1) to take entry k alone — the first entry for
    f ≤ 0 or NaN, the last one at and beyond the grid's end."""
    if not f > 0.0:  # also catches NaN
        return 0, -1.0
    k = int(f)
    if k >= last:
        return last, -1.0
    return k, f - k


@numba.njit(cache=True, inline="always")
def _read_row(rows, b, f, last):
    """log p of beam ``b`` at fractional z* index ``f``: its row interpolated linearly
    (unsigned indices spare numba's negative-index test on every read)."""
    k, t = _grid_position(f, last)
    if t < 0.0:
        return rows[b, np.uint64(k)]
    return rows[b, np.uint64(k)] * (1.0 - t) + rows[b, np.uint64(k + 1)] * t


@numba.njit(cache=True)
def _beam_scan_from_expected(expected, rows, inv_spacing, tempering, out):
    last = rows.shape[1] - 1
    for n in range(expected.shape[0]):
        acc = 0.0
        for b in range(expected.shape[1]):
            acc += _read_row(rows, np.uint64(b), expected[n, b] * inv_spacing, last)
        out[n] = tempering * acc


@numba.njit(cache=True)
def _beam_scan_fused(range_table, poses, beam_angles, rows, inv_spacing, tempering, out):
    """τ·Σ_b log p(z_b | z*_b) per particle, the expected ranges read from the range table on
    the fly (one cell lookup per particle). A blocked or off-map particle, or a non-finite
    heading, sees every expected range as 0, as :meth:`RangeTable.ranges` reports it.

    Particles go through in blocks of :data:`TOUCH_BLOCK`: their cells are looked up and their
    rows touched; their expected ranges are read, as fractional indices into the z* grid,
    beam-major; then each beam's row is read for the whole block. Each particle's sum still runs
    over the beams in order. Returns the sum of the touched codes, which means nothing: it is
    returned so that the compiler keeps the touches."""
    table, cell_index, inv_direction, origin_x, origin_y, resolution, max_range = range_table
    n_beams = beam_angles.shape[0]
    n_headings = table.shape[1]
    last = rows.shape[1] - 1
    bins_per_radian = n_headings / (2.0 * math.pi)
    beam_bins = beam_angles * bins_per_radian
    quantum = max_range / RANGE_LEVELS
    cells = np.empty(TOUCH_BLOCK, dtype=np.int64)
    offsets = np.empty((TOUCH_BLOCK, 2))
    grid_index = np.empty((n_beams, TOUCH_BLOCK))  # z* / spacing of each beam of each particle
    acc = np.empty(TOUCH_BLOCK)
    touched = 0
    for start in range(0, poses.shape[0], TOUCH_BLOCK):
        size = min(TOUCH_BLOCK, poses.shape[0] - start)
        for j in range(size):
            index, offset_x, offset_y = lookup_cell(cell_index, origin_x, origin_y, resolution,
                                                    poses[start + j, 0], poses[start + j, 1])
            cells[j], offsets[j, 0], offsets[j, 1] = index, offset_x, offset_y
            if index >= 0:
                for k in range(0, n_headings, 32):  # 32 uint16 codes: one 64-byte cache line
                    touched += table[np.uint64(index), np.uint64(k)]
        for j in range(size):
            theta = poses[start + j, 2]
            if cells[j] < 0 or not math.isfinite(theta):
                for b in range(n_beams):
                    grid_index[b, j] = 0.0  # every expected range 0
                continue
            codes = table[np.uint64(cells[j])]
            base = theta * bins_per_radian + 0.5
            for b in range(n_beams):
                r = range_in_row(codes, inv_direction, quantum, max_range, offsets[j, 0], offsets[j, 1],
                                 base + beam_bins[np.uint64(b)])
                grid_index[b, j] = r * inv_spacing
        for j in range(size):
            acc[j] = 0.0
        for b in range(n_beams):
            ub = np.uint64(b)
            for j in range(size):
                acc[j] += _read_row(rows, ub, grid_index[b, j], last)
        for j in range(size):
            out[start + j] = tempering * acc[j]
    return touched


def _table_order(table: RangeTable, poses: NDArray[np.float64]) -> NDArray[np.intp]:
    """An order of ``poses`` by their cell's row in ``table`` (blocked and off-map poses first),
    sorted on 16-bit row buckets — numpy's radix sort, a tenth of a comparison sort's time; rows
    in one bucket are a few kilobytes apart."""
    keys = table.rows_of(poses) + 1  # 0: blocked or off the map
    shift = max(0, (table.table.shape[0] + 1).bit_length() - 16)
    return np.argsort((keys >> shift).astype(np.uint16), kind="stable")


def laser_poses(poses: NDArray[np.float64], laser_pose: tuple[float, float, float]) -> NDArray[np.float64]:
    """The laser's pose in the map for each particle (robot pose ⊕ mounting pose)."""
    if laser_pose == (0.0, 0.0, 0.0):
        return poses
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out = np.empty_like(poses)
    out[:, 0] = poses[:, 0] + c * laser_pose[0] - s * laser_pose[1]
    out[:, 1] = poses[:, 1] + s * laser_pose[0] + c * laser_pose[1]
    out[:, 2] = poses[:, 2] + laser_pose[2]
    return out


def beam_log_likelihoods(
    expected: ExpectedRanges,
    poses: NDArray[np.float64],
    z: NDArray[np.float64],
    beam_angles: NDArray[np.float64],
    params: BeamModelParams,
    tempering: float = 1.0,
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    quantum: float = 0.02,
) -> NDArray[np.float64]:
    """log p(scan | pose) for every particle: τ·Σ_b log p(z_b | z*_b(pose)), shape (N,).

    ``z`` and ``beam_angles`` (robot frame) are the beams already subsampled; ``expected`` is a
    :class:`~filters.raycast.RangeTable` (fused single pass) or any :class:`ExpectedRanges`
    (tests use analytic ones), whose particles go through in chunks of :data:`CHUNK_PARTICLES`,
    so the expected ranges of a chunk stay in cache between the two compiled passes.
    """
    sensor = sensor_model_table(params, float(quantum))
    rows, inv_spacing = scan_log_rows(z, sensor), sensor.inv_spacing
    angles = np.ascontiguousarray(beam_angles, dtype=np.float64)
    p = np.ascontiguousarray(laser_poses(np.asarray(poses, dtype=np.float64), laser_pose))
    n = p.shape[0]
    out = np.empty(n)
    # A backend that only wraps a RangeTable (e.g. one shared between envs) may expose it as
    # ``range_table``, and gets the fused pass too.
    table = expected if isinstance(expected, RangeTable) else getattr(expected, "range_table", None)
    if isinstance(table, RangeTable):
        if n < SORT_MIN_PARTICLES:
            _beam_scan_fused(table.kernel_table, p, angles, rows, inv_spacing, float(tempering), out)
            return out
        order = _table_order(table, p)
        in_order = np.empty(n)
        _beam_scan_fused(table.kernel_table, p[order], angles, rows, inv_spacing, float(tempering), in_order)
        out[order] = in_order
        return out
    buffer = np.empty((min(n, CHUNK_PARTICLES), angles.shape[0]))
    for start in range(0, n, CHUNK_PARTICLES):
        stop = min(start + CHUNK_PARTICLES, n)
        ranges = expected.ranges(p[start:stop], angles, out=buffer[: stop - start])
        _beam_scan_from_expected(ranges, rows, inv_spacing, float(tempering), out[start:stop])
    return out


# ---------------------------------------------------------------------- many scans at once
@numba.njit(cache=True)
def _beam_scan_fused_batch(range_table, poses, offsets, beam_angles, beam_offsets, rows, inv_spacing, tempering,
                           out):  # pragma: no cover - compiled
    """:func:`_beam_scan_fused` of many (particle set, scan) pairs in one call: pair ``e`` is the
    particles ``offsets[e]:offsets[e + 1]`` of ``poses`` and ``out`` and the beams
    ``beam_offsets[e]:beam_offsets[e + 1]`` of ``beam_angles`` and ``rows``, tempered by
    ``tempering[e]``; each pair goes through the single call's kernel itself."""
    touched = 0
    for e in range(offsets.shape[0] - 1):
        a = offsets[e]
        b = offsets[e + 1]
        c = beam_offsets[e]
        d = beam_offsets[e + 1]
        touched += _beam_scan_fused(range_table, poses[a:b], beam_angles[c:d], rows[c:d], inv_spacing, tempering[e],
                                    out[a:b])
    return touched


def beam_log_likelihoods_batch(
    table: RangeTable,
    poses: list[NDArray[np.float64]],
    scans: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
    params: BeamModelParams,
    tempering: float = 1.0,
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    quantum: float = 0.02,
) -> list[NDArray[np.float64]]:
    """:func:`beam_log_likelihoods` on a :class:`~filters.raycast.RangeTable` for many particle
    sets, set ``e`` weighed by scan ``scans[e]`` (its beams' ranges and robot-frame angles),
    in one compiled pass over all of them: the same numbers, set by set, as one call each."""
    sensor = sensor_model_table(params, float(quantum))
    count = len(poses)
    offsets = np.zeros(count + 1, dtype=np.int64)
    beam_offsets = np.zeros(count + 1, dtype=np.int64)
    for e in range(count):
        offsets[e + 1] = offsets[e] + poses[e].shape[0]
        beam_offsets[e + 1] = beam_offsets[e] + scans[e][0].shape[0]
    rows = np.empty((int(beam_offsets[-1]), sensor.z_exp.shape[0]))
    angles = np.empty(int(beam_offsets[-1]))
    for e, (z, beam_angles) in enumerate(scans):
        c, d = beam_offsets[e], beam_offsets[e + 1]
        rows[c:d] = sensor.scan_rows(z)
        angles[c:d] = beam_angles
    stacked = np.concatenate([laser_poses(np.asarray(p, dtype=np.float64), laser_pose) for p in poses])
    out = np.empty(int(offsets[-1]))
    _beam_scan_fused_batch(table.kernel_table, stacked, offsets, angles, beam_offsets, rows, sensor.inv_spacing,
                           np.full(count, float(tempering)), out)
    return [out[offsets[e]:offsets[e + 1]] for e in range(count)]
