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
from typing import Any, NamedTuple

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


class VehicleGroup(NamedTuple):
    """The vehicles of a fleet that share one true and one nominal model: their indices
    ``index`` (int64, None: the whole fleet), ``params`` and ``nominal``
    (:class:`uuv_marl.nonlinear.VehicleParams`) and ``mass_diag`` (5,) the diagonal of M."""

    index: Any
    params: Any
    nominal: Any
    mass_diag: np.ndarray


@register("nonlinear_5dof")
class Nonlinear5DOF(Plant):
    """The 5-DOF model (1)-(2) behind the feedback-linearizing layer, RK4 with τ held over the
    step (:mod:`uuv_marl.nonlinear`; numpy only). ω acts as body forces diag(M) ω̄ with ω̄ the
    mean of ω over the step; leaving |pitch| <= max_pitch sets ``oob``.

    A heterogeneous fleet (``plant.vehicles``) is advanced one :class:`VehicleGroup` (the
    vehicles of one kind) at a time: a loop over the kinds, never over vehicles. Each
    vehicle's nominal model is its own parameters times the same ``model_error`` factors
    (a generator seeded with ``model_error_seed`` per kind), so a fleet of one kind is the
    homogeneous plant bit for bit."""

    backends = ("numpy",)
    can_terminate = True
    lumped = True

    def __init__(self, cfg: Any, dt: float) -> None:
        super().__init__(cfg, dt)
        from uuv_marl import nonlinear
        plant = self.plant
        kinds: dict[Any, list[int]] = {}
        for i, params in enumerate(plant.fleet(cfg.n_vehicles)):
            kinds.setdefault(params, []).append(i)
        self.groups: list[VehicleGroup] = []
        for params, members in kinds.items():
            gen = np.random.default_rng(plant.model_error_seed)
            nominal = (nonlinear.model_error(params, plant.model_error, gen)
                       if plant.model_error > 0 else params)
            index = None if len(kinds) == 1 else np.asarray(members, dtype=np.int64)
            self.groups.append(VehicleGroup(index, params, nominal,
                                            np.diag(nonlinear.mass_matrix(params))))
        self.current = np.asarray(plant.current, dtype=np.float64)

    def start(self, xp: Any, p0: Any, v0: Any) -> tuple[Any, Any]:
        from uuv_marl import nonlinear
        eta, eta_dot = np.moveaxis(p0, -1, 1), np.moveaxis(v0, -1, 1)  # (N, B, D)
        nu = np.moveaxis(nonlinear.earth_to_body(eta, eta_dot), 1, -1)
        return nu, ~nonlinear.pitch_ok(eta, self.plant.max_pitch)

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        from uuv_marl import nonlinear
        last = lambda x: np.moveaxis(x, -1, 1)  # noqa: E731 - (N, D, B) -> (N, B, D)
        back = lambda x: np.ascontiguousarray(np.moveaxis(x, 1, -1))  # noqa: E731
        a, eta0, nu0 = last(tau), last(state.p), last(state.nu)
        accel = np.broadcast_to(last(dv / self.dt), a.shape)  # ω̄ per unit mass
        if self.groups[0].index is None:
            eta, nu = self._advance(self.groups[0], eta0, nu0, a, accel)
        else:
            eta, nu = np.empty_like(eta0), np.empty_like(nu0)
            for g in self.groups:
                eta[g.index], nu[g.index] = self._advance(g, eta0[g.index], nu0[g.index],
                                                          a[g.index], accel[g.index])
        v = nonlinear.body_to_earth(eta, nu)
        oob = ~nonlinear.pitch_ok(eta, self.plant.max_pitch)
        return back(eta), back(v), back(nu), oob

    def _advance(self, g: VehicleGroup, eta: np.ndarray, nu: np.ndarray, a: np.ndarray,
                 accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step of the vehicles of group ``g``, arrays (n_g, B, 5)."""
        from uuv_marl import nonlinear
        plant = self.plant
        return nonlinear.rk4_step_linearized(
            eta, nu, a, g.nominal, g.params, self.dt, plant.substeps,
            omega_bar=g.mass_diag * accel, nu_c_earth=self.current,
            nu_c_hat=self.current if plant.current_known else None,
            tau_max=g.params.tau_max if plant.thruster_limits else None)
