"""The running count of non-finite action entries, for the views that step the core inside a
compiled program (the functional env, the vector env on JAX and torch).

Such a view cannot refuse a NaN or inf action (there is no host value to look at inside
``jax.jit``); :meth:`uuv_marl.core.Sim.scale_action` makes each such entry act as 0 (no
thrust) and :meth:`uuv_marl.core.Sim.nonfinite_entries` counts them per step. This module
keeps the total per copy in ``State.extra[NONFINITE]`` (B,) int64, so it travels with the
state through ``jit``, ``vmap`` and ``scan`` and survives the copy's resets (it counts over
the copy's whole life, not one episode).
"""

from __future__ import annotations

from typing import Any

from uuv_marl.core.sim import State

#: the ``State.extra`` key of the running count (also the views' info key of the total)
NONFINITE = "nonfinite_actions"


def with_count(xp: Any, state: State) -> State:
    """``state`` with a zero count (B,) int64 in ``State.extra`` (kept if it has one)."""
    extra = dict(state.extra or {})
    if NONFINITE not in extra:
        extra[NONFINITE] = xp.zeros_like(state.steps)
    return state._replace(extra=extra)


def add_count(xp: Any, state: State, nonfinite: Any) -> State:
    """``state`` with its count raised by this step's entries ``nonfinite`` (N, B)."""
    extra = dict(state.extra or {})
    step = xp.sum(nonfinite, axis=0)
    extra[NONFINITE] = step if NONFINITE not in extra else extra[NONFINITE] + step
    return state._replace(extra=extra)


def count(state: State) -> Any:
    """The running count (B,) int64 of ``state`` (see :func:`with_count`)."""
    return state.extra[NONFINITE]


__all__ = ["NONFINITE", "add_count", "count", "with_count"]
