"""Train Ray RLlib's PPO on ``CoopMCL-Localize-v0`` for a few iterations on a local Ray instance.

The environments are plain Gymnasium envs, so RLlib takes them as they are: the env creator
registered with ``ray.tune.registry.register_env`` is just ``gymnasium.make(env_id, config=...)``.

Ray pins its own Gymnasium (ray[rllib] 2.61.0 pins ``gymnasium==1.2.2``; the main ``.venv`` has
1.4), so RLlib lives in a separate virtual environment, ``.venv-ray``; never install ray into
``.venv``. Set it up once (1.5–2 min, 2.2 GB), then run the example::

    make ray-setup                                   # builds .venv-ray from requirements-ray.txt
    .venv-ray/bin/python -m train.rllib_localize  # 5 iterations, 30–90 s on 2 cores
    .venv-ray/bin/python -m train.rllib_localize --iterations 20 --seed 1 \\
        --env-id coopmcl_env:CoopMCL-Localize-LaserOnly-v0 --config '{"time_limit": 20.0}'
    make test-ray                                    # tests/test_rllib_example.py

What it does (RLlib's new API stack: RLModule, Learner, EnvRunner, ConnectorV2):

* ``ray.init(num_cpus=2, include_dashboard=False)``: a local Ray instance, nothing to connect to.
* One remote EnvRunner actor samples (``--num-env-runners``; 0 samples in the driver) while the
  learner updates in the driver process: one CPU each.
* The observation is the env's ``Dict`` (``raster``, ``summary``, ``laser``, ``cameras``). RLlib's
  default RLModules take 1-D (MLP) or 3-D (CNN) ``Box`` observations only, so a
  ``FlattenObservations`` env-to-module connector flattens the Dict into one vector for the default
  MLP — RLlib's documented way for Dict spaces on the new stack. The ``raster`` is uint8 (0..255);
  :class:`ScaleRaster` rescales it to float32 in [0, 1] first, so that it does not swamp the other
  keys (which are already in [-1, 1]). A CNN on the raster would need a custom RLModule.
* Small batches (``--batch-size`` 400 env steps per iteration, minibatches of 100, 2 epochs) and,
  by default, a 10 s time limit (100 steps) so that episodes end within an iteration and the
  episode return mean is defined. ``--config`` is the env config as JSON, merged over that
  default key by key, as the env merges any config.

Each iteration prints one line: the iteration, the mean return of the episodes finished so far
(RLlib's smoothed ``episode_return_mean``; ``nan`` until one has finished), the env steps sampled
in the iteration and in total, and the wall time; the last line is ``done: ...``. Exit status 0.
This is a smoke-scale run showing that the envs work with RLlib, not a tuned training recipe.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

DEFAULT_ENV_ID = "coopmcl_env:CoopMCL-Localize-v0"
#: Merged under ``--config``: 100-step episodes, so that a 400-step iteration finishes some.
DEFAULT_ENV_CONFIG: dict[str, Any] = {"time_limit": 10.0}
RLLIB_ENV_NAME = "coopmcl-rllib"


class ScaleRaster(gym.ObservationWrapper):
    """The ``raster`` key of a Dict observation as float32 in [0, 1] instead of uint8 0..255."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict) or "raster" not in space.spaces:
            return
        raster = space["raster"]
        self.observation_space = gym.spaces.Dict(
            {**space.spaces, "raster": gym.spaces.Box(0.0, 1.0, raster.shape, np.float32)}
        )

    def observation(self, observation: Any) -> Any:
        if isinstance(observation, dict) and "raster" in observation:
            observation = {**observation, "raster": observation["raster"].astype(np.float32) / 255.0}
        return observation


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def make_env(env_config: dict[str, Any]) -> gym.Env:
    """RLlib's env creator: ``env_config`` is ``{"env_id": ..., "config": {...}}`` (an EnvContext)."""
    env = gym.make(env_config["env_id"], config=dict(env_config.get("config") or {}))
    return ScaleRaster(env)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=5, help="training iterations (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of RLlib, the env runners' envs and torch")
    parser.add_argument("--env-id", default=DEFAULT_ENV_ID, help=f"Gymnasium id (default {DEFAULT_ENV_ID})")
    parser.add_argument(
        "--config",
        default="{}",
        help=f"env config as JSON, merged over {json.dumps(DEFAULT_ENV_CONFIG)} (e.g. '{{\"particles\": 200}}')",
    )
    parser.add_argument("--batch-size", type=int, default=400, help="env steps per iteration (default 400)")
    parser.add_argument("--num-env-runners", type=int, default=1, help="remote EnvRunner actors (0: the driver)")
    args = parser.parse_args(argv)
    if args.iterations < 1:
        parser.error("--iterations must be >= 1")
    try:
        user_config = json.loads(args.config)
    except json.JSONDecodeError as exc:
        parser.error(f"--config is not valid JSON: {exc}")
    if not isinstance(user_config, dict):
        parser.error("--config must be a JSON object")
    args.env_config = _merge(DEFAULT_ENV_CONFIG, user_config)
    return args


def build_config(args: argparse.Namespace):
    """The PPO :class:`~ray.rllib.algorithms.ppo.PPOConfig`: new API stack, small batches."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import FlattenObservations
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    batch = args.batch_size
    return (
        PPOConfig()
        # The default in ray 2.61 already; explicit, since the connector below is new-stack only.
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(RLLIB_ENV_NAME, env_config={"env_id": args.env_id, "config": args.env_config})
        .framework("torch")
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=1,
            rollout_fragment_length=max(1, batch // max(1, args.num_env_runners)),
            num_cpus_per_env_runner=1,
            env_to_module_connector=lambda env, spaces, device: FlattenObservations(),
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=batch,
            minibatch_size=max(1, batch // 4),
            num_epochs=2,
            lr=3e-4,
            gamma=0.99,
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64], vf_share_layers=True))
        .debugging(seed=args.seed, log_level="WARN")
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # Imported here, so that ``--help`` and the helpers above work without ray.
    import ray
    import torch
    from ray.rllib.utils.metrics import (
        ENV_RUNNER_RESULTS,
        EPISODE_RETURN_MEAN,
        NUM_ENV_STEPS_SAMPLED,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
    )
    from ray.tune.registry import register_env

    # The learner runs in this process. Ray gives each EnvRunner actor OMP_NUM_THREADS=1 (its one
    # CPU) but leaves the driver alone, and torch's default of one thread per core beside a busy
    # actor oversubscribes the cores: on a loaded 2-core machine a 2-thread forward pass of this
    # MLP was ~50x slower than a 1-thread one in a micro-benchmark.
    torch.set_num_threads(1)
    register_env(RLLIB_ENV_NAME, make_env)
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False)
    algo = None
    try:
        algo = build_config(args).build_algo()
        print(
            f"ray {ray.__version__}, gymnasium {gym.__version__}: PPO on {args.env_id} "
            f"(env config {json.dumps(args.env_config)}), {args.iterations} iterations of {args.batch_size} steps",
            flush=True,
        )
        total_steps, ret = 0, math.nan
        for iteration in range(1, args.iterations + 1):
            result = algo.train()
            runners = result.get(ENV_RUNNER_RESULTS, {})
            ret = float(runners.get(EPISODE_RETURN_MEAN, math.nan))
            steps = int(runners.get(NUM_ENV_STEPS_SAMPLED, 0))
            total_steps = int(runners.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, total_steps + steps))
            print(
                f"iteration {iteration}: episode_return_mean={ret:.4f} env_steps_sampled={steps} "
                f"env_steps_total={total_steps} time_s={time.perf_counter() - start:.1f}",
                flush=True,
            )
        print(
            f"done: iterations={args.iterations} env_steps_total={total_steps} "
            f"episode_return_mean={ret:.4f} time_s={time.perf_counter() - start:.1f}",
            flush=True,
        )
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
