"""PPO hyper-parameter files in rl-zoo3's format: read, checked, turned into PPO's arguments.

A file maps env ids to a hyper-parameter dict (``train/hyperparams/ppo.yml`` is the project's).
Of an entry's keys, rl-zoo3's own are interpreted here as rl-zoo3 does —

* ``n_envs``, ``n_timesteps``;
* ``policy``: an SB3 alias (``MultiInputPolicy``) or an import path (``agents.features.BeliefPolicy``);
* ``policy_kwargs``: a Python expression string (``"dict(net_arch=[64])"``), *parsed*, never
  run: literals (numbers, strings, booleans, ``None``, lists, tuples, dicts), ``dict(key=value,
  …)`` and the activation classes ``nn.<Name>`` / ``th.nn.<Name>`` of :data:`ACTIVATIONS`;
* ``env_wrapper``: an import path or a list of them, each optionally ``{path: kwargs}``;
* ``env_kwargs``: the keyword arguments of ``gym.make``, of which a coopmcl env takes one,
  ``config`` (the interface a recipe trains through, e.g. the ``"hypotheses"`` observation its
  MLP is sized for); ``coopmcl train --config`` is merged over it, section by section;
* ``learning_rate`` / ``clip_range`` as ``"lin_X"``: linear decay from X to 0;

— and every other key must be an argument of ``stable_baselines3.PPO``. Anything else (a typo, a
key of another algorithm, rl-zoo3 keys this project does not support) is refused with the file,
the env id and the closest valid key, instead of being dropped or crashing PPO later.
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from filters.yaml_file import read_yaml

#: The project's hyper-parameter file.
DEFAULT_HYPERPARAMS = Path(__file__).with_name("hyperparams") / "ppo.yml"

#: rl-zoo3's keys that this project interprets (the others rl-zoo3 knows are refused, by name).
ZOO_KEYS = frozenset({"n_envs", "n_timesteps", "policy", "policy_kwargs", "env_wrapper", "env_kwargs"})
UNSUPPORTED_ZOO_KEYS = frozenset({"normalize", "frame_stack", "callback", "vec_env_wrapper", "monitor_kwargs"})
#: PPO arguments the trainer sets itself.
RESERVED_PPO_ARGS = frozenset({"self", "env", "seed", "verbose", "tensorboard_log", "device", "_init_setup_model"})
SCHEDULED = ("learning_rate", "clip_range", "clip_range_vf")


class HyperparameterError(ValueError):
    """A hyper-parameter file that cannot be used; the message names the file, env id and key."""


@dataclass
class TrainingSpec:
    """What a hyper-parameter entry means, ready for ``PPO(policy, env, **ppo_kwargs)``."""

    env_id: str
    source: Path
    n_envs: int
    n_timesteps: int
    policy: Any
    ppo_kwargs: dict[str, Any]
    env_wrappers: list[tuple[type, dict[str, Any]]] = field(default_factory=list)
    raw: dict[str, Any] = field(default_factory=dict)
    #: The env config the recipe trains with (``env_kwargs: {config: ...}``; empty: the variant's own).
    env_config: dict[str, Any] = field(default_factory=dict)

    def config(self, overlay: dict[str, Any] | None) -> dict[str, Any] | None:
        """The env config of a run: the recipe's, with ``overlay`` (``--config``) over it."""
        from coopmcl_env.envs.config import overlay_config

        if not self.env_config:
            return overlay
        return overlay_config(self.env_config, overlay)

    def wrap(self, env: Any) -> Any:
        """``env`` inside the entry's wrappers, innermost first."""
        for cls, kwargs in self.env_wrappers:
            env = cls(env, **kwargs)
        return env


def ppo_arguments() -> frozenset[str]:
    """The keyword arguments of ``stable_baselines3.PPO`` a hyper-parameter file may set."""
    from stable_baselines3 import PPO

    return frozenset(inspect.signature(PPO.__init__).parameters) - RESERVED_PPO_ARGS - {"policy"}


def linear_schedule(initial: float) -> Callable[[float], float]:
    """SB3 schedule from ``initial`` (progress 1) down to 0 (progress 0)."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def import_object(path: str, what: str) -> Any:
    """The object at ``module.attr`` (a clear error naming ``what`` if it does not import)."""
    module_name, _, attr = path.rpartition(".")
    if not module_name:
        raise HyperparameterError(f"{what}: {path!r} is not an import path like 'package.module.Name'")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise HyperparameterError(f"{what}: cannot import {path!r} ({exc})") from exc


def load_hyperparams(env_id: str, path: str | Path | None = None) -> TrainingSpec:
    """The checked entry for ``env_id`` of the hyper-parameter file ``path`` (default: the project's)."""
    source = Path(path) if path is not None else DEFAULT_HYPERPARAMS
    document = read_yaml(source, HyperparameterError, "hyper-parameter file")
    if not isinstance(document, dict):
        raise HyperparameterError(f"{source}: expected a mapping of env ids to hyper-parameters")
    bare_id = env_id.split(":", 1)[-1]
    if bare_id not in document:
        entries = ", ".join(map(str, document))
        raise HyperparameterError(f"{source}: no entry for env id {bare_id!r}; entries: {entries}")
    entry = document[bare_id]
    where = f"{source} [{bare_id}]"
    if not isinstance(entry, dict):
        raise HyperparameterError(f"{where}: expected a mapping of hyper-parameters, got {type(entry).__name__}")
    return _interpret(bare_id, source, where, dict(entry))


def _interpret(env_id: str, source: Path, where: str, entry: dict[str, Any]) -> TrainingSpec:
    valid_ppo = ppo_arguments()
    for key in entry:
        if key in UNSUPPORTED_ZOO_KEYS:
            raise HyperparameterError(f"{where}: rl-zoo3 key {key!r} is not supported by coopmcl train")
        if key not in ZOO_KEYS and key not in valid_ppo:
            close = difflib.get_close_matches(str(key), sorted(ZOO_KEYS | valid_ppo), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise HyperparameterError(f"{where}: unknown key {key!r}{hint}")
    raw = dict(entry)
    n_envs = entry.pop("n_envs", 1)
    if not isinstance(n_envs, int) or isinstance(n_envs, bool) or n_envs < 1:
        raise HyperparameterError(f"{where}: n_envs must be an integer >= 1, got {n_envs!r}")
    if "n_timesteps" not in entry:
        raise HyperparameterError(f"{where}: n_timesteps is required")
    n_timesteps = entry.pop("n_timesteps")
    if not isinstance(n_timesteps, (int, float)) or isinstance(n_timesteps, bool) or n_timesteps < 1:
        raise HyperparameterError(f"{where}: n_timesteps must be a number >= 1, got {n_timesteps!r}")
    policy = entry.pop("policy", "MultiInputPolicy")
    if not isinstance(policy, str):
        raise HyperparameterError(f"{where}: policy must be a string, got {policy!r}")
    if "." in policy:
        policy = import_object(policy, f"{where}: policy")
    policy_kwargs = entry.pop("policy_kwargs", None)
    if isinstance(policy_kwargs, str):
        policy_kwargs = _eval_policy_kwargs(policy_kwargs, where)
    if policy_kwargs is not None:
        if not isinstance(policy_kwargs, dict):
            raise HyperparameterError(f"{where}: policy_kwargs must be a dict, got {policy_kwargs!r}")
        entry["policy_kwargs"] = policy_kwargs
    wrappers = _wrappers(entry.pop("env_wrapper", None), where)
    env_config = _env_config(entry.pop("env_kwargs", None), where)
    for key in SCHEDULED:
        value = entry.get(key)
        if isinstance(value, str):
            kind, _, number = value.partition("_")
            try:
                initial = float(number)
            except ValueError:
                initial = None
            if kind != "lin" or initial is None:
                raise HyperparameterError(f"{where}: {key} {value!r} must be a number or 'lin_<number>'")
            entry[key] = linear_schedule(initial)
    _check_types(entry, where)
    return TrainingSpec(env_id, source, n_envs, int(n_timesteps), policy, entry, wrappers, raw, env_config)


def _env_config(env_kwargs: Any, where: str) -> dict[str, Any]:
    """The ``config`` of an entry's ``env_kwargs`` (checked against the env when a run builds it)."""
    if env_kwargs is None:
        return {}
    if not isinstance(env_kwargs, dict):
        raise HyperparameterError(f"{where}: env_kwargs must be a mapping like {{config: {{...}}}}, got {env_kwargs!r}")
    other = sorted(set(env_kwargs) - {"config"})
    if other:
        raise HyperparameterError(f"{where}: env_kwargs may set only 'config' (a coopmcl env's one keyword), "
                                  f"got {other}")
    config = env_kwargs.get("config") or {}
    if not isinstance(config, dict):
        raise HyperparameterError(f"{where}: env_kwargs.config must be a mapping, got {config!r}")
    return config


def _check_types(ppo_kwargs: dict[str, Any], where: str) -> None:
    """Each PPO argument of the entry is of the type ``stable_baselines3.PPO`` declares for it
    (``n_steps: "lots"`` is refused here, by key, not by a traceback inside PPO)."""
    from stable_baselines3 import PPO

    parameters = inspect.signature(PPO.__init__).parameters
    for key, value in ppo_kwargs.items():
        annotation = parameters[key].annotation if key in parameters else inspect.Parameter.empty
        expected = _type_description(annotation)
        if expected is not None and not _matches(value, annotation):
            raise HyperparameterError(f"{where}: {key} must be {expected}, got {value!r} ({type(value).__name__})")


def _alternatives(annotation: Any) -> tuple[Any, ...]:
    import types
    import typing

    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _matches(value: Any, annotation: Any) -> bool:
    """Whether ``value`` fits ``annotation`` (a union of the plain types PPO's arguments use;
    an annotation this does not understand accepts anything)."""
    import collections.abc
    import typing

    for option in _alternatives(annotation):
        origin = typing.get_origin(option) or option
        if option is type(None) and value is None:
            return True
        if option is bool and isinstance(value, bool):
            return True
        if option is int and isinstance(value, int) and not isinstance(value, bool):
            return True
        if option is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if option is str and isinstance(value, str):
            return True
        if origin is dict and isinstance(value, dict):
            return True
        if origin is collections.abc.Callable and callable(value):
            return True
        if origin is type and isinstance(value, type):
            return True
        if option not in (type(None), bool, int, float, str) and origin not in (dict, collections.abc.Callable, type):
            return True  # an annotation not checked here
    return False


def _type_description(annotation: Any) -> str | None:
    """How a hyper-parameter file spells a value of ``annotation`` (None: not checked)."""
    import collections.abc
    import typing

    if annotation is inspect.Parameter.empty:
        return None
    words = {type(None): "null", bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    described = []
    for option in _alternatives(annotation):
        origin = typing.get_origin(option) or option
        if option in words:
            described.append(words[option])
        elif origin is dict:
            described.append("a mapping")
        elif origin is collections.abc.Callable:
            described.append("'lin_<number>'")
        elif origin is type:
            described.append("a class")
        else:
            return None
    return " or ".join(described)


#: The torch activation classes a ``policy_kwargs`` string may name (``nn.ReLU``, ``th.nn.Tanh``).
ACTIVATIONS = frozenset({"ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Identity"})


def _eval_policy_kwargs(text: str, where: str) -> Any:
    """The value of a ``policy_kwargs`` string, parsed from its syntax tree: a file of
    hyper-parameters is data, so nothing in it is executed."""
    import ast

    try:
        tree = ast.parse(text, mode="eval")
        return _policy_kwargs_value(tree.body)
    except (SyntaxError, ValueError) as exc:
        raise HyperparameterError(f"{where}: policy_kwargs {text!r} does not evaluate ({exc})") from exc


def _policy_kwargs_value(node: Any) -> Any:
    import ast

    from torch import nn

    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant):
        return -_policy_kwargs_value(node.operand)
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_policy_kwargs_value(item) for item in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict) and all(key is not None for key in node.keys):
        return {_policy_kwargs_value(k): _policy_kwargs_value(v) for k, v in zip(node.keys, node.values, strict=True)}
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
        if any(k.arg is None for k in node.keywords):
            raise ValueError("dict(**...) is not allowed")
        return {k.arg: _policy_kwargs_value(k.value) for k in node.keywords}
    if isinstance(node, ast.Attribute) and ast.unparse(node.value) in ("nn", "th.nn", "torch.nn"):
        if node.attr not in ACTIVATIONS:
            raise ValueError(f"nn.{node.attr} is not one of the allowed activations {sorted(ACTIVATIONS)}")
        return getattr(nn, node.attr)
    raise ValueError(
        f"{ast.unparse(node)!r} is not allowed: only literals, dict(...) and nn.<activation> (nothing is executed)"
    )


def _wrappers(value: Any, where: str) -> list[tuple[type, dict[str, Any]]]:
    if value is None:
        return []
    items = value if isinstance(value, list) else [value]
    out: list[tuple[type, dict[str, Any]]] = []
    for item in items:
        if isinstance(item, str):
            path, kwargs = item, {}
        elif isinstance(item, dict) and len(item) == 1:
            path, kwargs = next(iter(item.items()))
            kwargs = {} if kwargs is None else kwargs
        else:
            raise HyperparameterError(f"{where}: env_wrapper entries are 'path' or {{path: kwargs}}, got {item!r}")
        if not isinstance(kwargs, dict):
            raise HyperparameterError(f"{where}: env_wrapper {path!r} kwargs must be a mapping, got {kwargs!r}")
        cls = import_object(path, f"{where}: env_wrapper")
        accepted = inspect.signature(cls).parameters
        for key in kwargs:
            if key not in accepted:
                raise HyperparameterError(
                    f"{where}: env_wrapper {path!r} has no argument {key!r}; it takes {', '.join(list(accepted)[1:])}"
                )
        out.append((cls, dict(kwargs)))
    return out
