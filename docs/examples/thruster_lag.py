"""A new vehicle (plant) kind in one file: the double integrator with first-order thrusters.

Import this module once (it registers the kind), then use it in any config with one line:

    plant: {kind: thruster_lag, time_constant: 0.2}

The paper's model (4) assumes the commanded acceleration acts at once. Real thrusters spin
up: the acceleration a they deliver follows the command τ with a time constant T,

    ṗ = v,   v̇ = a + ω,   ȧ = (τ − a) / T,

and the lag is one more thing the disturbance observer has to absorb (scores compare its
estimate with the lumped disturbance, as for the 5-DOF plant). With τ held over the step the
solution is exact (ω enters through the simulator's quadrature integrals as for the double
integrator): with g = e^(−h/T),

    a(h) = τ + (a − τ) g
    v(h) = v + τ h + (a − τ) T (1 − g) + ∫ω
    p(h) = p + v h + τ h²/2 + (a − τ) T (h − T (1 − g)) + ∫(h − s) ω

The delivered acceleration a (N, D, B) is the plant's extra state ``nu``. It runs on every
backend (only the namespace ``xp`` is used); tests/test_plugins.py checks the closed form
v(t) = τ (t − T (1 − e^(−t/T))) from rest on numpy, JAX and torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from uuv_marl.core.plants import Plant
from uuv_marl.plugins import register_plant


@dataclass(frozen=True)
class ThrusterLagPlant:
    """The YAML schema of the ``plant`` section for this kind."""

    kind: str = "thruster_lag"
    time_constant: float = 0.2  # T, s


class ThrusterLag(Plant):
    """The core side: exact steps of the lagged double integrator, batch-last."""

    lumped = True  # the observers face ω plus the lag's a − τ

    def __init__(self, cfg: Any, dt: float) -> None:
        super().__init__(cfg, dt)
        t = self.plant.time_constant
        g = math.exp(-dt / t)  # host floats: nothing to trace
        self.g, self.c_v, self.c_p = g, t * (1.0 - g), t * (dt - t * (1.0 - g))

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        dt, lag = self.dt, state.nu - tau  # state.nu: the delivered acceleration a
        p = state.p + dt * state.v + (0.5 * dt * dt) * tau + self.c_p * lag + dp
        v = state.v + dt * tau + self.c_v * lag + dv
        return p, v, tau + self.g * lag, state.out_of_envelope


register_plant(ThrusterLagPlant, ThrusterLag,
               ranges={"time_constant": (0.0, 100.0, "s", True)})
