"""Many coopmcl envs stepped tick by tick together, their compiled work batched.

:func:`step_envs` does for a list of envs (of one class and config) what each env's
:meth:`~coopmcl_env.envs.base.CoopMCLEnv.step` does, bit for bit, but a tick at a time across
all of them: every env still driving at a tick (an action of several ticks, a goal, ends when
its own tick iterator does) advances its world's bodies; all their lasers are ray-cast in one
compiled call; each world finishes its tick (the scan's noise, the cameras); all their filters
predict in one compiled call and weigh their scans in one (:func:`filters.runtime.receive_batch`);
after the last tick all their belief summaries come from one compiled call. Each env draws from
its own generator in its own order, so stepping envs together changes none of their numbers.

In ``"image"`` camera mode the worlds step one by one (a frame's rendering and its perception
are per camera and per env; the filters are still batched).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from coopmcl_env.envs.base import CoopMCLEnv
from coopmcl_env.world.laser import true_ranges_batch
from coopmcl_env.world.simulator import WorldStep
from filters.mcl.estimates import belief_summaries
from filters.runtime import receive_batch

StepResult = tuple[Any, float, bool, bool, dict[str, Any]]


def step_envs(envs: Sequence[CoopMCLEnv], actions: Sequence[Any], *, observe: bool = True) -> list[StepResult]:
    """``[env.step(action) for env, action in zip(envs, actions)]``, stepped together;
    ``observe=False``: without the observations (None), which the caller encodes itself."""
    ticks: list[Iterator[tuple[float, float]]] = [env.begin_step(a) for env, a in zip(envs, actions, strict=True)]
    active = list(range(len(envs)))
    while active:
        driving: list[int] = []
        commands: list[tuple[float, float]] = []
        for k in active:
            command = next(ticks[k], None)
            if command is not None:
                driving.append(k)
                commands.append(command)
        if not driving:
            break
        _tick([envs[k] for k in driving], commands)
        active = driving
    return _end_steps(envs, observe)


def _tick(envs: Sequence[CoopMCLEnv], commands: Sequence[tuple[float, float]]) -> None:
    """One world tick of each env under its command, then its robot's messages."""
    results = _world_ticks(envs, commands)
    for env, result in zip(envs, results, strict=True):
        env.note_tick(result)
    receive_batch([env.robot for env in envs], [result.messages for result in results])
    for env, command in zip(envs, commands, strict=True):
        env.last_command = command


def _world_ticks(envs: Sequence[CoopMCLEnv], commands: Sequence[tuple[float, float]]) -> list[WorldStep]:
    """Each env's :meth:`World.step`, the lasers due ray-cast in one compiled call (geometric
    mode; image mode steps each world whole)."""
    worlds = [env.world for env in envs]
    if worlds[0].config.camera_mode != "geometric":
        return [world.step(v, w) for world, (v, w) in zip(worlds, commands, strict=True)]
    ticks = [world.begin_tick(v, w) for world, (v, w) in zip(worlds, commands, strict=True)]
    due = [k for k, world in enumerate(worlds) if world.laser_due()]
    truth: list[np.ndarray | None] = [None] * len(worlds)
    if due:
        ranges = true_ranges_batch(
            [worlds[k].laser for k in due],
            [tuple(worlds[k]._pose.tolist()) for k in due],
            [(ticks[k].people[0], ticks[k].people[1]) for k in due],
        )
        for row, k in enumerate(due):
            truth[k] = ranges[row]
    return [world.finish_tick(tick, ranges) for world, tick, ranges in zip(worlds, ticks, truth, strict=True)]


def _end_steps(envs: Sequence[CoopMCLEnv], observe: bool) -> list[StepResult]:
    """Each env's :meth:`CoopMCLEnv.end_step`, their belief summaries made in one compiled call."""
    filters = [env.filter for env in envs]
    bins = {(f.config.entropy_bin_xy, f.config.entropy_bin_theta) for f in filters}
    if len(bins) != 1:
        return [env.end_step(observe=observe) for env in envs]
    bin_xy, bin_theta = bins.pop()
    summaries = belief_summaries([f.poses for f in filters], [f.weights for f in filters], bin_xy, bin_theta)
    return [env.end_step(summary, observe=observe) for env, summary in zip(envs, summaries, strict=True)]
