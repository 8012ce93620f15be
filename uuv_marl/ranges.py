"""Documented ranges: every number of a config is finite and inside its field's range.

Physical ranges keep any accepted config from overflowing to inf/NaN in an episode: positions
stay below ~1e6 m, speeds and accelerations below ~1e4, and products with reward weights far
below float64's 1e308 (the float32 observation Box is bounded by position_bound <= 1e7). The
ranges are wide: they exclude no vehicle, ocean or simulation anyone runs. docs/GUIDE.md
lists them.

:data:`RANGES` is one table keyed by dotted field (list indices dropped:
``"disturbance.sigma"`` covers ``disturbance[2].sigma``; ``"<section>.*"`` covers every
field below it), each entry ``(low, high, unit, low end open)``. Every section declares its
own rows next to its schema (:func:`declare`): the top-level ones in :mod:`uuv_marl.config`,
a component's in its core module (``uuv_marl.core.disturbances`` and the others), a plug-in's
in its registration. This module is the ground floor: it imports nothing of the package but
the errors.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from typing import Any, Union

from uuv_marl.errors import ConfigError, require

Range = tuple[float, float, str, bool]  # low, high, unit, low end open
Vector = Union[float, tuple[float, ...]]

POSITION = 1e6  # m: positions, centres, starts, offsets
SPEED = 1e4  # m/s: initial velocities
ACCEL = 1e4  # m/s^2: tau_max, disturbance magnitudes
LEADER_SPEED = 100.0  # m/s, leader climb/speed/velocity; rad/s for its rate
TIME = 1e6  # s: periods, correlation times
WEIGHT = 1e6  # reward weights
#: largest seed: numpy's generators take any non-negative integer; 2**64 - 1 is one word
MAX_SEED = 2**64 - 1

RANGES: dict[str, Range] = {}


def declare(section: str, ranges: Mapping[str, Range]) -> None:
    """Add the rows ``<section>.<name>`` (``<name>`` for the top level, section ``""``) of
    ``ranges``; a row that exists with another range is a ValueError (two kinds of a section
    that share a field share its range)."""
    for name, rng in ranges.items():
        key = f"{section}.{name}" if section else name
        if key in RANGES and RANGES[key] != tuple(rng):
            raise ValueError(f"ranges: {key} already has the range {RANGES[key]}")
        RANGES[key] = tuple(rng)  # type: ignore[assignment]


def require_ranges(section: str, config_cls: type, ranges: Mapping[str, Range]) -> None:
    """Every field of ``config_cls`` but ``kind``, booleans and strings has a documented
    range, in :data:`RANGES` or in ``ranges`` (ValueError naming the first that has none)."""
    numbers = [f.name for f in dataclasses.fields(config_cls)
               if f.name != "kind" and f.type not in ("bool", "str", bool, str)]
    for name in numbers:
        key = f"{section}.{name}"
        if key not in RANGES and name not in ranges:
            raise ValueError(f"ranges: no documented range for {key}; pass "
                             f"ranges={{'{name}': (low, high, unit, low_open)}}")


def _range_key(field_name: str) -> str | None:
    key = re.sub(r"\[\d+\]", "", field_name)
    if key in RANGES:
        return key
    head = key.rsplit(".", 1)[0] + ".*"
    return head if head in RANGES else None


def range_text(field_name: str) -> str:
    """The documented range of a field, e.g. ``"(0, 1] s"`` ("" when it has none)."""
    key = _range_key(field_name)
    if key is None:
        return ""
    lo, hi, unit, lo_open = RANGES[key]
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")


def in_range(value: Any, field_name: str) -> None:
    """``value`` (a number or nested tuples of numbers) finite and inside the field's range."""
    key = _range_key(field_name)
    assert key is not None, field_name  # a field without a range is a bug in its schema
    lo, hi, _, lo_open = RANGES[key]
    for entry, x in _flat(value):
        ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi
        if not ok:
            where = f" (entry {entry} is {x!r})" if entry else ""
            what = "finite numbers" if entry else "a finite number"
            raise ConfigError(field_name, value, f"{what} in {range_text(field_name)}{where}")


def fields_in_range(section: Any, path: str) -> None:
    """Every field of a schema dataclass but ``kind``, booleans and strings in its range."""
    for fld in dataclasses.fields(section):
        value = getattr(section, fld.name)
        if fld.name != "kind" and not isinstance(value, (bool, str)):
            in_range(value, f"{path}.{fld.name}")


def _flat(value: Any) -> list[tuple[str, float]]:
    """(entry, number) of a number or nested tuples of numbers (entry "" for a scalar)."""
    if not isinstance(value, tuple):
        return [("", value)]
    out: list[tuple[str, float]] = []
    stack: list[tuple[str, Any]] = [(f"[{i}]", v) for i, v in reversed(list(enumerate(value)))]
    while stack:
        entry, v = stack.pop()
        if isinstance(v, tuple):
            stack.extend((f"{entry}[{j}]", w) for j, w in reversed(list(enumerate(v))))
        else:
            out.append((entry, v))
    return out


def check_vector(value: Vector, n: int, field_name: str, positive: bool) -> None:
    """A number or a list of ``n`` numbers, all positive (``positive``) or all finite."""
    if isinstance(value, tuple):
        require(len(value) == n, field_name, value, f"a number or a list of {n} numbers")
        values = value
    else:
        values = (value,)
    bad = [v for v in values if not (v > 0 if positive else v == v and abs(v) < float("inf"))]
    require(not bad, field_name, value, "positive numbers" if positive else "finite numbers")


def check_seed(value: int, field_name: str) -> None:
    """An integer seed in [0, MAX_SEED]."""
    require(0 <= value <= MAX_SEED, field_name, value, "an integer seed in [0, 2**64 - 1]")
