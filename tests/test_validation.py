"""The declarative settings rules of filters.validation: order, messages, and misuse caught early."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from filters.validation import at_most, integer_at_least, not_below, positive, together, validated


@dataclass(frozen=True)
@validated(
    integer_at_least("count", minimum=1),
    positive("low", "high"),
    at_most("low", "high"),
    not_below("scale", minimum=0),
    together("low", "count", expected="low * count < 10", ok=lambda s: s.low * s.count < 10.0),
    owner="demo",
)
class _Demo:
    count: int = 3
    low: float = 1.0
    high: float = 2.0
    scale: float = 1.0


def test_the_first_broken_rule_in_the_order_given_is_reported():
    _Demo()
    with pytest.raises(ValueError, match=r"^demo\.count must be an integer >= 1, got 0$"):
        _Demo(count=0, low=-1.0)
    with pytest.raises(ValueError, match=r"^demo\.low must be a finite number > 0, got -1\.0$"):
        _Demo(low=-1.0, high=-2.0)
    with pytest.raises(ValueError, match=r"^demo: need low <= high, got low=3\.0, high=2\.0$"):
        _Demo(low=3.0, scale=-1.0)
    with pytest.raises(ValueError, match=r"^demo: need low \* count < 10, got low=1\.0, count=20$"):
        _Demo(count=20)


def test_typed_rules_refuse_bools_and_comparisons_test_the_value_as_it_comes():
    with pytest.raises(ValueError, match=r"demo\.count"):
        _Demo(count=True)
    with pytest.raises(ValueError, match=r"demo\.high"):
        _Demo(high=float("inf"))
    with pytest.raises(ValueError, match=r"^demo\.scale must be >= 0, got -1$"):
        _Demo(scale=-1)
    assert _Demo(scale=True).scale is True
    assert math.isnan(_Demo(scale=float("nan")).scale)


def test_misplaced_decorator_and_unknown_fields_are_refused_when_the_class_is_defined():
    with pytest.raises(TypeError, match="under @dataclass"):

        @validated(positive("x"))
        @dataclass
        class _Above:
            x: float = 1.0

    with pytest.raises(TypeError, match=r"undeclared fields \['y'\]"):

        @dataclass
        @validated(positive("y"))
        class _Typo:
            x: float = 1.0
