"""The native Gymnasium vector environment of coopmcl: N robots of one env class and config.

:class:`CoopMCLVectorEnv` owns the whole vector API (spaces, the preallocated batch arrays,
the vector info dicts, seeding, autoreset, render, close). The robots themselves are advanced in
two methods only, :meth:`CoopMCLVectorEnv._step_robots` and
:meth:`CoopMCLVectorEnv._reset_robots`, which write their results into the batch arrays in
place. Stepping goes through :func:`coopmcl_env.envs.batched.step_envs`: the envs advance tick
by tick together, their lasers ray-cast, their filters' predictions and scan likelihoods and
their belief summaries each in one compiled call over all of them; resets go env by env.
"""

from __future__ import annotations

import copy
import importlib
import numbers
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, create_empty_array
from numpy.typing import NDArray

from coopmcl_env.envs.base import CoopMCLEnv
from coopmcl_env.envs.batched import step_envs
from coopmcl_env.envs.calibrate import CalibrateEnv
from coopmcl_env.envs.localize import LocalizeEnv
from coopmcl_env.envs.observations import write_batch_row
from coopmcl_env.registration import ENV_SPECS
from filters.mcl.camera_interface import CameraModel

#: The info keys whose values are whole observations (object arrays, as ``VectorEnv._add_info``).
_OBSERVATION_INFO_KEYS = frozenset({"final_obs"})


class CoopMCLVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` independent copies of one coopmcl env (``CoopMCL-Localize-v0``, a variant, or
    ``CoopMCL-Calibrate-v0``) with one config, stepped together. Each copy is the single env
    itself, so copy ``i`` of a vector env reset with ``seed=s`` runs bit for bit as
    ``gym.make(id)`` reset with ``seed=s + i`` (tested). The copies share the process-wide caches
    of the scenario, the calibrated cameras and the range tables (:mod:`.shared`).

    ## Spaces

    ``single_observation_space`` and ``single_action_space`` are the single env's;
    ``observation_space`` and ``action_space`` are their batches
    (``gymnasium.vector.utils.batch_space``): the ``Dict`` observation's boxes gain a leading
    axis of length ``num_envs``, ``Discrete(n)`` becomes ``MultiDiscrete([n] * num_envs)`` and
    ``Box(-1, 1, (2,))`` becomes ``Box(-1, 1, (num_envs, 2))``. A batch of actions of another
    shape, or one action outside the single action space (a NaN included), is a ``ValueError``
    naming the env index, raised before any robot moves.

    Rewards are ``float64``, terminations and truncations ``bool``, each of shape
    ``(num_envs,)``. ``info`` is Gymnasium's vector info dict: every key of the single env's info
    (``is_success``, ``pose_error_m``, ...) holds an array over the envs and ``"_" + key`` the
    boolean mask of the envs that reported it; nested dicts (``reward_terms``) are nested vector
    info dicts. An array is typed by its values (``float64``, ``int64``, ``bool``) when every env
    gives the same type, and is an object array otherwise (``floor_rms_m`` is None until a
    camera is calibrated).

    ## Autoreset

    ``metadata["autoreset_mode"]`` says which of Gymnasium's modes is in use:

    * ``AutoresetMode.NEXT_STEP`` (the default, Gymnasium 1.x's own and what RLlib's env
      runners expect): the step that ends an episode returns its last observation; the next
      step resets that env instead of stepping it (its action is checked but not used) and
      returns the first observation of the new episode with reward 0 and both flags False.
    * ``AutoresetMode.SAME_STEP`` (what stable-baselines3 expects; :mod:`train.sb3_vec`): the
      step that ends an episode resets that env at once and returns the new episode's first
      observation and reset info; the last observation and info are in ``info["final_obs"]``
      (an object array of single observations) and ``info["final_info"]`` (a vector info dict),
      masked by ``info["_final_obs"]`` and ``info["_final_info"]``.
    * ``AutoresetMode.DISABLED``: an ended env must be reset with
      ``reset(options={"reset_mask": mask})`` before it is stepped again (a ``ValueError``
      otherwise).

    ``reset(options={"reset_mask": mask})`` (a bool array of shape ``(num_envs,)``) resets only
    the envs of the mask, in every mode; the other options (``pose``) go to each env reset.

    ## Arguments

    * ``env_id_or_class``: a registered id (``"CoopMCL-Localize-v0"``, optionally with the
      ``"coopmcl_env:"`` prefix), whose variant config then applies, or a :class:`CoopMCLEnv`
      subclass.
    * ``num_envs``: the number of copies, an integer >= 1.
    * ``config``: overrides of the env's config, merged over the variant's key by key, as
      ``gym.make(id, config=...)`` merges them.
    * ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``; :meth:`render` returns one
      frame per env.
    * ``autoreset_mode``: an :class:`AutoresetMode` or its value (``"NextStep"``,
      ``"SameStep"``, ``"Disabled"``).
    * ``variant``: the variant config to apply before ``config`` (default: the id's; none for a
      class); ``gym.make_vec`` passes the registered one.
    * ``camera_models``: the robot's calibrated camera models, as the single env takes them.
    * ``copy``: whether :meth:`reset` and :meth:`step` return copies of the batch observation
      (True, the default) or the preallocated arrays themselves, overwritten by the next call.

    >>> import gymnasium as gym
    >>> envs = gym.make_vec("coopmcl_env:CoopMCL-Localize-v0", num_envs=3,
    ...                     vectorization_mode="vector_entry_point", config={"time_limit": 5.0})
    >>> obs, info = envs.reset(seed=0)
    >>> obs["summary"].shape, info["is_success"].shape
    ((3, 14), (3,))
    >>> obs, rewards, terminations, truncations, info = envs.step(envs.action_space.sample())
    >>> rewards.shape, terminations.dtype
    ((3,), dtype('bool'))
    >>> envs.close()
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        env_id_or_class: str | type[CoopMCLEnv],
        num_envs: int = 1,
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        *,
        variant: Mapping[str, Any] | None = None,
        camera_models: Mapping[str, CameraModel] | None = None,
        copy: bool = True,
    ) -> None:
        super().__init__()
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        env_class, id_variant = _resolve_env(env_id_or_class)
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]} (or an AutoresetMode), "
                f"got {autoreset_mode!r}"
            ) from None
        self.num_envs = int(num_envs)
        self.copy = bool(copy)
        self.env_class = env_class
        variant = id_variant if variant is None else variant
        first = env_class(config=config, render_mode=render_mode, camera_models=camera_models, variant=variant)
        # the other envs' worlds share the first's cameras (their static scenes, built once)
        self.envs: list[CoopMCLEnv] = [first] + [
            env_class(config=config, render_mode=render_mode, camera_models=camera_models, variant=variant,
                      share_world_with=first)
            for _ in range(self.num_envs - 1)
        ]
        self.config = first.config
        self.render_mode = render_mode
        self.metadata = {**env_class.metadata, "autoreset_mode": self.autoreset_mode}

        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        for i, env in enumerate(self.envs[1:], start=1):
            if env.observation_space != self.single_observation_space or env.action_space != self.single_action_space:
                raise RuntimeError(f"env {i} was built with other spaces than env 0 from the same config")
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        self._observations = create_empty_array(self.single_observation_space, n=self.num_envs, fn=np.zeros)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminations = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncations = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset_envs = np.zeros(self.num_envs, dtype=np.bool_)
        self._was_reset = np.zeros(self.num_envs, dtype=np.bool_)
        #: Rows stepped without their observation (``step_masked(observe=False)``), encoded when
        #: the batch is next read: an env's observation depends only on its state, which stays.
        self._stale = np.zeros(self.num_envs, dtype=np.bool_)

    # ------------------------------------------------------------------ the robots
    def _step_robots(
        self, indices: NDArray[np.intp], actions: Sequence[Any], observe: bool = True
    ) -> list[dict[str, Any]]:
        """Step the envs ``indices`` with their checked ``actions``; write their rewards and flags
        into the batch arrays in place and return their infos, in order. Their observations are
        written too, or with ``observe=False`` left stale until the batch is next read."""
        infos = []
        envs = [self.envs[i] for i in indices]
        results = step_envs(envs, actions, observe=False)
        for i, (_, reward, terminated, truncated, info) in zip(indices, results, strict=True):
            self._rewards[i] = reward
            self._terminations[i] = terminated
            self._truncations[i] = truncated
            infos.append(info)
        self._stale[indices] = True
        if observe:
            self._encode_stale_rows()
        return infos

    def _encode_stale_rows(self) -> None:
        """Write the observations of the stale rows from their envs' current beliefs."""
        rows = np.flatnonzero(self._stale)
        if rows.size:
            envs = [self.envs[i] for i in rows]
            type(envs[0].observation_type).observe_rows(
                [env.observation_type for env in envs], [env.belief_snapshot() for env in envs],
                self.single_observation_space, self._observations, rows,
            )
            self._stale[rows] = False

    def _reset_robots(
        self, indices: NDArray[np.intp], seeds: Sequence[int | None], options: dict[str, Any] | None
    ) -> list[dict[str, Any]]:
        """Reset the envs ``indices`` with their ``seeds`` and the shared ``options``; write their
        first observations into the batch array in place and return their infos, in order."""
        infos = []
        for i, seed in zip(indices, seeds, strict=True):
            obs, info = self.envs[i].reset(seed=seed, options=options)
            self._write_observation(i, obs)
            infos.append(info)
        return infos

    def _commands_checked(self, actions: Any) -> list[Any]:
        """The batch split into one action per env, each checked against the single action space
        as the env's own step would check it (a ``ValueError`` naming the env otherwise)."""
        expected = self.action_space.shape
        try:
            batch = np.asarray(actions)
        except (TypeError, ValueError):
            raise ValueError(
                f"actions must be an array of shape {expected} (one action of {self.single_action_space} per env), "
                f"got {actions!r}"
            ) from None
        if batch.shape != expected:
            raise ValueError(
                f"actions must be an array of shape {expected} (one action of {self.single_action_space} for each "
                f"of the {self.num_envs} envs), got shape {batch.shape}"
            )
        singles = [batch[i] for i in range(self.num_envs)]
        check_each_action([env.action_type for env in self.envs], singles, self.single_action_space)
        return singles

    # ------------------------------------------------------------------ the API
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every env (or those of ``options["reset_mask"]``): env ``i`` gets ``seed + i``
        for an int ``seed``, ``seed[i]`` for a list. Returns the batch observation and info."""
        self._check_open()
        seeds = self._seeds(seed)
        options = {} if options is None else dict(options)
        mask = self._reset_mask(options.pop("reset_mask", None))
        indices = np.flatnonzero(mask)
        self._terminations[mask] = False
        self._truncations[mask] = False
        self._autoreset_envs[mask] = False
        infos = self._reset_robots(indices, [seeds[i] for i in indices], options)
        self._was_reset[mask] = True
        return self._batch_observations(), self._vector_info(list(zip(indices, infos, strict=True)))

    def step(self, actions: Any) -> tuple[Any, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        """Step every env with its action of the batch; autoreset as ``metadata["autoreset_mode"]``."""
        self._check_open()
        if not self._was_reset.all():
            raise ResetNeeded(f"envs {np.flatnonzero(~self._was_reset).tolist()} were never reset: call reset() first")
        singles = self._commands_checked(actions)
        mode = self.autoreset_mode
        ended = self._autoreset_envs.copy()
        if mode is AutoresetMode.DISABLED and ended.any():
            raise ValueError(
                f"envs {np.flatnonzero(ended).tolist()} have ended their episode and autoreset is disabled: "
                "reset them with reset(options={'reset_mask': mask}) before stepping"
            )
        stepping = np.flatnonzero(~ended)
        entries: list[tuple[int, dict[str, Any]]] = list(
            zip(stepping, self._step_robots(stepping, [singles[i] for i in stepping]), strict=True)
        )
        if mode is AutoresetMode.NEXT_STEP and ended.any():
            resetting = np.flatnonzero(ended)
            self._rewards[resetting] = 0.0
            self._terminations[resetting] = False
            self._truncations[resetting] = False
            infos = self._reset_robots(resetting, [None] * resetting.size, None)
            entries += list(zip(resetting, infos, strict=True))
        elif mode is AutoresetMode.SAME_STEP:
            done = [(i, info) for i, info in entries if self._terminations[i] or self._truncations[i]]
            if done:
                finals = [(i, {"final_obs": self._observation_row(i), "final_info": info}) for i, info in done]
                resetting = np.array([i for i, _ in done], dtype=np.intp)
                reset_infos = self._reset_robots(resetting, [None] * resetting.size, None)
                by_env = dict(zip(resetting.tolist(), reset_infos, strict=True))
                entries = finals + [(i, by_env.get(int(i), info)) for i, info in entries]
        self._autoreset_envs = self._terminations | self._truncations
        if mode is AutoresetMode.SAME_STEP:
            self._autoreset_envs[:] = False
        return (
            self._batch_observations(),
            self._rewards.copy(),
            self._terminations.copy(),
            self._truncations.copy(),
            self._vector_info(entries),
        )

    def step_masked(
        self, actions: Any, mask: NDArray[np.bool_], observe: bool = True
    ) -> tuple[Any, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        """:meth:`step` for the envs of ``mask`` alone (autoreset disabled); the others are not
        stepped: their observation rows stay, reward 0, flags False, no info. Lets a wrapper hold
        an action over several steps when some envs' episodes end before the others'.
        ``observe=False`` returns no observation (None) and leaves the stepped rows' to be encoded
        when the batch is next read (:meth:`observations`): a wrapper that holds an action needs
        only its last step's."""
        if self.autoreset_mode is not AutoresetMode.DISABLED:
            raise ValueError(f"step_masked needs AutoresetMode.DISABLED, not {self.autoreset_mode}")
        self._check_open()
        mask = self._reset_mask(mask)
        singles = self._commands_checked(actions)
        unready = mask & (~self._was_reset | self._autoreset_envs)
        if unready.any():
            raise ValueError(f"step_masked: envs {np.flatnonzero(unready).tolist()} need a reset first")
        stepping = np.flatnonzero(mask)
        infos = self._step_robots(stepping, [singles[i] for i in stepping], observe)
        self._autoreset_envs[stepping] = self._terminations[stepping] | self._truncations[stepping]
        return (
            self._batch_observations() if observe else None,
            np.where(mask, self._rewards, 0.0),
            self._terminations & mask,
            self._truncations & mask,
            self._vector_info(list(zip(stepping, infos, strict=True))),
        )

    def render(self) -> tuple[Any, ...] | None:
        """One frame per env (``render_mode="rgb_array"``), as Gymnasium 1.x's vector envs return them."""
        self._check_open()
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the vector env with render_mode='rgb_array'")
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ the sub-envs
    def call_at(self, indices: Sequence[int] | None, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call method ``name`` of the envs ``indices`` (all: None), or read it if it is not callable."""
        results = []
        for i in self._indices(indices):
            value = getattr(self.envs[i], name)
            results.append(value(*args, **kwargs) if callable(value) else value)
        return tuple(results)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call method ``name`` of every env (Gymnasium's ``SyncVectorEnv.call``)."""
        return self.call_at(None, name, *args, **kwargs)

    def get_attr(self, name: str, indices: Sequence[int] | None = None) -> tuple[Any, ...]:
        """Attribute ``name`` of the envs ``indices`` (all: None)."""
        return tuple(getattr(self.envs[i], name) for i in self._indices(indices))

    def set_attr(self, name: str, values: Any, indices: Sequence[int] | None = None) -> None:
        """Set attribute ``name`` of the envs ``indices`` (all: None): to ``values[k]`` for the
        k-th when ``values`` is a list or tuple of their number, to ``values`` itself otherwise."""
        targets = self._indices(indices)
        if not isinstance(values, (list, tuple)):
            values = [values] * len(targets)
        if len(values) != len(targets):
            raise ValueError(f"set_attr({name!r}): {len(values)} values for {len(targets)} envs")
        for i, value in zip(targets, values, strict=True):
            setattr(self.envs[i], name, value)

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """The seed of each env's generator."""
        return self.get_attr("np_random_seed")

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """Each env's generator."""
        return self.get_attr("np_random")

    def __repr__(self) -> str:
        name = self.env_class.__name__ if self.spec is None else self.spec.id
        return f"{type(self).__name__}({name}, num_envs={self.num_envs})"

    # ------------------------------------------------------------------ helpers
    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError(f"{self!r} is closed")

    def _indices(self, indices: Sequence[int] | int | None) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        chosen = [indices] if isinstance(indices, numbers.Integral) else list(indices)
        for i in chosen:
            if not 0 <= int(i) < self.num_envs:
                raise ValueError(f"env index {i} is out of range for {self.num_envs} envs")
        return [int(i) for i in chosen]

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, numbers.Integral) and not isinstance(seed, (bool, np.bool_)):
            return [int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence | np.ndarray):
            raise ValueError(f"seed must be None, an int or a list of {self.num_envs} ints or None, got {seed!r}")
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: a list of seeds must have one per env ({self.num_envs}), got {len(seeds)}")
        for i, s in enumerate(seeds):
            if s is not None and (isinstance(s, (bool, np.bool_)) or not isinstance(s, numbers.Integral)):
                raise ValueError(f"seed[{i}] (env {i}) must be an int or None, got {s!r}")
        return [None if s is None else int(s) for s in seeds]

    def _reset_mask(self, mask: Any) -> NDArray[np.bool_]:
        if mask is None:
            return np.ones(self.num_envs, dtype=np.bool_)
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), "
                f"got {mask.dtype} of shape {mask.shape}"
            )
        if not mask.any():
            raise ValueError("options['reset_mask'] must select at least one env")
        return mask.copy()

    def _write_observation(self, i: int, obs: Any) -> None:
        write_batch_row(self.single_observation_space, self._observations, int(i), obs)
        self._stale[int(i)] = False

    def _observation_row(self, i: int) -> Any:
        """A copy of env ``i``'s observation in the batch (an element of the single space)."""
        self._encode_stale_rows()
        return _read_row(self.single_observation_space, self._observations, i)

    def observations(self) -> Any:
        """The batch observation of every env's current state (stale rows encoded first)."""
        return self._batch_observations()

    def _batch_observations(self) -> Any:
        self._encode_stale_rows()
        return copy.deepcopy(self._observations) if self.copy else self._observations

    def _vector_info(self, entries: Sequence[tuple[int, dict[str, Any]]]) -> dict[str, Any]:
        """Gymnasium's vector info dict of the envs' infos (``VectorEnv._add_info``'s layout),
        each array typed by all the envs' values of its key."""
        return _batch_infos(self.num_envs, [(int(i), info) for i, info in entries])


# ---------------------------------------------------------------------- entry points
def check_each_action(action_types: Sequence[Any], actions: Sequence[Any], space: spaces.Space) -> None:
    """Check action ``i`` with ``action_types[i]`` (an env's :class:`ActionType`), before any env
    steps: the first refused is a ``ValueError`` naming its index among all the envs."""
    for i, (action_type, action) in enumerate(zip(action_types, actions, strict=True)):
        try:
            action_type.check(action)
        except ValueError as error:
            raise ValueError(f"actions[{i}] (env {i}): {error}; expected an element of {space}") from None


def make_localize_vector_env(num_envs: int = 1, **kwargs: Any) -> CoopMCLVectorEnv:
    """``vector_entry_point`` of the Localize ids (``gym.make_vec`` passes the variant)."""
    return CoopMCLVectorEnv(LocalizeEnv, num_envs, **kwargs)


def make_calibrate_vector_env(num_envs: int = 1, **kwargs: Any) -> CoopMCLVectorEnv:
    """``vector_entry_point`` of ``CoopMCL-Calibrate-v0``."""
    return CoopMCLVectorEnv(CalibrateEnv, num_envs, **kwargs)


def _resolve_env(env_id_or_class: str | type[CoopMCLEnv]) -> tuple[type[CoopMCLEnv], dict[str, Any] | None]:
    """(env class, variant config) of a registered id or an env class."""
    if isinstance(env_id_or_class, str):
        env_id = env_id_or_class.split(":", 1)[1] if ":" in env_id_or_class else env_id_or_class
        if env_id not in ENV_SPECS:
            raise ValueError(f"unknown env id {env_id_or_class!r}; known: {sorted(ENV_SPECS)}")
        entry_point, variant = ENV_SPECS[env_id]
        module, name = entry_point.split(":")
        return getattr(importlib.import_module(module), name), copy.deepcopy(variant)
    if isinstance(env_id_or_class, type) and issubclass(env_id_or_class, CoopMCLEnv):
        return env_id_or_class, None
    raise ValueError(f"env_id_or_class must be a registered id or a CoopMCLEnv subclass, got {env_id_or_class!r}")


# ---------------------------------------------------------------------- batch rows
def _read_row(space: spaces.Space, batch: Any, i: int) -> Any:
    if isinstance(space, spaces.Dict):
        return {key: _read_row(sub, batch[key], i) for key, sub in space.spaces.items()}
    if isinstance(space, spaces.Tuple):
        return tuple(_read_row(sub, part, i) for sub, part in zip(space.spaces, batch, strict=True))
    return batch[i].copy()


# ---------------------------------------------------------------------- vector infos
def _batch_infos(num_envs: int, entries: Sequence[tuple[int, Mapping[str, Any]]]) -> dict[str, Any]:
    """The infos of the envs in ``entries`` ((index, info) pairs) as one vector info dict: per
    key an array over the envs and the ``_key`` mask of those that have it; a dict value
    recursively; ``final_obs`` an object array of observations."""
    grouped: list[tuple[str, list[int], list[Any]]]
    if entries and all(info.keys() == entries[0][1].keys() for _, info in entries):
        # the usual step: every env reports the same keys, so each key's rows are all the envs'
        indices = [i for i, _ in entries]
        grouped = [(key, indices, [info[key] for _, info in entries]) for key in entries[0][1]]
    else:
        by_key: dict[str, tuple[list[int], list[Any]]] = {}
        for i, info in entries:
            for key, value in info.items():
                rows, values = by_key.setdefault(key, ([], []))
                rows.append(i)
                values.append(value)
        grouped = [(key, rows, values) for key, (rows, values) in by_key.items()]
    out: dict[str, Any] = {}
    row_arrays: dict[int, tuple[NDArray[np.intp], bool]] = {}  # per rows list: (indices, all envs in order)
    for key, rows, values in grouped:
        if id(rows) not in row_arrays:
            index = np.array(rows, dtype=np.intp)
            row_arrays[id(rows)] = index, index.size == num_envs and bool((index == np.arange(num_envs)).all())
        index, every_env = row_arrays[id(rows)]
        if key not in _OBSERVATION_INFO_KEYS and all(isinstance(v, dict) for v in values):
            array: Any = _batch_infos(num_envs, list(zip(rows, values, strict=True)))
        else:
            array = _info_array(num_envs, values, observations=key in _OBSERVATION_INFO_KEYS)
            if array.dtype == object or array.ndim != 1:
                for i, value in zip(rows, values, strict=True):
                    array[i] = value
            elif every_env:
                array = np.array(values, dtype=array.dtype)  # numbers of one type: the same values
            else:
                array[index] = values
        mask = np.zeros(num_envs, dtype=np.bool_)
        mask[index] = True
        out[key], out[f"_{key}"] = array, mask
    return out


def _info_array(num_envs: int, values: Sequence[Any], observations: bool) -> NDArray:
    """An empty array for one info key: typed as ``VectorEnv._add_info`` types it when all the
    values have one type, an object array otherwise (and always for observations)."""
    kinds = set(map(type, values))
    if not observations and len(kinds) == 1:
        kind = kinds.pop()
        if kind in (int, float, bool) or issubclass(kind, np.number | np.bool_):
            return np.zeros(num_envs, dtype=kind)
        if kind is np.ndarray and len({(v.shape, v.dtype) for v in values}) == 1:
            return np.zeros((num_envs, *values[0].shape), dtype=values[0].dtype)
    return np.full(num_envs, None, dtype=object)
