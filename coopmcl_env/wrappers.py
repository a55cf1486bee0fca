"""Alternative observation views, as wrappers (Minigrid's pattern), so the env has one encoding.

* :class:`EgocentricRaster` — the belief raster re-sampled in a window centred on the robot's
  *estimated* position (optionally rotated so that its estimated heading points "up", row 0),
  at the same cell size: a translation-invariant view a CNN learns from more easily, and the
  same shape on every map. Replaces (or, with ``keep_global=True``, adds beside) the global
  ``raster``.

Training-time changes of the task, also as wrappers so that the registered envs stay the spec:

* :class:`ShapedReward` — adds a per-step time cost, a success bonus and a potential-based term
  on the paper's sample error to the env's reward (all reported in ``info["reward_terms"]``),
  the shaping PPO trains with (``train/hyperparams``).
* :class:`HoldAction` — each action held for k env steps (a frame skip): a learned policy decides
  every k·dt s, which shortens its credit-assignment horizon k-fold and divides the cost of its
  network per simulated second by k. A policy trained so must act so when evaluated
  (:class:`agents.ppo.PPOPolicy` reads k from the model).
* :class:`MapCurriculum` — each episode on a map drawn from a list (procedurally generated
  offices, ``procedural-office-<seed>``, real maps), so that a policy learns more than one floor.

The training wrappers' vector forms, over the native vector env, are in
:mod:`coopmcl_env.vector_wrappers`.

Gymnasium's own wrappers cover the rest: ``FilterObservation`` (keep some keys),
``FlattenObservation`` (one vector), ``FrameStackObservation``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopmcl_env.assets import PROCEDURAL_PREFIX


class EgocentricRaster(gym.ObservationWrapper):
    """A ``size`` × ``size`` crop of ``obs["raster"]`` centred on the estimated position.

    Args:
        env: a coopmcl env with the ``"belief"`` observation type.
        size: crop side in raster cells (default 48, ≥ 36 so SB3's NatureCNN still applies).
        rotate: rotate with the estimated heading (robot-centred and robot-aligned).
        keep_global: keep the global raster as ``raster_global`` beside the crop.

    Outside the raster window the map channel reads 255 (blocked), the others 0. Sampling is
    nearest-neighbour through a precomputed offset grid: one gather per step.
    """

    def __init__(self, env: gym.Env, size: int = 48, rotate: bool = True, keep_global: bool = False) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "raster" not in space.spaces:
            raise ValueError("EgocentricRaster needs the 'belief' observation type (a Dict with a 'raster' key)")
        if int(size) != size or size < 4:
            raise ValueError(f"EgocentricRaster: size must be an integer >= 4, got {size!r}")
        raster = space["raster"]
        self.channels, self.rows, self.cols = raster.shape
        self.map_channel = int(env.unwrapped.config["observation"]["headings"])
        self.size = int(size)
        self.rotate = bool(rotate)
        self.keep_global = bool(keep_global)
        # Offsets (in cells) of the crop's pixel centres from the robot, "up" = forward.
        v, u = np.mgrid[0 : self.size, 0 : self.size].astype(np.float64)
        self._forward = (self.size - 1) / 2.0 - v
        self._left = (self.size - 1) / 2.0 - u
        self._fill = np.zeros((self.channels, 1), dtype=np.uint8)
        self._fill[self.map_channel] = 255
        new = dict(space.spaces)
        new["raster"] = spaces.Box(0, 255, shape=(self.channels, self.size, self.size), dtype=np.uint8)
        if self.keep_global:
            new["raster_global"] = raster
        self.observation_space = spaces.Dict(new)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        out = dict(observation)
        out["raster"] = self.crop(observation["raster"], observation["summary"])
        if self.keep_global:
            out["raster_global"] = observation["raster"]
        return out

    def crop(self, raster: NDArray[np.uint8], summary: NDArray[np.float32]) -> NDArray[np.uint8]:
        """The crop of ``raster`` around the estimate in ``summary`` (x, y in 0..1, cos θ, sin θ)."""
        col0 = float(summary[0]) * self.cols - 0.5
        row0 = float(summary[1]) * self.rows - 0.5
        heading = math.atan2(float(summary[3]), float(summary[2])) if self.rotate else math.pi / 2
        c, s = math.cos(heading), math.sin(heading)
        # forward = (cos θ, sin θ) in (x = col, y = row); left = (−sin θ, cos θ)
        cols = np.rint(col0 + self._forward * c - self._left * s).astype(np.intp)
        rows = np.rint(row0 + self._forward * s + self._left * c).astype(np.intp)
        inside = (cols >= 0) & (cols < self.cols) & (rows >= 0) & (rows < self.rows)
        flat = np.where(inside, rows * self.cols + cols, 0).reshape(-1)
        out = raster.reshape(self.channels, -1)[:, flat]
        out[:, ~inside.reshape(-1)] = self._fill
        return out.reshape(self.channels, self.size, self.size)


def check_shaping_weights(wrapper: str, **weights: Any) -> None:
    """Refuse, by name, a shaping weight that is not a finite number >= 0."""
    for name, value in weights.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{wrapper}: {name} must be a finite number >= 0, got {value!r}")


class ShapingWeights:
    """The shaped reward's four weights, checked and kept as floats (the single-env wrapper and its
    vector form share them)."""

    def set_weights(self, wrapper: str, step_cost: float, success_bonus: float, sample_error: float,
                    time_cost: float) -> None:
        check_shaping_weights(wrapper, step_cost=step_cost, success_bonus=success_bonus,
                              sample_error=sample_error, time_cost=time_cost)
        self.step_cost = float(step_cost)
        self.success_bonus = float(success_bonus)
        self.sample_error = float(sample_error)
        self.time_cost = float(time_cost)


def check_hold_steps(wrapper: str, steps: Any) -> None:
    """Refuse, by name, a number of held steps that is not an integer >= 1."""
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"{wrapper}: steps must be an integer >= 1, got {steps!r}")


class ShapedReward(ShapingWeights, gym.Wrapper):
    """The env's reward plus a time cost, a success bonus and progress of the sample error.

    Args:
        env: a coopmcl env.
        step_cost: subtracted every step (≥ 0): the pressure to localize *soon*, which the pure
            entropy-drop reward gives only through the discount.
        time_cost: subtracted per second of simulated time the step took (≥ 0, from
            ``info["time_s"]``): the same pressure where steps last unequally long (goal actions),
            so that the return measures the time to localize, as the restricted mean does.
        success_bonus: added on the step that ends the episode with ``info["is_success"]`` (≥ 0).
        sample_error: weight (≥ 0, per metre) of the drop of ``info["sample_error_m"]`` — the
            paper's average distance of the particles from the true position — over the step.
            The entropy drop pays a belief that collapses onto the *wrong* twin room as much as
            one that collapses onto the right one; this term tells them apart. It reads the
            truth, which a training reward may (the policy never observes it), and it is the
            difference of a potential, so it changes how soon the learner finds the goal, not
            which behaviour is best (Ng, Harada and Russell 1999).

    The terms are added to ``info["reward_terms"]`` as ``shaping_step_cost``,
    ``shaping_time_cost``, ``shaping_success`` and ``shaping_sample_error``, so that the sum of the
    terms stays the reward.
    """

    def __init__(
        self,
        env: gym.Env,
        step_cost: float = 0.0,
        success_bonus: float = 0.0,
        sample_error: float = 0.0,
        time_cost: float = 0.0,
    ) -> None:
        super().__init__(env)
        self.set_weights("ShapedReward", step_cost, success_bonus, sample_error, time_cost)
        self._last_error = 0.0
        self._last_time = 0.0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(**kwargs)
        self._last_error = float(info.get("sample_error_m", 0.0))
        self._last_time = float(info.get("time_s", 0.0))
        return observation, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        bonus = self.success_bonus if terminated and info.get("is_success", False) else 0.0
        error = float(info.get("sample_error_m", self._last_error))
        progress = self.sample_error * (self._last_error - error)
        self._last_error = error
        now = float(info.get("time_s", self._last_time))
        time_cost = self.time_cost * (now - self._last_time)
        self._last_time = now
        terms = dict(info.get("reward_terms", {}))
        terms["shaping_step_cost"] = -self.step_cost
        terms["shaping_time_cost"] = -time_cost
        terms["shaping_success"] = bonus
        terms["shaping_sample_error"] = progress
        info = {**info, "reward_terms": terms}
        shaped = float(reward) - self.step_cost - time_cost + bonus + progress
        return observation, shaped, terminated, truncated, info


class HoldAction(gym.Wrapper):
    """Each action applied for ``steps`` consecutive env steps (fewer if the episode ends).

    The reward is the sum over the held steps, ``info["reward_terms"]`` the per-term sums, the
    observation and the rest of ``info`` those of the last step.
    """

    def __init__(self, env: gym.Env, steps: int = 2) -> None:
        super().__init__(env)
        check_hold_steps("HoldAction", steps)
        self.steps = steps

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        total = 0.0
        terms: dict[str, float] = {}
        for _ in range(self.steps):
            observation, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            for key, value in info.get("reward_terms", {}).items():
                terms[key] = terms.get(key, 0.0) + float(value)
            if terminated or truncated:
                break
        return observation, total, terminated, truncated, {**info, "reward_terms": terms}


#: Maps :class:`MapCurriculum` draws from by default: the built-in office and twelve generated ones,
#: the floors the shipped ``ppo-curriculum`` model was trained on (seeds 4, 5, 6, 8 and 10 were left
#: out then: camera 2 did not self-calibrate on them before the scenario path learned to turn corners).
DEFAULT_CURRICULUM_MAPS: tuple[str, ...] = (
    "office",
    *(f"{PROCEDURAL_PREFIX}{i}" for i in (0, 1, 2, 3, 7, 9, 11, 12, 13, 14, 15, 16)),
)
#: A harder curriculum: the office and twelve twins offices (``procedural-office-twins-<seed>``,
#: one furnished room repeated along each side: the laser cannot tell the rooms apart).
TWINS_CURRICULUM_MAPS: tuple[str, ...] = ("office", *(f"{PROCEDURAL_PREFIX}twins-{i}" for i in range(12)))


class MapCurriculum(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Each episode on a map drawn uniformly from ``maps``: a training curriculum over floors.

    Args:
        env: a coopmcl env made by ``gym.make`` (its id and config are the template: every map's
            env is that id with that config and another ``map``); it must be the innermost
            wrapper, since the wrapper swaps it for the drawn map's env on each reset.
        maps: map names or map_server YAML paths (``coopmcl_env.assets.map_path``), each once;
            default :data:`DEFAULT_CURRICULUM_MAPS`. Cameras are placed on a map without a
            scenario from its ``scenario_seed`` and self-calibrated on first use (about 10 s per
            map, then cached on disk).

    Every map's env is built once, on the first episode that draws it, and kept. ``reset(seed=s)``
    seeds the wrapper's own generator, which draws the map and the map env's episode seed, so
    that a seeded sequence of episodes is reproducible. ``info["map"]`` names the episode's map;
    ``env.unwrapped`` is that map's env. Scripted agents plan on the map they were made for: make
    them per map, not over the curriculum.
    """

    def __init__(self, env: gym.Env, maps: list[str] | tuple[str, ...] = DEFAULT_CURRICULUM_MAPS) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, maps=maps)
        gym.Wrapper.__init__(self, env)
        if env.spec is None:
            raise ValueError("MapCurriculum: wrap an env made by gym.make (its id is the template)")
        if isinstance(maps, str) or not maps or not all(isinstance(m, str) and m for m in maps):
            raise ValueError(f"MapCurriculum: maps must be a non-empty list of map names or paths, got {maps!r}")
        if len(set(maps)) != len(maps):
            raise ValueError(f"MapCurriculum: each map once, got {list(maps)!r}")
        config = dict(env.unwrapped.config)
        if config.get("scenario") is not None:
            raise ValueError("MapCurriculum: the template env has a scenario file, which belongs to one map")
        if config.get("start", {}).get("pose") is not None:
            raise ValueError("MapCurriculum: the template env has a fixed start pose, which belongs to one map")
        from coopmcl_env.assets import map_path

        for name in maps:
            map_path(name)  # a missing map is named now, not in the middle of training
        self.maps = tuple(maps)
        self._template = (env.spec.id, config, env.unwrapped.render_mode)
        self._envs: dict[str, gym.Env] = {str(config["map"]): env}
        self._rng = np.random.default_rng()
        self.map: str = str(config["map"])

    def _env_for(self, name: str) -> gym.Env:
        env = self._envs.get(name)
        if env is None:
            env_id, config, render_mode = self._template
            env = gym.make(env_id, config={**config, "map": name}, render_mode=render_mode)
            for key in ("observation_space", "action_space"):
                have, want = getattr(env, key), getattr(self, key)
                if have != want:
                    raise ValueError(f"MapCurriculum: map {name!r} gives {key} {have}, the curriculum's is {want}")
            self._envs[name] = env
        return env

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.map = self.maps[int(self._rng.integers(len(self.maps)))]
        self.env = self._env_for(self.map)
        observation, info = self.env.reset(seed=int(self._rng.integers(2**31)), options=options)
        return observation, {**info, "map": self.map}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, {**info, "map": self.map}

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
