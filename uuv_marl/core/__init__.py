"""The simulator core: pure functions over explicit state on numpy, JAX or torch.

See :mod:`uuv_marl.core.sim` (the step), :mod:`uuv_marl.core.backend` (namespaces),
:mod:`uuv_marl.core.rng` (counter-based noise), :mod:`uuv_marl.core.leaders`,
:mod:`uuv_marl.core.disturbances` and :mod:`uuv_marl.core.plants` (the registered component
kinds, each with its config schema).

The names of :mod:`uuv_marl.core.sim` are imported on first use (PEP 562): the component
modules hold the config schemas that :mod:`uuv_marl.config` composes, so importing one of
them must not import the simulator, which itself imports :mod:`uuv_marl.config`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from uuv_marl.core.backend import BACKENDS, namespace

if TYPE_CHECKING:
    from uuv_marl.core.sim import (
        COMM_INFO_KEYS,
        INFO_KEYS,
        Derived,
        Sim,
        State,
        StepOut,
        initial_keys,
    )

__all__ = ["BACKENDS", "COMM_INFO_KEYS", "INFO_KEYS", "Derived", "Sim", "State", "StepOut",
           "initial_keys", "namespace"]
_SIM_NAMES = ("COMM_INFO_KEYS", "INFO_KEYS", "Derived", "Sim", "State", "StepOut",
              "initial_keys")


def __getattr__(name: str) -> Any:
    if name in _SIM_NAMES:
        return getattr(importlib.import_module("uuv_marl.core.sim"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
