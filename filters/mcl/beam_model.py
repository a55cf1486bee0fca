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

Fast path. For a scan, log p(z_b | z*) depends on the particle only through z*; so the filter
first tabulates, per beam, log p on a grid of z* (spacing ``range_quantum``, ~400 entries at
8 m, exact at the grid points) — lazily, each entry the first time a particle reads it
(:class:`ScanLogTable`), so a concentrated belief pays for a few entries per beam —, then one
compiled loop over the particles finds each
particle's cell in the ray-cast :class:`~filters.raycast.RangeTable` once
(``raycast.lookup_cell``), and for each beam decodes the expected range
(``raycast.lookup_range_in_cell``), reads the log table with linear interpolation and sums — no
(N, B) intermediate and no transcendental function per particle and beam. Any other
:class:`ExpectedRanges` backend goes through two passes per chunk of particles (fill the
chunk's (n, B) expected ranges, then interpolate and sum).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple, Protocol

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.raycast import RangeTable, lookup_cell, lookup_range_in_cell

CHUNK_PARTICLES = 2048
"""Particles per pass of the two compiled loops (2048 × 60 float64 = 1 MB, cache-sized)."""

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


# ---------------------------------------------------------------------- per-scan table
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
    """Per beam: the clipped reading z, the part of p that does not depend on z* (p_max and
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


@numba.njit(cache=True)
def _fill_log_table(z, z_exp, hit_norm, short_norm, sigma, lam, z_max, z_rand, max_range, bin_width, table):
    inv_sigma = 1.0 / sigma
    for b in range(z.shape[0]):
        zb, constant, short_shape = _beam_constants(z[b], lam, z_max, z_rand, max_range, bin_width)
        for k in range(z_exp.shape[0]):
            table[b, k] = _log_entry(zb, constant, short_shape, z_exp[k], hit_norm[k], short_norm[k], inv_sigma)


@numba.njit(cache=True)
def _fill_beam_constants(z, lam, z_max, z_rand, max_range, bin_width, beams):
    for b in range(z.shape[0]):
        beams[b, 0], beams[b, 1], beams[b, 2] = _beam_constants(z[b], lam, z_max, z_rand, max_range, bin_width)


def beam_log_density_table(
    z: NDArray[np.float64], params: BeamModelParams, quantum: float
) -> tuple[NDArray[np.float64], float]:
    """(B, K) table of log p(z_b | z*_k) on the z* grid, and 1 / grid spacing."""
    z_exp, hit_norm, short_norm, inv_spacing = _expected_grid(params, float(quantum))
    table = np.empty((z.shape[0], z_exp.shape[0]))
    _fill_log_table(
        np.ascontiguousarray(z, dtype=np.float64), z_exp, hit_norm, short_norm, params.sigma_hit,
        params.lambda_short, params.z_max, params.z_rand, params.max_range, params.max_range_bin, table,
    )
    return table, inv_spacing


class ScanLogTable(NamedTuple):
    """The table of :func:`beam_log_density_table` for one scan, filled *lazily*: an entry is
    computed (by the same formula, so to the same bits) the first time a particle's expected
    range reads it, and NaN until then. A tracked robot's particles read a few entries per beam
    out of ~400, so most of the exp/log work of a full table is never done. ``beams`` (B, 3)
    holds each beam's :func:`_beam_constants`."""

    table: NDArray[np.float64]
    beams: NDArray[np.float64]
    z_exp: NDArray[np.float64]
    hit_norm: NDArray[np.float64]
    short_norm: NDArray[np.float64]
    inv_sigma: float
    inv_spacing: float


_LAST_SCAN: list[tuple[tuple, ScanLogTable]] = []


def scan_log_table(z: NDArray[np.float64], params: BeamModelParams, quantum: float) -> ScanLogTable:
    """The lazily filled table of one scan's beams ``z``. The last scan's is kept: the filter
    may weigh several pose sets with one scan (its particles and augmented MCL's candidates),
    and they share the entries already computed."""
    z = np.ascontiguousarray(z, dtype=np.float64)
    key = (params, float(quantum), z.tobytes())
    if _LAST_SCAN and _LAST_SCAN[0][0] == key:
        return _LAST_SCAN[0][1]
    z_exp, hit_norm, short_norm, inv_spacing = _expected_grid(params, float(quantum))
    beams = np.empty((z.shape[0], 3))
    _fill_beam_constants(
        z, params.lambda_short, params.z_max, params.z_rand, params.max_range, params.max_range_bin, beams
    )
    table = np.full((z.shape[0], z_exp.shape[0]), np.nan)
    scan = ScanLogTable(table, beams, z_exp, hit_norm, short_norm, 1.0 / params.sigma_hit, inv_spacing)
    _LAST_SCAN[:] = [(key, scan)]
    return scan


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


# The kernels below read the lazily filled table inline — a helper taking the arrays would
# cost more per call than the lookup itself. Each entry they need is first computed if it is
# still NaN (a computed entry is finite or −inf), then read:
#
#     for j in range(k, k + (1 if t < 0 else 2)):
#         if isnan(log_table[b, j]): log_table[b, j] = _log_entry(beam b's constants, grid point j)
#     value = log_table[b, k] if t < 0 else log_table[b, k]·(1 − t) + log_table[b, k + 1]·t


@numba.njit(cache=True)
def _beam_scan_from_expected(expected, log_table, beams, z_exp, hit_norm, short_norm, inv_sigma, inv_spacing,
                             tempering, out):
    last = log_table.shape[1] - 1
    for n in range(expected.shape[0]):
        acc = 0.0
        for b in range(expected.shape[1]):
            k, t = _grid_position(expected[n, b] * inv_spacing, last)
            for j in range(k, k + (1 if t < 0.0 else 2)):
                if math.isnan(log_table[b, j]):
                    log_table[b, j] = _log_entry(beams[b, 0], beams[b, 1], beams[b, 2], z_exp[j], hit_norm[j],
                                                 short_norm[j], inv_sigma)
            acc += log_table[b, k] if t < 0.0 else log_table[b, k] * (1.0 - t) + log_table[b, k + 1] * t
        out[n] = tempering * acc


@numba.njit(cache=True)
def _beam_scan_fused(table, cell_index, inv_direction, origin_x, origin_y, resolution, max_range,
                     poses, beam_angles, log_table, beams, z_exp, hit_norm, short_norm, inv_sigma, inv_spacing,
                     tempering, out):
    """τ·Σ_b log p(z_b | z*_b) per particle, the expected ranges read from the range table on
    the fly (one cell lookup per particle). A blocked or off-map particle, or a non-finite
    heading, sees every expected range as 0, as :meth:`RangeTable.ranges` reports it."""
    n_beams = beam_angles.shape[0]
    last = log_table.shape[1] - 1
    bins_per_radian = table.shape[1] / (2.0 * math.pi)
    beam_bins = beam_angles * bins_per_radian
    at_zero = 0.0
    for b in range(n_beams):
        if math.isnan(log_table[b, 0]):
            log_table[b, 0] = _log_entry(beams[b, 0], beams[b, 1], beams[b, 2], z_exp[0], hit_norm[0], short_norm[0],
                                         inv_sigma)
        at_zero += log_table[b, 0]
    for n in range(poses.shape[0]):
        index, offset_x, offset_y = lookup_cell(cell_index, origin_x, origin_y, resolution, poses[n, 0], poses[n, 1])
        theta = poses[n, 2]
        if index < 0 or not math.isfinite(theta):
            out[n] = tempering * at_zero
            continue
        base = theta * bins_per_radian + 0.5
        acc = 0.0
        for b in range(n_beams):
            r = lookup_range_in_cell(table, inv_direction, max_range, index, offset_x, offset_y, base + beam_bins[b])
            k, t = _grid_position(r * inv_spacing, last)
            for j in range(k, k + (1 if t < 0.0 else 2)):
                if math.isnan(log_table[b, j]):
                    log_table[b, j] = _log_entry(beams[b, 0], beams[b, 1], beams[b, 2], z_exp[j], hit_norm[j],
                                                 short_norm[j], inv_sigma)
            acc += log_table[b, k] if t < 0.0 else log_table[b, k] * (1.0 - t) + log_table[b, k + 1] * t
        out[n] = tempering * acc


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
    scan = scan_log_table(z, params, quantum)
    lazy = (scan.table, scan.beams, scan.z_exp, scan.hit_norm, scan.short_norm, scan.inv_sigma, scan.inv_spacing)
    angles = np.ascontiguousarray(beam_angles, dtype=np.float64)
    p = np.ascontiguousarray(laser_poses(np.asarray(poses, dtype=np.float64), laser_pose))
    n = p.shape[0]
    out = np.empty(n)
    # A backend that only wraps a RangeTable (e.g. one shared between envs) may expose it as
    # ``range_table``, and gets the fused pass too.
    table = expected if isinstance(expected, RangeTable) else getattr(expected, "range_table", None)
    if isinstance(table, RangeTable):
        _beam_scan_fused(*table.kernel_args(), p, angles, *lazy, float(tempering), out)
        return out
    buffer = np.empty((min(n, CHUNK_PARTICLES), angles.shape[0]))
    for start in range(0, n, CHUNK_PARTICLES):
        stop = min(start + CHUNK_PARTICLES, n)
        ranges = expected.ranges(p[start:stop], angles, out=buffer[: stop - start])
        _beam_scan_from_expected(ranges, *lazy, float(tempering), out[start:stop])
    return out
