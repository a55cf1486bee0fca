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

* ``vector[N=…]`` for N = 1, 8, 32, 128 (geometric mode): env steps/s of the native vector env
  (:mod:`coopmcl_env.envs.vector`, stepped in batched compiled passes) beside Gymnasium's
  ``SyncVectorEnv`` of N single envs and the single env, on the same trajectories, interleaved;
  the step's compiled kernels' time alone (the limit of the design) and the memory per env at
  the largest N (``--vector-only`` runs these rows alone).

* ``ppo_throughput[<path>]``: PPO's decisions per second with the default recipe (``ppo.yml``'s
  ``CoopMCL-Localize-v0`` entry: its interface, policy, wrappers, ``n_steps`` and update), over
  two rollouts, on the training envs of ``coopmcl train --vec subproc`` (two single envs in worker
  processes) and ``--vec native`` (N robots in this process, or split over ``--workers`` worker
  processes), in the same run; with where the time goes:
  waiting for the envs, the rest of the rollouts (the policy's forward passes, the buffer) and
  the PPO update. These run on all the process's cores, as training does (``--ppo-only`` runs
  them alone).

Targets: ≥ 2,000 steps/s geometric, ≥ 300 steps/s image, env ≤ 25 % of PPO's time; for the
vector env at N = 32 (``targets``): ≥ 4,000 env steps/s, ≥ 2.5× ``SyncVectorEnv``, ≤ 1.3× the
kernels' time; PPO ≥ 600 decisions/s on its best path.

The cameras are the robot's own calibrated models, shipped for the built-in office.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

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


VECTOR_SIZES = (1, 8, 32, 128)
VECTOR_TARGETS = {"vector_steps_per_s_n32": 4000.0, "vector_vs_sync_n32": 2.5, "vector_vs_kernels_n32": 1.3}
_VECTOR_ACTIONS = [0] * 20 + [1] * 5 + [0] * 20 + [4] * 8


def _rss_bytes() -> int:
    """This process's resident memory (Linux ``/proc``; 0 where it is not available)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _vector_action(t: int, i: int) -> int:
    """The action of env ``i`` at step ``t``: the cyclic sequence, shifted by the env's index so
    that the envs drive apart."""
    return _VECTOR_ACTIONS[(t + i) % len(_VECTOR_ACTIONS)]


def _run_vector(envs: Any, n: int, first: int, vector_steps: int) -> float:
    """Seconds for the vector steps ``first .. first + vector_steps - 1`` of a vector env."""
    import numpy as np

    t0 = time.perf_counter()
    for t in range(first, first + vector_steps):
        envs.step(np.array([_vector_action(t, i) for i in range(n)]))
    return time.perf_counter() - t0


def _run_single_as_env(env: Any, i: int, seed: int, warm_up: int, vector_steps: int) -> tuple[int, float]:
    """Env ``i``'s trajectory of a vector env (seed ``seed + i``, its actions, Gymnasium's
    next-step autoreset) run by one single env; (steps, seconds) of its timed part, the steps
    ``warm_up .. warm_up + vector_steps - 1``."""
    env.reset(seed=seed + i)
    pending = False
    seconds = 0.0
    for t in range(warm_up + vector_steps):
        t0 = time.perf_counter()
        if pending:
            env.reset()
            pending = False
        else:
            _, _, term, trunc, _ = env.step(_vector_action(t, i))
            pending = term or trunc
        if t >= warm_up:
            seconds += time.perf_counter() - t0
    return vector_steps, seconds


class _KernelTimer:
    """Times every call of a compiled kernel (a numba dispatcher) made from Python by the
    project's modules while installed: the module attributes that hold a dispatcher are
    replaced by a timing wrapper and put back on exit. Calls between kernels run inside the
    compiled code and are not seen (they are part of their caller's time). Install it only
    after every kernel has been compiled."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0
        self._saved: list[tuple[Any, str, Any]] = []

    def __enter__(self) -> _KernelTimer:
        import sys

        from numba.core.registry import CPUDispatcher

        wrappers: dict[int, Any] = {}
        for name, module in list(sys.modules.items()):
            if module is None or not name.startswith(("filters", "coopmcl_env")):
                continue
            for attr, value in list(vars(module).items()):
                if isinstance(value, CPUDispatcher):
                    wrapper = wrappers.get(id(value))
                    if wrapper is None:
                        wrapper = wrappers[id(value)] = self._wrap(value)
                    self._saved.append((module, attr, value))
                    setattr(module, attr, wrapper)
        return self

    def _wrap(self, kernel: Any) -> Any:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return kernel(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
                self.calls += 1

        return timed

    def __exit__(self, *exc: Any) -> None:
        for module, attr, value in self._saved:
            setattr(module, attr, value)
        self._saved.clear()


def measure_vector_rows(
    sizes: tuple[int, ...] = VECTOR_SIZES,
    env_steps: int = 2048,
    repeats: int = 3,
    seed: int = 0,
    warm_up: int = 40,
    single_envs: int = 8,
) -> dict[str, Any]:
    """Env steps/s of ``CoopMCL-Localize-v0`` (geometric mode, default config) at each ``N`` of
    ``sizes``, all three paths on the same trajectories (env ``i`` seeded ``seed + i``, its own
    actions): the native vector env, Gymnasium's ``SyncVectorEnv`` of N single envs, and one
    single env running the trajectories of the first ``single_envs`` envs one after the other;
    interleaved repeat by repeat (medians). Each repeat starts from the reset, steps
    ``warm_up`` vector steps untimed (the envs are then at different points of their episodes,
    as in training) and times about ``env_steps`` env steps. Also: the time of the native
    step's compiled kernels alone (µs per env step, the kernels called from Python, their call
    overhead included) and the resident memory per env of the largest native vector env."""
    import gymnasium as gym

    import coopmcl_env  # noqa: F401  (registers the ids)

    env_id = "coopmcl_env:CoopMCL-Localize-v0"
    cfg: dict[str, Any] = {"cameras": {"mode": "geometric"}}
    single = gym.make(env_id, config=cfg)  # builds the shared parts (range table, cameras) first
    _run_single_as_env(single, 0, seed, 0, 100)
    rows = []
    memory_per_env = None
    for n in sizes:
        vector_steps = max(8, env_steps // n)
        rss_before = _rss_bytes()
        started = time.perf_counter()
        native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", config=cfg)
        native_build = time.perf_counter() - started
        native.reset(seed=seed)
        _run_vector(native, n, 0, 10)  # compiles the batched kernels
        if n == max(sizes):
            memory_per_env = (_rss_bytes() - rss_before) / n
        started = time.perf_counter()
        sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", config=cfg)
        sync_build = time.perf_counter() - started
        native_rates, sync_rates, single_rates = [], [], []
        for _ in range(repeats):
            for envs, rates in ((native, native_rates), (sync, sync_rates)):
                envs.reset(seed=seed)
                _run_vector(envs, n, 0, warm_up)
                rates.append(n * vector_steps / _run_vector(envs, n, warm_up, vector_steps))
            runs = [_run_single_as_env(single, i, seed, warm_up, vector_steps) for i in range(min(n, single_envs))]
            single_rates.append(sum(k for k, _ in runs) / sum(sec for _, sec in runs))
        native.reset(seed=seed)
        _run_vector(native, n, 0, warm_up)
        with _KernelTimer() as kernels:
            total = _run_vector(native, n, warm_up, vector_steps)
        native.close()
        sync.close()
        del native, sync
        rows.append(
            {
                "num_envs": n,
                "native_steps_per_s": statistics.median(native_rates),
                "sync_steps_per_s": statistics.median(sync_rates),
                "single_steps_per_s": statistics.median(single_rates),
                "kernels_us_per_step": 1e6 * kernels.seconds / (n * vector_steps),
                "timed_us_per_step": 1e6 * total / (n * vector_steps),
                "kernel_calls_per_vector_step": kernels.calls / vector_steps,
                "native_build_s": native_build,
                "sync_build_s": sync_build,
                "native_runs": native_rates,
                "sync_runs": sync_rates,
            }
        )
    single.close()
    return {"rows": rows, "memory_per_env_bytes": memory_per_env, "memory_num_envs": max(sizes)}


def vector_targets(measured: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The vector env's targets at N = 32 from :func:`measure_vector_rows` (``measured``,
    ``target``, ``met``); an empty dict when N = 32 was not measured."""
    at = {r["num_envs"]: r for r in measured["rows"]}
    if 32 not in at:
        return {}
    r = at[32]
    native_us = r["timed_us_per_step"]  # the step time of the kernel-timed run itself
    figures = {
        "vector_steps_per_s_n32": (r["native_steps_per_s"], True),
        "vector_vs_sync_n32": (r["native_steps_per_s"] / r["sync_steps_per_s"], True),
        "vector_vs_kernels_n32": (native_us / r["kernels_us_per_step"], False),
    }
    out = {}
    for name, (value, at_least) in figures.items():
        target = VECTOR_TARGETS[name]
        out[name] = {"measured": value, "target": target, "met": value >= target if at_least else value <= target}
    return out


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


#: The training paths ``ppo_throughput`` compares: (``coopmcl train --vec`` value, number of envs
#: and, for the native path, ``--workers``: 0 is every robot in PPO's process).
PPO_PATHS: tuple[tuple[str, int, int], ...] = (("subproc", 2, 0), ("native", 32, 0), ("native", 32, 2))
PPO_TARGET_DECISIONS_PER_S = 600.0
#: Decisions each path is timed over at least: several rollouts, so that the first one's resets
#: (and their global initialisation on the first scan) weigh as they do in a run.
PPO_TIMED_DECISIONS = 8192


def measure_ppo_throughput(
    paths: tuple[tuple[str, int] | tuple[str, int, int], ...] = PPO_PATHS,
    rollouts: int | None = None,
    env_id: str = "CoopMCL-Localize-v0",
    config: dict[str, Any] | None = None,
    ppo_overrides: dict[str, Any] | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """PPO's decisions per second on each training path of ``paths`` with the default recipe of
    ``env_id`` (``ppo_overrides`` replaces some of its PPO arguments: tests use tiny rollouts):
    ``rollouts`` rollouts and their updates (None: as many as make :data:`PPO_TIMED_DECISIONS`,
    at least two), timed after the envs' and the model's builds and a few untimed steps (numba's
    first calls). The envs are those ``coopmcl train`` makes
    (:func:`train.train_ppo.make_vec_env`); one torch thread, as there."""
    import torch
    from stable_baselines3 import PPO

    from train.ppo_config import load_hyperparams
    from train.train_ppo import TRAIN_SEED_BASE, make_vec_env

    torch.set_num_threads(1)
    spec = load_hyperparams(env_id)
    config = spec.config(config)
    kwargs = {**spec.ppo_kwargs, **(ppo_overrides or {})}
    out = []
    for vec, n_envs, *split in paths:
        workers = split[0] if split else 0
        started = time.perf_counter()
        venv = _TimedVecEnv(make_vec_env(spec, config, n_envs, TRAIN_SEED_BASE + 1000 * seed, vec, workers))
        model = PPO(spec.policy, venv, seed=TRAIN_SEED_BASE + 1000 * seed, verbose=0, device="cpu", **kwargs)
        build_s = time.perf_counter() - started
        venv.reset()
        for _ in range(3):
            venv.step(np.array([venv.action_space.sample() for _ in range(n_envs)]))
        clock = _RolloutClock(venv)
        venv.spent = 0.0
        started = time.perf_counter()
        per_rollout = model.n_steps * n_envs
        timed = rollouts if rollouts is not None else max(2, math.ceil(PPO_TIMED_DECISIONS / per_rollout))
        model.learn(total_timesteps=timed * per_rollout, callback=clock)
        wall = time.perf_counter() - started
        venv.close()
        decisions = int(model.num_timesteps)
        env_outside_rollouts = venv.spent - clock.env_seconds  # learn()'s first reset
        out.append({
            "vec": vec,
            "num_envs": n_envs,
            "workers": workers,
            "decisions": decisions,
            "wall_s": wall,
            "decisions_per_s": decisions / wall,
            "build_s": build_s,
            "seconds": {
                "env": venv.spent,
                "rollout_rest": clock.seconds - clock.env_seconds,
                "update": wall - clock.seconds - env_outside_rollouts,
            },
        })
    return out


class _TimedVecEnv(VecEnvWrapper):
    """The seconds PPO spends waiting for its ``VecEnv`` (steps and resets)."""

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self.spent = 0.0

    def reset(self) -> Any:
        t0 = time.perf_counter()
        try:
            return self.venv.reset()
        finally:
            self.spent += time.perf_counter() - t0

    def step_async(self, actions: Any) -> None:
        t0 = time.perf_counter()
        try:
            self.venv.step_async(actions)
        finally:
            self.spent += time.perf_counter() - t0

    def step_wait(self) -> Any:
        t0 = time.perf_counter()
        try:
            return self.venv.step_wait()
        finally:
            self.spent += time.perf_counter() - t0


class _RolloutClock(BaseCallback):
    """The seconds PPO spends collecting rollouts (everything between a rollout's start and end),
    and of them the seconds it waits for ``timed_env``."""

    def __init__(self, timed_env: _TimedVecEnv) -> None:
        super().__init__()
        self.timed_env = timed_env
        self.seconds = 0.0
        self.env_seconds = 0.0
        self._started = 0.0
        self._env_at_start = 0.0

    def _on_rollout_start(self) -> None:
        self._started = time.perf_counter()
        self._env_at_start = self.timed_env.spent

    def _on_rollout_end(self) -> None:
        self.seconds += time.perf_counter() - self._started
        self.env_seconds += self.timed_env.spent - self._env_at_start

    def _on_step(self) -> bool:
        return True


def ppo_throughput_rows(measured: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows of :func:`measure_ppo_throughput` and the ``ppo_decisions_per_s`` target entry
    (the best path's figure)."""
    rows = []
    for r in measured:
        rows.append({
            "name": f"ppo_throughput[{r['vec']} N={r['num_envs']}"
                    + (f" workers={r['workers']}]" if r.get("workers") else "]"),
            "value": round(r["decisions_per_s"], 1),
            "target": "",
            "met": None,
            "decisions": r["decisions"],
            "wall_s": round(r["wall_s"], 2),
            "build_s": round(r["build_s"], 2),
            "seconds": {part: round(sec, 2) for part, sec in r["seconds"].items()},
        })
    best = max(r["decisions_per_s"] for r in measured)
    target = {"measured": best, "target": PPO_TARGET_DECISIONS_PER_S, "met": best >= PPO_TARGET_DECISIONS_PER_S}
    rows.append({"name": "ppo_decisions_per_s", "value": round(best, 1),
                 "target": f">= {PPO_TARGET_DECISIONS_PER_S:g}", "met": target["met"]})
    return rows, {"ppo_decisions_per_s": target}


def _vector_report(sizes: tuple[int, ...], repeats: int) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The native vector env's rows (:func:`measure_vector_rows`) and its ``targets`` entries."""
    measured = measure_vector_rows(sizes, repeats=repeats)
    rows: list[dict[str, Any]] = []
    targets: dict[str, Any] = {}
    for r in measured["rows"]:
        rows.append(
            {
                "name": f"vector[N={r['num_envs']}]",
                "value": round(r["native_steps_per_s"], 1),
                "target": "",
                "met": None,
                "sync_steps_per_s": round(r["sync_steps_per_s"], 1),
                "single_steps_per_s": round(r["single_steps_per_s"], 1),
                "kernels_us_per_step": round(r["kernels_us_per_step"], 1),
                "native_us_per_step": round(1e6 / r["native_steps_per_s"], 1),
                "kernel_calls_per_vector_step": round(r["kernel_calls_per_vector_step"], 1),
                "native_build_s": round(r["native_build_s"], 2),
                "sync_build_s": round(r["sync_build_s"], 2),
                "native_runs": [round(x, 1) for x in r["native_runs"]],
                "sync_runs": [round(x, 1) for x in r["sync_runs"]],
            }
        )
    if measured["memory_per_env_bytes"] is not None:
        rows.append(
            {
                "name": f"vector_memory_per_env[N={measured['memory_num_envs']}]",
                "value": round(measured["memory_per_env_bytes"] / 2**20, 2),
                "unit": "MiB",
                "target": "",
                "met": None,
            }
        )
    for name, t in vector_targets(measured).items():
        targets[name] = t
        rows.append(
            {
                "name": name,
                "value": round(t["measured"], 2),
                "target": f"{'<=' if name == 'vector_vs_kernels_n32' else '>='} {t['target']:g}",
                "met": t["met"],
            }
        )
    return rows, targets


def bench_env_report(
    steps: int = 2000,
    repeats: int = 3,
    ppo_timesteps: int = 2048,
    modes: tuple[str, ...] = ("geometric", "image"),
    ppo: bool = True,
    vector: bool = True,
    vector_only: bool = False,
    vector_sizes: tuple[int, ...] = VECTOR_SIZES,
    ppo_throughput: bool = True,
    ppo_only: bool = False,
    ppo_paths: tuple[tuple[str, int] | tuple[str, int, int], ...] = PPO_PATHS,
) -> dict[str, Any]:
    """The benchmark as a dict: ``rows`` (one per measurement, with its target and whether it
    is met) and ``targets``; ``coopmcl bench env`` prints it and writes it with ``--json``.
    ``vector``: add the native vector env's rows (:func:`measure_vector_rows`);
    ``vector_only``: those rows alone; ``ppo_throughput``: add PPO's decisions/s by training path
    (:func:`measure_ppo_throughput`, first: on all the process's cores, before the rest is pinned
    to one); ``ppo_only``: those rows alone."""
    rows: list[dict[str, Any]] = []
    targets: dict[str, Any] = dict(TARGETS)
    if vector_only:
        modes, ppo, vector, ppo_throughput = (), False, True, False
    if ppo_only:
        modes, ppo, vector, ppo_throughput = (), False, False, True
    if ppo_throughput:
        throughput_rows, throughput_target = ppo_throughput_rows(measure_ppo_throughput(ppo_paths))
        rows += throughput_rows
        targets.update(throughput_target)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    affinity = f"not pinned ({cores} cores, as training runs)" if ppo_only else pin_to_one_core()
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
    if vector:
        vector_rows, vector_target_entries = _vector_report(vector_sizes, repeats)
        rows += vector_rows
        targets.update(vector_target_entries)
    return {
        "rows": rows,
        "targets": targets,
        "affinity": affinity,
        "note": "medians of repeated runs; steps/s after a warm-up, builds reported as build_s",
    }


def format_report(report: dict[str, Any]) -> str:
    """The rows as a small text table."""
    lines = [f"{'measurement':<24} {'value':>10} {'target':>10}  met"]
    vector_rows = [row for row in report["rows"] if row["name"].startswith("vector[")]
    ppo_rows = [row for row in report["rows"] if row["name"].startswith("ppo_throughput[")]
    for row in report["rows"]:
        value = row["value"]
        if row["name"].startswith("vector["):
            if row is vector_rows[0]:
                lines.append("env steps/s by N (one core): native vector env, SyncVectorEnv, single env; "
                             "µs per env step: native, its compiled kernels alone")
            lines.append(
                f"  {row['name']:<14} native {value:>8,.0f}  sync {row['sync_steps_per_s']:>8,.0f}  "
                f"single {row['single_steps_per_s']:>8,.0f}  |  {row['native_us_per_step']:>6,.0f} µs, "
                f"kernels {row['kernels_us_per_step']:>6,.0f} µs"
            )
            continue
        if row["name"].startswith("ppo_throughput["):
            if row is ppo_rows[0]:
                lines.append("PPO decisions/s by training path (default recipe, rollouts and updates); time "
                             "waiting for the envs, in the rest of the rollouts (policy, buffer), in the update")
            seconds = row["seconds"]
            total = sum(seconds.values())
            shares = ", ".join(f"{part} {sec / total:.0%}" for part, sec in seconds.items())
            lines.append(f"{row['name']:<32} {value:>8,.0f} decisions/s  ({row['decisions']:,} in "
                         f"{row['wall_s']:,.1f} s: {shares})")
            continue
        if row["name"].startswith("vector_memory_per_env"):
            lines.append(f"{row['name']:<24} {value:>7,.2f} MiB")
            continue
        if row["name"].startswith("vector_vs_"):
            lines.append(f"{row['name']:<24} {value:>10,.2f} {row['target']:>10}  {'yes' if row['met'] else 'NO'}")
            continue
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

    rep = bench_env_report(ppo="--no-ppo" not in sys.argv, vector_only="--vector-only" in sys.argv,
                           ppo_only="--ppo-only" in sys.argv)
    print(format_report(rep))
    if "--json" in sys.argv:
        print(json.dumps(rep, indent=2, default=lambda x: x if not isinstance(x, float) or math.isfinite(x) else None))
