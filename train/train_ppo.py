"""``coopmcl train``: stable-baselines3 PPO on a coopmcl env, resumable, evaluated on held-out seeds.

A run lives in one folder (``--out``, default ``runs/<env id>``)::

    run.json                 env id, config, seed, hyper-parameters, budget, measured speed
    checkpoints/ppo_<N>_steps.zip   every --save-freq steps, and on Ctrl-C
    eval/evaluations.npz     EvalCallback's returns, lengths and success rates
    eval/best_model.zip      the best policy on the held-out evaluation episodes
    tb/                      TensorBoard logs (``tensorboard --logdir runs``)
    model.zip                the policy at the end of the budget

``--resume`` continues from the newest checkpoint to the same total budget, so an interrupted
run loses at most the steps since that checkpoint (Ctrl-C or SIGTERM itself writes one, and so
does an env worker process that dies: the run then stops with a message naming it). The checkpoint
must come from the same env id and observation and action spaces; anything else is refused by
name. A run is reproducible from its seed when it is not interrupted: training envs are seeded
``TRAIN_SEED_BASE + 1000·seed + i``, the evaluation episodes ``EVAL_SEED_BASE + 1000·seed + k``,
both far from the seeds 0 … 9,999 ``coopmcl evaluate`` uses, which the policy therefore never saw
(a resumed run re-seeds its envs, so it is reproducible but not identical to an uninterrupted one).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import re
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from train.ppo_config import DEFAULT_HYPERPARAMS, HyperparameterError, TrainingSpec, load_hyperparams

TRAIN_SEED_BASE = 100_000
EVAL_SEED_BASE = 200_000
CHECKPOINT_PATTERN = re.compile(r"ppo_(\d+)_steps\.zip$")
VEC_CHOICES = ("auto", "native", "subproc", "dummy")


class TrainingError(ValueError):
    """A training request that cannot be carried out (the message says what and where)."""


# ---------------------------------------------------------------------- envs
def make_env_factory(spec: TrainingSpec, config: dict[str, Any] | None, seed: int) -> Any:
    """A picklable factory of one wrapped, monitored env (for SubprocVecEnv)."""
    return _EnvFactory(spec.env_id, config, seed, spec.env_wrappers)


class _EnvFactory:
    def __init__(self, env_id: str, config: dict[str, Any] | None, seed: int, wrappers: list) -> None:
        self.env_id, self.config, self.seed, self.wrappers = env_id, config, seed, wrappers

    def __call__(self) -> Any:
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        env = gym.make(f"coopmcl_env:{self.env_id}", config=self.config)
        for cls, kwargs in self.wrappers:
            env = cls(env, **kwargs)
        env = Monitor(env, info_keywords=("is_success",))
        env.reset(seed=self.seed)
        env.action_space.seed(self.seed)
        return env


def make_vec_env(
    spec: TrainingSpec, config: dict[str, Any] | None, n_envs: int, seed_base: int, vec: str,
    workers: int = 0,
) -> Any:
    """The training envs, env ``i`` seeded ``seed_base + i``, with the episode statistics SB3 logs.

    ``vec``: ``"native"``, native vector envs (their robots stepped in batched compiled passes)
    inside the vector forms of the recipe's wrappers — one in this process (``workers`` 0), or
    the robots split over ``workers`` worker processes (:class:`train.sb3_vec.ShardedVecEnv`;
    :func:`train` asks :func:`auto_workers` by default); ``"subproc"``, a ``SubprocVecEnv`` of single wrapped envs;
    ``"dummy"``, a ``DummyVecEnv`` of them; ``"auto"``, native when every wrapper of the recipe
    has a vector form, else subproc on more than one core.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if resolve_vec(spec, vec, n_envs) == "native":
        return make_native_vec_env(spec, config, n_envs, seed_base, workers)
    factories = [make_env_factory(spec, config, seed_base + i) for i in range(n_envs)]
    if resolve_vec(spec, vec, n_envs) == "subproc":
        # forkserver: safe with torch's threads in the parent, cheaper than spawn.
        return SubprocVecEnv(factories, start_method="forkserver")
    return DummyVecEnv(factories)


def resolve_vec(spec: TrainingSpec, vec: str, n_envs: int) -> str:
    """Which vector env ``vec`` (``auto``, ``native``, ``subproc``, ``dummy``) means for a recipe:
    ``auto`` is native when all its wrappers have vector forms, else subproc (dummy for one env
    or one core); ``native`` with a wrapper that has none is a :class:`TrainingError`."""
    from coopmcl_env.vector_wrappers import vector_form

    missing = [cls.__name__ for cls, _ in spec.env_wrappers if vector_form(cls) is None]
    if vec == "native" and missing:
        raise TrainingError(f"--vec native: the recipe's wrapper(s) {', '.join(missing)} have no vector form "
                            "(coopmcl_env.vector_wrappers); use --vec subproc or dummy")
    if vec == "auto":
        if not missing:
            return "native"
        return "subproc" if n_envs > 1 and (os.cpu_count() or 1) > 1 else "dummy"
    return vec


#: The fewest robots a native worker process is given: below this the batched passes save little
#: over single envs, and a worker's own overhead per step is not worth a core.
ROBOTS_PER_WORKER = 8


def auto_workers(n_envs: int) -> int:
    """Worker processes for ``n_envs`` native robots: one per core, each with at least
    :data:`ROBOTS_PER_WORKER` robots; 0 (the robots in the learner's process) when that leaves
    fewer than two. While the workers step, the learner's process only waits for them."""
    workers = min(os.cpu_count() or 1, n_envs // ROBOTS_PER_WORKER)
    return workers if workers >= 2 else 0


def make_native_vec_env(
    spec: TrainingSpec, config: dict[str, Any] | None, n_envs: int, seed_base: int, workers: int = 0
) -> Any:
    """``n_envs`` native robots in the vector forms of the recipe's wrappers, in this process or
    split over ``workers`` worker processes, as an SB3 ``VecEnv`` with a ``VecMonitor``; reset
    once with seeds ``seed_base + i`` at construction, as each single env of the other paths is."""
    from stable_baselines3.common.vec_env import VecMonitor

    from train.sb3_vec import SB3VecEnv, ShardedVecEnv

    env_id = f"coopmcl_env:{spec.env_id}"
    if workers:
        venv = ShardedVecEnv(env_id, n_envs, workers, config=config, wrappers=spec.env_wrappers)
    else:
        venv = SB3VecEnv.make(env_id, n_envs, config=config, wrappers=spec.env_wrappers)
    venv.seed(seed_base)
    venv.reset()
    return VecMonitor(venv, info_keywords=("is_success",))


# ---------------------------------------------------------------------- checkpoints
def latest_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint with the most steps in ``run_dir/checkpoints`` (None if there is none)."""
    folder = run_dir / "checkpoints"
    found = [(int(m.group(1)), p) for p in folder.glob("ppo_*_steps.zip") if (m := CHECKPOINT_PATTERN.search(p.name))]
    return max(found)[1] if found else None


def check_compatible(model_path: Path, env: Any, env_id: str, saved_env_id: str | None) -> None:
    """Refuse a checkpoint of another env id or another observation/action space, by name."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from agents.ppo import check_model_file

    try:
        check_model_file(model_path)
    except ValueError as exc:
        raise TrainingError(f"--resume: {exc}; delete it to resume from the checkpoint before") from exc
    data, _, _ = load_from_zip_file(model_path, device="cpu", load_data=True)
    if data is None:
        raise TrainingError(f"checkpoint {model_path} is not an SB3 model file")
    trained_on = data.get("coopmcl_env_id", saved_env_id)
    if trained_on is not None and trained_on != env_id:
        raise TrainingError(f"checkpoint {model_path} was trained on {trained_on}, not {env_id}")
    for key, want in (("observation_space", env.observation_space), ("action_space", env.action_space)):
        have = data.get(key)
        if have != want:
            raise TrainingError(f"checkpoint {model_path}: its {key} {have} does not match the env's {want}")


# ---------------------------------------------------------------------- the job
def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train PPO (stable-baselines3) on a coopmcl env",
        description=__doc__.split("\n\n", 1)[0],
    )
    parser.add_argument("--env", default="CoopMCL-Localize-v0", help="env id (default CoopMCL-Localize-v0)")
    parser.add_argument("--hyperparams", default=str(DEFAULT_HYPERPARAMS), help="rl-zoo3-format YAML file")
    parser.add_argument("--timesteps", type=int, default=None, help="total budget (default: the file's n_timesteps)")
    parser.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: the file's n_envs)")
    parser.add_argument("--vec", choices=VEC_CHOICES, default="auto",
                        help="vector env: native (batched robots in this process), subproc or dummy (single envs); "
                        "auto: native when the recipe's wrappers all have vector forms, else subproc")
    parser.add_argument("--workers", type=_workers_option, default=None, metavar="N|auto",
                        help="worker processes the native vector env's robots are split over (0: all in this "
                        f"process; default auto: one per core, at least {ROBOTS_PER_WORKER} robots each)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--config", default=None, help="JSON object merged into the env's config")
    parser.add_argument("--out", default=None, help="run folder (default runs/<env id>)")
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    parser.add_argument("--save-freq", type=int, default=50_000, help="checkpoint every N steps (default 50,000)")
    parser.add_argument("--eval-freq", type=int, default=50_000, help="evaluate every N steps (0: never)")
    parser.add_argument("--eval-episodes", type=int, default=20, help="held-out episodes per evaluation")
    parser.add_argument("--expert", default=None, metavar="POLICY",
                        help="warm-start by behaviour cloning this scripted policy (train/imitation.py)")
    parser.add_argument("--expert-episodes", type=int, default=200, help="expert episodes to clone (default 200)")
    parser.add_argument("--expert-epochs", type=int, default=8,
                        help="behaviour cloning passes over the demonstrations (default 8)")
    parser.add_argument("--dagger-rounds", type=int, default=0,
                        help="after cloning, rounds of DAgger: the clone drives, the expert labels (default 0)")
    parser.add_argument("--dagger-episodes", type=int, default=None,
                        help="episodes per DAgger round (default: --expert-episodes)")
    parser.add_argument("--stochastic", action="store_true",
                        help="evaluate (and later act) by sampling the policy, not by its mode")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: see train())")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def _workers_option(text: str) -> int | None:
    """``--workers``: ``auto`` (None) or a count of worker processes >= 0."""
    if text == "auto":
        return None
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer >= 0, got {text!r}")
    return value


def _positive(name: str, value: int | None, allow_zero: bool = False) -> None:
    if value is not None and (value < 0 or (value == 0 and not allow_zero)):
        raise TrainingError(f"{name} must be {'>= 0' if allow_zero else '>= 1'}, got {value}")


#: The ``coopmcl train`` options that :func:`train` takes under the same names.
_SAME_NAMED_OPTIONS = (
    "hyperparams", "timesteps", "n_envs", "vec", "workers", "seed", "out", "resume", "save_freq", "eval_freq",
    "eval_episodes", "threads", "expert", "stochastic", "expert_episodes", "expert_epochs", "dagger_rounds",
    "dagger_episodes",
)


def run(args: argparse.Namespace) -> int:
    from train.evaluate import parse_config_option

    try:
        result = train(
            env_id=args.env,
            config=parse_config_option(args.config),
            progress=not args.no_progress,
            command=shlex.join(["coopmcl", *sys.argv[1:]]),
            **{name: getattr(args, name) for name in _SAME_NAMED_OPTIONS},
        )
    except (TrainingError, HyperparameterError) as exc:
        raise SystemExit(f"coopmcl train: {exc}") from exc
    print(json.dumps({k: result[k] for k in ("run_dir", "timesteps", "wall_s", "steps_per_s", "interrupted")}))
    return 130 if result["interrupted"] else 0


def train(
    env_id: str = "CoopMCL-Localize-v0",
    hyperparams: str | Path | None = None,
    timesteps: int | None = None,
    n_envs: int | None = None,
    vec: str = "auto",
    workers: int | None = None,
    seed: int = 0,
    config: dict[str, Any] | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    save_freq: int = 50_000,
    eval_freq: int = 50_000,
    eval_episodes: int = 20,
    threads: int = 1,
    expert: str | None = None,
    expert_episodes: int = 200,
    expert_epochs: int = 8,
    dagger_rounds: int = 0,
    dagger_episodes: int | None = None,
    stochastic: bool = False,
    progress: bool = True,
    command: str = "",
) -> dict[str, Any]:
    """Train (or resume) PPO on ``env_id``; returns the run's record (also in ``run.json``)."""
    import torch as th
    from stable_baselines3.common.callbacks import CheckpointCallback

    env_id = _checked_options(env_id, timesteps, n_envs, save_freq, eval_freq, eval_episodes, expert,
                              expert_episodes, threads, vec)
    _checked_imitation(expert, expert_epochs, dagger_rounds, dagger_episodes)
    spec = load_hyperparams(env_id, hyperparams)
    _check_config(env_id, config, "--config")
    config = spec.config(config)  # the recipe's env config, --config over it
    _check_config(env_id, config, f"{spec.source} [{spec.env_id}] env_kwargs.config with --config over it")
    total = int(timesteps or spec.n_timesteps)
    n_envs = int(n_envs or spec.n_envs)
    workers = _checked_workers(workers, n_envs, resolve_vec(spec, vec, n_envs))
    run_dir = Path(out) if out is not None else Path("runs") / env_id
    record_path = run_dir / "run.json"
    saved = json.loads(record_path.read_text()) if record_path.is_file() else None
    checkpoint = _checkpoint_to_resume(run_dir, resume)
    # One torch thread: the policy's per-step forward pass is tiny, and OpenMP threads that spin
    # while the env workers hold the cores made it 10x slower on this 2-core machine.
    th.set_num_threads(threads)

    venv = make_vec_env(spec, config, n_envs, TRAIN_SEED_BASE + 1000 * seed, vec, workers)
    eval_env = None
    interrupted = False
    try:
        model = _model(spec, venv, env_id, run_dir, checkpoint, saved, seed, stochastic, config)
        imitation = (saved or {}).get("imitation")
        if expert is not None and checkpoint is None:
            imitation = _warm_start(model, expert, spec, config, expert_episodes, expert_epochs, seed, n_envs,
                                    run_dir, dagger_rounds, dagger_episodes or expert_episodes)
        record = _run_record(env_id, config, seed, spec, total, n_envs, venv, command, model, saved, imitation)
        callbacks = [CheckpointCallback(max(save_freq // n_envs, 1), str(run_dir / "checkpoints"), name_prefix="ppo")]
        if eval_freq > 0:
            eval_env = make_vec_env(spec, config, 1, EVAL_SEED_BASE + 1000 * seed, "dummy")
            callbacks.append(_held_out_eval(eval_env, EVAL_SEED_BASE + 1000 * seed, eval_freq // n_envs, eval_episodes,
                                            run_dir / "eval", model.coopmcl_deterministic))
        segment, steps_per_s = _learn(model, total, callbacks, checkpoint is None, progress, run_dir)
        interrupted = segment["interrupted"]
        record["segments"].append(segment)
        record.update({
            "run_dir": str(run_dir),
            "timesteps": int(model.num_timesteps),
            "wall_s": round(sum(s["wall_s"] for s in record["segments"]), 1),
            "steps_per_s": steps_per_s,
            "interrupted": interrupted,
        })
        record_path.write_text(json.dumps(record, indent=2, default=str) + "\n")
    finally:
        _close(venv, eval_env, interrupted)
    if "worker_died" in segment:
        raise TrainingError(segment["worker_died"])
    return record


def _run_record(
    env_id: str,
    config: dict[str, Any] | None,
    seed: int,
    spec: TrainingSpec,
    total: int,
    n_envs: int,
    venv: Any,
    command: str,
    model: Any,
    saved: dict[str, Any] | None,
    imitation: dict[str, Any] | None,
) -> dict[str, Any]:
    """What ``run.json`` records of a run before this segment's training."""
    import torch as th

    return {
        "env_id": env_id,
        "config": config,
        "seed": seed,
        "hyperparams_file": str(spec.source),
        "hyperparams": spec.raw,
        "timesteps_target": total,
        "n_envs": n_envs,
        "vec": vec_description(venv),
        "command": command,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": th.__version__},
        "deterministic": model.coopmcl_deterministic,
        "segments": (saved or {}).get("segments", []),
        "imitation": imitation,
    }


def _checked_options(
    env_id: str,
    timesteps: int | None,
    n_envs: int | None,
    save_freq: int,
    eval_freq: int,
    eval_episodes: int,
    expert: str | None,
    expert_episodes: int,
    threads: int,
    vec: str = "auto",
) -> str:
    """The env id without its ``coopmcl_env:`` prefix, once every option is checked."""
    from coopmcl_env.registration import ENV_SPECS

    env_id = env_id.removeprefix("coopmcl_env:")
    if env_id not in ENV_SPECS:
        raise TrainingError(f"--env: unknown env id {env_id!r}; choose from {', '.join(ENV_SPECS)}")
    _positive("--timesteps", timesteps)
    _positive("--n-envs", n_envs)
    _positive("--save-freq", save_freq)
    _positive("--eval-freq", eval_freq, allow_zero=True)
    _positive("--eval-episodes", eval_episodes)
    _positive("--expert-episodes", expert_episodes)
    _positive("--threads", threads)
    if vec not in VEC_CHOICES:
        raise TrainingError(f"--vec: unknown vector env {vec!r}; choose from {', '.join(VEC_CHOICES)}")
    if expert is not None:
        import train.oracle  # noqa: F401  (a privileged bound may label: the learner sees only its observation)
        from agents.base import available_policies

        if expert not in available_policies() or expert == "ppo":
            names = [p for p in available_policies() if p != "ppo"]
            raise TrainingError(f"--expert: unknown scripted policy {expert!r}; choose from {', '.join(names)}")
    return env_id


def _checked_imitation(expert: str | None, epochs: int, dagger_rounds: int, dagger_episodes: int | None) -> None:
    """The warm start's options: counts >= 1 (rounds >= 0), and DAgger only with an expert."""
    _positive("--expert-epochs", epochs)
    _positive("--dagger-rounds", dagger_rounds, allow_zero=True)
    _positive("--dagger-episodes", dagger_episodes)
    if dagger_rounds and expert is None:
        raise TrainingError("--dagger-rounds needs --expert (the policy that labels the learner's states)")


def _checked_workers(workers: int | None, n_envs: int, vec: str) -> int:
    """The worker processes of the run's native vector env (0 for the other paths)."""
    if vec != "native":
        if workers:
            raise TrainingError(f"--workers {workers}: worker processes split a native vector env's robots, and this "
                                f"run steps its envs with --vec {vec}")
        return 0
    if workers is None:
        return auto_workers(n_envs)
    if workers > n_envs:
        raise TrainingError(f"--workers {workers}: more worker processes than robots (--n-envs {n_envs})")
    return workers


def _checkpoint_to_resume(run_dir: Path, resume: bool) -> Path | None:
    """The checkpoint ``--resume`` continues from (None: a new run), the run folder made ready."""
    checkpoint = latest_checkpoint(run_dir) if resume else None
    if resume and checkpoint is None:
        raise TrainingError(f"--resume: no checkpoint (checkpoints/ppo_<N>_steps.zip) in {run_dir}")
    if not resume and latest_checkpoint(run_dir) is not None:
        raise TrainingError(f"{run_dir} already holds checkpoints of a run; pass --resume or another --out")
    try:
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrainingError(f"--out {run_dir}: cannot write there ({exc.strerror or exc})") from exc
    return checkpoint


def _model(
    spec: Any,
    venv: Any,
    env_id: str,
    run_dir: Path,
    checkpoint: Path | None,
    saved: dict[str, Any] | None,
    seed: int,
    stochastic: bool,
    config: dict[str, Any] | None = None,
) -> Any:
    """A new PPO model, or the checkpoint's, with what a policy needs to act saved inside it."""
    from stable_baselines3 import PPO

    if checkpoint is not None:
        check_compatible(checkpoint, venv, env_id, saved.get("env_id") if saved else None)
        model = PPO.load(checkpoint, env=venv, device="cpu", tensorboard_log=str(run_dir / "tb"))
        print(f"resuming from {checkpoint} at {model.num_timesteps} steps")
    else:
        # PPO's seed also re-seeds the envs (seed + i at their next reset): keep them in the
        # training range, away from the evaluation seeds.
        try:
            model = PPO(
                spec.policy, venv, seed=TRAIN_SEED_BASE + 1000 * seed, verbose=0, device="cpu",
                tensorboard_log=str(run_dir / "tb"), **spec.ppo_kwargs,
            )
        except (TypeError, ValueError, AssertionError, KeyError) as exc:
            # a value of the right type that PPO still refuses (n_steps: 0, a policy_kwargs key)
            raise TrainingError(
                f"{spec.source} [{env_id}]: PPO refuses these hyper-parameters ({type(exc).__name__}: {exc})"
            ) from exc
    # Saved inside every zip (SB3 stores the model's attributes): what a checkpoint was trained
    # on, and the wrappers a policy must reproduce when it acts (HoldAction's k).
    model.coopmcl_env_id = env_id
    model.coopmcl_wrappers = spec.raw.get("env_wrapper") or []
    # The action and observation it acts through (the variant's, with --config's over them), so
    # that it can act on a floor of another id (agents.ppo.trained_interface).
    model.coopmcl_interface = training_interface(env_id, config)
    # How the policy is meant to act: by the mode of its action distribution, or by sampling
    # it (a policy can learn a mixture whose mode alone is poor, e.g. "always turn").
    model.coopmcl_deterministic = not stochastic if checkpoint is None else getattr(
        model, "coopmcl_deterministic", True)
    return model


def training_interface(env_id: str, config: dict[str, Any] | None) -> dict[str, Any]:
    """The ``action`` and ``observation`` sections that the variant ``env_id`` and ``config`` set,
    the action's type always named (the default's too), so that on a variant of other actions
    (the Goal variant's) the model still gets the actions it was trained on."""
    from coopmcl_env.envs.actions import action_defaults
    from coopmcl_env.registration import ENV_SPECS

    variant = ENV_SPECS[env_id][1]
    out: dict[str, Any] = {}
    for key in ("action", "observation"):
        section = {**variant.get(key, {}), **(config or {}).get(key, {})}
        if section:
            out[key] = section
    out["action"] = {"type": action_defaults()["type"], **out.get("action", {})}
    return out


def _warm_start(
    model: Any,
    expert: str,
    spec: Any,
    config: dict[str, Any] | None,
    episodes: int,
    epochs: int,
    seed: int,
    n_envs: int,
    run_dir: Path,
    dagger_rounds: int = 0,
    dagger_episodes: int = 0,
) -> dict[str, Any]:
    """Behaviour cloning of ``expert`` before PPO, then ``dagger_rounds`` rounds of DAgger (Ross
    et al.): the clone drives ``dagger_episodes`` new training episodes, mixed with the expert
    with probability 1/2, 1/4, … per round, the expert labels every state, and the clone is fitted
    again to all the labels so far. The record of what was cloned."""
    from train.imitation import aggregate, clone, collect_demonstrations

    started = time.perf_counter()
    seed_base = TRAIN_SEED_BASE + 1000 * seed + 500
    demos = collect_demonstrations(expert, spec, config, episodes, seed_base, model.gamma, jobs=n_envs)
    fit = clone(model, demos, epochs=epochs, seed=seed)
    imitation = {"expert": expert, "episodes": episodes, "samples": len(demos["actions"]),
                 "expert_success_rate": demos["success_rate"], "expert_median_time_s": demos["median_time_s"],
                 **fit, "dagger": []}
    checkpoints = run_dir / "checkpoints"
    seed_base += episodes
    for round_ in range(1, dagger_rounds + 1):
        learner = checkpoints / f"dagger_{round_ - 1}.zip"
        model.save(learner)
        beta = 0.5**round_
        driven = collect_demonstrations(expert, spec, config, dagger_episodes, seed_base, model.gamma, jobs=n_envs,
                                        learner_path=str(learner), beta=beta)
        seed_base += dagger_episodes
        demos = aggregate(demos, driven)
        fit = clone(model, demos, epochs=epochs, seed=seed + round_)
        imitation["dagger"].append({"round": round_, "beta": beta, "episodes": dagger_episodes,
                                    "success_rate": driven["success_rate"], "median_time_s": driven["median_time_s"],
                                    "samples": len(demos["actions"]), **fit})
        print(f"DAgger round {round_}/{dagger_rounds} (expert share {beta:g}): the mixed drive succeeded in "
              f"{driven['success_rate']:.0%}; {len(demos['actions'])} labelled states")
    imitation["wall_s"] = round(time.perf_counter() - started, 1)
    model.save(checkpoints / "ppo_0_steps.zip")
    return imitation


def _learn(
    model: Any, total: int, callbacks: list[Any], fresh: bool, progress: bool, run_dir: Path
) -> tuple[dict[str, Any], float | None]:
    """Train up to ``total`` steps; (the segment's record, its steps per second). Ctrl-C
    and SIGTERM (a batch system's stop, ``kill``) save a checkpoint, then stop."""
    from stable_baselines3.common.callbacks import CallbackList

    start_steps = int(model.num_timesteps)
    remaining = max(total - start_steps, 0)
    interrupted = False
    worker_died = None
    started = time.perf_counter()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        if remaining:
            model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=fresh,
                        progress_bar=progress, tb_log_name="ppo")
    except KeyboardInterrupt:
        interrupted = True
        path = run_dir / "checkpoints" / f"ppo_{model.num_timesteps}_steps.zip"
        model.save(path)
        print(f"interrupted: saved {path}", file=sys.stderr)
    except (EOFError, ConnectionResetError, BrokenPipeError):
        # an env worker's pipe broke: name the dead worker, keep the model as it is
        worker_died = dead_env_workers(model.get_env(), wait_s=0.5)
        if worker_died is None:
            raise
        interrupted = True
        path = run_dir / "checkpoints" / f"ppo_{model.num_timesteps}_steps.zip"
        model.save(path)
        worker_died += f" at {model.num_timesteps:,} steps; saved {path}: continue the run with --resume"
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall = time.perf_counter() - started
    done = int(model.num_timesteps) - start_steps
    if not interrupted:
        model.save(run_dir / "model.zip")
    segment = {"from_steps": start_steps, "to_steps": int(model.num_timesteps), "wall_s": round(wall, 1),
               "interrupted": interrupted}
    if worker_died is not None:
        segment["worker_died"] = worker_died
    return segment, round(done / wall, 1) if wall > 0 and done else None


def vec_description(venv: Any) -> str:
    """The vector env's class under SB3's monitoring wrapper (``SubprocVecEnv``, ``DummyVecEnv``,
    ``SB3VecEnv``), what ``run.json`` records."""
    from stable_baselines3.common.vec_env import VecMonitor

    return type(venv.venv if isinstance(venv, VecMonitor) else venv).__name__


def dead_env_workers(venv: Any, wait_s: float = 0.0) -> str | None:
    """Which worker processes of a ``SubprocVecEnv`` have died, and how (None: all alive, or not
    a vector env of worker processes), waiting up to ``wait_s`` for each to be reaped. Unwraps
    SB3's vec-env wrappers."""
    while venv is not None and not hasattr(venv, "processes") and hasattr(venv, "venv"):
        venv = venv.venv
    processes = getattr(venv, "processes", None)
    if not processes:
        return None
    from train.jobs import describe_exit

    dead = []
    for index, process in enumerate(processes):
        if process.exitcode is None and wait_s > 0:
            process.join(timeout=wait_s)  # a killed worker's pipe can close just before it is reaped
        if process.exitcode is not None:
            dead.append(f"env worker {index} of {len(processes)} (pid {process.pid}) {describe_exit(process.exitcode)}")
    return "; ".join(dead) if dead else None


def _close(venv: Any, eval_env: Any, interrupted: bool) -> None:
    if (interrupted or dead_env_workers(venv) is not None) and hasattr(venv, "processes"):
        # After an interrupt, or with a worker dead, the workers' pipes may hold half a message:
        # stop them instead of asking them to close (which can wait forever).
        for process in venv.processes:
            process.terminate()
        venv.closed = True
    for vec_env in (venv, eval_env):
        if vec_env is not None and not getattr(vec_env, "closed", False):
            with contextlib.suppress(EOFError, BrokenPipeError, ConnectionResetError):  # workers gone after Ctrl-C
                vec_env.close()


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _check_config(env_id: str, config: dict[str, Any] | None, what: str) -> None:
    from coopmcl_env.registration import check_config

    try:
        check_config(env_id, config)
    except ValueError as exc:
        raise TrainingError(f"{what} for {env_id}: {exc}") from exc


def _held_out_eval(eval_env: Any, seed: int, every: int, episodes: int, folder: Path, deterministic: bool) -> Any:
    import warnings

    from stable_baselines3.common.callbacks import EvalCallback

    # One evaluation env needs no subprocess; SB3 warns when its type differs from the training envs'.
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")

    class HeldOutEvalCallback(EvalCallback):
        """EvalCallback on the same held-out episodes each time (re-seeded), so the curve is
        comparable; it also keeps each episode's simulated end time (``info["time_s"]``: the time to
        localize, or the time limit for a failure), from which the restricted mean follows, in
        ``eval/episode_times.npz`` and as ``eval/restricted_mean_s`` in TensorBoard."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._episode_times: list[float] = []
            self.evaluations_times: list[list[float]] = []

        def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            super()._log_success_callback(locals_, globals_)
            if locals_["done"] and "time_s" in locals_["info"]:
                self._episode_times.append(float(locals_["info"]["time_s"]))

        def _on_step(self) -> bool:
            evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if evaluating:
                self.eval_env.seed(seed)
                self._episode_times = []
            result = super()._on_step()
            if evaluating and self._episode_times:
                self.evaluations_times.append(self._episode_times)
                self.logger.record("eval/restricted_mean_s", float(np.mean(self._episode_times)))
                np.savez(folder / "episode_times.npz", timesteps=np.asarray(self.evaluations_timesteps),
                         times=np.asarray(self.evaluations_times), successes=np.asarray(self.evaluations_successes))
            return result

    return HeldOutEvalCallback(
        eval_env, n_eval_episodes=episodes, eval_freq=max(every, 1), log_path=str(folder),
        best_model_save_path=str(folder), deterministic=deterministic, verbose=0,
    )
