"""YAML: strict and bounded, floats as in YAML 1.2.

:func:`parse_yaml` and :func:`read_yaml` are PyYAML's SafeLoader plus: a duplicate key is an
error (naming both lines), numbers and booleans resolve as in YAML 1.2 (``1e-2`` is a float,
``010`` the int 10, ``yes`` the string "yes"; PyYAML's YAML 1.1 reads them as a string, 8 and
True), nesting is at most MAX_DEPTH levels, aliases expand to at most MAX_ALIAS_NODES extra
values, a file is at most MAX_YAML_BYTES of UTF-8. Every error is a
:class:`~uuv_marl.errors.ConfigError` naming the file and line.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from uuv_marl.errors import ConfigError, abbreviate, require
from uuv_marl.schema import MAX_DEPTH

#: most extra nodes that YAML aliases may add when expanded (a config needs a handful; an
#: "alias bomb" of a few hundred bytes expands to billions)
MAX_ALIAS_NODES = 10_000
#: largest YAML file read (bytes): an explicit 1000 x 1000 adjacency is about 6 MB
MAX_YAML_BYTES = 64 * 2**20

# YAML 1.1 (PyYAML) reads ``1e-2`` and ``1e5`` as strings: its float needs a dot and a signed
# exponent. People write them as numbers, so floats resolve as in YAML 1.2: a dot or an
# exponent (sign optional). Plain integers keep resolving as ints (the int resolver follows).
_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[eE][-+]?[0-9]+)
    |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)


# YAML 1.1 also reads a leading zero as octal (``010`` is 8), ``1:30`` as sexagesimal (90) and
# ``yes``/``no``/``on``/``off`` as booleans: a value written as a number or a word arrives as
# something else, silently. Ints and booleans resolve as in YAML 1.2's core schema instead:
# decimal ints (``010`` is 10; ``1_000`` is 1000), ``0o`` octal and ``0x`` hex; booleans only
# true/false (in three spellings), so ``yes`` stays the string "yes" and a bool field
# refuses it by name.
_INT = re.compile(r"^(?:[-+]?[0-9][0-9_]*|0o[0-7]+|0x[0-9a-fA-F]+)$")
_BOOL = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_YAML12_TAGS = ("tag:yaml.org,2002:float", "tag:yaml.org,2002:int", "tag:yaml.org,2002:bool")


def _construct_int(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    text = str(loader.construct_scalar(node)).replace("_", "")  # 1_000 is 1000
    if text.startswith(("0o", "0x")):
        return int(text[2:], 8 if text[1] == "o" else 16)
    return int(text, 10)


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader plus: duplicate keys are errors, YAML 1.2 floats, bounded nesting depth.

    Alias expansion is bounded separately (:func:`_check_aliases`) on the composed graph,
    before anything is constructed.
    """

    yaml_implicit_resolvers = {
        first: [(tag, rx) for tag, rx in resolvers if tag not in _YAML12_TAGS]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def __init__(self, stream: str, name: str) -> None:
        super().__init__(stream)
        self.name = name
        self.depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        # the composer recurses once per nesting level: 20,000 levels overflow the stack
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(f"{self.name}: line {mark.line + 1}", "<nested too deep>",
                                  f"at most {MAX_DEPTH} levels of nested lists/mappings")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<" merges: later keys override merged ones (YAML spec)
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    first = seen.get(key)
                except TypeError:  # an unhashable key: SafeLoader reports it below
                    continue
                if first is not None:
                    raise ConfigError(f"{self.name}: line {line}", key,
                                      f"unique keys in a mapping; {abbreviate(key)} is "
                                      f"already set on line {first}")
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


for _first in "-+0123456789.":
    _StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, [_first])
for _first in "-+0123456789":
    _StrictLoader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, [_first])
for _first in "tTfF":
    _StrictLoader.add_implicit_resolver("tag:yaml.org,2002:bool", _BOOL, [_first])
_StrictLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
# the float resolver must come before the int one for each first character (as in PyYAML),
# otherwise "1.5" would be tried as int first; int's regex rejects a dot, so order only
# matters for clarity, but keep float first as SafeLoader does
for _first, _resolvers in _StrictLoader.yaml_implicit_resolvers.items():
    _resolvers.sort(key=lambda r: r[0] != "tag:yaml.org,2002:float")


def _check_aliases(node: Any, name: str) -> None:
    """Refuse a composed YAML graph whose aliases expand to more than MAX_ALIAS_NODES extra
    nodes (or that is recursive), in time linear in the file's size."""
    sizes: dict[int, float] = {}

    def size(n: Any) -> float:
        key = id(n)
        if key in sizes:
            return sizes[key]
        sizes[key] = math.inf  # seen again while being counted: a recursive alias
        if isinstance(n, yaml.SequenceNode):
            total = 1 + sum(size(c) for c in n.value)
        elif isinstance(n, yaml.MappingNode):
            total = 1 + sum(size(k) + size(v) for k, v in n.value)
        else:
            total = 1
        sizes[key] = total
        return total

    expanded = size(node)
    extra = expanded - len(sizes)
    if extra > MAX_ALIAS_NODES:
        much = "infinitely many (recursive)" if math.isinf(extra) else f"{extra:.3g}"
        raise ConfigError(name, "<YAML anchors and aliases>",
                          f"aliases that expand to at most {MAX_ALIAS_NODES} extra values; "
                          f"these expand to {much}")


def parse_yaml(text: str, name: str = "<string>") -> Any:
    """Parse YAML text strictly (see :class:`_StrictLoader`); errors name ``name`` and line."""
    loader = _StrictLoader(text, name)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_aliases(node, name)
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
        where = f"{name}: line {mark.line + 1}" if mark is not None else name
        problem = getattr(err, "problem", None) or str(err)
        raise ConfigError(where, "<invalid YAML>", f"valid YAML ({problem})") from None
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping (empty file -> {}): UTF-8, strict (see :func:`parse_yaml`)."""
    name = str(path)
    try:
        with open(path, "rb") as fh:
            # check the size first: read(n) allocates n bytes up front (64 MiB per load)
            size = os.fstat(fh.fileno()).st_size
            raw = fh.read(min(size, MAX_YAML_BYTES) + 1)
    except OSError as err:
        raise ConfigError(name, "<unreadable>", f"a readable YAML file ({err.strerror})") from None
    require(len(raw) <= MAX_YAML_BYTES, name, f"<more than {MAX_YAML_BYTES} bytes>",
            f"a YAML file of at most {MAX_YAML_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise ConfigError(f"{name}: line {line}", raw[err.start: err.start + 8],
                          f"UTF-8 text (byte {err.start} is not)") from None
    data = parse_yaml(text, name) or {}
    require(isinstance(data, Mapping), name, type(data).__name__, "a YAML mapping")
    return dict(data)
