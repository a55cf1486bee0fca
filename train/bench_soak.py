"""``coopmcl bench soak``: a long run of the fault variant, watched for leaks, NaNs and slowdown.

One ``CoopMCL-Localize-Faulty-v0`` env in geometric mode (a fault drawn per episode from its seed)
with the camera defence on, stepped ``steps`` times with seeded random actions, resetting each
ended episode with the next seed. The run is cut into ``chunks`` equal parts; after each one the
process's resident memory and the chunk's steps/s are recorded. Every observation, reward and
numeric ``info`` value is checked to be finite. Targets: resident memory at the end within 5 % of
its value after the first chunk (the first chunk warms the caches), no non-finite value, and the
last chunk's steps/s within 15 % of the first's (the machine's noise, see docs/speed.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from train.reporting import machine_info

ENV_ID = "coopmcl_env:CoopMCL-Localize-Faulty-v0"
CONFIG: dict[str, Any] = {"cameras": {"mode": "geometric"}, "filter": {"camera_defence": True}}
COLUMNS = ("chunk", "steps", "episodes", "steps_per_s", "rss_mib", "non_finite")
RSS_GROWTH_TARGET = 0.05
SPEED_DRIFT_TARGET = 0.15


def resident_mib() -> float:
    """This process's resident set size, MiB (Linux ``/proc``)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * 4096 / 2**20


def non_finite(value: Any) -> int:
    """How many non-finite numbers ``value`` holds (arrays, numbers, and dicts / sequences of them)."""
    if isinstance(value, Mapping):
        return sum(non_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(non_finite(v) for v in value)
    if isinstance(value, np.ndarray):
        return int(np.count_nonzero(~np.isfinite(value))) if value.dtype.kind == "f" else 0
    if isinstance(value, float):
        return int(not math.isfinite(value))
    return 0


def bench_soak_report(steps: int = 1_000_000, chunks: int = 10, seed: int = 0, pin: bool = True) -> dict[str, Any]:
    """The soak's rows (one per chunk) and its three targets; ``pin``: on one core (the process
    stays pinned afterwards)."""
    import gymnasium as gym

    from train.timing import pin_to_one_core

    if steps < chunks or chunks < 2:
        raise ValueError(f"bench soak: needs chunks >= 2 and steps >= chunks, got steps={steps}, chunks={chunks}")
    affinity = pin_to_one_core() if pin else "not pinned"  # pinned: steps/s comparable from chunk to chunk
    env = gym.make(ENV_ID, config=CONFIG)
    rng = np.random.default_rng(seed)
    n_actions = int(env.action_space.n)
    episode_seed = seed
    obs, info = env.reset(seed=episode_seed)
    bad = non_finite(obs) + non_finite(info)
    rows = []
    per_chunk = steps // chunks
    for chunk in range(chunks):
        episodes = 0
        started = time.perf_counter()
        for _ in range(per_chunk):
            obs, reward, terminated, truncated, info = env.step(int(rng.integers(n_actions)))
            bad += non_finite(obs) + non_finite(float(reward)) + non_finite(info)
            if terminated or truncated:
                episodes += 1
                episode_seed += 1
                obs, info = env.reset(seed=episode_seed)
                bad += non_finite(obs) + non_finite(info)
        wall = time.perf_counter() - started
        rows.append({"chunk": chunk + 1, "steps": per_chunk, "episodes": episodes, "steps_per_s": per_chunk / wall,
                     "rss_mib": resident_mib(), "non_finite": bad})
    env.close()
    growth = rows[-1]["rss_mib"] / rows[0]["rss_mib"] - 1.0
    drift = 1.0 - rows[-1]["steps_per_s"] / rows[0]["steps_per_s"]
    targets = {
        "rss_growth": {"measured": growth, "target": RSS_GROWTH_TARGET, "met": growth <= RSS_GROWTH_TARGET},
        "non_finite_values": {"measured": bad, "target": 0, "met": bad == 0},
        "speed_drift": {"measured": drift, "target": SPEED_DRIFT_TARGET, "met": drift <= SPEED_DRIFT_TARGET},
    }
    return {"suite": "soak", "env": ENV_ID, "config": CONFIG, "steps": per_chunk * chunks, "rows": rows,
            "targets": targets, "machine": machine_info(), "affinity": affinity}


def format_targets(report: dict[str, Any]) -> str:
    """The targets' lines under the table."""
    t = report["targets"]
    verdict = {name: "met" if t[name]["met"] else "NOT met" for name in t}
    return "\n".join([
        f"resident memory, last chunk over first: {t['rss_growth']['measured']:+.1%} (target <= "
        f"+{RSS_GROWTH_TARGET:.0%}) {verdict['rss_growth']}",
        f"non-finite values in observations, rewards and infos: {t['non_finite_values']['measured']} (target 0) "
        f"{verdict['non_finite_values']}",
        f"steps/s, last chunk below first: {t['speed_drift']['measured']:+.1%} (target <= {SPEED_DRIFT_TARGET:.0%}) "
        f"{verdict['speed_drift']}",
    ])
