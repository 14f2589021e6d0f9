"""Value rules shared by the robot and trajectory files: numbers within documented ranges, vectors of them,
names.

Every number of a file has a range that a real robot could need (docs/files.md lists them beside each key);
outside it a value is rejected up front, its message naming the range, so that nothing overflows, hangs or
fails later in the run. Each rule checks a plain value (as read from YAML) and raises errors.invalid with the
file's wording; the annotated types below attach them to the fields of the file models.
"""

from __future__ import annotations

import math
import numbers
import unicodedata
from dataclasses import dataclass
from typing import Annotated, Any, Callable

import numpy as np
from pydantic import BeforeValidator

from .errors import invalid, show

# Two points closer than this are the same point (two steering joints, two waypoints, the ends of a line).
SAME_POINT = 1e-9


@dataclass(frozen=True)
class Range:
    """The numbers from `low` to `high` (both included, unless `open_low` or `open_high`), in `unit`."""

    low: float
    high: float
    unit: str = ""
    open_low: bool = False
    open_high: bool = False

    def __contains__(self, value: float) -> bool:
        above = self.low < value if self.open_low else self.low <= value
        return above and (value < self.high if self.open_high else value <= self.high)

    def __str__(self) -> str:
        text = f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}{')' if self.open_high else ']'}"
        return f"{text} {self.unit}" if self.unit else text


def positive(high: float, unit: str = "") -> Range:
    """(0, high]."""
    return Range(0.0, high, unit, open_low=True)


# How many wheels a robot may have. Two make the smallest SWMR; 64 is far beyond any built one (they have 2
# to 8) and keeps the OCP, whose size and build time grow with the number of wheels, buildable in minutes.
WHEELS = (2, 64)
# Shared by several keys. A plane coordinate: 10 km either way (float64 keeps 10⁻¹² m there).
COORDINATE = Range(-1e4, 1e4, "m")
ANGLE = Range(-4 * math.pi, 4 * math.pi, "rad")  # a heading or steering angle: two turns either way
DEGREES = Range(-360.0, 360.0, "deg")
LENGTH = positive(1e4, "m")  # a path's size, at most the coordinates' span
DURATION = positive(3600.0, "s")  # a reference is tabulated (every 10 ms) and logged in memory: 1 h at most


def is_number(value: Any) -> bool:
    # bool is an int subclass in Python, but `true` is never meant as 1 in a config file.
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def finite(value: Any) -> bool:
    """A number that is finite as a float (an integer of 400 digits is not: it overflows)."""
    if not is_number(value):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def within(value: Any, rule: Range) -> bool:
    return finite(value) and float(value) in rule


def number(rule: Range) -> Callable[[Any], float]:
    """A number in `rule`'s range."""

    def check(value: Any) -> float:
        if not within(value, rule):
            raise invalid(f"must be a finite number in {rule}, got {show(value)}")
        return float(value)

    return check


def vector(what: str, length: int | None, rule: Range, most: int = 64) -> Callable[[Any], tuple[float, ...]]:
    """A list of `length` numbers in `rule` (1 to `most` of them if `length` is None); `what` describes the
    list in the message, which adds the range."""

    def check(value: Any) -> tuple[float, ...]:
        if (
            not isinstance(value, (list, tuple))
            or (len(value) != length if length is not None else not 1 <= len(value) <= most)
            or not all(within(v, rule) for v in value)
        ):
            raise invalid(f"must be {what} in {rule}, got {show(value)}")
        return tuple(float(v) for v in value)

    return check


def count(low: int, high: int, what: str) -> Callable[[Any], Any]:
    """A list of `low` to `high` items, checked before its items are (so that a huge list is refused at once)."""

    def check(value: Any) -> Any:
        if isinstance(value, (list, tuple)) and not low <= len(value) <= high:
            raise invalid(f"must list {low} to {high} {what}, got {len(value)}")
        return value

    return check


def integer(low: int, high: int) -> Callable[[Any], int]:
    """An integer from `low` to `high` (not a float, not a bool)."""

    def check(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not low <= value <= high:
            raise invalid(f"must be an integer in [{low}, {high}], got {show(value)}")
        return int(value)

    return check


def _name(value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise invalid(f"must be a non-empty text, got {show(value)}")
    control = next((c for c in value if unicodedata.category(c) == "Cc"), None)
    if control is not None:  # a NUL, a newline, an escape: no name (of a run folder, in a table) holds one
        raise invalid(f"must be a text without control characters, got {show(value)} (with {control!r})")
    return value


def In(rule: Range):  # noqa: N802  (reads as a type: `radius: In(LENGTH)`)
    """The annotated float type of a number in `rule`."""
    return Annotated[float, BeforeValidator(number(rule))]


Point = Annotated[tuple[float, float], BeforeValidator(vector("an [x, y] pair of numbers", 2, COORDINATE))]
Name = Annotated[str, BeforeValidator(_name)]
