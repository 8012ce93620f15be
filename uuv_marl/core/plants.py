"""Plant kinds: how the vehicles move under the control τ and the disturbance ω, batch-last.

A kind is one place: its frozen config dataclass (the YAML schema of the ``plant`` section,
with ``kind``; optionally ``validate(cfg, path)``, then all of its checks, the ranges
included), its :class:`Plant` subclass and one line
``register_plant(Schema, PlantClass, ranges=...)``, here for the built-ins, in a plug-in file
for the others (:func:`uuv_marl.plugins.register_plant` is this function). The registries:
:data:`PLANT_KINDS` (kind -> schema) and :data:`PLANTS` (kind -> class). The simulator calls,
per copy,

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

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, Union

import array_api_compat
import numpy as np

from uuv_marl import schema
from uuv_marl.core import backend
from uuv_marl.errors import require
from uuv_marl.nonlinear import VehicleParams
from uuv_marl.ranges import Range, check_seed, in_range

if TYPE_CHECKING:
    from uuv_marl.config import Config


# --------------------------------------------------------------------------------------------
# The schemas of the ``plant`` section (tagged union on ``kind``)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DoubleIntegratorPlant:
    """The paper's linearized model (4), ṗ = v, v̇ = τ + ω (the default). No other keys."""

    kind: str = "double_integrator"


@dataclass(frozen=True)
class Nonlinear5DOFPlant:
    """The 5-DOF model (1)-(2) of ``vehicle`` (3-D only; default: the BlueROV2 Heavy, see
    :class:`uuv_marl.nonlinear.VehicleParams`) behind a feedback linearization through a
    nominal model whose parameters are perturbed by a seeded uniform factor in
    [1 - model_error, 1 + model_error] (``model_error_seed``, the same nominal model for every
    copy). The controller's τ is the desired earth-frame acceleration η̈; the body forces are
    saturated at ``vehicle.tau_max`` when ``thruster_limits``. The configured disturbance
    terms act as body-frame forces ω̄ = diag(M) ω (so ω keeps its units of acceleration), and
    an earth-frame ``current`` (m/s) acts through the relative velocity; ``current_known``
    lets the linearization compensate it. Leaving |pitch| <= ``max_pitch`` ends the episode
    (terminated, info ``out_of_envelope``), well before J(η)'s singularity.

    ``vehicles`` (a heterogeneous fleet; null: every vehicle is ``vehicle``): one mapping per
    vehicle of :class:`~uuv_marl.nonlinear.VehicleParams` fields that vehicle i has
    differently from ``vehicle`` (``{}``: none), e.g. ``{mass: 20.0, tau_max: [...]}``.
    Overrides rather than full parameter sets, so a fleet of two kinds is two short lines.
    Each vehicle's nominal model is its own parameters times the same ``model_error``
    factors (one draw from ``model_error_seed``), so vehicles of one kind share one model.
    """

    kind: str = "nonlinear_5dof"
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    vehicles: Union[None, tuple[Mapping[str, Any], ...]] = None
    model_error: float = 0.0
    model_error_seed: int = 0
    current: tuple[float, ...] = (0.0, 0.0, 0.0)  # m/s, earth frame
    current_known: bool = False
    thruster_limits: bool = True
    substeps: int = 2  # RK4 substeps per dt
    max_pitch: float = 1.2  # rad

    def fleet(self, n_vehicles: int) -> tuple[VehicleParams, ...]:
        """The true parameters of each of the ``n_vehicles`` vehicles (validated on load)."""
        if self.vehicles is None:
            return (self.vehicle,) * n_vehicles
        base = schema.to_dict(self.vehicle)
        return tuple(schema.from_mapping(VehicleParams, {**base, **v}, f"plant.vehicles[{i}]")
                     for i, v in enumerate(self.vehicles))

    def validate(self, cfg: Config, path: str) -> None:
        """3-D only, a seed, substeps, a model error, a current and a pitch envelope in
        range, every vehicle's parameters valid."""
        require(cfg.dim == 3, f"{path}.kind", self.kind, "nonlinear_5dof only with dim: 3")
        check_seed(self.model_error_seed, f"{path}.model_error_seed")
        require(1 <= self.substeps <= 1000, f"{path}.substeps", self.substeps,
                "an integer in [1, 1000]")
        require(0 <= self.model_error < 1, f"{path}.model_error", self.model_error,
                "a relative error in [0, 1)")
        require(len(self.current) == 3, f"{path}.current", self.current,
                "3 numbers: an earth-frame current (m/s)")
        in_range(self.current, f"{path}.current")
        require(0 < self.max_pitch < 1.5, f"{path}.max_pitch", self.max_pitch,
                "a pitch envelope in (0, 1.5) rad (J(η) is singular at ±π/2)")
        for fld in dataclasses.fields(self.vehicle):  # magnitudes: keep forces far from inf
            in_range(getattr(self.vehicle, fld.name), f"{path}.vehicle.{fld.name}")
        self.vehicle.validate(prefix=f"{path}.vehicle.")
        if self.vehicles is not None:
            self._validate_vehicles(cfg.n_vehicles, path)

    def _validate_vehicles(self, n: int, path: str) -> None:
        """``vehicles``: one mapping of known VehicleParams fields per vehicle, each
        vehicle's parameters valid (ranges and :meth:`VehicleParams.validate`)."""
        given = typing.cast(tuple[Mapping[str, Any], ...], self.vehicles)
        require(len(given) == n, f"{path}.vehicles", given,
                f"null or a list of {n} mappings (one per vehicle); got {len(given)}")
        names = [f.name for f in dataclasses.fields(VehicleParams)]
        for i, override in enumerate(given):
            for key in override:
                require(key in names, f"{path}.vehicles[{i}].{key}", override[key],
                        f"a known key: one of {names}")
        for i, params in enumerate(self.fleet(n)):  # types checked here, naming the entry
            where = f"{path}.vehicles[{i}]"
            for key in given[i]:
                in_range(getattr(params, key), f"{where}.{key}")
            params.validate(prefix=f"{where}.")


PlantConfig = Union[DoubleIntegratorPlant, Nonlinear5DOFPlant]  # the built-ins
#: plant kind -> its schema (built-ins and registered plug-ins); no ``kind``: the default
PLANT_KINDS: dict[str, type] = schema.tagged_union(PlantConfig, default="double_integrator")

#: plant kind -> its class
PLANTS: dict[str, type[Plant]] = {}


def register_plant(config_cls: type, plant_cls: type,
                   ranges: Mapping[str, Range] | None = None) -> str:
    """Register a plant (vehicle) kind: its config dataclass (the ``plant`` section) and its
    core class (a subclass of :class:`Plant`), with the range of every number field. Returns
    the kind name."""
    if not (isinstance(plant_cls, type) and issubclass(plant_cls, Plant)):
        raise TypeError(f"plant_cls: got {plant_cls!r}; allowed: a subclass of "
                        "uuv_marl.core.plants.Plant")
    return schema.register_kind("plant", config_cls, PLANT_KINDS, PLANTS, plant_cls, ranges)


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


class DoubleIntegrator(Plant):
    """The paper's linearized model (4), ṗ = v, v̇ = τ + ω, solved exactly over the step:
    v(t+h) = v + h τ + ∫ω,  p(t+h) = p + h v + h²/2 τ + ∫(h − s) ω(t + s) ds."""

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        dt = self.dt
        p = state.p + dt * state.v + (0.5 * dt * dt) * tau + dp
        v = state.v + dt * tau + dv
        return p, v, state.nu, state.out_of_envelope


register_plant(DoubleIntegratorPlant, DoubleIntegrator)


class VehicleGroup(NamedTuple):
    """The vehicles of a fleet that share one true and one nominal model: their indices
    ``index`` (int64, None: the whole fleet), ``params`` and ``nominal``
    (:class:`uuv_marl.nonlinear.VehicleParams`) and ``mass_diag`` (5,) the diagonal of M."""

    index: Any
    params: Any
    nominal: Any
    mass_diag: np.ndarray


def _vehicles_second(xp: Any, x: Any) -> Any:
    """(N, D, B) -> (N, B, D): the layout of :mod:`uuv_marl.nonlinear` (vectors last)."""
    return xp.moveaxis(x, -1, 1)


def _batch_last(xp: Any, x: Any) -> Any:
    """(N, B, D) -> (N, D, B), the core's layout; C-contiguous on numpy (as before the port:
    later reductions see the same memory order)."""
    moved = xp.moveaxis(x, 1, -1)
    return np.ascontiguousarray(moved) if isinstance(moved, np.ndarray) else moved


def _rows(xp: Any, x: Any, index: Any) -> Any:
    """The rows ``index`` (int64 numpy, a static gather; None: all) of ``x`` along axis 0."""
    if index is None:
        return x
    return xp.take(x, backend.asarray(xp, index, xp.int64, array_api_compat.device(x)), axis=0)


class Nonlinear5DOF(Plant):
    """The 5-DOF model (1)-(2) behind the feedback-linearizing layer, RK4 with τ held over the
    step (:mod:`uuv_marl.nonlinear`, array-API code: numpy, JAX (jit-able) and torch). ω acts
    as body forces diag(M) ω̄ with ω̄ the mean of ω over the step; leaving |pitch| <=
    max_pitch sets ``oob``.

    A heterogeneous fleet (``plant.vehicles``) is advanced one :class:`VehicleGroup` (the
    vehicles of one kind) at a time: a loop over the kinds, never over vehicles, each group
    gathered by its static indices and the results put back in vehicle order by one static
    permutation of their concatenation (no in-place writes). Each vehicle's nominal model is
    its own parameters times the same ``model_error`` factors (a generator seeded with
    ``model_error_seed`` per kind), so a fleet of one kind is the homogeneous plant bit for
    bit."""

    backends = ("numpy", "jax", "torch")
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
        #: vehicle i's row in the groups' concatenated results (None: one group)
        self.order = (None if len(kinds) == 1 else
                      np.argsort(np.concatenate([g.index for g in self.groups])))
        self.current = np.asarray(plant.current, dtype=np.float64)

    def start(self, xp: Any, p0: Any, v0: Any) -> tuple[Any, Any]:
        from uuv_marl import nonlinear
        eta, eta_dot = _vehicles_second(xp, p0), _vehicles_second(xp, v0)  # (N, B, D)
        nu = xp.moveaxis(nonlinear.earth_to_body(eta, eta_dot), 1, -1)
        return nu, ~nonlinear.pitch_ok(eta, self.plant.max_pitch)

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        from uuv_marl import nonlinear
        a, eta0, nu0 = (_vehicles_second(xp, x) for x in (tau, state.p, state.nu))
        accel = xp.broadcast_to(_vehicles_second(xp, dv / self.dt), a.shape)  # ω̄ per unit mass
        parts = [self._advance(g, *(_rows(xp, x, g.index) for x in (eta0, nu0, a, accel)))
                 for g in self.groups]
        eta, nu = parts[0] if self.order is None else (
            _rows(xp, xp.concat([part[k] for part in parts], axis=0), self.order)
            for k in (0, 1))
        v = nonlinear.body_to_earth(eta, nu)
        oob = ~nonlinear.pitch_ok(eta, self.plant.max_pitch)
        return _batch_last(xp, eta), _batch_last(xp, v), _batch_last(xp, nu), oob

    def _advance(self, g: VehicleGroup, eta: Any, nu: Any, a: Any, accel: Any
                 ) -> tuple[Any, Any]:
        """One step of the vehicles of group ``g``, arrays (n_g, B, 5)."""
        from uuv_marl import nonlinear
        plant = self.plant
        mass_diag = nonlinear.as_constant(backend.array_namespace(eta), g.mass_diag, eta)
        return nonlinear.rk4_step_linearized(
            eta, nu, a, g.nominal, g.params, self.dt, plant.substeps,
            omega_bar=mass_diag * accel, nu_c_earth=self.current,
            nu_c_hat=self.current if plant.current_known else None,
            tau_max=g.params.tau_max if plant.thruster_limits else None)


register_plant(Nonlinear5DOFPlant, Nonlinear5DOF, ranges={
    "model_error": (0.0, 0.999999, "(relative)", False),
    "current": (-10.0, 10.0, "m/s", False),
    "max_pitch": (0.0, 1.5, "rad", True),
    "vehicle.*": (-1e6, 1e6, "(SI units)", False),
    "vehicles.*": (-1e6, 1e6, "(SI units)", False),
})
