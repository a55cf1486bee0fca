"""Many robots' filters advanced together: one compiled pass over all their particles where the
single filter makes one call each.

:func:`predict_batch` and :func:`update_laser_batch` do for a list of :class:`CoopMCL` exactly
what :meth:`CoopMCL.predict` and :meth:`CoopMCL.update_laser` do for each, bit for bit: every
filter draws from its own generator, in its own order (the draws of one filter do not depend on
another's), and each particle goes through the same compiled operations. What is batched is the
work over the particles (the motion model, the beam model's scan likelihood); the branches of an
update (gating, recovery, resampling) stay each filter's own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from filters.mcl.beam_model import BeamModelParams, beam_log_likelihoods_batch
from filters.mcl.filter import CoopMCL, LaserWork, UpdateResult
from filters.mcl.laser_models import BeamModel
from filters.mcl.motion import move_particles_batch
from filters.messages import LaserScan, OdometryIncrement
from filters.raycast import RangeTable


def predict_batch(filters: Sequence[CoopMCL], increments: Sequence[OdometryIncrement]) -> None:
    """:meth:`CoopMCL.predict` of each filter with its increment, the particles of all moved in
    one compiled call."""
    if not filters:
        return
    offsets = np.zeros(len(filters) + 1, dtype=np.int64)
    for e, f in enumerate(filters):
        offsets[e + 1] = offsets[e] + f.n_particles
    total = int(offsets[-1])
    noise = np.empty((total, 3))
    poses = np.empty((total, 3))
    motions = np.empty((len(filters), 6))
    for e, (f, odom) in enumerate(zip(filters, increments, strict=True)):
        a, b = offsets[e], offsets[e + 1]
        poses[a:b] = f.poses
        motions[e], _ = f.begin_predict(odom, noise_out=noise[a:b])
    moved = np.empty((total, 3))
    move_particles_batch(poses, offsets, motions, noise, moved)
    for e, f in enumerate(filters):
        f.set_moved_poses(moved[offsets[e]:offsets[e + 1]])


def update_laser_batch(filters: Sequence[CoopMCL], scans: Sequence[LaserScan]) -> list[UpdateResult]:
    """:meth:`CoopMCL.update_laser` of each filter with its scan; the particles' scan
    likelihoods of the filters that weigh theirs (not gated) in as few compiled calls as their
    laser models allow (one for all the beam models on one range table)."""
    results: list[UpdateResult | None] = [None] * len(filters)
    pending: list[tuple[int, LaserWork]] = []
    for e, (f, scan) in enumerate(zip(filters, scans, strict=True)):
        work = f.begin_laser(scan)
        if isinstance(work, UpdateResult):
            results[e] = work
        else:
            pending.append((e, work))
    logliks = particle_log_likelihoods([filters[e] for e, _ in pending], [w for _, w in pending])
    for (e, work), loglik in zip(pending, logliks, strict=True):
        results[e] = filters[e].finish_laser(work, loglik)
    return results  # type: ignore[return-value]


def particle_log_likelihoods(filters: Sequence[CoopMCL], works: Sequence[LaserWork]) -> list[NDArray[np.float64]]:
    """Each filter's particles' log-likelihoods of its scan (``works``, from
    :meth:`CoopMCL.begin_laser`): those whose beam model reads one range table with the same
    parameters in one compiled call per such group, any other laser model by its own call."""
    out: list[NDArray[np.float64] | None] = [None] * len(filters)
    groups: dict[tuple, list[int]] = {}
    for e, (f, work) in enumerate(zip(filters, works, strict=True)):
        key = _beam_group(f, work)
        if key is None:
            out[e] = f.laser_model.log_likelihoods(f.poses, work.z, work.angles, work.range_max)
        else:
            groups.setdefault(key, []).append(e)
    for (_, params, tempering, _, quantum), members in groups.items():
        first = filters[members[0]]
        table = _range_table(first, works[members[0]].range_max)
        logliks = beam_log_likelihoods_batch(
            table, [filters[e].poses for e in members], [(works[e].z, works[e].angles) for e in members],
            params, tempering, first.config.laser_pose, quantum,
        )
        for e, loglik in zip(members, logliks, strict=True):
            out[e] = loglik
    return out  # type: ignore[return-value]


def _range_table(f: CoopMCL, range_max: float) -> RangeTable | None:
    model = f.laser_model
    if not isinstance(model, BeamModel):
        return None
    expected = model._expected_for(range_max)
    table = expected if isinstance(expected, RangeTable) else getattr(expected, "range_table", None)
    return table if isinstance(table, RangeTable) else None


def _beam_group(f: CoopMCL, work: LaserWork) -> tuple | None:
    """The key of the filters whose beam models can be weighed in one call (the same range
    table and parameters), or None for a filter whose laser model is not such a beam model."""
    table = _range_table(f, work.range_max)
    if table is None:
        return None
    c = f.config
    params = BeamModelParams(c.z_hit, c.z_short, c.z_max, c.z_rand, c.sigma_hit, c.lambda_short, work.range_max,
                             c.max_range_bin)
    return id(table), params, float(c.laser_tempering), tuple(c.laser_pose), float(c.range_quantum)
