"""The simulator core: pure functions over explicit state on numpy, JAX or torch.

See :mod:`uuv_marl.core.sim` (the step), :mod:`uuv_marl.core.backend` (namespaces),
:mod:`uuv_marl.core.rng` (counter-based noise), :mod:`uuv_marl.core.leaders` and
:mod:`uuv_marl.core.disturbances` (the registered component kinds).
"""

from uuv_marl.core.backend import BACKENDS, namespace
from uuv_marl.core.sim import COMM_INFO_KEYS, INFO_KEYS, Derived, Sim, State, StepOut, initial_keys

__all__ = ["BACKENDS", "COMM_INFO_KEYS", "INFO_KEYS", "Derived", "Sim", "State", "StepOut",
           "initial_keys", "namespace"]
