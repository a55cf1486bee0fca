"""Learned policies: a PPO model (stable-baselines3 zip) behind the common :class:`~agents.base.Policy`.

``coopmcl evaluate --policy ppo`` loads the policy shipped for the env's task
(:data:`SHIPPED`, in ``agents/policies/``; how each was trained is in that folder's README), or
the model given with ``--ppo-model PATH``; ``--policy ppo-curriculum`` the Localize policy trained
over many floors (:data:`CURRICULUM_MODEL`). The model sees only the Gym observation
(``uses_robot_state = False``), like a deployed policy. Loading checks that the model's
observation and action spaces are the env's, so that a Calibrate model cannot silently drive
Localize, nor a model of another raster size a resized env; and that a shipped model's bytes
match its SHA-256 in ``agents/policies/SHA256SUMS`` (:func:`check_model_file`), so that a
damaged or swapped zip is refused by name. After replacing a shipped zip, regenerate that
manifest with ``python -m agents.ppo --write-manifest``.
"""

from __future__ import annotations

import argparse
import hashlib
import zipfile
import zlib
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym

from agents.base import Policy, register_policy

POLICY_DIR = Path(__file__).with_name("policies")
#: The shipped models' SHA-256 checksums, in ``sha256sum``'s format (``sha256sum -c`` reads it).
MANIFEST_NAME = "SHA256SUMS"
#: env id prefix → the shipped model for it (first match: the depth camera variant has its own, the
#: other Localize variants share the Localize policy).
SHIPPED: dict[str, Path] = {
    "CoopMCL-Localize-Depth": POLICY_DIR / "ppo_depth_localize.zip",
    "CoopMCL-Localize": POLICY_DIR / "ppo_localize.zip",
    "CoopMCL-Calibrate": POLICY_DIR / "ppo_calibrate.zip",
}


#: ``--policy ppo-curriculum``: the Localize policy trained on the map curriculum.
CURRICULUM_MODEL = POLICY_DIR / "ppo_curriculum_localize.zip"


def shipped_model(env: gym.Env) -> Path:
    """The shipped model for ``env``'s id (a ``ValueError`` naming the id if there is none)."""
    env_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    return shipped_model_for(env_id)


def shipped_model_for(env_id: str) -> Path:
    """The shipped model for the env id ``env_id`` (a ``ValueError`` naming it if there is none)."""
    env_id = env_id.split(":", 1)[-1]
    for prefix, path in SHIPPED.items():
        if env_id.startswith(prefix):
            return path
    raise ValueError(f"no shipped PPO policy for env {env_id!r}; pass a model file (--ppo-model PATH)")


# ---------------------------------------------------------------------- checksums
_REGENERATE = f"regenerate the manifest with: python -m agents.ppo --write-manifest ({MANIFEST_NAME})"


def file_sha256(path: Path) -> str:
    with open(path, "rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()


def read_manifest(folder: Path | None = None) -> dict[str, str]:
    """The checksums of ``folder``'s manifest (default :data:`POLICY_DIR`), by file name; a
    malformed line is a ``ValueError`` naming the manifest and the line."""
    manifest = (folder or POLICY_DIR) / MANIFEST_NAME
    sums: dict[str, str] = {}
    for number, line in enumerate(manifest.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        digest, _, name = line.partition("  ")
        if len(digest) != 64 or not name or any(c not in "0123456789abcdef" for c in digest):
            raise ValueError(f"{manifest}:{number}: expected '<sha256 hex>  <file name>', got {line!r}")
        sums[name.lstrip("*")] = digest
    return sums


def write_manifest(folder: Path | None = None) -> Path:
    """(Re)write ``folder``'s manifest (default :data:`POLICY_DIR`) from the ``*.zip`` files in it."""
    folder = folder or POLICY_DIR
    lines = [f"{file_sha256(path)}  {path.name}\n" for path in sorted(folder.glob("*.zip"))]
    manifest = folder / MANIFEST_NAME
    manifest.write_text("".join(lines), encoding="utf-8")
    return manifest


def check_model_file(path: Path) -> None:
    """Refuse, by a ``ValueError`` naming it, a model file that cannot be an intact SB3 model: a
    shipped one (in :data:`POLICY_DIR`) whose SHA-256 is not the manifest's, and any zip that is
    truncated, corrupt (a member fails its CRC) or holds no SB3 ``data`` member."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"PPO policy file {path} does not exist")
    if path.resolve().parent == POLICY_DIR.resolve():
        manifest = POLICY_DIR / MANIFEST_NAME
        try:
            expected = read_manifest().get(path.name)
        except OSError as exc:
            raise ValueError(f"PPO policy file {path}: its manifest {manifest} cannot be read ({exc})") from None
        if expected is None:
            raise ValueError(f"PPO policy file {path} is not listed in {manifest}; {_REGENERATE}")
        actual = file_sha256(path)
        if actual != expected:
            raise ValueError(
                f"PPO policy file {path}: its SHA-256 checksum differs from the one in {manifest} "
                f"({actual[:16]}… against {expected[:16]}…): the file is damaged or was replaced; "
                f"if it was replaced on purpose, {_REGENERATE}"
            )
    try:
        with zipfile.ZipFile(path) as archive:
            bad_member = archive.testzip()
            names = archive.namelist()
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
        raise ValueError(f"PPO policy file {path} is not a readable zip (truncated or damaged: {exc})") from None
    if bad_member is not None:
        raise ValueError(f"PPO policy file {path} is damaged: its member {bad_member!r} fails its CRC check")
    if "data" not in names:
        raise ValueError(f"PPO policy file {path} is a zip but not an SB3 model (no 'data' member)")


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
    """The action and observation config a model was trained in (``coopmcl_interface``, which
    ``coopmcl train`` records): what a floor's env takes on for the model to act in it; nothing
    for a model of the default interface or one without the record."""
    interface = _trained_record(path).get("coopmcl_interface")
    return interface if isinstance(interface, dict) else {}


def load_model(path: Path) -> Any:
    """The SB3 PPO model in ``path``, on the CPU and one torch thread; a missing, damaged or
    truncated file, a shipped one that fails its checksum (:func:`check_model_file`) or one that
    is not an SB3 PPO model is an error naming it."""
    import torch as th
    from stable_baselines3 import PPO

    # One decision is one tiny forward pass: a second OpenMP thread only spins against the
    # env (10x slower on a loaded 2-core machine, see train/train_ppo.py).
    th.set_num_threads(1)
    path = Path(path)
    check_model_file(path)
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

    @classmethod
    def model_path(cls, env_id: str) -> Path:
        """The model this policy loads for ``env_id`` when no path is given."""
        return shipped_model_for(env_id)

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
        return trained_interface(Path(path) if path is not None else cls.model_path(env_id))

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

    @classmethod
    def model_path(cls, env_id: str) -> Path:
        return CURRICULUM_MODEL

    def __init__(self, env: gym.Env, path: str | Path | None = None, deterministic: bool | None = None) -> None:
        super().__init__(env, path if path is not None else CURRICULUM_MODEL, deterministic)


register_policy("ppo", PPOPolicy)
register_policy(CurriculumPPOPolicy.name, CurriculumPPOPolicy)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="The shipped PPO policies' checksum manifest.")
    parser.add_argument("--write-manifest", action="store_true",
                        help=f"rewrite {POLICY_DIR / MANIFEST_NAME} from the zips in that folder")
    args = parser.parse_args(argv)
    if args.write_manifest:
        print(f"wrote {write_manifest()}")
        return 0
    recorded = read_manifest()
    bad = [name for name, digest in recorded.items()
           if not (POLICY_DIR / name).is_file() or file_sha256(POLICY_DIR / name) != digest]
    unlisted = sorted(p.name for p in POLICY_DIR.glob("*.zip") if p.name not in recorded)
    for name in bad:
        print(f"{POLICY_DIR / name}: missing or its checksum differs from {MANIFEST_NAME}")
    for name in unlisted:
        print(f"{POLICY_DIR / name}: not listed in {MANIFEST_NAME}")
    if not bad and not unlisted:
        print(f"{len(recorded)} shipped policies match {POLICY_DIR / MANIFEST_NAME}")
    return 1 if bad or unlisted else 0


if __name__ == "__main__":
    raise SystemExit(main())
