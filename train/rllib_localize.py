"""Train Ray RLlib's PPO on ``CoopMCL-Localize-v0`` for a few iterations on a local Ray instance.

RLlib's new API stack builds each EnvRunner's env with ``gym.make_vec`` when ``config.env`` is a
registered Gymnasium id, so the example names the id (``.environment(env="coopmcl_env:<ID>",
env_config={"config": ...})``) and RLlib runs coopmcl's native vector env, which steps its
``--num-envs-per-runner`` robots together (``gym_env_vectorize_mode="vector_entry_point"``);
``--vectorize sync`` makes RLlib wrap that many single envs in Gymnasium's ``SyncVectorEnv``
instead, from the same id and config.

Ray pins its own Gymnasium (ray[rllib] 2.61.0 pins ``gymnasium==1.2.2``; the main ``.venv`` has
1.4), so RLlib lives in a separate virtual environment, ``.venv-ray``; never install ray into
``.venv``. Set it up once (1.5–2 min, 2.2 GB), then run the example::

    make ray-setup                                   # builds .venv-ray from requirements-ray.txt
    .venv-ray/bin/python -m train.rllib_localize  # 5 iterations on 4 envs of one EnvRunner
    .venv-ray/bin/python -m train.rllib_localize --iterations 20 --seed 1 \\
        --env-id coopmcl_env:CoopMCL-Localize-LaserOnly-v0 --config '{"time_limit": 20.0}'
    .venv-ray/bin/python -m train.rllib_localize --vectorize sync --sampling-rate 5
    make test-ray                                    # tests/test_rllib_example.py

What it does (RLlib's new API stack: RLModule, Learner, EnvRunner, ConnectorV2):

* ``ray.init(num_cpus=2, include_dashboard=False)``: a local Ray instance, nothing to connect to.
* One remote EnvRunner actor samples (``--num-env-runners``; 0 samples in the driver) while the
  learner updates in the driver process: one CPU each.
* The observation is the ``"hypotheses"`` type by default (one flat float32 ``Box`` in [-1, 1],
  which RLlib's default MLP takes as it is): a native vector env builds its robots itself, so
  no per-env Gymnasium wrapper can reach them. Another type through ``--config`` works too: a
  ``Dict`` observation (the env's own ``"belief"`` type: ``raster``, ``summary``, ``laser``,
  ``cameras``) is flattened by RLlib's ``FlattenObservations`` env-to-module connector, and its
  uint8 ``raster`` (0..255) is rescaled to float32 in [0, 1] before that by this example's
  connector piece (:func:`scale_raster`), in either vectorize mode, so that it does not swamp
  the other keys.
* Small batches (``--batch-size`` 400 env steps per iteration, minibatches of 100, 2 epochs) and,
  by default, a 10 s time limit (100 steps) so that episodes end within an iteration and the
  episode return mean is defined. ``--config`` is the env config as JSON, merged over that
  default key by key, as the env merges any config.

It prints the EnvRunner's env (``env_runner_env=CoopMCLVectorEnv num_envs=4``), then one line
per iteration: the iteration, the mean return of the episodes finished so far (RLlib's smoothed
``episode_return_mean``; ``nan`` until one has finished), the env steps sampled in the iteration
and in total, and the wall time. ``--sampling-rate K`` then times K ``sample()`` calls of each
EnvRunner (one batch each, with the trained weights) and prints its env steps per second. The
last line is ``done: ...``; exit status 0. This is a smoke-scale run showing that the envs work
with RLlib, not a tuned training recipe.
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
#: Merged under ``--config``: 100-step episodes, so that a 400-step iteration finishes some, and
#: the flat ``"hypotheses"`` observation.
DEFAULT_ENV_CONFIG: dict[str, Any] = {"time_limit": 10.0, "observation": {"type": "hypotheses"}}
#: ``--vectorize`` choices: Gymnasium ``VectorizeMode`` values RLlib passes to ``gym.make_vec``.
VECTORIZE_MODES = ("vector_entry_point", "sync")
RASTER_KEY = "raster"


def scaled_raster_space(space: gym.Space) -> gym.Space:
    """``space`` with a Dict's uint8 ``raster`` box as float32 in [0, 1]; any other space as it is."""
    if not isinstance(space, gym.spaces.Dict) or RASTER_KEY not in space.spaces:
        return space
    raster = space[RASTER_KEY]
    if not isinstance(raster, gym.spaces.Box) or raster.dtype != np.uint8:
        return space
    return gym.spaces.Dict({**space.spaces, RASTER_KEY: gym.spaces.Box(0.0, 1.0, raster.shape, np.float32)})


def scale_raster(observation: Any) -> Any:
    """One observation with its uint8 ``raster`` as float32 in [0, 1] (others unchanged)."""
    if isinstance(observation, dict) and RASTER_KEY in observation:
        raster = np.asarray(observation[RASTER_KEY])
        if raster.dtype == np.uint8:
            return {**observation, RASTER_KEY: raster.astype(np.float32) / 255.0}
    return observation


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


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
    parser.add_argument(
        "--num-envs-per-runner", type=_positive_int, default=4, help="envs each EnvRunner steps together (default 4)"
    )
    parser.add_argument(
        "--vectorize",
        choices=VECTORIZE_MODES,
        default=VECTORIZE_MODES[0],
        help="vector_entry_point: coopmcl's native vector env (default); sync: a SyncVectorEnv of single envs",
    )
    parser.add_argument(
        "--sampling-rate",
        type=int,
        default=0,
        metavar="K",
        help="after training, time K sample() calls of each EnvRunner and print its env steps/s (default 0: off)",
    )
    args = parser.parse_args(argv)
    if args.iterations < 1:
        parser.error("--iterations must be >= 1")
    if args.sampling_rate < 0:
        parser.error("--sampling-rate must be >= 0")
    try:
        user_config = json.loads(args.config)
    except json.JSONDecodeError as exc:
        parser.error(f"--config is not valid JSON: {exc}")
    if not isinstance(user_config, dict):
        parser.error("--config must be a JSON object")
    from coopmcl_env.envs.config import overlay_config

    args.env_config = overlay_config(DEFAULT_ENV_CONFIG, user_config)
    return args


def rollout_fragment_length(args: argparse.Namespace) -> int:
    """Steps per env and ``sample()`` call, so that one round of every runner's envs fills a batch."""
    return max(1, math.ceil(args.batch_size / (max(1, args.num_env_runners) * args.num_envs_per_runner)))


def env_to_module_pieces() -> list[Any]:
    """The env-to-module connector pieces: :func:`scale_raster` (a no-op on a ``Box``), then
    RLlib's ``FlattenObservations``, which turns a ``Dict`` into the one vector the MLP takes."""
    from ray.rllib.connectors.env_to_module import FlattenObservations
    from ray.rllib.connectors.env_to_module.observation_preprocessor import SingleAgentObservationPreprocessor

    class ScaleRaster(SingleAgentObservationPreprocessor):
        """A Dict observation's uint8 ``raster`` as float32 in [0, 1], before it is flattened."""

        def recompute_output_observation_space(self, input_observation_space, input_action_space):
            return scaled_raster_space(input_observation_space)

        def preprocess(self, observation, episode):
            return scale_raster(observation)

    return [ScaleRaster(), FlattenObservations()]


def build_config(args: argparse.Namespace):
    """The PPO :class:`~ray.rllib.algorithms.ppo.PPOConfig`: new API stack, the env by its
    Gymnasium id (vectorized as ``--vectorize`` says), small batches."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    batch = args.batch_size
    return (
        PPOConfig()
        # The default in ray 2.61 already; explicit, since the env runner's gym.make_vec and the
        # connectors below are new-stack only.
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        # A registered id, not a registered env creator: RLlib then calls
        # gym.make_vec(id, num_envs=..., vectorization_mode=..., config=...).
        .environment(env=args.env_id, env_config={"config": args.env_config})
        .framework("torch")
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_runner,
            gym_env_vectorize_mode=args.vectorize,
            rollout_fragment_length=rollout_fragment_length(args),
            num_cpus_per_env_runner=1,
            env_to_module_connector=lambda env, spaces, device: env_to_module_pieces(),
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


def _runner_env(runner) -> tuple[str, int]:
    """The class name of an EnvRunner's (unwrapped) vector env and its number of envs."""
    env = runner.env.unwrapped
    return type(env).__name__, int(env.num_envs)


def _timed_sample(runner) -> tuple[int, float]:
    """One ``sample()`` call of an EnvRunner (its configured batch): env steps and seconds."""
    start = time.perf_counter()
    episodes = runner.sample()
    return sum(len(episode) for episode in episodes), time.perf_counter() - start


def _foreach_sampling_runner(algo, args: argparse.Namespace, func) -> list:
    """``func`` on each EnvRunner that samples: the remote ones, or the driver's without any."""
    return algo.env_runner_group.foreach_env_runner(
        func, local_env_runner=args.num_env_runners == 0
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

    # The learner runs in this process. Ray gives each EnvRunner actor OMP_NUM_THREADS=1 (its one
    # CPU) but leaves the driver alone, and torch's default of one thread per core beside a busy
    # actor oversubscribes the cores: on a loaded 2-core machine a 2-thread forward pass of this
    # MLP was ~50x slower than a 1-thread one in a micro-benchmark.
    torch.set_num_threads(1)
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False)
    algo = None
    try:
        algo = build_config(args).build_algo()
        print(
            f"ray {ray.__version__}, gymnasium {gym.__version__}: PPO on {args.env_id} "
            f"(env config {json.dumps(args.env_config)}), {args.iterations} iterations of {args.batch_size} steps, "
            f"{args.num_envs_per_runner} envs per EnvRunner (vectorize {args.vectorize})",
            flush=True,
        )
        for name, num_envs in _foreach_sampling_runner(algo, args, _runner_env):
            print(f"env_runner_env={name} num_envs={num_envs}", flush=True)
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
        if args.sampling_rate:
            timings = [_foreach_sampling_runner(algo, args, _timed_sample) for _ in range(args.sampling_rate)]
            for runner, calls in enumerate(zip(*timings, strict=True)):
                sampled = sum(steps for steps, _ in calls)
                seconds = sum(seconds for _, seconds in calls)
                print(
                    f"sampling: env_runner={runner} calls={len(calls)} env_steps={sampled} time_s={seconds:.2f} "
                    f"env_steps_per_s={sampled / seconds:.1f}",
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
