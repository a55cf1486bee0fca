"""Learned policies: a PPO model (stable-baselines3 zip) behind the common :class:`~agents.base.Policy`.

``coopmcl evaluate --policy ppo`` loads the policy shipped for the env's task
(:data:`SHIPPED`, in ``agents/policies/``; how each was trained is in that folder's README), or
the model given with ``--ppo-model PATH``; ``--policy ppo-curriculum`` the Localize policy trained
over many floors (:data:`CURRICULUM_MODEL`). The model sees only the Gym observation
(``uses_robot_state = False``), like a deployed policy. Loading checks that the model's
observation and action spaces are the env's, so that a Calibrate model cannot silently drive
Localize, nor a model of another raster size a resized env.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym

from agents.base import Policy, register_policy

POLICY_DIR = Path(__file__).with_name("policies")
#: env id prefix → the shipped model for it (the Localize variants share the Localize policy).
SHIPPED: dict[str, Path] = {
    "CoopMCL-Localize": POLICY_DIR / "ppo_localize.zip",
    "CoopMCL-Calibrate": POLICY_DIR / "ppo_calibrate.zip",
}


#: ``--policy ppo-curriculum``: the Localize policy trained on the map curriculum.
CURRICULUM_MODEL = POLICY_DIR / "ppo_curriculum_localize.zip"


def shipped_model(env: gym.Env | str) -> Path:
    """The shipped model for ``env``'s id (a ``ValueError`` naming the id if there is none)."""
    if not isinstance(env, str):
        env = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    env_id = env.split(":", 1)[-1]
    for prefix, path in SHIPPED.items():
        if env_id.startswith(prefix):
            return path
    raise ValueError(f"no shipped PPO policy for env {env_id!r}; pass a model file (--ppo-model PATH)")


def trained_wrapper_options(model: Any, class_name: str) -> dict[str, Any] | None:
    """The arguments of the training wrapper ``class_name`` (e.g. ``"HoldAction"``) a model was
    trained in, from the ``env_wrapper`` list ``coopmcl train`` stores in it (None if absent)."""
    for item in getattr(model, "coopmcl_wrappers", None) or []:
        path, kwargs = next(iter(item.items())) if isinstance(item, dict) else (item, {})
        if str(path).rsplit(".", 1)[-1] == class_name:
            return dict(kwargs or {})
    return None


def hold_steps(model: Any) -> int:
    """k of the ``coopmcl_env.wrappers.HoldAction`` the model was trained in (1 if none)."""
    options = trained_wrapper_options(model, "HoldAction")
    return 1 if options is None else int(options.get("steps", 2))


def _trained_record(path: Path) -> dict[str, Any]:
    """The attributes ``coopmcl train`` saved in a model zip, read without loading the model
    (empty for a file that is not such a zip)."""
    import json
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return {}
    return data if isinstance(data, dict) else {}


def trained_interface(path: Path) -> dict[str, Any]:
    """The action and observation config a model was trained in: what a floor's env takes on
    for the model to act in it (nothing for a model of the default interface). Models saved
    before the interface was recorded fall back to their env id's variant."""
    from coopmcl_env.registration import ENV_SPECS

    record = _trained_record(path)
    interface = record.get("coopmcl_interface")
    if isinstance(interface, dict):
        return interface
    env_id = record.get("coopmcl_env_id")
    if env_id not in ENV_SPECS:
        return {}
    variant = ENV_SPECS[env_id][1]
    return {key: variant[key] for key in ("action", "observation") if key in variant}


def load_model(path: Path) -> Any:
    """The SB3 PPO model in ``path``, on the CPU and one torch thread; a missing file or one that
    is not an SB3 PPO model is an error naming it."""
    import torch as th
    from stable_baselines3 import PPO

    # One decision is one tiny forward pass: a second OpenMP thread only spins against the
    # env (10x slower on a loaded 2-core machine, see train/train_ppo.py).
    th.set_num_threads(1)
    if not path.is_file():
        raise FileNotFoundError(f"PPO policy file {path} does not exist")
    try:
        return PPO.load(path, device="cpu")
    except Exception as exc:  # a zip that is not an SB3 model, or of an incompatible version
        raise ValueError(f"PPO policy file {path} cannot be loaded as an SB3 PPO model ({exc})") from exc


def acts_deterministically(model: Any, deterministic: bool | None) -> bool:
    """``deterministic`` if given, else as the model was trained to act (``coopmcl train --stochastic``)."""
    return bool(getattr(model, "coopmcl_deterministic", True) if deterministic is None else deterministic)


def seed_sampling(deterministic: bool, seed: int | None) -> None:
    """Seed torch's generator for a policy that samples its actions, so an episode repeats."""
    if not deterministic and seed is not None:
        import torch as th

        th.manual_seed(seed)


class PPOPolicy(Policy):
    """A trained SB3 PPO model; deterministic (the distribution's mode) unless asked otherwise.

    Args:
        env: the env the policy will drive (its spaces are checked against the model's).
        path: the model zip (default: :func:`shipped_model`).
        deterministic: act by the mode of the action distribution or sample it (then seeded by
            :meth:`reset`, through torch's generator); default: as the model was trained to act
            (``coopmcl train --stochastic``).
    """

    name: ClassVar[str] = "ppo"
    uses_robot_state: ClassVar[bool] = False

    def __init__(self, env: gym.Env, path: str | Path | None = None, deterministic: bool | None = None) -> None:
        super().__init__()
        self.path = Path(path) if path is not None else shipped_model(env)
        self.model = load_model(self.path)
        for key, want in (("observation", env.observation_space), ("action", env.action_space)):
            have = getattr(self.model, f"{key}_space")
            if have != want:
                raise ValueError(f"PPO policy {self.path}: its {key} space {have} is not the env's {want}")
        self.deterministic = acts_deterministically(self.model, deterministic)
        self.hold_steps = hold_steps(self.model)
        self._held: Any = None
        self._age = 0

    @classmethod
    def env_interface(cls, env_id: str, path: str | Path | None = None, **options: Any) -> dict[str, Any]:
        """The interface (action, observation) the model was trained in."""
        return trained_interface(Path(path) if path is not None else cls.default_model(env_id))

    @classmethod
    def default_model(cls, env_id: str) -> Path:
        return shipped_model(env_id)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._held, self._age = None, 0
        seed_sampling(self.deterministic, seed)

    def act(self, observation: Any, robot_state: Any = None) -> Any:
        # A model trained inside HoldAction(k) decides on every k-th step and holds in between.
        if self._held is None or self._age >= self.hold_steps:
            action, _ = self.model.predict(observation, deterministic=self.deterministic)
            self._held = int(action) if isinstance(self.model.action_space, gym.spaces.Discrete) else action
            self._age = 0
        self._age += 1
        return self._held

    def info(self) -> dict[str, Any]:
        return {"model": str(self.path)}


class CurriculumPPOPolicy(PPOPolicy):
    """The Localize policy trained over many floors (``train/hyperparams/ppo_curriculum.yml``:
    the office and twelve procedural offices, :class:`coopmcl_env.wrappers.MapCurriculum`)."""

    name: ClassVar[str] = "ppo-curriculum"

    def __init__(self, env: gym.Env, path: str | Path | None = None, deterministic: bool | None = None) -> None:
        super().__init__(env, path if path is not None else CURRICULUM_MODEL, deterministic)

    @classmethod
    def default_model(cls, env_id: str) -> Path:
        return CURRICULUM_MODEL


register_policy("ppo", PPOPolicy)
register_policy(CurriculumPPOPolicy.name, CurriculumPPOPolicy)
