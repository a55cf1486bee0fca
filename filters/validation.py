"""Checks of settings values for the configuration dataclasses: a refused value raises a
``ValueError`` that names the setting (``owner.field``) and the value, so a wrong config says what
to fix instead of failing later inside a kernel."""

from __future__ import annotations

import math
from collections.abc import Callable
from numbers import Real


def check_real(owner: str, name: str, value: object, expected: str, ok: Callable[[float], bool]) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite real number (not a bool) for which ``ok``
    holds; ``expected`` says in words what ``ok`` asks (e.g. ``"a probability in [0, 1]"``)."""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or not ok(float(value)):
        raise ValueError(f"{owner}.{name} must be {expected}, got {value!r}")


def check_positive(settings: object, names: tuple[str, ...], owner: str | None = None) -> None:
    """Raise ``ValueError`` unless each field ``names`` of ``settings`` is a finite number > 0;
    the message names ``owner`` (default: the class of ``settings``), the field and the value."""
    owner = type(settings).__name__ if owner is None else owner
    for name in names:
        check_real(owner, name, getattr(settings, name), "a finite number > 0", lambda v: v > 0.0)
