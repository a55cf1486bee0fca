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

from coopmcl_env.envs.vector import CoopMCLVectorEnv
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
