"""Configuration: frozen dataclasses loaded strictly from YAML.

A config is a YAML file in ``configs/`` (or any path) whose keys map one to one onto the
dataclasses below. Loading is strict: an unknown key, a wrong type or an invalid value raises
:class:`~uuv_marl.errors.ConfigError` naming the dotted field, the value and what is allowed.
Sections whose shape depends on a ``kind`` (leader, disturbance terms) are tagged unions: the
``kind`` picks the dataclass, so a key that the kind does not use is an error, not ignored.

The paper's Assumptions 1-3 are checked in :func:`validate` (graph connected and undirected,
at least one vehicle informed of the leader, one offset per vehicle) together with the
geometric and numeric constraints (``dt > 0``, ``r_s > 2 r_c``).

The ``controller`` section is carried as a plain mapping: the environment never reads it;
``baselines`` parses and validates it with the same strict loader.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import importlib.resources
import math
import os
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np
import yaml

from uuv_marl.errors import ConfigError, abbreviate, require
from uuv_marl.nonlinear import VehicleParams

Matrix = tuple[tuple[float, ...], ...]
Vector = Union[float, tuple[float, ...]]


# --------------------------------------------------------------------------------------------
# Leader trajectories (tagged union on ``kind``)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HelixLeader:
    """The paper's helix: p_l = [c_x + R cos(wt), c_y + R sin(wt), c_z + climb t], zero angles."""

    kind: str = "helix"
    radius: float = 20.0  # m
    rate: float = 0.1  # rad/s
    climb: float = 0.1  # m/s (ignored in 2-D, where the helix is its circle)
    center: tuple[float, ...] = (0.0, 0.0, 0.0)  # m


@dataclass(frozen=True)
class CircleLeader:
    """A horizontal circle: p_l = [c_x + R cos(wt), c_y + R sin(wt), c_z]."""

    kind: str = "circle"
    radius: float = 20.0
    rate: float = 0.1
    center: tuple[float, ...] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LineLeader:
    """Constant velocity: p_l = start + velocity * t."""

    kind: str = "line"
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    velocity: tuple[float, ...] = (1.0, 0.0, 0.0)  # m/s


@dataclass(frozen=True)
class LawnmowerLeader:
    """A smooth survey pattern: x advances at ``speed``, y sweeps ±``amplitude`` sinusoidally.

    p_l = [x0 + speed*t, y0 + amplitude*sin(2π t/period), z0]; analytic and C^∞, so the leader
    acceleration g_l is bounded (|g_l| = amplitude (2π/period)^2), as the paper's (5) requires.
    """

    kind: str = "lawnmower"
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    speed: float = 0.5  # m/s along x
    amplitude: float = 10.0  # m
    period: float = 60.0  # s


LeaderConfig = Union[HelixLeader, CircleLeader, LineLeader, LawnmowerLeader]
LEADER_KINDS: dict[str, type] = {
    "helix": HelixLeader,
    "circle": CircleLeader,
    "line": LineLeader,
    "lawnmower": LawnmowerLeader,
}


# --------------------------------------------------------------------------------------------
# Disturbance terms (tagged union on ``kind``); the disturbance is the sum of its terms
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperDisturbance:
    """Section 4.1's formula, the same for every vehicle, times ``scale``.

    In 2-D the channels (x, y, psi) take the paper's channels 1, 2 and 5.
    """

    kind: str = "paper"
    scale: float = 1.0


@dataclass(frozen=True)
class GaussMarkovDisturbance:
    """First-order Gauss-Markov (Ornstein-Uhlenbeck) current, exact discretization.

    dω = -(ω - mean)/tau_c dt + sigma*sqrt(2/tau_c) dW: stationary std ``sigma``, correlation
    time ``tau_c``; started from the stationary law at reset. ``per_vehicle`` gives each vehicle
    its own realization; otherwise one fleet-wide current.
    """

    kind: str = "gauss_markov"
    mean: Vector = 0.0  # m/s^2, scalar or one per channel
    sigma: Vector = 0.2  # m/s^2
    tau_c: float = 10.0  # s
    per_vehicle: bool = False


@dataclass(frozen=True)
class WavesDisturbance:
    """Sum of sinusoids with random phases drawn at reset: Σ_k a_k sin(2π t / T_k + φ_k).

    ``amplitude`` is per component (scalar: the same for all components) and applies to every
    channel; phases are independent per channel (and per vehicle if ``per_vehicle``).
    """

    kind: str = "waves"
    amplitude: Vector = 0.3  # m/s^2
    periods: tuple[float, ...] = (6.0, 9.0, 14.0)  # s
    per_vehicle: bool = False


@dataclass(frozen=True)
class ConstantDisturbance:
    """A constant ω (a steady current force), scalar or one value per channel."""

    kind: str = "constant"
    value: Vector = 0.5


@dataclass(frozen=True)
class NoDisturbance:
    """ω = 0."""

    kind: str = "none"


DisturbanceTerm = Union[
    PaperDisturbance, GaussMarkovDisturbance, WavesDisturbance, ConstantDisturbance, NoDisturbance
]
DISTURBANCE_KINDS: dict[str, type] = {
    "paper": PaperDisturbance,
    "gauss_markov": GaussMarkovDisturbance,
    "waves": WavesDisturbance,
    "constant": ConstantDisturbance,
    "none": NoDisturbance,
}


# --------------------------------------------------------------------------------------------
# Fleet, graph, formation, reward, observation
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InitialConfig:
    """Initial state at reset.

    ``positions``: an explicit (N, D) list, or ``"random"``: the formation slots around the
    leader's start plus uniform noise of half-width ``spread`` (spatial axes only), redrawn
    until every pair is at least ``min_separation`` apart. ``noise``: std (m) of a Gaussian
    perturbation of the spatial coordinates added at every reset (0 = deterministic start).
    """

    positions: Union[str, Matrix] = "random"
    velocities: Union[None, Matrix] = None  # None: zeros
    spread: float = 10.0  # m
    noise: float = 0.0  # m
    min_separation: float = 1.0  # m


@dataclass(frozen=True)
class GraphConfig:
    """Communication graph A and leader access θ.

    ``adjacency``: explicit (N, N) 0/1 matrix or a preset: ``paper`` (N = 4), ``ring``,
    ``complete``, ``star``, ``line``, ``random_geometric`` (N points uniform in the unit square,
    linked within ``radius``, redrawn from ``seed`` until connected).
    ``leader_access``: explicit list of N 0/1 flags or a preset: ``paper`` (0,0,1,1),
    ``first`` (vehicle 0 only), ``all``.
    """

    adjacency: Union[str, Matrix] = "ring"
    leader_access: Union[str, tuple[int, ...]] = "first"
    radius: float = 0.6
    seed: int = 0


@dataclass(frozen=True)
class FormationConfig:
    """Desired offsets ε_i from the leader (the paper never gives them).

    ``offsets``: explicit (N, S) or (N, D) list (m; missing angle columns are zero) or a preset
    (``square``, ``diamond``, ``line``, ``wedge``, ``ring``), multiplied by ``scale``.
    """

    offsets: Union[str, Matrix] = "ring"
    scale: float = 1.0


@dataclass(frozen=True)
class RewardConfig:
    """Per-vehicle reward r_i = -(w_f‖e_pi‖ + w_v‖e_vi‖ + w_u‖τ_i/τ_max‖² + w_c·c_i + w_p·h_i).

    c_i: vehicles in contact with i (‖d_ij‖ <= 2 r_c); h_i = Σ_j clip((r_s - ‖d_ij‖) /
    (r_s - 2 r_c), 0, 1), a hinge that grows from 0 at the safety radius to 1 at contact
    (shaping that warns a learner before the collision penalty; off by default). With
    obstacles, w_c also weighs the obstacles i touches (info ``reward_obstacle``).
    """

    formation: float = 1.0  # w_f, per metre of formation error
    velocity: float = 0.1  # w_v, per m/s of velocity error
    effort: float = 0.01  # w_u, per unit of normalized squared control
    collision: float = 10.0  # w_c, per pair in contact this step
    proximity: float = 0.0  # w_p, per unit of the proximity hinge


@dataclass(frozen=True)
class ObservationConfig:
    """Observation options.

    ``max_neighbors``: number of neighbour slots K (None: N - 1). With K < N - 1 the slots hold
    the linked vehicles first, then the nearest. Quantities are clipped to the Box bounds
    (``position_bound`` m for positions and position errors, ``velocity_bound`` m/s for
    velocities), which act as the sensor range. ``relative_velocity``: each neighbour slot
    also carries v_i − v_j (spatial) of a vehicle within the safety radius r_s, what a
    safety filter needs (an observation change, off by default so that the default layout
    and the models trained on it stay valid: ``ObsLayout.rel_velocity``).
    ``sensing_radius`` (m, >= r_s; null: r_s): the range of the slots' ``near`` flag,
    relative position and relative velocity. A safety filter needs to see a vehicle before
    it is too close to stop (BENCHMARKS.md); the APF still acts within r_s only.
    """

    max_neighbors: Union[None, int] = None
    position_bound: float = 1000.0
    velocity_bound: float = 100.0
    relative_velocity: bool = False
    sensing_radius: Union[None, float] = None

    def sensing(self, safety_radius: float) -> float:
        """The radius within which the slots see other vehicles: sensing_radius or r_s."""
        return safety_radius if self.sensing_radius is None else float(self.sensing_radius)


# --------------------------------------------------------------------------------------------
# Communication: message loss, delay and range of the neighbour links and the leader's
# broadcast (the simulator side is uuv_marl.core.comm). Off by default.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NoLoss:
    """Every message sent on a link is delivered."""

    kind: str = "none"


@dataclass(frozen=True)
class BernoulliLoss:
    """Each message is lost independently with probability ``rate``."""

    kind: str = "bernoulli"
    rate: float = 0.0  # probability in [0, 1]


@dataclass(frozen=True)
class GilbertElliottLoss:
    """Bursty loss: each link is a two-state Markov chain (good G, bad B), advanced once a
    step before the message is sent: G -> B with probability ``p_gb``, B -> G with ``p_bg``;
    a message is lost with probability ``loss_good`` in G and ``loss_bad`` in B. The chain
    starts in its stationary law (P(B) = p_gb / (p_gb + p_bg)) at every reset."""

    kind: str = "gilbert_elliott"
    p_gb: float = 0.05  # probability per step
    p_bg: float = 0.25  # probability per step
    loss_good: float = 0.0  # probability
    loss_bad: float = 1.0  # probability


@dataclass(frozen=True)
class NoDelay:
    """A message sent at step k is seen at step k."""

    kind: str = "none"


@dataclass(frozen=True)
class FixedDelay:
    """A message sent at step k is seen at step k + ``steps``."""

    kind: str = "fixed"
    steps: int = 0


@dataclass(frozen=True)
class UniformDelay:
    """A message sent at step k is seen at step k + d, d uniform on the integers
    [``min_steps``, ``max_steps``], drawn per message; the receiver keeps the newest."""

    kind: str = "uniform"
    min_steps: int = 0
    max_steps: int = 0


LossConfig = Union[NoLoss, BernoulliLoss, GilbertElliottLoss]
DelayConfig = Union[NoDelay, FixedDelay, UniformDelay]
LOSS_KINDS: dict[str, type] = {"none": NoLoss, "bernoulli": BernoulliLoss,
                               "gilbert_elliott": GilbertElliottLoss}
DELAY_KINDS: dict[str, type] = {"none": NoDelay, "fixed": FixedDelay, "uniform": UniformDelay}
MAX_DELAY_STEPS = 10_000  # the receivers' ring buffers hold max delay + 1 steps


@dataclass(frozen=True)
class ChannelConfig:
    """One message channel: ``loss`` and ``delay`` per link, and ``range`` (m, null: no
    limit): a link exists only while its two ends are at most ``range`` apart (the leader's
    broadcast: vehicle to the virtual leader's position)."""

    loss: LossConfig = field(default_factory=NoLoss)
    delay: DelayConfig = field(default_factory=NoDelay)
    range: Union[None, float] = None

    @property
    def active(self) -> bool:
        """Whether this channel differs from perfect, instantaneous, unlimited links."""
        return not (isinstance(self.loss, NoLoss) and isinstance(self.delay, NoDelay)
                    and self.range is None)

    @property
    def max_delay(self) -> int:
        """The largest delay in steps (0 without delay)."""
        d = self.delay
        return d.steps if isinstance(d, FixedDelay) else \
            d.max_steps if isinstance(d, UniformDelay) else 0


@dataclass(frozen=True)
class CommunicationConfig:
    """Communication of the neighbour messages (vehicle j's position and velocity, what
    vehicle i's slot of j is computed from) and of the leader's broadcast (its position,
    velocity and acceleration, to the vehicles with θ_i = 1). A receiver acts on the newest
    message it has received (zero-order hold); with any of it on (``enabled``), the
    observation carries each message's age (s)."""

    neighbours: ChannelConfig = field(default_factory=ChannelConfig)
    leader: ChannelConfig = field(default_factory=ChannelConfig)

    @property
    def enabled(self) -> bool:
        return self.neighbours.active or self.leader.active


# --------------------------------------------------------------------------------------------
# Sensing: noise and bias on what each vehicle measures (the simulator side is
# uuv_marl.core.sensing). Off by default; scores and rewards always use the truth.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PositionFixConfig:
    """The vehicle's own position fix (USBL-like), on the S spatial axes: a fix every
    ``interval`` steps (at steps 0, interval, 2 interval, ...), held in between; each fix is
    the true position plus white noise of std ``noise`` (m) plus the vehicle's bias, drawn at
    every reset with std ``bias`` (m) per axis and constant over the episode."""

    noise: float = 0.0  # m
    bias: float = 0.0  # m
    interval: int = 1  # steps


@dataclass(frozen=True)
class VelocitySensorConfig:
    """The vehicle's own velocity (DVL-like), on the S spatial axes, every step: the truth
    plus white noise of std ``noise`` (m/s) plus a per-vehicle bias drawn at every reset with
    std ``bias`` (m/s)."""

    noise: float = 0.0  # m/s
    bias: float = 0.0  # m/s


@dataclass(frozen=True)
class RelativeSensorConfig:
    """The relative position d_ij and velocity v_i - v_j of the vehicles nearby (sonar-like),
    every step: the truth plus white noise of std ``position_noise`` (m) and
    ``velocity_noise`` (m/s) per axis, independent per ordered pair; the slots' ``near`` flag
    is decided on the measured distance."""

    position_noise: float = 0.0  # m
    velocity_noise: float = 0.0  # m/s


@dataclass(frozen=True)
class SensingConfig:
    """What each vehicle measures of itself and of its neighbours. The observation (so every
    controller and observer) sees the measurements, the neighbour messages carry the sender's
    measured position and velocity; the scores and rewards use the truth."""

    position: PositionFixConfig = field(default_factory=PositionFixConfig)
    velocity: VelocitySensorConfig = field(default_factory=VelocitySensorConfig)
    relative: RelativeSensorConfig = field(default_factory=RelativeSensorConfig)

    @property
    def enabled(self) -> bool:
        p, v, r = self.position, self.velocity, self.relative
        return bool(p.noise or p.bias or p.interval != 1 or v.noise or v.bias
                    or r.position_noise or r.velocity_noise)


MAX_FIX_INTERVAL = 10**6  # steps
MAX_OBSTACLES = 4096


# --------------------------------------------------------------------------------------------
# Obstacles: static spheres / vertical cylinders (3-D) and circles (2-D), given or placed at
# random per episode (the simulator side is uuv_marl.core.obstacles). Off by default.
# --------------------------------------------------------------------------------------------
#: obstacle kinds per dimension: a ball (sphere in 3-D, circle in 2-D) or a vertical cylinder
OBSTACLE_KINDS: dict[int, tuple[str, ...]] = {3: ("sphere", "cylinder"), 2: ("circle",)}
#: candidate draws per random obstacle before its clearance counts as unsatisfiable
PLACEMENT_DRAWS = 64
#: instants at which the leader's path is sampled for the placement clearance (a polyline)
PATH_SAMPLES = 256


@dataclass(frozen=True)
class ObstacleSpec:
    """One static obstacle. ``kind``: ``sphere`` or ``cylinder`` in 3-D, ``circle`` in 2-D.
    ``center`` (S numbers, m) and ``radius`` (m). A cylinder is vertical (its axis along z
    through ``center``'s x, y); ``height`` (m, cylinders only): its extent along z, centred on
    ``center[2]``, with flat caps; null: infinite (a pillar from seabed to surface)."""

    kind: str = "sphere"
    center: tuple[float, ...] = (0.0, 0.0, 0.0)
    radius: float = 1.0  # m
    height: Union[None, float] = None  # m, cylinders only; null: infinite


@dataclass(frozen=True)
class RandomObstacles:
    """``count`` obstacles of ``kind`` (null: the ball of the dimension, a sphere in 3-D, a
    circle in 2-D) placed anew at every reset: centre uniform in ``region`` (S rows [low,
    high], m), radius uniform in ``radius`` [low, high] (m), cylinders of ``height`` (null:
    infinite). ``clearance`` (m, null: none): every obstacle's surface stays at least this
    far from every vehicle's start slot (the formation slots around the leader's start, or the
    explicit initial positions; the random spread is not included) and from the leader's
    path over the episode (a polyline through PATH_SAMPLES instants; for a cylinder the
    horizontal distance); a candidate that violates it is redrawn, at most PLACEMENT_DRAWS
    times. Obstacles may overlap each other."""

    count: int = 0
    kind: Union[None, str] = None
    radius: tuple[float, float] = (0.5, 1.0)  # m
    region: Matrix = ()  # S rows [low, high], m
    height: Union[None, float] = None  # m, cylinders only
    clearance: Union[None, float] = None  # m


@dataclass(frozen=True)
class ObstaclesConfig:
    """Static obstacles: the ``fixed`` ones and ``random.count`` placed per episode
    (``uuv_marl.core.obstacles``). A vehicle is in contact with an obstacle when the signed
    distance from its centre to the obstacle's surface is <= r_c (``collision_radius``),
    counted apart from vehicle-vehicle contacts (infos ``obstacle_contact``,
    ``obstacle_events``, ``min_obstacle_distance``). With any obstacle the observation
    carries the ``nearest`` (null: all) obstacles seen within ``sensing_radius`` (m of surface
    distance; null: ``observation.sensing_radius``, else r_s): flag, signed distance and
    outward normal of each (``uuv_marl.obs``)."""

    fixed: tuple[ObstacleSpec, ...] = ()
    random: RandomObstacles = field(default_factory=RandomObstacles)
    nearest: Union[None, int] = None
    sensing_radius: Union[None, float] = None

    @property
    def count(self) -> int:
        """O, the number of obstacles of every episode."""
        return len(self.fixed) + self.random.count

    @property
    def enabled(self) -> bool:
        return self.count > 0

    @property
    def observed(self) -> int:
        """M, the obstacle slots of the observation (0 when off)."""
        return self.count if self.nearest is None else min(self.nearest, self.count)

    def sensing(self, observation: ObservationConfig, safety_radius: float) -> float:
        """The surface distance (m) within which a vehicle observes an obstacle."""
        if self.sensing_radius is not None:
            return float(self.sensing_radius)
        return observation.sensing(safety_radius)


# --------------------------------------------------------------------------------------------
# Plant kinds (tagged union on ``kind``; the simulator side is uuv_marl.core.plants)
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
        base = to_dict(self.vehicle)
        return tuple(from_mapping(VehicleParams, {**base, **v}, f"plant.vehicles[{i}]")
                     for i, v in enumerate(self.vehicles))


PlantConfig = Union[DoubleIntegratorPlant, Nonlinear5DOFPlant]
PLANT_KINDS: dict[str, type] = {
    "double_integrator": DoubleIntegratorPlant,
    "nonlinear_5dof": Nonlinear5DOFPlant,
}


@dataclass(frozen=True)
class Config:
    """The full scenario. See ``configs/*.yaml`` for documented examples."""

    name: str = "custom"
    dim: int = 3
    n_vehicles: int = 4
    dt: float = 0.01  # s
    max_cycles: int = 2000
    collision_radius: float = 0.3  # r_c, m: collision when ‖d_ij‖ <= 2 r_c
    safety_radius: float = 0.8  # r_s, m: collision-avoidance neighbours within r_s
    tau_max: Union[float, tuple[float, ...], Matrix] = 50.0  # m/s^2, action scale
    terminate_on_collision: bool = False
    plant: PlantConfig = field(default_factory=DoubleIntegratorPlant)
    initial: InitialConfig = field(default_factory=InitialConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    leader: LeaderConfig = field(default_factory=HelixLeader)
    disturbance: tuple[DisturbanceTerm, ...] = (PaperDisturbance(),)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    communication: CommunicationConfig = field(default_factory=CommunicationConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    obstacles: ObstaclesConfig = field(default_factory=ObstaclesConfig)
    controller: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n_dof(self) -> int:
        """D: 5 in 3-D (x, y, z, θ, ψ), 3 in 2-D (x, y, ψ)."""
        return 5 if self.dim == 3 else 3

    @property
    def n_spatial(self) -> int:
        """S: the number of position components used for distances."""
        return self.dim

    @property
    def vehicle_tau_max(self) -> np.ndarray:
        """(N, D) float64: vehicle i's saturation τ_max per channel (m/s^2), from ``tau_max``
        given as one number (the whole fleet), D numbers (one per channel) or N rows of D
        numbers (a heterogeneous fleet: one row per vehicle). A fresh array."""
        return np.broadcast_to(np.asarray(self.tau_max, dtype=np.float64),
                               (self.n_vehicles, self.n_dof)).copy()


# --------------------------------------------------------------------------------------------
# Strict loading
# --------------------------------------------------------------------------------------------
_TAGGED = {LeaderConfig: LEADER_KINDS, DisturbanceTerm: DISTURBANCE_KINDS,
           PlantConfig: PLANT_KINDS, LossConfig: LOSS_KINDS, DelayConfig: DELAY_KINDS}
#: the kind of a tagged section written without ``kind`` (the paper configs omit the plant)
_DEFAULT_KIND = {PlantConfig: "double_integrator"}

#: deepest nesting of lists/mappings accepted in a YAML file or a ``controller`` mapping
#: (the configs need 4; the bound keeps parsers and copies far from Python's recursion limit)
MAX_DEPTH = 32
#: most extra nodes that YAML aliases may add when expanded (a config needs a handful; an
#: "alias bomb" of a few hundred bytes expands to billions)
MAX_ALIAS_NODES = 10_000
#: largest YAML file read (bytes): an explicit 1000 x 1000 adjacency is about 6 MB
MAX_YAML_BYTES = 64 * 2**20
#: most entries of a plain ``controller`` mapping (nested values included)
MAX_MAPPING_ITEMS = 100_000
#: largest seed: numpy's generators take any non-negative integer; 2**64 - 1 is one word
MAX_SEED = 2**64 - 1


def _type_name(tp: Any) -> str:
    if tp is type(None):
        return "null"
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _is_int(value: Any) -> bool:
    """An integer (Python or numpy), not a bool: users compute overrides with numpy."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_number(value: Any) -> bool:
    return _is_int(value) or isinstance(value, (float, np.floating))


def _coerce(value: Any, tp: Any, path: str) -> Any:
    """Convert a YAML value to annotation ``tp`` or raise ConfigError naming ``path``."""
    if tp in _TAGGED:
        return _tagged(value, _TAGGED[tp], path, _DEFAULT_KIND.get(tp))
    if isinstance(value, np.ndarray):  # an array where a list is expected: same rules
        value = value.tolist()
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        errors = []
        for option in typing.get_args(tp):
            try:
                return _coerce(value, option, path)
            except ConfigError as err:
                errors.append(err.allowed)
        raise ConfigError(path, value, " or ".join(dict.fromkeys(errors)))
    if tp is Any:
        return value
    if tp is type(None):
        require(value is None, path, value, "null")
        return None
    if dataclasses.is_dataclass(tp):
        return from_mapping(typing.cast(type, tp), value, path)
    if origin is tuple:
        args = typing.get_args(tp)
        require(isinstance(value, (list, tuple)), path, value, f"a list ({_type_name(tp)})")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        require(len(value) == len(args), path, value, f"a list of {len(args)} items")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_coerce(v, a, f"{path}[{i}]") for i, (v, a) in pairs)
    if origin in (collections.abc.Mapping, dict) or tp is dict:
        require(isinstance(value, Mapping), path, value, "a mapping")
        return _plain_copy(value, path, [0], 0)
    if tp is bool:
        require(isinstance(value, (bool, np.bool_)), path, value, "true or false")
        return bool(value)
    if tp is int:
        require(_is_int(value), path, value, "an integer")
        return int(value)
    if tp is float:
        require(_is_number(value), path, value, "a number")
        if isinstance(value, np.floating) and value.dtype.itemsize < 8:
            # np.float32(0.01) is 0.009999999776 as a double; the user meant the decimal
            # that numpy prints (the shortest that round-trips in float32)
            return float(str(value))
        try:
            return float(value)
        except OverflowError:  # an int beyond float range (10**400): not a physical value
            rng = range_text(path)
            raise ConfigError(path, value, "a finite number" + (f" in {rng}" if rng else "")
                              ) from None
    if tp is str:
        require(isinstance(value, str), path, value, "a string")
        return str(value)
    raise TypeError(f"unsupported annotation {tp!r} at {path}")  # a bug in this module


def _plain_copy(value: Any, path: str, count: list[int], depth: int) -> Any:
    """A deep copy of free-form data (the ``controller`` mapping) as plain Python values.

    numpy scalars/arrays become numbers/lists; non-finite floats, nesting deeper than
    MAX_DEPTH and more than MAX_MAPPING_ITEMS entries are errors (``copy.deepcopy`` would hit
    the recursion limit or copy a shared-reference bomb entry by entry).
    """
    require(depth <= MAX_DEPTH, path, value, f"at most {MAX_DEPTH} levels of nesting")
    count[0] += 1
    require(count[0] <= MAX_MAPPING_ITEMS, path, value,
            f"at most {MAX_MAPPING_ITEMS} entries in all")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, Mapping):
        return {k: _plain_copy(v, f"{path}.{k}", count, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        out = [_plain_copy(v, f"{path}[{i}]", count, depth + 1) for i, v in enumerate(value)]
        return out if isinstance(value, list) else tuple(out)
    if isinstance(value, float):
        require(math.isfinite(value), path, value, "a finite number")
    elif not isinstance(value, (str, int, type(None))):
        raise ConfigError(path, value, "plain data: numbers, strings, booleans, null, lists "
                          "and mappings")
    return value


def _tagged(value: Any, kinds: dict[str, type], path: str, default: str | None = None) -> Any:
    if dataclasses.is_dataclass(value) and type(value) in kinds.values():
        return value
    require(isinstance(value, Mapping), path, value, f"a mapping with kind in {sorted(kinds)}")
    kind = value.get("kind", default)
    require(isinstance(kind, str) and kind in kinds, f"{path}.kind", kind,
            f"one of {sorted(kinds)}")
    return from_mapping(kinds[kind], {"kind": kind, **value}, path)


def strict_params(cls: type, given: Mapping[str, Any], path: str) -> Any:
    """``cls(**given)`` for a parameters dataclass that validates itself: an unknown key or
    a ConfigError from ``cls`` is re-raised naming ``<path>.<field>``."""
    allowed = [f.name for f in dataclasses.fields(cls) if f.init]
    for key in given:
        require(key in allowed, f"{path}.{key}", given[key], f"a known key: one of {allowed}")
    try:
        return cls(**given)
    except ConfigError as err:
        raise ConfigError(f"{path}.{err.field}", err.value, err.allowed) from None


def from_mapping(cls: type, data: Any, path: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and wrong types.

    ``path`` is the dotted name of the mapping in error messages ("" at the top level).
    """
    if isinstance(data, cls):
        return data
    require(isinstance(data, Mapping), path or "config", data,
            f"a mapping of {cls.__name__} fields")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    prefix = f"{path}." if path else ""
    for key in data:
        require(isinstance(key, str) and key in names, prefix + str(key), data[key],
                f"a known key: one of {names}")
    kwargs = {key: _coerce(data[key], hints[key], prefix + str(key)) for key in data}
    return cls(**kwargs)


def _merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: mappings merge key by key, anything else replaces. A tagged
    section (a mapping with ``kind``) is replaced when the override names another kind, as
    the keys of one kind mean nothing to another; ``leader`` is always replaced."""
    out = dict(base)
    for key, value in overrides.items():
        old = out.get(key)
        other_kind = (isinstance(value, Mapping) and isinstance(old, Mapping)
                      and "kind" in value and value["kind"] != old.get("kind"))
        if isinstance(value, Mapping) and isinstance(old, Mapping) and key != "leader" \
                and not other_kind:
            out[key] = _merge(old, value)
        else:
            out[key] = value
    return out


def to_dict(cfg: Any) -> Any:
    """The plain-data (YAML-ready) form of a config or any of its sections."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, Mapping):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg


def config_path(name: str) -> Path:
    """Resolve a config name (``paper_3d``) or path to a YAML file."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    if "/" not in name and "\\" not in name and name not in ("", ".", ".."):
        bundled = importlib.resources.files("uuv_marl.configs") / f"{name}.yaml"
        if bundled.is_file():
            return Path(str(bundled))
    available = sorted(p.name[:-5] for p in importlib.resources.files("uuv_marl.configs").iterdir()
                       if p.name.endswith(".yaml"))
    raise ConfigError("config", name, f"an existing .yaml path or a bundled name: {available}")


# --------------------------------------------------------------------------------------------
# YAML: strict, bounded
# --------------------------------------------------------------------------------------------
# YAML 1.1 (PyYAML) reads ``1e-2`` and ``1e5`` as strings: its float needs a dot and a signed
# exponent. People write them as numbers, so floats resolve as in YAML 1.2: a dot or an
# exponent (sign optional). Plain integers keep resolving as ints (the int resolver follows).
_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[eE][-+]?[0-9]+)
    |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader plus: duplicate keys are errors, YAML 1.2 floats, bounded nesting depth.

    Alias expansion is bounded separately (:func:`_check_aliases`) on the composed graph,
    before anything is constructed.
    """

    yaml_implicit_resolvers = {
        first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def __init__(self, stream: str, name: str) -> None:
        super().__init__(stream)
        self.name = name
        self.depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        # the composer recurses once per nesting level: 20,000 levels overflow the stack
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(f"{self.name}: line {mark.line + 1}", "<nested too deep>",
                                  f"at most {MAX_DEPTH} levels of nested lists/mappings")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<" merges: later keys override merged ones (YAML spec)
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    first = seen.get(key)
                except TypeError:  # an unhashable key: SafeLoader reports it below
                    continue
                if first is not None:
                    raise ConfigError(f"{self.name}: line {line}", key,
                                      f"unique keys in a mapping; {abbreviate(key)} is "
                                      f"already set on line {first}")
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


for _first in "-+0123456789.":
    _StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, [_first])
# the float resolver must come before the int one for each first character (as in PyYAML),
# otherwise "1.5" would be tried as int first; int's regex rejects a dot, so order only
# matters for clarity, but keep float first as SafeLoader does
for _first, _resolvers in _StrictLoader.yaml_implicit_resolvers.items():
    _resolvers.sort(key=lambda r: r[0] != "tag:yaml.org,2002:float")


def _check_aliases(node: Any, name: str) -> None:
    """Refuse a composed YAML graph whose aliases expand to more than MAX_ALIAS_NODES extra
    nodes (or that is recursive), in time linear in the file's size."""
    sizes: dict[int, float] = {}

    def size(n: Any) -> float:
        key = id(n)
        if key in sizes:
            return sizes[key]
        sizes[key] = math.inf  # seen again while being counted: a recursive alias
        if isinstance(n, yaml.SequenceNode):
            total = 1 + sum(size(c) for c in n.value)
        elif isinstance(n, yaml.MappingNode):
            total = 1 + sum(size(k) + size(v) for k, v in n.value)
        else:
            total = 1
        sizes[key] = total
        return total

    expanded = size(node)
    extra = expanded - len(sizes)
    if extra > MAX_ALIAS_NODES:
        much = "infinitely many (recursive)" if math.isinf(extra) else f"{extra:.3g}"
        raise ConfigError(name, "<YAML anchors and aliases>",
                          f"aliases that expand to at most {MAX_ALIAS_NODES} extra values; "
                          f"these expand to {much}")


def parse_yaml(text: str, name: str = "<string>") -> Any:
    """Parse YAML text strictly (see :class:`_StrictLoader`); errors name ``name`` and line."""
    loader = _StrictLoader(text, name)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_aliases(node, name)
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
        where = f"{name}: line {mark.line + 1}" if mark is not None else name
        problem = getattr(err, "problem", None) or str(err)
        raise ConfigError(where, "<invalid YAML>", f"valid YAML ({problem})") from None
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping (empty file -> {}): UTF-8, strict (see :func:`parse_yaml`)."""
    name = str(path)
    try:
        with open(path, "rb") as fh:
            # check the size first: read(n) allocates n bytes up front (64 MiB per load)
            size = os.fstat(fh.fileno()).st_size
            raw = fh.read(min(size, MAX_YAML_BYTES) + 1)
    except OSError as err:
        raise ConfigError(name, "<unreadable>", f"a readable YAML file ({err.strerror})") from None
    require(len(raw) <= MAX_YAML_BYTES, name, f"<more than {MAX_YAML_BYTES} bytes>",
            f"a YAML file of at most {MAX_YAML_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise ConfigError(f"{name}: line {line}", raw[err.start: err.start + 8],
                          f"UTF-8 text (byte {err.start} is not)") from None
    data = parse_yaml(text, name) or {}
    require(isinstance(data, Mapping), name, type(data).__name__, "a YAML mapping")
    return dict(data)


def load_config(config: str | Path | Mapping[str, Any] | Config = "paper_3d",
                **overrides: Any) -> Config:
    """Load and validate a config from a bundled name, a path, a mapping or a Config.

    Keyword overrides replace top-level keys; mapping values merge into their section
    (``initial={"noise": 0.5}`` keeps the other initial-state keys). The result is validated.
    """
    if isinstance(config, Config):
        data = to_dict(config)
    elif isinstance(config, Mapping):
        data = dict(config)
    elif isinstance(config, (str, Path)):
        data = read_yaml(config_path(str(config)))
    else:
        raise ConfigError("config", config, "a bundled name, a YAML path, a mapping or a Config")
    data = _merge(data, overrides)
    if isinstance(data.get("disturbance"), Mapping):  # one term may be written without a list
        data["disturbance"] = [data["disturbance"]]
    cfg = from_mapping(Config, data)
    validate(cfg)
    return cfg


# --------------------------------------------------------------------------------------------
# Validation (the paper's Assumptions 1-3 and the numeric constraints)
# --------------------------------------------------------------------------------------------
# Physical ranges. Every float of a config is finite and inside its range, so that no
# accepted config can overflow to inf/NaN in an episode: positions stay below ~1e6 m, speeds
# and accelerations below ~1e4, and products with reward weights far below float64's 1e308
# (the float32 observation Box is bounded by position_bound <= 1e7). The ranges are wide: they
# exclude no vehicle, ocean or simulation anyone runs. docs/GUIDE.md lists them.
# Each entry: (low, high, unit, low end open). Keys are dotted fields with list indices
# dropped ("disturbance.sigma" covers disturbance[2].sigma); "*" covers every field below.
POSITION = 1e6  # m: positions, centres, starts, offsets
SPEED = 1e4  # m/s: initial velocities
ACCEL = 1e4  # m/s^2: tau_max, disturbance magnitudes
LEADER_SPEED = 100.0  # m/s, leader climb/speed/velocity; rad/s for its rate
TIME = 1e6  # s: periods, correlation times
WEIGHT = 1e6  # reward weights
MAX_CYCLES = 10**9
START_DRAWS = 1000  # the fleet's redraws of random initial positions at reset
MAX_VEHICLES = 10**6  # a hard cap before the memory estimate (which is then the real bound)

RANGES: dict[str, tuple[float, float, str, bool]] = {
    "dt": (0.0, 1.0, "s", True),
    "collision_radius": (0.0, 1e3, "m", True),
    "safety_radius": (0.0, 1e4, "m (and r_s > 2 r_c)", True),
    "tau_max": (0.0, ACCEL, "m/s^2", True),
    "initial.positions": (-POSITION, POSITION, "m", False),
    "initial.velocities": (-SPEED, SPEED, "m/s", False),
    "initial.spread": (0.0, 1e5, "m", False),
    "initial.noise": (0.0, 1e4, "m", False),
    "initial.min_separation": (0.0, 1e4, "m", False),
    "graph.adjacency": (0.0, 1.0, "(0/1 flags)", False),
    "graph.radius": (0.0, 10.0, "(unit-square distance)", True),
    "formation.offsets": (-POSITION, POSITION, "m", False),
    "formation.scale": (0.0, 1e5, "", True),
    "reward.*": (0.0, WEIGHT, "(a weight)", False),
    "observation.position_bound": (0.0, 1e7, "m", True),
    "observation.velocity_bound": (0.0, 1e5, "m/s", True),
    "observation.sensing_radius": (0.0, 1e4, "m", True),
    "communication.neighbours.loss.*": (0.0, 1.0, "(a probability)", False),
    "communication.leader.loss.*": (0.0, 1.0, "(a probability)", False),
    "communication.neighbours.range": (0.0, 1e7, "m", True),
    "communication.leader.range": (0.0, 1e7, "m", True),
    "sensing.position.noise": (0.0, 1e4, "m", False),
    "sensing.position.bias": (0.0, 1e4, "m", False),
    "sensing.velocity.noise": (0.0, 1e3, "m/s", False),
    "sensing.velocity.bias": (0.0, 1e3, "m/s", False),
    "sensing.relative.position_noise": (0.0, 1e4, "m", False),
    "sensing.relative.velocity_noise": (0.0, 1e3, "m/s", False),
    "obstacles.fixed.center": (-POSITION, POSITION, "m", False),
    "obstacles.fixed.radius": (0.0, 1e4, "m", True),
    "obstacles.fixed.height": (0.0, 1e5, "m", True),
    "obstacles.random.radius": (0.0, 1e4, "m", True),
    "obstacles.random.region": (-POSITION, POSITION, "m", False),
    "obstacles.random.height": (0.0, 1e5, "m", True),
    "obstacles.random.clearance": (0.0, 1e4, "m", False),
    "obstacles.sensing_radius": (0.0, 1e4, "m", True),
    "plant.model_error": (0.0, 0.999999, "(relative)", False),
    "plant.current": (-10.0, 10.0, "m/s", False),
    "plant.max_pitch": (0.0, 1.5, "rad", True),
    "plant.vehicle.*": (-1e6, 1e6, "(SI units)", False),
    "plant.vehicles.*": (-1e6, 1e6, "(SI units)", False),
    "leader.radius": (0.0, 1e5, "m", True),
    "leader.rate": (-LEADER_SPEED, LEADER_SPEED, "rad/s", False),
    "leader.climb": (-LEADER_SPEED, LEADER_SPEED, "m/s", False),
    "leader.center": (-POSITION, POSITION, "m", False),
    "leader.start": (-POSITION, POSITION, "m", False),
    "leader.velocity": (-LEADER_SPEED, LEADER_SPEED, "m/s", False),
    "leader.speed": (-LEADER_SPEED, LEADER_SPEED, "m/s", False),
    "leader.amplitude": (-1e5, 1e5, "m", False),
    "leader.period": (0.0, TIME, "s", True),
    "disturbance.scale": (-ACCEL, ACCEL, "", False),
    "disturbance.mean": (-ACCEL, ACCEL, "m/s^2", False),
    "disturbance.sigma": (0.0, ACCEL, "m/s^2", False),
    "disturbance.tau_c": (0.0, TIME, "s", True),
    "disturbance.amplitude": (-ACCEL, ACCEL, "m/s^2", False),
    "disturbance.periods": (0.0, TIME, "s", True),
    "disturbance.value": (-ACCEL, ACCEL, "m/s^2", False),
}


def _range_key(field_name: str) -> str | None:
    key = re.sub(r"\[\d+\]", "", field_name)
    if key in RANGES:
        return key
    head = key.rsplit(".", 1)[0] + ".*"
    return head if head in RANGES else None


def range_text(field_name: str) -> str:
    """The documented range of a field, e.g. ``"(0, 1] s"`` ("" when it has none)."""
    key = _range_key(field_name)
    if key is None:
        return ""
    lo, hi, unit, lo_open = RANGES[key]
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")


def _in_range(value: Any, field_name: str) -> None:
    """``value`` (a number or nested tuples of numbers) finite and inside the field's range."""
    key = _range_key(field_name)
    assert key is not None, field_name  # a field without a range is a bug in this module
    lo, hi, _, lo_open = RANGES[key]
    for entry, x in _flat(value):
        ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi
        if not ok:
            where = f" (entry {entry} is {x!r})" if entry else ""
            what = "finite numbers" if entry else "a finite number"
            raise ConfigError(field_name, value, f"{what} in {range_text(field_name)}{where}")


def _flat(value: Any) -> list[tuple[str, float]]:
    """(entry, number) of a number or nested tuples of numbers (entry "" for a scalar)."""
    if not isinstance(value, tuple):
        return [("", value)]
    out: list[tuple[str, float]] = []
    stack: list[tuple[str, Any]] = [(f"[{i}]", v) for i, v in reversed(list(enumerate(value)))]
    while stack:
        entry, v = stack.pop()
        if isinstance(v, tuple):
            stack.extend((f"{entry}[{j}]", w) for j, w in reversed(list(enumerate(v))))
        else:
            out.append((entry, v))
    return out


def _numbers(obj: Any, path: str) -> collections.abc.Iterator[tuple[str, Any, str, float]]:
    """(dotted field, field value, entry, number) for every float in a config tree.

    Numbers inside (nested) lists are reported against the list's field, with the entry
    (``"[2][1]"``) spelled out; the ``controller`` mapping is included.
    """
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _numbers(getattr(obj, f.name), f"{path}.{f.name}" if path else f.name)
    elif isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(obj, (list, tuple)):
        stack: list[tuple[str, Any]] = [(f"[{i}]", v) for i, v in enumerate(obj)]
        while stack:  # iterative: depth is bounded on load, but stay off the C stack anyway
            entry, v = stack.pop()
            if isinstance(v, (list, tuple)):
                stack.extend((f"{entry}[{j}]", w) for j, w in enumerate(v))
            elif dataclasses.is_dataclass(v) or isinstance(v, Mapping):
                yield from _numbers(v, path + entry)
            elif isinstance(v, float):
                yield path, obj, entry, v
    elif isinstance(obj, float):
        yield path, obj, "", obj


def _check_finite(cfg: Config) -> None:
    """No NaN/inf anywhere (controller and unused sections included), naming the field and
    its documented range. Runs first, so that no later comparison ever sees a NaN."""
    for path, value, entry, x in _numbers(cfg, ""):
        if not math.isfinite(x):
            rng = range_text(path)
            what = ("finite numbers" if entry else "a finite number") + (f" in {rng}" if rng
                                                                          else "")
            raise ConfigError(path, value, what + (f" (entry {entry} is {x!r})" if entry else ""))


def _rows(rows: Any, field_name: str, n_rows: int, widths: tuple[int, ...]) -> None:
    """An explicit matrix: exactly ``n_rows`` rows, all of one width in ``widths``.

    Checked here so that numpy never sees a ragged list ("inhomogeneous shape").
    """
    text = " or ".join(map(str, widths))
    allowed = f"a list of {n_rows} rows (one per vehicle) of {text} numbers each"
    require(len(rows) == n_rows, field_name, rows, allowed + f"; got {len(rows)} rows")
    lengths = sorted({len(r) for r in rows})
    require(len(lengths) <= 1, field_name, rows, allowed + f"; rows have lengths {lengths}")
    require(not lengths or lengths[0] in widths, field_name, rows,
            allowed + f"; rows have {lengths[0] if lengths else 0} numbers")


def _seed(value: int, field_name: str) -> None:
    require(0 <= value <= MAX_SEED, field_name, value, "an integer seed in [0, 2**64 - 1]")


def validate(cfg: Config) -> None:
    """Check every constraint; raise ConfigError naming the first violated field.

    Order matters: non-finite numbers first, then sizes and the memory estimate, then shapes
    (so numpy never sees a ragged list), then the formation (which allocates N x N arrays).
    """
    # imported here: formation imports config for the dataclasses
    from uuv_marl import formation

    _check_finite(cfg)
    # the name becomes a folder (results/<name>): no path tricks, no megabyte names
    require(0 < len(cfg.name) <= 128 and not set(cfg.name) & set("/\\\0")
            and cfg.name not in (".", ".."), "name", cfg.name,
            "1 to 128 characters, no '/', '\\' or NUL, not '.' or '..' (it names folders)")
    require(cfg.dim in (2, 3), "dim", cfg.dim, "2 or 3")
    require(1 <= cfg.n_vehicles <= MAX_VEHICLES, "n_vehicles", cfg.n_vehicles,
            f"an integer in [1, {MAX_VEHICLES}] (and a fleet that fits in memory)")
    _in_range(cfg.dt, "dt")
    require(1 <= cfg.max_cycles <= MAX_CYCLES, "max_cycles", cfg.max_cycles,
            f"an integer in [1, {MAX_CYCLES}]")
    require(cfg.collision_radius > 0, "collision_radius", cfg.collision_radius, "r_c > 0 (m)")
    _in_range(cfg.collision_radius, "collision_radius")
    require(cfg.safety_radius > 2 * cfg.collision_radius, "safety_radius", cfg.safety_radius,
            f"r_s > 2 r_c = {2 * cfg.collision_radius} (m)")
    _in_range(cfg.safety_radius, "safety_radius")
    _validate_tau_max(cfg)
    obs = cfg.observation
    if obs.max_neighbors is not None:
        if cfg.n_vehicles == 1:
            raise ConfigError("observation.max_neighbors", obs.max_neighbors,
                              "null: a single vehicle (n_vehicles = 1) has no neighbours")
        require(1 <= obs.max_neighbors <= cfg.n_vehicles - 1, "observation.max_neighbors",
                obs.max_neighbors, f"null or an integer in [1, n_vehicles - 1 = "
                f"{cfg.n_vehicles - 1}]")
    _in_range(obs.position_bound, "observation.position_bound")
    _in_range(obs.velocity_bound, "observation.velocity_bound")
    if obs.sensing_radius is not None:
        _in_range(obs.sensing_radius, "observation.sensing_radius")
        require(obs.sensing_radius >= cfg.safety_radius, "observation.sensing_radius",
                obs.sensing_radius, f"null or a radius >= safety_radius = {cfg.safety_radius} m")
    check_memory(cfg)  # before anything of size N x N is allocated
    ini = cfg.initial
    for name in ("spread", "noise", "min_separation"):
        _in_range(getattr(ini, name), f"initial.{name}")
    if isinstance(ini.positions, str):
        require(ini.positions == "random", "initial.positions", ini.positions,
                "'random' or an explicit list of n_vehicles rows")
    for name in ("positions", "velocities"):
        rows = getattr(ini, name)
        if isinstance(rows, tuple):  # explicit: one row of D finite numbers per vehicle
            _rows(rows, f"initial.{name}", cfg.n_vehicles, (cfg.n_dof,))
            _in_range(rows, f"initial.{name}")
    g, f = cfg.graph, cfg.formation
    if isinstance(g.adjacency, tuple):
        _rows(g.adjacency, "graph.adjacency", cfg.n_vehicles, (cfg.n_vehicles,))
    _in_range(g.radius, "graph.radius")
    _seed(g.seed, "graph.seed")
    if isinstance(f.offsets, tuple):
        _rows(f.offsets, "formation.offsets", cfg.n_vehicles,
              tuple(sorted({2, cfg.n_spatial, cfg.n_dof})))
        _in_range(f.offsets, "formation.offsets")
    require(f.scale > 0, "formation.scale", f.scale, "> 0")
    _in_range(f.scale, "formation.scale")
    built = formation.build(cfg)  # graph, leader access and offsets: Assumptions 1 and 3
    _validate_separation(cfg, built.offsets)
    _validate_leader(cfg)
    for k, term in enumerate(cfg.disturbance):
        _validate_disturbance(term, cfg.n_dof, f"disturbance[{k}]")
    for name in ("formation", "velocity", "effort", "collision", "proximity"):
        weight = getattr(cfg.reward, name)
        require(weight >= 0, f"reward.{name}", weight, "a weight >= 0")
        _in_range(weight, f"reward.{name}")
    _validate_plant(cfg)
    for name in ("neighbours", "leader"):
        _validate_channel(getattr(cfg.communication, name), f"communication.{name}")
    sense = cfg.sensing
    for part in ("position", "velocity", "relative"):
        section = getattr(sense, part)
        for fld in dataclasses.fields(section):
            if fld.name != "interval":
                _in_range(getattr(section, fld.name), f"sensing.{part}.{fld.name}")
    require(1 <= sense.position.interval <= MAX_FIX_INTERVAL, "sensing.position.interval",
            sense.position.interval, f"an integer number of steps in [1, {MAX_FIX_INTERVAL}]")
    _validate_obstacles(cfg)


def _validate_obstacle_kind(kind: Any, height: Any, dim: int, path: str) -> None:
    """A kind of the dimension; a height only for cylinders."""
    kinds = OBSTACLE_KINDS[dim]
    require(kind in kinds, f"{path}.kind", kind, f"one of {list(kinds)} in {dim}-D")
    if height is not None:
        require(kind == "cylinder", f"{path}.height", height,
                "null: only a cylinder has a height")
        _in_range(height, f"{path}.height")


def _validate_obstacles(cfg: Config) -> None:
    """Kinds of the dimension, S coordinates, positive radii, a region of S ordered rows, a
    count and a number of observed obstacles in range."""
    obst, s = cfg.obstacles, cfg.n_spatial
    for k, spec in enumerate(obst.fixed):
        path = f"obstacles.fixed[{k}]"
        _validate_obstacle_kind(spec.kind, spec.height, cfg.dim, path)
        require(len(spec.center) == s, f"{path}.center", spec.center,
                f"a list of S = {s} coordinates (m)")
        _in_range(spec.center, f"{path}.center")
        _in_range(spec.radius, f"{path}.radius")
    rnd = obst.random
    require(0 <= rnd.count <= MAX_OBSTACLES, "obstacles.random.count", rnd.count,
            f"an integer in [0, {MAX_OBSTACLES}]")
    require(obst.count <= MAX_OBSTACLES, "obstacles.fixed", len(obst.fixed),
            f"at most {MAX_OBSTACLES} obstacles in all (with obstacles.random.count)")
    _in_range(rnd.radius, "obstacles.random.radius")  # in range even while count is 0
    if rnd.clearance is not None:
        _in_range(rnd.clearance, "obstacles.random.clearance")
    if rnd.count:
        kind = OBSTACLE_KINDS[cfg.dim][0] if rnd.kind is None else rnd.kind
        _validate_obstacle_kind(kind, rnd.height, cfg.dim, "obstacles.random")
        require(rnd.radius[0] <= rnd.radius[1], "obstacles.random.radius", rnd.radius,
                "[low, high] with low <= high (m)")
        rows = rnd.region
        require(len(rows) == s and all(len(r) == 2 for r in rows), "obstacles.random.region",
                rows, f"S = {s} rows [low, high] (m), one per spatial axis")
        _in_range(rows, "obstacles.random.region")
        require(all(r[0] <= r[1] for r in rows), "obstacles.random.region", rows,
                "rows [low, high] with low <= high (m)")
    if obst.nearest is not None:
        require(1 <= obst.nearest <= max(obst.count, 1), "obstacles.nearest", obst.nearest,
                f"null or an integer in [1, the number of obstacles = {obst.count}]")
    if obst.sensing_radius is not None:
        _in_range(obst.sensing_radius, "obstacles.sensing_radius")


def _validate_tau_max(cfg: Config) -> None:
    """``tau_max``: a number, D numbers or N rows of D numbers, every one > 0 and in range."""
    tau, n, d = cfg.tau_max, cfg.n_vehicles, cfg.n_dof
    if isinstance(tau, tuple) and any(isinstance(r, tuple) for r in tau):
        allowed = (f"a number, a list of {d} numbers (one per channel) or a list of {n} rows "
                   f"(one per vehicle) of {d} numbers")
        require(len(tau) == n, "tau_max", tau, allowed + f"; got {len(tau)} rows")
        _rows(typing.cast(Matrix, tau), "tau_max", n, (d,))
        bad = [x for r in typing.cast(Matrix, tau) for x in r if not x > 0]
        require(not bad, "tau_max", tau, "positive numbers")
    else:
        _check_vector(typing.cast(Vector, tau), d, "tau_max", positive=True)
    _in_range(tau, "tau_max")


def _validate_channel(ch: ChannelConfig, path: str) -> None:
    """Probabilities in [0, 1], a Markov chain that has a stationary law, delays in
    [0, MAX_DELAY_STEPS] steps with min <= max, a range > 0 m."""
    loss = ch.loss
    for fld in dataclasses.fields(loss):
        if fld.name != "kind":
            _in_range(getattr(loss, fld.name), f"{path}.loss.{fld.name}")
    if isinstance(loss, GilbertElliottLoss):
        require(loss.p_gb + loss.p_bg > 0, f"{path}.loss.p_bg", loss.p_bg,
                "p_gb + p_bg > 0 (a chain that never moves has no stationary law)")
    delay = ch.delay
    for fld in dataclasses.fields(delay):
        if fld.name != "kind":
            value = getattr(delay, fld.name)
            require(0 <= value <= MAX_DELAY_STEPS, f"{path}.delay.{fld.name}", value,
                    f"an integer number of steps in [0, {MAX_DELAY_STEPS}]")
    if isinstance(delay, UniformDelay):
        require(delay.min_steps <= delay.max_steps, f"{path}.delay.max_steps",
                delay.max_steps, f"an integer >= min_steps = {delay.min_steps}")
    if ch.range is not None:
        _in_range(ch.range, f"{path}.range")


def _validate_separation(cfg: Config, offsets: Any) -> None:
    """Refuse a ``min_separation`` that random initial positions can never satisfy.

    Exact when nothing is random (formation slots with spread = noise = 0): their own
    smallest distance. Otherwise a packing bound: N disjoint balls of diameter d must fit in
    the box the draws can reach, enlarged by d (a necessary condition; without this check the
    fleet fails at reset after 1000 draws).
    """
    ini, n, s = cfg.initial, cfg.n_vehicles, cfg.n_spatial
    d = ini.min_separation
    random_slots = isinstance(ini.positions, str)
    if d == 0 or n == 1 or not (random_slots or ini.noise > 0):
        return
    base = np.asarray(offsets if random_slots else ini.positions, dtype=np.float64)[:, :s]
    if random_slots and ini.spread == 0 and ini.noise == 0:
        if n <= 2000:  # N x N x S doubles: 96 MB at the cap, skipped beyond
            diff = base[:, None, :] - base[None, :, :]
            dist = np.sqrt((diff ** 2).sum(-1))
            np.fill_diagonal(dist, np.inf)
            require(float(dist.min()) >= d, "initial.min_separation", d,
                    f"at most the smallest distance between formation slots, "
                    f"{float(dist.min()):.6g} m, when initial.spread and initial.noise are 0")
        return
    reach = (ini.spread if random_slots else 0.0) + 4.0 * ini.noise  # noise: 4 sigma
    side = base.max(axis=0) - base.min(axis=0) + 2 * reach + d
    unit_ball = math.pi ** (s / 2) / math.gamma(s / 2 + 1)
    require(n * unit_ball * (d / 2) ** s <= float(np.prod(side)), "initial.min_separation", d,
            f"a separation that {n} vehicles can have within the reachable start region "
            f"(spread {ini.spread} m, noise {ini.noise} m): {n} balls of diameter {d} m do "
            "not fit in it")
    if random_slots and ini.noise == 0:
        # The fleet redraws all N positions (up to START_DRAWS times) until every pair is d
        # apart. Uniform draws: the expected number of close pairs is about
        # lam = C(N, 2) v_d / V (v_d: the ball of radius d, V: the region the draws cover), so
        # a draw succeeds with probability ~exp(-lam) (the birthday problem). Beyond
        # lam = 8 the 1000 draws fail more often than not: refuse now, not at reset.
        # V: each start's own box (side 2 spread) widened by half the slots' extent, between
        # the pair bound (2 spread)^S (an upper bound of lam) and the union's volume
        volume = float(np.prod(0.5 * (base.max(axis=0) - base.min(axis=0)) + 2 * ini.spread))
        lam = n * (n - 1) / 2 * unit_ball * d ** s / max(volume, 1e-300)
        require(lam <= 8.0, "initial.min_separation", d,
                f"a separation that {n} random starts (spread {ini.spread} m) can meet: about "
                f"{lam:.3g} pairs closer than {d} m are expected per draw, so the reset's "
                f"{START_DRAWS} redraws would almost surely fail (lower min_separation, raise "
                "initial.spread or formation.scale)")


def _validate_plant(cfg: Config) -> None:
    plant = cfg.plant
    if not isinstance(plant, Nonlinear5DOFPlant):  # a registered kind: its ranges
        for fld in dataclasses.fields(plant):
            value = getattr(plant, fld.name)
            if fld.name != "kind" and not isinstance(value, (bool, str)):
                _in_range(value, f"plant.{fld.name}")
        return
    require(cfg.dim == 3, "plant.kind", plant.kind, "nonlinear_5dof only with dim: 3")
    _seed(plant.model_error_seed, "plant.model_error_seed")
    require(1 <= plant.substeps <= 1000, "plant.substeps", plant.substeps,
            "an integer in [1, 1000]")
    require(0 <= plant.model_error < 1, "plant.model_error", plant.model_error,
            "a relative error in [0, 1)")
    require(len(plant.current) == 3, "plant.current", plant.current,
            "3 numbers: an earth-frame current (m/s)")
    _in_range(plant.current, "plant.current")
    require(0 < plant.max_pitch < 1.5, "plant.max_pitch", plant.max_pitch,
            "a pitch envelope in (0, 1.5) rad (J(η) is singular at ±π/2)")
    for fld in dataclasses.fields(plant.vehicle):  # magnitudes: keep the forces far from inf
        _in_range(getattr(plant.vehicle, fld.name), f"plant.vehicle.{fld.name}")
    plant.vehicle.validate(prefix="plant.vehicle.")
    if plant.vehicles is not None:
        _validate_vehicles(plant, cfg.n_vehicles)


def _validate_vehicles(plant: Nonlinear5DOFPlant, n: int) -> None:
    """``plant.vehicles``: one mapping of known VehicleParams fields per vehicle, each
    vehicle's parameters valid (ranges and :meth:`VehicleParams.validate`)."""
    given = typing.cast(tuple[Mapping[str, Any], ...], plant.vehicles)
    require(len(given) == n, "plant.vehicles", given,
            f"null or a list of {n} mappings (one per vehicle); got {len(given)}")
    names = [f.name for f in dataclasses.fields(VehicleParams)]
    for i, override in enumerate(given):
        for key in override:
            require(key in names, f"plant.vehicles[{i}].{key}", override[key],
                    f"a known key: one of {names}")
    for i, params in enumerate(plant.fleet(n)):  # types checked here, naming the entry
        path = f"plant.vehicles[{i}]"
        for key in given[i]:
            _in_range(getattr(params, key), f"{path}.{key}")
        params.validate(prefix=f"{path}.")


def _validate_leader(cfg: Config) -> None:
    leader = cfg.leader
    for name in ("center", "start", "velocity"):
        if hasattr(leader, name):
            value = getattr(leader, name)
            require(len(value) == 3, f"leader.{name}", value, "a list of 3 numbers (x, y, z)")
    for name in ("radius", "period"):
        if hasattr(leader, name):
            require(getattr(leader, name) > 0, f"leader.{name}", getattr(leader, name), "> 0")
    for fld in dataclasses.fields(leader):
        if fld.name != "kind":
            _in_range(getattr(leader, fld.name), f"leader.{fld.name}")


def _check_vector(value: Vector, n: int, field_name: str, positive: bool) -> None:
    if isinstance(value, tuple):
        require(len(value) == n, field_name, value, f"a number or a list of {n} numbers")
        values = value
    else:
        values = (value,)
    bad = [v for v in values if not (v > 0 if positive else v == v and abs(v) < float("inf"))]
    require(not bad, field_name, value, "positive numbers" if positive else "finite numbers")


def _validate_disturbance(term: DisturbanceTerm, n_dof: int, path: str) -> None:
    if isinstance(term, GaussMarkovDisturbance):
        require(term.tau_c > 0, f"{path}.tau_c", term.tau_c, "a correlation time > 0 (s)")
        _check_vector(term.sigma, n_dof, f"{path}.sigma", positive=False)
        _check_vector(term.mean, n_dof, f"{path}.mean", positive=False)
        sig = term.sigma if isinstance(term.sigma, tuple) else (term.sigma,)
        require(min(sig) >= 0, f"{path}.sigma", term.sigma, "standard deviations >= 0")
    elif isinstance(term, WavesDisturbance):
        require(len(term.periods) >= 1 and min(term.periods) > 0, f"{path}.periods",
                term.periods, "a non-empty list of periods > 0 (s)")
        amp = term.amplitude
        if isinstance(amp, tuple):
            require(len(amp) == len(term.periods), f"{path}.amplitude", amp,
                    f"a number or one per period ({len(term.periods)})")
    elif isinstance(term, ConstantDisturbance):
        _check_vector(term.value, n_dof, f"{path}.value", positive=False)
    for fld in dataclasses.fields(term):  # every float of every kind inside its range
        value = getattr(term, fld.name)
        if fld.name != "kind" and not isinstance(value, bool):
            _in_range(value, f"{path}.{fld.name}")


# --------------------------------------------------------------------------------------------
# Memory: refuse a fleet that cannot fit before allocating it
# --------------------------------------------------------------------------------------------
# Peak bytes of FormationVectorEnv(cfg, B): reset + steps, measured with tracemalloc
# (N = 200..1600, K = 4 and N - 1, B = 1, 2) and rounded up: a per-copy term in N·K (the
# neighbour slots of the observation and of the simulator's gathers), a per-copy term in N²
# (distances, contacts), a per-vehicle term, and a shared N² term (adjacency, Laplacian).
BYTES_PER_SLOT = 700
BYTES_PER_PAIR = 100
BYTES_PER_VEHICLE = 20_000
BYTES_PER_SHARED_PAIR = 60
MEMORY_ENV = "UUV_MARL_MEMORY_LIMIT_GB"


def memory_estimate(cfg: Config, copies: int = 1) -> float:
    """Estimated peak bytes of ``copies`` batched copies of ``cfg``'s fleet (sim + obs)."""
    n = float(cfg.n_vehicles)  # float: no integer overflow in the products, ever
    k = n - 1 if cfg.observation.max_neighbors is None else float(cfg.observation.max_neighbors)
    per_copy = BYTES_PER_SLOT * n * max(k, 1.0) + BYTES_PER_PAIR * n * n + BYTES_PER_VEHICLE * n
    comm = cfg.communication
    if comm.enabled:  # held messages per link and the ring buffers of max delay + 1 steps
        d = float(cfg.n_dof)
        for ch, senders, width in ((comm.neighbours, n, 2 * d), (comm.leader, 1.0, 3 * d)):
            h = ch.max_delay + 1.0
            per_copy += 8.0 * (n * senders * (width + 4) + h * senders * (width + n))
    if cfg.obstacles.enabled:  # per vehicle-obstacle pair: distance, normal, contact
        per_copy += 8.0 * n * cfg.obstacles.count * (cfg.n_spatial + 3)
    return copies * per_copy + BYTES_PER_SHARED_PAIR * n * n


def memory_limit() -> float:
    """Bytes a config may need: ``$UUV_MARL_MEMORY_LIMIT_GB`` GiB, else 80 % of the RAM."""
    env = os.environ.get(MEMORY_ENV)
    if env:
        try:
            gb = float(env)
        except ValueError:
            gb = math.nan
        require(math.isfinite(gb) and gb > 0, MEMORY_ENV, env, "a number of GiB > 0")
        return gb * 2**30
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a 16 GiB machine
        total = 16 * 2**30
    return 0.8 * total


def check_memory(cfg: Config, copies: int = 1) -> None:
    """Raise ConfigError (field ``n_vehicles``) when the estimate exceeds :func:`memory_limit`.

    ``load_config`` checks one copy; batched users (vector env, training, evaluation) call it
    with their number of copies.
    """
    need, limit = memory_estimate(cfg, copies), memory_limit()
    if need > limit:
        slots = cfg.observation.max_neighbors
        raise ConfigError(
            "n_vehicles", cfg.n_vehicles,
            f"a fleet that fits in memory: {copies} cop{'y' if copies == 1 else 'ies'} of "
            f"{cfg.n_vehicles} vehicles with {'N - 1' if slots is None else slots} neighbour "
            f"slots need about {need / 2**30:.3g} GiB; the limit is {limit / 2**30:.3g} GiB "
            f"(lower n_vehicles or copies, set observation.max_neighbors, or raise "
            f"${MEMORY_ENV})")
