"""Checks of settings values for the configuration dataclasses: a refused value raises a
``ValueError`` that names the setting (``owner.field``), what was expected and the value, so a
wrong config says what to fix instead of failing later inside a kernel.

A settings class states its rules once, above its fields, with :func:`validated` placed *under*
``@dataclass`` (so that the ``__init__`` the dataclass generates calls the ``__post_init__`` that
:func:`validated` installs)::

    @dataclass(frozen=True)
    @validated(
        integer_at_least("n_beams", minimum=2),
        positive("max_range", "rate_hz"),
        probability("p_short", "p_rand"),
        together("p_short", "p_rand", expected="p_short + p_rand <= 1",
                 ok=lambda laser: laser.p_short + laser.p_rand <= 1.0),
        owner="laser",
    )
    class SensorConfig:
        n_beams: int = 181
        ...

The rules run in the order given, each over its fields in the order named; the first refused
value raises. A field rule's message reads ``laser.n_beams must be an integer >= 2, got 1``; a
cross-field rule's (:func:`together`, :func:`at_most`) ``laser: need p_short + p_rand <= 1, got
p_short=0.6, p_rand=0.5``.

:func:`real` and the rules built on it (:func:`positive`, :func:`finite`, :func:`probability`)
and :func:`integer_at_least` refuse bools and anything but finite real numbers before their test;
:func:`plain`, :func:`not_below` and :func:`one_of` test the value as it comes. :func:`check_real`
and :func:`check_positive` are the same tests for a ``__post_init__`` written by hand.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, is_dataclass
from numbers import Integral, Real
from typing import Any, TypeGuard, TypeVar

__all__ = [
    "Rule",
    "at_most",
    "check_positive",
    "check_real",
    "finite",
    "integer_at_least",
    "not_below",
    "one_of",
    "plain",
    "positive",
    "probability",
    "real",
    "together",
    "validated",
]

SettingsClass = TypeVar("SettingsClass", bound=type)


def _is_finite_real(value: object) -> TypeGuard[Real]:
    return not isinstance(value, bool) and isinstance(value, Real) and math.isfinite(value)


def check_real(owner: str, name: str, value: object, expected: str, ok: Callable[[float], bool]) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite real number (not a bool) for which ``ok``
    holds; ``expected`` says in words what ``ok`` asks (e.g. ``"a probability in [0, 1]"``)."""
    if not (_is_finite_real(value) and ok(float(value))):
        raise ValueError(f"{owner}.{name} must be {expected}, got {value!r}")


def check_positive(settings: object, names: tuple[str, ...], owner: str | None = None) -> None:
    """Raise ``ValueError`` unless each field ``names`` of ``settings`` is a finite number > 0;
    the message names ``owner`` (default: the class of ``settings``), the field and the value."""
    owner = type(settings).__name__ if owner is None else owner
    for name in names:
        check_real(owner, name, getattr(settings, name), "a finite number > 0", lambda v: v > 0.0)


@dataclass(frozen=True)
class Rule:
    """``ok`` must hold for each field ``names`` (called with the field's value), or, for a rule
    made by :func:`together`, for the settings as a whole (called with the settings object);
    ``expected`` says in words what ``ok`` asks."""

    names: tuple[str, ...]
    expected: str
    ok: Callable[[Any], bool]
    across: bool = False

    def check(self, settings: object, owner: str) -> None:
        """Raise ``ValueError`` naming ``owner``, the field(s), ``expected`` and the value(s) if
        ``settings`` breaks this rule."""
        if self.across:
            if not self.ok(settings):
                got = ", ".join(f"{name}={getattr(settings, name)!r}" for name in self.names)
                raise ValueError(f"{owner}: need {self.expected}, got {got}")
            return
        for name in self.names:
            value = getattr(settings, name)
            if not self.ok(value):
                raise ValueError(f"{owner}.{name} must be {self.expected}, got {value!r}")


def real(*names: str, expected: str, ok: Callable[[float], bool]) -> Rule:
    """Each field is a finite real number (not a bool) for which ``ok`` holds."""
    return Rule(names, expected, lambda value: _is_finite_real(value) and ok(float(value)))


def positive(*names: str, expected: str = "a finite number > 0") -> Rule:
    """Each field is a finite real number > 0."""
    return real(*names, expected=expected, ok=lambda v: v > 0.0)


def finite(*names: str, expected: str = "a finite number") -> Rule:
    """Each field is a finite real number."""
    return real(*names, expected=expected, ok=lambda v: True)


def probability(*names: str) -> Rule:
    """Each field is a finite real number in [0, 1]."""
    return real(*names, expected="a probability in [0, 1]", ok=lambda v: 0.0 <= v <= 1.0)


def integer_at_least(*names: str, minimum: int) -> Rule:
    """Each field is an integer (not a bool) >= ``minimum``."""
    return Rule(
        names,
        f"an integer >= {minimum}",
        lambda value: not isinstance(value, bool) and isinstance(value, Integral) and value >= minimum,
    )


def plain(*names: str, expected: str, ok: Callable[[Any], bool]) -> Rule:
    """Each field's value, as it comes (no type check), satisfies ``ok``."""
    return Rule(names, expected, ok)


def not_below(*names: str, minimum: float) -> Rule:
    """No field's value is below ``minimum``: a plain comparison, so NaN, below nothing, passes."""
    return Rule(names, f">= {minimum:g}", lambda value: not value < minimum)


def one_of(*names: str, choices: tuple[object, ...]) -> Rule:
    """Each field's value is one of ``choices``."""
    return Rule(names, f"one of {choices}", lambda value: value in choices)


def together(*names: str, expected: str, ok: Callable[[Any], bool]) -> Rule:
    """A rule across fields: ``ok(settings)`` holds; the message shows the fields ``names``."""
    return Rule(names, expected, ok, across=True)


def at_most(name: str, limit: str) -> Rule:
    """A rule across fields: field ``name`` is not above field ``limit``."""
    return together(name, limit, expected=f"{name} <= {limit}", ok=lambda s: getattr(s, name) <= getattr(s, limit))


def validated(*rules: Rule, owner: str | None = None) -> Callable[[SettingsClass], SettingsClass]:
    """Class decorator, placed under ``@dataclass``: installs a ``__post_init__`` that applies
    ``rules`` in order; messages name ``owner`` (default: the class's name). A rule naming a field
    the class does not declare is a ``TypeError`` when the class is defined."""

    def install(cls: SettingsClass) -> SettingsClass:
        if is_dataclass(cls) or "__post_init__" in vars(cls):
            raise TypeError(f"@validated goes under @dataclass, on a class without __post_init__: {cls.__name__}")
        declared = {name for klass in cls.__mro__ for name in vars(klass).get("__annotations__", {})}
        unknown = [name for rule in rules for name in rule.names if name not in declared]
        if unknown:
            raise TypeError(f"{cls.__name__}: rules name undeclared fields {unknown}")
        label = cls.__name__ if owner is None else owner

        def __post_init__(self: object) -> None:  # noqa: N807 (the name dataclasses call)
            for rule in rules:
                rule.check(self, label)

        __post_init__.__qualname__ = f"{cls.__qualname__}.__post_init__"
        cls.__post_init__ = __post_init__  # type: ignore[attr-defined]
        return cls

    return install
