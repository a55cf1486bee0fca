"""The configuration framework of the coopmcl environments (HighwayEnv's ``default_config()``).

An env's config is its class's :meth:`default_config` merged with a registered variant's config
and then the user's ``config=``, checked once at construction: an unknown key is refused with the
closest valid key suggested (HighwayEnv users' most common complaint is a config change that
silently did not apply), and a value of the wrong type or out of range is refused naming the key.
"""

from __future__ import annotations

import copy
import difflib
import math
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np

from coopmcl_env.envs.actions import action_defaults
from coopmcl_env.envs.observations import observation_defaults

#: Keys whose value is a free-form dict checked elsewhere (``filter`` by ``MCLConfig.from_dict``,
#: ``world.faults`` by ``FaultConfig.from_dict``), merged key by key over the defaults' (or a
#: variant's) dict.
_FREE_FORM = frozenset({"filter", "faults"})
#: Keys whose default is ``None`` and the types they accept otherwise.
_NULLABLE: dict[str, tuple[type, ...]] = {
    "scenario": (str,),
    "cameras.ids": (list, tuple),
    "cameras.cache_dir": (str,),
    "cameras.calibration_dir": (str,),
    "start.pose": (list, tuple),
    "calibration.camera": (str,),
    "filter_seed": (int,),
}


# ---------------------------------------------------------------------- configuration
def base_default_config() -> dict[str, Any]:
    """The configuration every coopmcl environment shares (see :class:`CoopMCLEnv`)."""
    return {
        "map": "office",
        "scenario": None,
        "scenario_seed": 0,
        "n_cameras": 2,
        "dt": 0.1,
        "action_repeat": 1,
        "time_limit": 60.0,
        "particles": 400,
        "laser_beams": 60,
        "range_sensor": {"fov_deg": 180.0, "range_m": 8.0, "rays": 181},
        "filter": {},
        "filter_seed": None,
        "world": {"people": True, "occluders": False, "lighting_sigma": 0.08, "faults": {}},
        "cameras": {
            "enabled": True,
            "ids": None,
            "mode": "geometric",
            "positive": True,
            "negative": True,
            "occlusion": True,
            "max_cameras": 2,
            "calibration_dir": None,
            "calibration_seed": 0,
            "cache_dir": None,
        },
        "action": action_defaults(),
        "observation": observation_defaults(),
        "reward": {"entropy": 1.0, "step_cost": 0.0, "collision": 1.0, "success": 0.0},
        "success": {"position_m": 0.5, "heading_deg": 30.0, "spread_m": 0.5},
        "start": {"pose": None},
        "render": {"pixels_per_metre": 30, "camera_insets": True},
    }


def overlay_config(base: Mapping[str, Any] | None, overlay: Mapping[str, Any] | None) -> dict[str, Any]:
    """A new config: ``base`` with ``overlay``'s keys set over it, nested sections key by key (a
    floor's config under a user's override, a policy's interface over a floor's). Unchecked:
    the env checks the result when it is built."""
    out = copy.deepcopy(dict(base or {}))
    for key, value in (overlay or {}).items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = overlay_config(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _dotted_keys(tree: Mapping[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key, value in tree.items():
        path = f"{prefix}{key}"
        out.append(path)
        if isinstance(value, Mapping) and key not in _FREE_FORM:
            out.extend(_dotted_keys(value, f"{path}."))
    return out


def _suggestion(key: str, level: Mapping[str, Any], root: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(key, list(level), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    # A key given at the wrong level ("positive" for "cameras.positive"), or a typo of one.
    paths = _dotted_keys(root)
    leaves = {p.rsplit(".", 1)[-1]: p for p in paths}
    close = difflib.get_close_matches(key, list(leaves), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {leaves[close[0]]!r}?"
    return f"; valid keys here: {sorted(level)}"


def merge_config(
    base: Mapping[str, Any],
    user: Mapping[str, Any] | None,
    schema: Mapping[str, Any] | None = None,
    where: str = "",
    root: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``base`` overridden by ``user``, recursively; unknown keys and wrong types refused.

    ``schema`` (default: ``base``) holds the defaults the types are checked against: a value must
    have its default's type (an int is accepted for a float, a list or tuple for a list); keys
    whose default is ``None`` accept the types in ``_NULLABLE``.
    """
    schema = base if schema is None else schema
    root = schema if root is None else root
    out = copy.deepcopy(dict(base))
    if user is None:
        return out
    if not isinstance(user, Mapping):
        raise ValueError(f"config{'.' + where if where else ''} must be a dict, got {type(user).__name__}")
    for key, value in user.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in schema:
            raise ValueError(f"unknown config key {name!r}{_suggestion(str(key), schema, root)}")
        default = schema[key]
        if isinstance(default, Mapping) and key not in _FREE_FORM:
            out[key] = merge_config(base[key], value, default, name, root)
        elif key in _FREE_FORM:
            # checked elsewhere, key by key over the base's: a user's {"alpha1": 0.1} keeps
            # what a default or variant set there (CoopMCL-Calibrate-v0's recovery: False)
            out[key] = {**out[key], **copy.deepcopy(dict(_checked_value(name, value, default)))}
        else:
            out[key] = _checked_value(name, value, default)
    return out


def _checked_value(name: str, value: Any, default: Any) -> Any:
    def fail(expected: str) -> ValueError:
        return ValueError(f"config key {name!r} must be {expected}, got {value!r}")

    if default is None:
        allowed = _NULLABLE.get(name)
        if value is None:
            return None
        if allowed is not None and not isinstance(value, allowed):
            raise fail(f"None or {' / '.join(t.__name__ for t in allowed)}")
        return list(value) if isinstance(value, tuple) else value
    if isinstance(default, bool):
        if not isinstance(value, (bool, np.bool_)):
            raise fail("True or False")
        return bool(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise fail("an integer")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
            raise fail("a finite number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise fail("a string")
        return value
    if isinstance(default, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            raise fail("a list")
        return copy.deepcopy(list(value))
    if isinstance(default, Mapping):
        if not isinstance(value, Mapping):
            raise fail("a dict")
        return copy.deepcopy(dict(value))
    return value


def require_positive(cfg: Mapping[str, Any], dotted: str, integer: bool = False, minimum: float = 0.0) -> None:
    value: Any = cfg
    for part in dotted.split("."):
        value = value[part]
    if not value > minimum:
        kind = "an integer" if integer else "a number"
        raise ValueError(f"config key {dotted!r} must be {kind} > {minimum}, got {value!r}")

