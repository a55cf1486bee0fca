"""``coopmcl bench env``: how fast the environments step, and what share of a PPO run they take.

Rows (medians of ``repeats`` timed runs, each on one core — numba's threads are pinned to one):

* ``steps_per_s`` of ``CoopMCL-Localize-v0`` with the default config (400 particles, both
  cameras, positive and negative information) in ``"geometric"`` and ``"image"`` camera mode,
  after a warm-up (the one-off builds — range table, camera scenes — are reported apart as
  ``build_s``);
* ``breakdown[<mode>]``: where one step's time goes, measured in the same run by timing the
  env's parts on a further ``steps`` steps (µs per env step and share): the simulator
  (``World.step``: robot, people, laser, cameras' rendering or their geometric stand-in), the
  filter (odometry, laser and detection updates), the robot's perception (frames → detections
  and occlusion: marker detector and background subtraction) and the rest (belief read-out,
  reward, observation, info, wrappers);
* ``env_share`` of a fixed-length SB3 PPO ``MultiInputPolicy`` run: wall time spent inside
  ``env.step`` / ``env.reset`` divided by the run's wall time (a ``DummyVecEnv`` of one env, so
  the two are measured on the same core).

Targets: ≥ 2,000 steps/s geometric, ≥ 300 steps/s image, env ≤ 25 % of PPO's time.

The cameras are the robot's own calibrated models, shipped for the built-in office.
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

from train.timing import pin_to_one_core

TARGETS = {"geometric_steps_per_s": 2000.0, "image_steps_per_s": 300.0, "env_share_max": 0.25}


def measure_steps_per_s(
    camera_mode: str, steps: int = 2000, repeats: int = 3, seed: int = 0, config: dict | None = None
) -> dict[str, Any]:
    """Median env steps per second of ``CoopMCL-Localize-v0`` (default config, ``camera_mode``)
    under a fixed cyclic action sequence, resetting when an episode ends. Every repeat (and the
    breakdown) starts again from ``reset(seed=seed)``, so each measures the same steps: the
    work of a step varies along an episode (the recovery's search runs while the belief is
    spread), and repeats that continued one another measured different work."""
    import gymnasium as gym

    import coopmcl_env  # noqa: F401  (registers the ids)

    cfg: dict[str, Any] = {"cameras": {"mode": camera_mode}}
    for key, value in (config or {}).items():
        cfg[key] = {**cfg.get(key, {}), **value} if isinstance(value, dict) else value
    started = time.perf_counter()
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=cfg)
    env.reset(seed=seed)
    build_s = time.perf_counter() - started
    actions = [0] * 20 + [1] * 5 + [0] * 20 + [4] * 8
    for i in range(100):  # warm-up: first scans, first detections
        _, _, term, trunc, _ = env.step(actions[i % len(actions)])
        if term or trunc:
            env.reset()
    rates = []
    for _ in range(repeats):
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(actions[i % len(actions)])
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    breakdown = _breakdown(env, actions, steps, seed)
    env.close()
    return {
        "camera_mode": camera_mode,
        "steps_per_s": statistics.median(rates),
        "runs": rates,
        "build_s": build_s,
        "breakdown_us_per_step": breakdown,
    }


def _breakdown(env: Any, actions: list[int], steps: int, seed: int) -> dict[str, float]:
    """µs per env step in the simulator, the filter, the perception and the rest, over ``steps``
    more steps with those parts' methods wrapped in timers (after the timed runs: the wrappers'
    own ~1 µs per call would otherwise count against the steps/s figure)."""
    env.reset(seed=seed)  # before the timers: the reset's own updates are not a step's
    base = env.unwrapped
    spent = {"simulator": 0.0, "filter": 0.0, "perception": 0.0}

    def timed(obj: Any, name: str, part: str) -> None:
        inner = getattr(obj, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - t0

        setattr(obj, name, wrapper)

    timed(base.world, "step", "simulator")
    for name in ("predict", "update_laser", "update_detection"):
        timed(base.filter, name, "filter")
    for perception in base.robot.perception.values():  # image mode: the frames' pipelines
        timed(perception, "process", "perception")
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = env.step(actions[i % len(actions)])
        if term or trunc:
            env.reset()
    total = time.perf_counter() - t0
    for perception in base.robot.perception.values():  # shared by the process: unwrap
        del perception.process
    us = {part: 1e6 * seconds / steps for part, seconds in spent.items()}
    us["rest"] = 1e6 * total / steps - sum(us.values())
    us["total"] = 1e6 * total / steps
    return us


def measure_ppo_env_share(timesteps: int = 2048, n_steps: int = 256, seed: int = 0) -> dict[str, Any]:
    """Share of a PPO run's wall time spent inside the env (geometric mode, default config)."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    import coopmcl_env  # noqa: F401

    cfg: dict[str, Any] = {"cameras": {"mode": "geometric"}}

    class Timed(gym.Wrapper):
        spent = 0.0

        def step(self, action):  # type: ignore[no-untyped-def]
            t0 = time.perf_counter()
            out = self.env.step(action)
            Timed.spent += time.perf_counter() - t0
            return out

        def reset(self, **kwargs):  # type: ignore[no-untyped-def]
            t0 = time.perf_counter()
            out = self.env.reset(**kwargs)
            Timed.spent += time.perf_counter() - t0
            return out

    import torch

    torch.set_num_threads(1)
    vec = DummyVecEnv([lambda: Timed(gym.make("coopmcl_env:CoopMCL-Localize-v0", config=cfg))])
    model = PPO("MultiInputPolicy", vec, n_steps=n_steps, batch_size=64, n_epochs=4, seed=seed, verbose=0, device="cpu")
    vec.reset()
    Timed.spent = 0.0
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    wall = time.perf_counter() - t0
    vec.close()
    return {
        "timesteps": timesteps,
        "n_steps": n_steps,
        "wall_s": wall,
        "env_s": Timed.spent,
        "env_share": Timed.spent / wall,
        "ppo_steps_per_s": timesteps / wall,
    }


def bench_env_report(
    steps: int = 2000,
    repeats: int = 3,
    ppo_timesteps: int = 2048,
    modes: tuple[str, ...] = ("geometric", "image"),
    ppo: bool = True,
) -> dict[str, Any]:
    """The benchmark as a dict: ``rows`` (one per measurement, with its target and whether it
    is met) and ``targets``; ``coopmcl bench env`` prints it and writes it with ``--json``."""
    affinity = pin_to_one_core()
    rows: list[dict[str, Any]] = []
    for mode in modes:
        r = measure_steps_per_s(mode, steps=steps if mode == "geometric" else max(steps // 4, 100), repeats=repeats)
        target = TARGETS[f"{mode}_steps_per_s"]
        rows.append(
            {
                "name": f"steps_per_s[{mode}]",
                "value": round(r["steps_per_s"], 1),
                "target": f">= {target:g}",
                "met": r["steps_per_s"] >= target,
                "build_s": round(r["build_s"], 2),
                "runs": [round(x, 1) for x in r["runs"]],
            }
        )
        rows.append(
            {
                "name": f"breakdown[{mode}]",
                "value": {part: round(us, 1) for part, us in r["breakdown_us_per_step"].items()},
                "target": "",
                "met": None,
            }
        )
    if ppo:
        p = measure_ppo_env_share(timesteps=ppo_timesteps)
        rows.append(
            {
                "name": "env_share_of_ppo",
                "value": round(p["env_share"], 3),
                "target": f"<= {TARGETS['env_share_max']:g}",
                "met": p["env_share"] <= TARGETS["env_share_max"],
                "ppo_steps_per_s": round(p["ppo_steps_per_s"], 1),
                "wall_s": round(p["wall_s"], 2),
            }
        )
    return {
        "rows": rows,
        "targets": TARGETS,
        "affinity": affinity,
        "note": "medians of repeated runs; steps/s after a warm-up, builds reported as build_s",
    }


def format_report(report: dict[str, Any]) -> str:
    """The rows as a small text table."""
    lines = [f"{'measurement':<24} {'value':>10} {'target':>10}  met"]
    for row in report["rows"]:
        value = row["value"]
        if isinstance(value, dict):  # a breakdown: µs per step and share of the step, per part
            total = value["total"]
            lines.append(f"{row['name']:<24} {total:>7,.0f} µs per step, of it:")
            for part, us in value.items():
                if part != "total":
                    lines.append(f"  {part:<22} {us:>7,.0f} µs  {us / total:>4.0%}")
            continue
        shown = f"{value:.1%}" if row["name"] == "env_share_of_ppo" else f"{value:,.0f}"
        lines.append(f"{row['name']:<24} {shown:>10} {row['target']:>10}  {'yes' if row['met'] else 'NO'}")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m train.bench_env
    import json
    import sys

    rep = bench_env_report(ppo="--no-ppo" not in sys.argv)
    print(format_report(rep))
    if "--json" in sys.argv:
        print(json.dumps(rep, indent=2, default=lambda x: x if not isinstance(x, float) or math.isfinite(x) else None))
