"""Plant kinds: how the vehicles move under the control τ and the disturbance ω, batch-last.

A kind is a :class:`Plant` subclass registered under its config's ``plant.kind``
(:data:`PLANTS`; the config dataclass is in ``uuv_marl.config.PLANT_KINDS``, and
:func:`uuv_marl.plugins.register_plant` registers both). The simulator calls, per copy,

    nu, oob = plant.start(xp, p0, v0)                       # at every episode start
    p, v, nu, oob = plant.step(xp, state, tau, dv, dp)      # every step of dt seconds

with positions/velocities (N, D, B) in the earth frame (the controller's coordinates), ``tau``
the physical control (N, D, B) m/s^2 already within ±τ_max, ``dv = ∫ω`` and ``dp = ∫(dt − s) ω``
over the step (N, D, B) from the disturbance quadrature, ``nu`` (N, 5, B) any extra per-vehicle
state of the kind (body velocities for the 5-DOF plant), ``oob`` (N, B) bool a vehicle left the
kind's envelope (ends the episode). Class attributes: ``backends`` the array namespaces it runs
on, ``can_terminate`` whether ``oob`` can ever be true, ``lumped`` whether the observers face
more than ω (scores then compare their estimates with the lumped disturbance).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

#: plant kind -> its class
PLANTS: dict[str, type[Plant]] = {}


def register(kind: str) -> Callable[[type[Plant]], type[Plant]]:
    """Class decorator: ``@register("my_plant")`` puts the class in :data:`PLANTS`."""
    def put(cls: type[Plant]) -> type[Plant]:
        PLANTS[kind] = cls
        return cls
    return put


class Plant:
    """A plant kind (see the module docstring); the base keeps no extra state."""

    backends: tuple[str, ...] = ("numpy", "jax", "torch")
    can_terminate = False
    lumped = False

    def __init__(self, cfg: Any, dt: float) -> None:
        self.cfg, self.plant, self.dt = cfg, cfg.plant, dt

    def start(self, xp: Any, p0: Any, v0: Any) -> tuple[Any, Any]:
        n, _, b = p0.shape
        dev = getattr(p0, "device", None)
        return (xp.zeros(p0.shape, dtype=p0.dtype, device=dev),
                xp.zeros((n, b), dtype=xp.bool, device=dev))

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        raise NotImplementedError


@register("double_integrator")
class DoubleIntegrator(Plant):
    """The paper's linearized model (4), ṗ = v, v̇ = τ + ω, solved exactly over the step:
    v(t+h) = v + h τ + ∫ω,  p(t+h) = p + h v + h²/2 τ + ∫(h − s) ω(t + s) ds."""

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        dt = self.dt
        p = state.p + dt * state.v + (0.5 * dt * dt) * tau + dp
        v = state.v + dt * tau + dv
        return p, v, state.nu, state.out_of_envelope


@register("nonlinear_5dof")
class Nonlinear5DOF(Plant):
    """The 5-DOF model (1)-(2) behind the feedback-linearizing layer, RK4 with τ held over the
    step (:mod:`uuv_marl.nonlinear`; numpy only). ω acts as body forces diag(M) ω̄ with ω̄ the
    mean of ω over the step; leaving |pitch| <= max_pitch sets ``oob``."""

    backends = ("numpy",)
    can_terminate = True
    lumped = True

    def __init__(self, cfg: Any, dt: float) -> None:
        super().__init__(cfg, dt)
        from uuv_marl import nonlinear
        plant = self.plant
        gen = np.random.default_rng(plant.model_error_seed)
        self.nominal = (nonlinear.model_error(plant.vehicle, plant.model_error, gen)
                        if plant.model_error > 0 else plant.vehicle)
        self.mass_diag = np.diag(nonlinear.mass_matrix(plant.vehicle))
        self.current = np.asarray(plant.current, dtype=np.float64)

    def start(self, xp: Any, p0: Any, v0: Any) -> tuple[Any, Any]:
        from uuv_marl import nonlinear
        eta, eta_dot = np.moveaxis(p0, -1, 1), np.moveaxis(v0, -1, 1)  # (N, B, D)
        nu = np.moveaxis(nonlinear.earth_to_body(eta, eta_dot), 1, -1)
        return nu, ~nonlinear.pitch_ok(eta, self.plant.max_pitch)

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        from uuv_marl import nonlinear
        plant = self.plant
        last = lambda x: np.moveaxis(x, -1, 1)  # noqa: E731 - (N, D, B) -> (N, B, D)
        back = lambda x: np.ascontiguousarray(np.moveaxis(x, 1, -1))  # noqa: E731
        a = last(tau)
        omega_bar = self.mass_diag * np.broadcast_to(last(dv / self.dt), a.shape)
        eta, nu = nonlinear.rk4_step_linearized(
            last(state.p), last(state.nu), a, self.nominal, plant.vehicle, self.dt,
            plant.substeps, omega_bar=omega_bar, nu_c_earth=self.current,
            nu_c_hat=self.current if plant.current_known else None,
            tau_max=plant.vehicle.tau_max if plant.thruster_limits else None)
        v = nonlinear.body_to_earth(eta, nu)
        oob = ~nonlinear.pitch_ok(eta, plant.max_pitch)
        return back(eta), back(v), back(nu), oob
