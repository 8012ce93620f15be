"""The global state of B copies for centralized critics, as one pure array-API function.

:func:`global_state` is the content of :meth:`uuv_marl.fleet.Fleet.state` (the PettingZoo
env's ``state()``, bounded by its ``state_space``) computed from the core's batch-last
:class:`uuv_marl.core.State` on any backend (numpy, JAX inside ``jit``, torch), so a compiled
or a TorchRL learner's critic reads exactly what the PettingZoo env reports:

    (B, 3·N·D + 2·D) float32: positions p (N·D, vehicle-major, clipped to
    ± ``observation.position_bound`` m), velocities v (N·D, ± ``observation.velocity_bound``
    m/s, rad/s for the angular ones), the last applied controls τ (N·D, m/s^2 and rad/s^2),
    the leader's position (D) and velocity (D), clipped as the vehicles'.
"""

from __future__ import annotations

from typing import Any

from uuv_marl.core import Sim, State


def state_size(n_vehicles: int, n_dof: int) -> int:
    """S = 3·N·D + 2·D."""
    return 3 * n_vehicles * n_dof + 2 * n_dof


def global_state(sim: Sim, state: State) -> Any:
    """(B, S) float32 global state of ``state`` (module docstring), in ``sim``'s namespace."""
    xp, ob = sim.xp, sim.cfg.observation
    lim, vlim = float(ob.position_bound), float(ob.velocity_bound)
    lp, lv, _ = sim.leader(xp, state.t)
    b = state.t.shape[0]

    def rows(x: Any) -> Any:  # (N, D, B) -> (B, N·D), vehicle-major as Fleet.state
        return xp.reshape(xp.permute_dims(x, (2, 0, 1)), (b, -1))

    parts = [rows(xp.clip(state.p, -lim, lim)), rows(xp.clip(state.v, -vlim, vlim)),
             rows(state.tau), xp.permute_dims(xp.clip(lp, -lim, lim), (1, 0)),
             xp.permute_dims(xp.clip(lv, -vlim, vlim), (1, 0))]
    return xp.astype(xp.concat(parts, axis=1), xp.float32)
