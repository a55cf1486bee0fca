"""stable-baselines3's ``VecEnv`` over the native vector env (:mod:`coopmcl_env.envs.vector`).

SB3 resets an ended env within the step that ended it and wants the last observation in that
env's info; the native env does exactly that in ``AutoresetMode.SAME_STEP``, so
:class:`SB3VecEnv` only translates the conventions: ``reset()`` returns the observation alone
(the infos go to ``reset_infos``), ``step`` returns ``dones = terminated | truncated`` and a
list of one info dict per env, the ended episode's last info with ``terminal_observation`` and
``TimeLimit.truncated`` added, as SB3's ``DummyVecEnv`` gives them. Episode statistics
(``info["episode"]``) come from SB3's ``VecMonitor`` around it.

A training recipe's wrappers run as their vector forms (:mod:`coopmcl_env.vector_wrappers`)
between the native env and the adapter; they need the native env's autoreset disabled, and the
adapter then resets the ended envs itself within the step (a masked reset), as SB3 expects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from coopmcl_env.envs.vector import CoopMCLVectorEnv, check_each_action
from coopmcl_env.vector_wrappers import wrap_vector


class SB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` API on a :class:`CoopMCLVectorEnv` (or vector wrappers over one) made with
    ``AutoresetMode.SAME_STEP``, or with ``AutoresetMode.DISABLED``, in which case the adapter
    resets an env in the step that ended its episode.

    ``seed(s)`` and ``set_options(...)`` apply at the next ``reset()``, env ``i`` getting
    ``s + i``, as in every SB3 ``VecEnv``. ``get_attr``, ``set_attr`` and ``env_method`` reach
    the single envs inside; those are never wrapped (the vector wrappers wrap them all), so
    ``env_is_wrapped`` is False for each.
    """

    def __init__(self, venv: VectorEnv) -> None:
        native = venv.unwrapped if isinstance(venv, VectorEnv) else venv
        if not isinstance(native, CoopMCLVectorEnv):
            raise ValueError(f"SB3VecEnv wraps a CoopMCLVectorEnv, got {type(native).__name__}")
        mode = native.metadata.get("autoreset_mode")
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.DISABLED):
            raise ValueError(
                "SB3VecEnv needs the vector env's autoreset_mode to be AutoresetMode.SAME_STEP (SB3 resets an "
                f"ended env within the step) or AutoresetMode.DISABLED (the adapter resets it), got {mode}"
            )
        self.venv = venv
        self.native = native
        self._resets_ended_envs = mode is AutoresetMode.DISABLED
        self._actions: Any = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    @classmethod
    def make(
        cls,
        env_id: str,
        num_envs: int,
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        wrappers: Sequence[tuple[type, dict[str, Any]]] = (),
    ) -> SB3VecEnv:
        """The adapter over a new native vector env of ``env_id``, inside the vector forms of the
        single-env ``wrappers`` ((class, kwargs), innermost first, as a recipe lists them)."""
        venv = gym.make_vec(
            env_id,
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            config=config,
            render_mode=render_mode,
            autoreset_mode=AutoresetMode.DISABLED if wrappers else AutoresetMode.SAME_STEP,
        )
        return cls(wrap_vector(venv.unwrapped, wrappers) if wrappers else venv.unwrapped)

    # ------------------------------------------------------------------ reset / step
    def reset(self) -> VecEnvObs:
        seeds = list(self._seeds)
        groups: dict[int, list[int]] = {}
        for i, options in enumerate(self._options):
            key = next(k for k in range(self.num_envs) if self._options[k] == options)
            groups.setdefault(key, []).append(i)
        obs: Any = None
        for first, members in groups.items():
            options = dict(self._options[first])
            if len(groups) > 1:
                mask = np.zeros(self.num_envs, dtype=np.bool_)
                mask[members] = True
                options["reset_mask"] = mask
            obs, infos = self.venv.reset(seed=seeds, options=options or None)
            for i in members:
                self.reset_infos[i] = _env_info(infos, i)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminations, truncations, infos = self.venv.step(self._actions)
        dones = terminations | truncations
        if self._resets_ended_envs:
            final_obs = {int(i): _observation_row(self.observation_space, obs, int(i)) for i in np.flatnonzero(dones)}
            final_infos, reset_infos = infos, {}
            if dones.any():
                obs, reset_infos = self.venv.reset(options={"reset_mask": dones.copy()})
        else:
            final_obs, final_infos, reset_infos = infos.get("final_obs"), infos.get("final_info"), infos
        out: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if dones[i]:
                info = _env_info(final_infos, i)
                info["terminal_observation"] = final_obs[i]
                self.reset_infos[i] = _env_info(reset_infos, i)
            else:
                info = _env_info(infos, i)
            info["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
            out.append(info)
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------------------------ the single envs
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return list(self.native.get_attr(attr_name, indices=self._index_list(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        targets = self._index_list(indices)
        self.native.set_attr(attr_name, [value] * len(targets), indices=targets)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return list(self.native.call_at(self._index_list(indices), method_name, *method_args, **method_kwargs))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._index_list(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render() or ())

    def _index_list(self, indices: VecEnvIndices) -> list[int]:
        return [int(i) for i in self._get_indices(indices)]


def _env_info(vector_info: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Env ``i``'s own info dict out of a Gymnasium vector info dict (the keys its mask marks)."""
    out: dict[str, Any] = {}
    for key, value in vector_info.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = vector_info.get(f"_{key}")
        if mask is not None and not mask[i]:
            continue
        out[key] = _env_info(value, i) if isinstance(value, Mapping) else _plain(value[i])
    return out


def _observation_row(space: spaces.Space, batch: Any, i: int) -> Any:
    """A copy of env ``i``'s observation in a batch observation (an element of ``space``)."""
    if isinstance(space, spaces.Dict):
        return {key: _observation_row(sub, batch[key], i) for key, sub in space.spaces.items()}
    if isinstance(space, spaces.Tuple):
        return tuple(_observation_row(sub, part, i) for sub, part in zip(space.spaces, batch, strict=True))
    return np.array(batch[i], copy=True)


def _plain(value: Any) -> Any:
    """A numpy scalar as the Python number the single env gave (SB3's loggers and callbacks
    read ``info["is_success"]`` and the like)."""
    return value.item() if isinstance(value, np.generic) else value


class ShardedVecEnv(VecEnv):
    """SB3's ``VecEnv`` over ``workers`` native vector envs, each of a share of the robots in its
    own worker process: the batched kernels of each share run on their own core while the other
    shares step, and PPO's process only dispatches actions and gathers the batches.

    Robot ``i`` is robot ``i - lo`` of the worker whose share starts at ``lo``; it is seeded
    ``s + i`` after ``seed(s)`` and follows the trajectory it would follow in one
    :class:`SB3VecEnv` of all the robots (each robot's draws are its own). A batch of actions is
    checked in this process, against the single env's action type, before any worker steps: a
    bad action is a ``ValueError`` naming its env, and no robot moves. ``processes`` and
    ``closed`` are those SB3's ``SubprocVecEnv`` has, so that a dead worker is named and the
    others stopped as for single envs in worker processes.
    """

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        workers: int,
        config: Mapping[str, Any] | None = None,
        wrappers: Sequence[tuple[type, dict[str, Any]]] = (),
    ) -> None:
        import multiprocessing

        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= num_envs:
            raise ValueError(f"workers must be an integer in [1, num_envs = {num_envs}], got {workers!r}")
        base, extra = divmod(num_envs, workers)
        sizes = [base + (w < extra) for w in range(workers)]
        self.bounds = [(sum(sizes[:w]), sum(sizes[: w + 1])) for w in range(workers)]
        # forkserver: safe with torch's threads in this process, cheaper than spawn.
        context = multiprocessing.get_context("forkserver")
        self.remotes, self.processes = [], []
        for size in sizes:
            remote, child = context.Pipe()
            process = context.Process(
                target=_shard_worker, args=(child, env_id, size, dict(config or {}), list(wrappers)), daemon=True
            )
            process.start()
            child.close()
            self.remotes.append(remote)
            self.processes.append(process)
        self.closed = False
        try:  # each worker answers first with its envs' spaces and action type, or why it could not build them
            observation_space, action_space, self._action_type = self._receive()[0]
        except BaseException:
            for process in self.processes:
                process.terminate()
            self.closed = True
            raise
        super().__init__(num_envs, observation_space, action_space)

    # ------------------------------------------------------------------ reset / step
    def reset(self) -> VecEnvObs:
        for remote, (lo, hi) in zip(self.remotes, self.bounds, strict=True):
            remote.send(("reset", (self._seeds[lo:hi], self._options[lo:hi])))
        shards = self._receive()
        self.reset_infos = [info for _, infos in shards for info in infos]
        self._reset_seeds()
        self._reset_options()
        return _concatenate(self.observation_space, [obs for obs, _ in shards])

    def step_async(self, actions: np.ndarray) -> None:
        batch = np.asarray(actions)
        if batch.ndim == 0 or batch.shape[0] != self.num_envs:
            raise ValueError(f"actions must hold one action for each of the {self.num_envs} envs, got shape "
                             f"{batch.shape}")
        check_each_action([self._action_type] * self.num_envs, list(batch), self.action_space)
        for remote, (lo, hi) in zip(self.remotes, self.bounds, strict=True):
            remote.send(("step", batch[lo:hi]))

    def step_wait(self) -> VecEnvStepReturn:
        shards = self._receive()
        self.reset_infos = [info for *_, reset_infos in shards for info in reset_infos]
        obs = _concatenate(self.observation_space, [s[0] for s in shards])
        rewards = np.concatenate([s[1] for s in shards])
        dones = np.concatenate([s[2] for s in shards])
        return obs, rewards, dones, [info for s in shards for info in s[3]]

    def close(self) -> None:
        if self.closed:
            return
        for remote in self.remotes:
            remote.send(("close", None))
        for remote in self.remotes:
            remote.recv()
        for process in self.processes:
            process.join()
        self.closed = True

    # ------------------------------------------------------------------ the single envs
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._per_env("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._per_env("set_attr", indices, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return self._per_env("env_method", indices, method_name, method_args, method_kwargs)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [image for images in self._gather("get_images") for image in images]

    # ------------------------------------------------------------------ messages
    def _gather(self, command: str) -> list[Any]:
        for remote in self.remotes:
            remote.send((command, None))
        return self._receive()

    def _receive(self) -> list[Any]:
        """Every worker's answer; a worker's exception is raised here (after all have answered,
        so that no answer is left in a pipe)."""
        answers = [remote.recv() for remote in self.remotes]
        for ok, value in answers:
            if not ok:
                raise value
        return [value for _, value in answers]

    def _per_env(self, command: str, indices: VecEnvIndices, *args: Any) -> list[Any]:
        """``command`` on the envs ``indices`` (global), asked of the workers that hold them."""
        wanted = [int(i) for i in self._get_indices(indices)]
        asked = []
        for remote, (lo, hi) in zip(self.remotes, self.bounds, strict=True):
            mine = [i for i in wanted if lo <= i < hi]
            if mine:
                remote.send((command, ([i - lo for i in mine], *args)))
                asked.append((remote, mine))
        answers = [(mine, remote.recv()) for remote, mine in asked]
        by_env: dict[int, Any] = {}
        for mine, (ok, value) in answers:
            if not ok:
                raise value
            by_env.update(zip(mine, value if value is not None else [None] * len(mine), strict=True))
        return [by_env[i] for i in wanted]


def _shard_worker(
    remote: Any, env_id: str, num_envs: int, config: dict[str, Any], wrappers: list[tuple[type, dict[str, Any]]]
) -> None:
    """A worker of :class:`ShardedVecEnv`: one :class:`SB3VecEnv` of its share of the robots,
    answering each message with ``(True, result)`` or ``(False, exception)``."""
    try:
        venv = SB3VecEnv.make(env_id, num_envs, config=config, wrappers=wrappers)
    except Exception as error:  # handed to the parent, which raises it
        remote.send((False, error))
        return
    remote.send((True, (venv.observation_space, venv.action_space, venv.native.envs[0].action_type)))
    while True:
        command, data = remote.recv()
        try:
            if command == "step":
                venv.step_async(data)
                result: Any = (*venv.step_wait(), list(venv.reset_infos))
            elif command == "reset":
                venv._seeds, venv._options = list(data[0]), list(data[1])
                result = (venv.reset(), list(venv.reset_infos))
            elif command == "get_attr":
                result = venv.get_attr(data[1], data[0])
            elif command == "set_attr":
                result = venv.set_attr(data[1], data[2], data[0])
            elif command == "env_method":
                result = venv.env_method(data[1], *data[2], indices=data[0], **data[3])
            elif command == "get_images":
                result = list(venv.get_images())
            elif command == "close":
                venv.close()
                remote.send((True, None))
                remote.close()
                return
            else:
                raise ValueError(f"ShardedVecEnv worker: unknown command {command!r}")
        except Exception as error:  # handed to the parent, which raises it
            remote.send((False, error))
            continue
        remote.send((True, result))


def _concatenate(space: spaces.Space, parts: Sequence[Any]) -> Any:
    """The batch of ``parts`` (the workers' batches, in order) as one."""
    if isinstance(space, spaces.Dict):
        return {key: _concatenate(sub, [p[key] for p in parts]) for key, sub in space.spaces.items()}
    return np.concatenate(parts)
