"""Schemas: frozen dataclasses built strictly from plain data, and the registries of kinds.

:func:`from_mapping` builds a dataclass from a mapping: an unknown key, a wrong type or an
invalid value raises :class:`~uuv_marl.errors.ConfigError` naming the dotted field, the value
and what is allowed. A section whose shape depends on a ``kind`` (leader, disturbance terms,
plant, message loss and delay) is a tagged union: its annotation (a ``Union`` of the built-in
dataclasses, the static type) is registered with :func:`tagged_union` together with the
registry ``kind -> dataclass`` that the ``kind`` key picks from, so a key that the kind does
not use is an error, not ignored, and a kind registered later (a plug-in) is accepted like a
built-in one.

:func:`register_kind` is the one route of every kind, built-in or plug-in: its schema, its
core implementation and the documented ranges of its fields (:mod:`uuv_marl.ranges`).

The ground floor, with :mod:`uuv_marl.ranges` and :mod:`uuv_marl.errors`: the core modules
declare their schemas with it and import nothing of :mod:`uuv_marl.config`.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Union

import numpy as np

from uuv_marl import ranges
from uuv_marl.errors import ConfigError, require

Matrix = tuple[tuple[float, ...], ...]
Vector = ranges.Vector

#: deepest nesting of lists/mappings accepted in a YAML file or a ``controller`` mapping
#: (the configs need 4; the bound keeps parsers and copies far from Python's recursion limit)
MAX_DEPTH = 32
#: most entries of a plain ``controller`` mapping (nested values included)
MAX_MAPPING_ITEMS = 100_000

#: tagged-union annotation -> its registry (kind -> schema dataclass)
TAGGED: dict[Any, dict[str, type]] = {}
#: the kind of a tagged section written without ``kind`` (the paper configs omit the plant)
DEFAULT_KIND: dict[Any, str] = {}


def tagged_union(union: Any, default: str | None = None) -> dict[str, type]:
    """Register ``union`` (an annotation) as a tagged section; returns its (empty) registry
    ``kind -> dataclass``, filled by :func:`register_kind`. ``default``: the kind of a
    mapping without ``kind``."""
    kinds: dict[str, type] = {}
    TAGGED[union] = kinds
    if default is not None:
        DEFAULT_KIND[union] = default
    return kinds


def kind_of(config_cls: type) -> str:
    """The ``kind`` of a schema dataclass: the default of its field ``kind: str``."""
    if not dataclasses.is_dataclass(config_cls):
        raise TypeError(f"config_cls: got {config_cls!r}; allowed: a frozen dataclass")
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    kind = fields.get("kind")
    if kind is None or not isinstance(kind.default, str):
        raise TypeError(f"config_cls {config_cls.__name__}: needs a field kind: str = '<name>'")
    return kind.default


def register_kind(section: str, config_cls: type, kinds: dict[str, type],
                  core: dict[str, Any], impl: Any,
                  field_ranges: Mapping[str, ranges.Range] | None = None) -> str:
    """Register a kind of ``section``: ``kinds[kind] = config_cls``, ``core[kind] = impl``
    and the ranges of its fields (``<section>.<name>``). Every field but ``kind``, booleans
    and strings needs a range unless the schema checks its own fields (a method
    ``validate(cfg, path)``). Returns the kind name."""
    field_ranges = field_ranges or {}
    kind = kind_of(config_cls)
    if kind in kinds and kinds[kind] is not config_cls:
        raise ValueError(f"{section} kind {kind!r} is already registered "
                         f"({kinds[kind].__name__})")
    if not callable(getattr(config_cls, "validate", None)):
        ranges.require_ranges(section, config_cls, field_ranges)
    ranges.declare(section, field_ranges)
    kinds[kind] = config_cls
    core[kind] = impl
    return kind


def _type_name(tp: Any) -> str:
    if tp is type(None):
        return "null"
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _is_int(value: Any) -> bool:
    """An integer (Python or numpy), not a bool: users compute overrides with numpy."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_number(value: Any) -> bool:
    return _is_int(value) or isinstance(value, (float, np.floating))


def _coerce(value: Any, tp: Any, path: str) -> Any:
    """Convert a YAML value to annotation ``tp`` or raise ConfigError naming ``path``."""
    if tp in TAGGED:
        return _tagged(value, TAGGED[tp], path, DEFAULT_KIND.get(tp))
    if isinstance(value, np.ndarray):  # an array where a list is expected: same rules
        value = value.tolist()
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        errors = []
        for option in typing.get_args(tp):
            try:
                return _coerce(value, option, path)
            except ConfigError as err:
                errors.append(err.allowed)
        raise ConfigError(path, value, " or ".join(dict.fromkeys(errors)))
    if tp is Any:
        return value
    if tp is type(None):
        require(value is None, path, value, "null")
        return None
    if dataclasses.is_dataclass(tp):
        return from_mapping(typing.cast(type, tp), value, path)
    if origin is tuple:
        args = typing.get_args(tp)
        require(isinstance(value, (list, tuple)), path, value, f"a list ({_type_name(tp)})")
        if len(args) == 2 and args[1] is Ellipsis:
            if args[0] is float and all(type(v) in (float, int) for v in value):
                try:  # plain numbers (a matrix row): no per-entry path text, same values
                    return tuple(map(float, value))
                except OverflowError:
                    pass  # an int beyond float range: the entry-wise path names it
            return tuple(_coerce(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        require(len(value) == len(args), path, value, f"a list of {len(args)} items")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_coerce(v, a, f"{path}[{i}]") for i, (v, a) in pairs)
    if origin in (collections.abc.Mapping, dict) or tp is dict:
        require(isinstance(value, Mapping), path, value, "a mapping")
        return _plain_copy(value, path, [0], 0)
    if tp is bool:
        require(isinstance(value, (bool, np.bool_)), path, value, "true or false")
        return bool(value)
    if tp is int:
        require(_is_int(value), path, value, "an integer")
        return int(value)
    if tp is float:
        require(_is_number(value), path, value, "a number")
        if isinstance(value, np.floating) and value.dtype.itemsize < 8:
            # np.float32(0.01) is 0.009999999776 as a double; the user meant the decimal
            # that numpy prints (the shortest that round-trips in float32)
            return float(str(value))
        try:
            return float(value)
        except OverflowError:  # an int beyond float range (10**400): not a physical value
            rng = ranges.range_text(path)
            raise ConfigError(path, value, "a finite number" + (f" in {rng}" if rng else "")
                              ) from None
    if tp is str:
        require(isinstance(value, str), path, value, "a string")
        return str(value)
    raise TypeError(f"unsupported annotation {tp!r} at {path}")  # a bug in a schema


def _plain_copy(value: Any, path: str, count: list[int], depth: int) -> Any:
    """A deep copy of free-form data (the ``controller`` mapping) as plain Python values.

    numpy scalars/arrays become numbers/lists; non-finite floats, nesting deeper than
    MAX_DEPTH and more than MAX_MAPPING_ITEMS entries are errors (``copy.deepcopy`` would hit
    the recursion limit or copy a shared-reference bomb entry by entry).
    """
    require(depth <= MAX_DEPTH, path, value, f"at most {MAX_DEPTH} levels of nesting")
    count[0] += 1
    require(count[0] <= MAX_MAPPING_ITEMS, path, value,
            f"at most {MAX_MAPPING_ITEMS} entries in all")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, Mapping):
        return {k: _plain_copy(v, f"{path}.{k}", count, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        out = [_plain_copy(v, f"{path}[{i}]", count, depth + 1) for i, v in enumerate(value)]
        return out if isinstance(value, list) else tuple(out)
    if isinstance(value, float):
        require(math.isfinite(value), path, value, "a finite number")
    elif not isinstance(value, (str, int, type(None))):
        raise ConfigError(path, value, "plain data: numbers, strings, booleans, null, lists "
                          "and mappings")
    return value


def _tagged(value: Any, kinds: dict[str, type], path: str, default: str | None = None) -> Any:
    if dataclasses.is_dataclass(value) and type(value) in kinds.values():
        return value
    require(isinstance(value, Mapping), path, value, f"a mapping with kind in {sorted(kinds)}")
    kind = value.get("kind", default)
    require(isinstance(kind, str) and kind in kinds, f"{path}.kind", kind,
            f"one of {sorted(kinds)}")
    return from_mapping(kinds[kind], {"kind": kind, **value}, path)


def strict_params(cls: type, given: Mapping[str, Any], path: str) -> Any:
    """``cls(**given)`` for a parameters dataclass that validates itself: an unknown key or
    a ConfigError from ``cls`` is re-raised naming ``<path>.<field>``."""
    allowed = [f.name for f in dataclasses.fields(cls) if f.init]
    for key in given:
        require(key in allowed, f"{path}.{key}", given[key], f"a known key: one of {allowed}")
    try:
        return cls(**given)
    except ConfigError as err:
        raise ConfigError(f"{path}.{err.field}", err.value, err.allowed) from None


def from_mapping(cls: type, data: Any, path: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys, wrong types and
    missing required keys.

    ``path`` is the dotted name of the mapping in error messages ("" at the top level).
    """
    if isinstance(data, cls):
        return data
    require(isinstance(data, Mapping), path or "config", data,
            f"a mapping of {cls.__name__} fields")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    prefix = f"{path}." if path else ""
    for key in data:
        require(isinstance(key, str) and key in names, prefix + str(key), data[key],
                f"a known key: one of {names}")
    kwargs = {key: _coerce(data[key], hints[key], prefix + str(key)) for key in data}
    for f in dataclasses.fields(cls):
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        require(not (f.init and required and f.name not in data), prefix + f.name,
                "<missing>", "a value; this key is required")
    return cls(**kwargs)


def to_dict(cfg: Any) -> Any:
    """The plain-data (YAML-ready) form of a config or any of its sections."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, Mapping):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg
