"""The simulator core: pure functions over explicit state on numpy, JAX or torch.

See :mod:`uuv_marl.core.sim` (the step: ``transition``, ``env_step``), :mod:`uuv_marl.core.
features` (the world-feature hooks), :mod:`uuv_marl.core.rewards` (the reward terms),
:mod:`uuv_marl.core.backend` (namespaces), :mod:`uuv_marl.core.rng` (counter-based noise),
:mod:`uuv_marl.core.neighbors` (K neighbours per vehicle, the pair distances),
:mod:`uuv_marl.core.leaders`, :mod:`uuv_marl.core.disturbances` and
:mod:`uuv_marl.core.plants` (the registered component kinds, each with its config schema).

The core is the ground floor: it imports :mod:`uuv_marl.config` only for type hints
(tests/test_components.py checks), and the config module composes the schemas it holds.
"""

from __future__ import annotations

from uuv_marl.core.backend import BACKENDS, namespace
from uuv_marl.core.sim import (
    COMM_INFO_KEYS,
    FEATURES,
    INFO_KEYS,
    NEIGHBOURS,
    Derived,
    Sim,
    State,
    StepOut,
    Transition,
    initial_keys,
)

__all__ = ["BACKENDS", "COMM_INFO_KEYS", "FEATURES", "INFO_KEYS", "NEIGHBOURS", "Derived",
           "Sim", "State", "StepOut", "Transition", "initial_keys", "namespace"]
