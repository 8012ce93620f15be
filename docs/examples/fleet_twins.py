"""The homogeneous twins of ``HeterogeneousFleet-v0``, registered as two more tasks.

``StrongFleet-v0`` and ``WeakFleet-v0`` are HeterogeneousFleet's scenario and held-out
episodes with every vehicle at its strong kind's limits or at its weak kind's, so that one
command separates what the mix costs from what the lower limits cost::

    python scripts/benchmark.py --plugin docs/examples/fleet_twins.py --policy smdo_apf smdo \\
        none --tasks HeterogeneousFleet-v0 StrongFleet WeakFleet

A worked example of a user's task too: ``register_task`` on a changed copy of a built-in one.
"""

from __future__ import annotations

import dataclasses

from uuv_marl.tasks import Task, get_task, register_task

MIXED = get_task("HeterogeneousFleet-v0")
_ROWS = MIXED.scenario().vehicle_tau_max  # (N, D): each vehicle's own limits


def _twin(name: str, limits: list[float], which: str) -> Task:
    return register_task(dataclasses.replace(
        MIXED, name=name, overrides={**MIXED.overrides, "tau_max": limits},
        doc=f"HeterogeneousFleet-v0 with every vehicle at the {which} kind's limits "
            f"{limits} m/s² (the same held-out episodes)."))


STRONG = _twin("StrongFleet", [float(x) for x in _ROWS.max(axis=0)], "strong")
WEAK = _twin("WeakFleet", [float(x) for x in _ROWS.min(axis=0)], "weak")
