"""The training wrappers of :mod:`coopmcl_env.wrappers` as Gymnasium vector wrappers.

:class:`VectorShapedReward` and :class:`VectorHoldAction` give env ``i`` of a native vector env
(:class:`~coopmcl_env.envs.vector.CoopMCLVectorEnv`) exactly the rewards, observations and
infos that :class:`~coopmcl_env.wrappers.ShapedReward` and :class:`~coopmcl_env.wrappers.HoldAction`
give the single env, so that a recipe's wrapper chain runs on the native env and its batched
stepping. They work on vector info dicts (an array per key, ``_key`` the mask of the envs that
reported it) with the same floating-point operations in the same order as the single forms.

They need the native env made with ``autoreset_mode=AutoresetMode.DISABLED``: an action held
over several steps stops at an episode's end, so some envs must be stepped while the others
wait (:meth:`CoopMCLVectorEnv.step_masked`), and the caller resets the ended envs with
``reset(options={"reset_mask": ...})`` — :class:`train.sb3_vec.SB3VecEnv` does it as SB3 expects.
Each wrapper also has ``step_masked``, so that they stack in any order.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from numpy.typing import NDArray

from coopmcl_env.wrappers import HoldAction, ShapedReward, ShapingWeights, check_hold_steps

StepReturn = tuple[Any, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]


def step_masked(env: VectorEnv, actions: Any, mask: NDArray[np.bool_], observe: bool = True) -> StepReturn:
    """``env.step_masked(actions, mask, observe)``, or a ``TypeError`` naming an env that cannot
    step some of its envs alone. With ``observe=False`` the observation is None (see
    :meth:`CoopMCLVectorEnv.step_masked`)."""
    method = getattr(env, "step_masked", None)
    if method is None:
        raise TypeError(
            f"{env!r} steps all its envs at once; the coopmcl vector wrappers need a CoopMCLVectorEnv with "
            "AutoresetMode.DISABLED, or one of coopmcl_env.vector_wrappers over it"
        )
    return method(actions, mask, observe=observe)


class _MaskedStepWrapper(VectorWrapper):
    """A vector wrapper whose ``step`` is its ``step_masked`` over every env, over a native env
    whose autoreset is disabled."""

    def __init__(self, env: VectorEnv) -> None:
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode")
        if mode is not AutoresetMode.DISABLED:
            raise ValueError(
                f"{type(self).__name__} needs the vector env's autoreset_mode to be AutoresetMode.DISABLED "
                f"(the caller resets ended envs), got {mode}"
            )

    def step(self, actions: Any) -> StepReturn:
        return self.step_masked(actions, np.ones(self.num_envs, dtype=np.bool_))

    def step_masked(self, actions: Any, mask: NDArray[np.bool_], observe: bool = True) -> StepReturn:
        raise NotImplementedError


class VectorShapedReward(ShapingWeights, _MaskedStepWrapper):
    """:class:`~coopmcl_env.wrappers.ShapedReward` for every env of a vector env: the env's reward
    plus a time cost, a success bonus and progress of the sample error, the terms added to
    ``info["reward_terms"]``. Same arguments."""

    def __init__(
        self,
        env: VectorEnv,
        step_cost: float = 0.0,
        success_bonus: float = 0.0,
        sample_error: float = 0.0,
        time_cost: float = 0.0,
    ) -> None:
        super().__init__(env)
        self.set_weights("VectorShapedReward", step_cost, success_bonus, sample_error, time_cost)
        self._last_error = np.zeros(self.num_envs, dtype=np.float64)
        self._last_time = np.zeros(self.num_envs, dtype=np.float64)

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        mask = _reset_mask(options, self.num_envs)
        zeros = np.zeros(self.num_envs, dtype=np.float64)
        self._last_error = np.where(mask, _values(info, "sample_error_m", zeros, mask), self._last_error)
        self._last_time = np.where(mask, _values(info, "time_s", zeros, mask), self._last_time)
        return observation, info

    def step_masked(self, actions: Any, mask: NDArray[np.bool_], observe: bool = True) -> StepReturn:
        observation, reward, terminated, truncated, info = step_masked(self.env, actions, mask, observe)
        success = _flags(info, "is_success", mask)
        bonus = np.where(terminated & success, self.success_bonus, 0.0)
        error = _values(info, "sample_error_m", self._last_error, mask)
        progress = self.sample_error * (self._last_error - error)
        self._last_error = np.where(mask, error, self._last_error)
        now = _values(info, "time_s", self._last_time, mask)
        time_cost = self.time_cost * (now - self._last_time)
        self._last_time = np.where(mask, now, self._last_time)
        terms = dict(info.get("reward_terms", {}))
        for key, value in (
            ("shaping_step_cost", np.full(self.num_envs, -self.step_cost)),
            ("shaping_time_cost", -time_cost),
            ("shaping_success", bonus),
            ("shaping_sample_error", progress),
        ):
            terms[key], terms[f"_{key}"] = value, mask.copy()
        info = {**info, "reward_terms": terms, "_reward_terms": mask.copy()}
        shaped = reward - self.step_cost - time_cost + bonus + progress
        return observation, np.where(mask, shaped, reward), terminated, truncated, info


class VectorHoldAction(_MaskedStepWrapper):
    """:class:`~coopmcl_env.wrappers.HoldAction` for every env of a vector env: each action applied
    for ``steps`` consecutive steps, fewer for an env whose episode ends (the others go on while
    it waits). The reward is the sum over the env's held steps, ``info["reward_terms"]`` the
    per-term sums, the observation and the rest of the info those of its last step."""

    def __init__(self, env: VectorEnv, steps: int = 2) -> None:
        super().__init__(env)
        check_hold_steps("VectorHoldAction", steps)
        self.steps = steps

    def step_masked(self, actions: Any, mask: NDArray[np.bool_], observe: bool = True) -> StepReturn:
        n = self.num_envs
        active = np.asarray(mask, dtype=np.bool_).copy()
        total = np.zeros(n, dtype=np.float64)
        sums: dict[str, tuple[NDArray[np.float64], NDArray[np.bool_]]] = {}
        terminated = np.zeros(n, dtype=np.bool_)
        truncated = np.zeros(n, dtype=np.bool_)
        last_step = np.full(n, -1, dtype=np.intp)
        infos: list[dict[str, Any]] = []
        # Only the observation after an env's last held step is returned: the steps before build
        # none (the native env encodes the rows still stale when the batch is read at the end).
        for step in range(self.steps):
            _, reward, step_terminated, step_truncated, info = step_masked(self.env, actions, active, observe=False)
            total[active] += reward[active]
            terms = info.get("reward_terms", {})
            for key in _keys(terms):
                reported = active & terms[f"_{key}"]
                acc, has = sums.setdefault(key, (np.zeros(n, dtype=np.float64), np.zeros(n, dtype=np.bool_)))
                acc[reported] += terms[key][reported].astype(np.float64)
                has |= reported
            terminated[active] = step_terminated[active]
            truncated[active] = step_truncated[active]
            last_step[active] = step
            infos.append(info)
            active &= ~(step_terminated | step_truncated)
            if not active.any():
                break
        observation = self.env.unwrapped.observations() if observe else None
        out = _last_infos(infos, last_step, n)
        reward_terms: dict[str, Any] = {}
        for key, (acc, has) in sums.items():
            reward_terms[key], reward_terms[f"_{key}"] = acc, has
        out["reward_terms"], out["_reward_terms"] = reward_terms, np.asarray(mask, dtype=np.bool_).copy()
        return observation, total, terminated, truncated, out


#: The vector form of each training wrapper that has one.
VECTOR_FORMS: dict[type, type[_MaskedStepWrapper]] = {ShapedReward: VectorShapedReward, HoldAction: VectorHoldAction}


def vector_form(wrapper_class: type) -> type[_MaskedStepWrapper] | None:
    """The vector form of a single-env wrapper class (None when it has none)."""
    return VECTOR_FORMS.get(wrapper_class)


def wrap_vector(env: VectorEnv, wrappers: Sequence[tuple[type, dict[str, Any]]]) -> VectorEnv:
    """``env`` wrapped in the vector forms of ``wrappers`` ((single-env class, kwargs), innermost
    first, as a recipe lists them); a ``ValueError`` naming a wrapper without one."""
    for cls, kwargs in wrappers:
        form = vector_form(cls)
        if form is None:
            raise ValueError(f"{cls.__module__}.{cls.__name__} has no vector form (known: "
                             f"{', '.join(c.__name__ for c in VECTOR_FORMS)})")
        env = form(env, **kwargs)
    return env


# ---------------------------------------------------------------------- vector info dicts
def _keys(vector_info: dict[str, Any]) -> list[str]:
    """The info keys of a vector info dict (not their ``_`` masks)."""
    return [key for key in vector_info if not key.startswith("_")]


def _reset_mask(options: dict[str, Any] | None, num_envs: int) -> NDArray[np.bool_]:
    mask = (options or {}).get("reset_mask")
    return np.ones(num_envs, dtype=np.bool_) if mask is None else np.asarray(mask, dtype=np.bool_)


def _values(
    info: dict[str, Any], key: str, default: NDArray[np.float64], mask: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """``float(info_i.get(key, default_i))`` for each env ``i`` of ``mask``, ``default_i`` elsewhere."""
    out = np.array(default, dtype=np.float64)
    if key in info:
        chosen = mask & info[f"_{key}"]
        out[chosen] = info[key][chosen].astype(np.float64)
    return out


def _flags(info: dict[str, Any], key: str, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``bool(info_i.get(key, False))`` for each env ``i`` of ``mask``, False elsewhere."""
    out = np.zeros(mask.shape, dtype=np.bool_)
    if key in info:
        chosen = mask & info[f"_{key}"]
        out[chosen] = info[key][chosen].astype(np.bool_)
    return out


def _last_infos(infos: Sequence[dict[str, Any]], last_step: NDArray[np.intp], num_envs: int) -> dict[str, Any]:
    """One vector info dict holding, for each env ``i``, the entries of ``infos[last_step[i]]``
    (nested dicts likewise); an array keeps its dtype when every step it is taken from has it."""
    out: dict[str, Any] = {}
    keys = list(dict.fromkeys(key for info in infos for key in _keys(info)))
    for key in keys:
        parts = [(step, info[key], info[f"_{key}"] & (last_step == step)) for step, info in enumerate(infos)
                 if key in info]
        parts = [part for part in parts if part[2].any()]
        if not parts:
            continue
        mask = np.logical_or.reduce([taken for _, _, taken in parts])
        if all(isinstance(value, dict) for _, value, _ in parts):
            nested = [info.get(key, {}) if isinstance(info.get(key), dict) else {} for info in infos]
            out[key] = _last_infos(nested, np.where(mask, last_step, -1), num_envs)
        else:
            kinds = {(value.dtype, value.shape[1:]) for _, value, _ in parts}
            if len(kinds) == 1 and parts[0][1].dtype != object:
                dtype, shape = kinds.pop()
                array = np.zeros((num_envs, *shape), dtype=dtype)
            else:
                array = np.full(num_envs, None, dtype=object)
            for _, value, taken in parts:
                for i in np.flatnonzero(taken):
                    array[i] = value[i]
            out[key] = array
        out[f"_{key}"] = mask
    return out
