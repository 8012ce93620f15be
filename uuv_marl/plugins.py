"""Registering new component kinds: a disturbance, a leader, a plant or an observer is a file.

A kind is two pieces: its frozen config dataclass (the YAML schema: the loader builds it from
a mapping whose ``kind`` names it, strictly — a key it does not declare is an error) and its
pure functions on the simulator core (any backend). ``register_disturbance``,
``register_leader`` and ``register_plant`` put both where the config loader and the core
look them up, with the documented range of every number field (configs are checked against
it at load time). They are the core modules' own functions, the route of the built-in kinds
too (:mod:`uuv_marl.core.disturbances`, :mod:`~uuv_marl.core.leaders`,
:mod:`~uuv_marl.core.plants`): a built-in kind is a plug-in that ships with the package.

Observers live with the controllers: :func:`uuv_marl.baselines.controllers.register_observer`.
:func:`load_plugin` imports such a file by path or module name (the scripts' ``--plugin``).

Worked examples: ``docs/examples/ramp_disturbance.py``, ``docs/examples/thruster_lag.py`` and
``docs/examples/eso_observer.py`` (tested in ``tests/test_plugins.py``) and
docs/ARCHITECTURE.md, "Components are plug-ins".
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from uuv_marl import formation
from uuv_marl.core.disturbances import register_disturbance
from uuv_marl.core.leaders import register_leader
from uuv_marl.core.plants import register_plant
from uuv_marl.errors import ConfigError
from uuv_marl.ranges import Range

__all__ = ["Range", "load_plugin", "load_plugins_of", "register_disturbance", "register_graph",
           "register_leader", "register_offsets", "register_plant"]


def _preset(kind: str, name: str, fn: Callable[..., Any], table: dict[str, Any]) -> str:
    if not (isinstance(name, str) and name.isidentifier()):
        raise ValueError(f"name: got {name!r}; allowed: a Python identifier")
    if not callable(fn):
        raise TypeError(f"fn: got {fn!r}; allowed: a function")
    if table.get(name, fn) is not fn:
        raise ValueError(f"{kind} preset {name!r} is already registered")
    table[name] = fn
    return name


def register_graph(name: str, fn: Callable[[int, float, int], Any]) -> str:
    """Register a graph preset ``graph.adjacency: <name>``: ``fn(n, radius, seed)`` returns
    the (n, n) 0/1 adjacency (checked: symmetric, zero diagonal, connected)."""
    return _preset("graph", name, fn, formation.GRAPHS)


def register_offsets(name: str, fn: Callable[[int], Any]) -> str:
    """Register an offset preset ``formation.offsets: <name>``: ``fn(n)`` returns (n, 2)
    unit-scale horizontal offsets (multiplied by ``formation.scale``)."""
    return _preset("offsets", name, fn, formation.OFFSETS)


def load_plugins_of(argv: list[str] | None) -> list[ModuleType]:
    """Import every ``--plugin`` of a command line (``sys.argv[1:]`` when None) before the
    rest is parsed, so that the kinds, variants and tasks they register are accepted."""
    import argparse

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--plugin", action="append", default=[])
    return [load_plugin(spec) for spec in pre.parse_known_args(argv)[0].plugin]


def load_plugin(spec: str) -> ModuleType:
    """Import a plug-in module (which registers its kinds on import): a dotted module name
    (``my_pkg.my_observer``) or the path of a ``.py`` file, imported under its file name so
    that configs and objects that refer to it pickle. Importing runs the file's code: load
    only files you trust (docs/SECURITY.md).

    Every failure is a :class:`~uuv_marl.errors.ConfigError` on ``--plugin`` (the scripts
    print it as one line, exit 2): a missing file or module, a module name already taken, and
    an exception the plug-in's own code raises on import (a syntax error, a name it registers
    that is taken), named with its type and message."""
    if not spec.endswith(".py"):
        if importlib.util.find_spec(spec.split(".")[0]) is None:
            raise ConfigError("--plugin", spec, "an importable module name or a .py file "
                              f"(no module named {spec.split('.')[0]!r})")
        return _run_plugin(spec, lambda: importlib.import_module(spec))
    path = Path(spec)
    if not path.is_file():
        raise ConfigError("--plugin", spec, "an existing .py file or a module name")
    name = path.stem
    if name in sys.modules:
        loaded = getattr(sys.modules[name], "__file__", None)
        if loaded and Path(loaded).resolve() == path.resolve():
            return sys.modules[name]
        raise ConfigError("--plugin", spec, f"a file whose module name is free; {name!r} is "
                                            f"already taken by {loaded or 'a built-in module'}")
    module_spec = importlib.util.spec_from_file_location(name, path)
    assert module_spec is not None and module_spec.loader is not None
    module = importlib.util.module_from_spec(module_spec)
    loader = module_spec.loader
    sys.modules[name] = module

    def run() -> ModuleType:
        try:
            loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        return module

    return _run_plugin(spec, run)


def _run_plugin(spec: str, load: Callable[[], ModuleType]) -> ModuleType:
    """``load()``, with what the plug-in's code raises turned into ConfigError on --plugin
    (KeyboardInterrupt and SystemExit pass)."""
    try:
        return load()
    except ConfigError as err:
        raise ConfigError("--plugin", spec, f"a plug-in that loads; it raised: {err}") from err
    except Exception as err:
        raise ConfigError("--plugin", spec, f"a plug-in that loads; importing it raised "
                                            f"{type(err).__name__}: {err}") from err
