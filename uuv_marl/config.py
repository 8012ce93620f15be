"""Configuration: the top :class:`Config`, its composition from YAML and its validation.

A config is a YAML file in ``configs/`` (or any path) whose keys map one to one onto frozen
dataclasses. Loading is strict (:mod:`uuv_marl.schema`): an unknown key, a wrong type or an
invalid value raises :class:`~uuv_marl.errors.ConfigError` naming the dotted field, the value
and what is allowed. Sections whose shape depends on a ``kind`` (leader, disturbance terms,
plant, message loss and delay) are tagged unions: the ``kind`` picks the dataclass, so a key
that the kind does not use is an error, not ignored.

Each component's schema, defaults and documented ranges sit next to its code: the leader,
disturbance and plant kinds in :mod:`uuv_marl.core.leaders`, :mod:`~uuv_marl.core.disturbances`
and :mod:`~uuv_marl.core.plants`, the ``communication``, ``sensing`` and ``obstacles`` sections
in :mod:`uuv_marl.core.comm`, :mod:`~uuv_marl.core.sensing` and :mod:`~uuv_marl.core.obstacles`.
This module holds the sections of the scenario itself (initial state, graph, formation,
reward, observation), composes everything into :class:`Config`, loads it and validates the
whole (the cross-field checks; a kind's own checks are its schema's ``validate``). The YAML
reader is :mod:`uuv_marl.yaml_io`, the range table :mod:`uuv_marl.ranges`, the memory
estimate :mod:`uuv_marl.memory`; the names this module always offered are re-exported.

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
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from uuv_marl.core.comm import (
    DELAY_KINDS,
    LOSS_KINDS,
    MAX_DELAY_STEPS,
    BernoulliLoss,
    ChannelConfig,
    CommunicationConfig,
    DelayConfig,
    FixedDelay,
    GilbertElliottLoss,
    LossConfig,
    NoDelay,
    NoLoss,
    UniformDelay,
)
from uuv_marl.core.disturbances import (
    DISTURBANCE_KINDS,
    ConstantDisturbance,
    DisturbanceTerm,
    GaussMarkovDisturbance,
    NoDisturbance,
    PaperDisturbance,
    WavesDisturbance,
)
from uuv_marl.core.leaders import (
    LEADER_KINDS,
    CircleLeader,
    HelixLeader,
    LawnmowerLeader,
    LeaderConfig,
    LineLeader,
)
from uuv_marl.core.obstacles import (
    MAX_OBSTACLES,
    OBSTACLE_KINDS,
    PATH_SAMPLES,
    PLACEMENT_DRAWS,
    ObstaclesConfig,
    ObstacleSpec,
    RandomObstacles,
)
from uuv_marl.core.plants import (
    PLANT_KINDS,
    DoubleIntegratorPlant,
    Nonlinear5DOFPlant,
    PlantConfig,
)
from uuv_marl.core.sensing import (
    MAX_FIX_INTERVAL,
    PositionFixConfig,
    RelativeSensorConfig,
    SensingConfig,
    VelocitySensorConfig,
)
from uuv_marl.core.sim import START_DRAWS
from uuv_marl.errors import ConfigError, require
from uuv_marl.memory import (
    BYTES_PER_PAIR,
    BYTES_PER_SHARED_PAIR,
    BYTES_PER_SLOT,
    BYTES_PER_VEHICLE,
    MEMORY_ENV,
    check_memory,
    memory_estimate,
    memory_limit,
)
from uuv_marl.nonlinear import VehicleParams
from uuv_marl.ranges import (
    ACCEL,
    LEADER_SPEED,
    MAX_SEED,
    POSITION,
    RANGES,
    SPEED,
    TIME,
    WEIGHT,
    Vector,
    check_seed,
    check_vector,
    declare,
    fields_in_range,
    in_range,
    range_text,
)
from uuv_marl.schema import (
    MAX_DEPTH,
    MAX_MAPPING_ITEMS,
    Matrix,
    from_mapping,
    strict_params,
    to_dict,
)
from uuv_marl.yaml_io import MAX_ALIAS_NODES, MAX_YAML_BYTES, parse_yaml, read_yaml

__all__ = [  # every name this module has offered, wherever it lives now
    "ACCEL", "BYTES_PER_PAIR", "BYTES_PER_SHARED_PAIR", "BYTES_PER_SLOT", "BYTES_PER_VEHICLE",
    "DELAY_KINDS", "DISTURBANCE_KINDS", "LEADER_KINDS", "LEADER_SPEED", "LOSS_KINDS",
    "MAX_ALIAS_NODES", "MAX_CYCLES", "MAX_DELAY_STEPS", "MAX_DEPTH", "MAX_FIX_INTERVAL",
    "MAX_MAPPING_ITEMS", "MAX_OBSTACLES", "MAX_SEED", "MAX_VEHICLES", "MAX_YAML_BYTES",
    "MEMORY_ENV", "OBSTACLE_KINDS", "PATH_SAMPLES", "PLACEMENT_DRAWS", "PLANT_KINDS",
    "POSITION", "RANGES", "SPEED", "START_DRAWS", "TIME", "WEIGHT",
    "BernoulliLoss", "ChannelConfig", "CircleLeader", "CommunicationConfig", "Config",
    "ConfigError", "ConstantDisturbance", "DelayConfig", "DisturbanceTerm",
    "DoubleIntegratorPlant", "FixedDelay", "FormationConfig", "GaussMarkovDisturbance",
    "GilbertElliottLoss", "GraphConfig", "HelixLeader", "InitialConfig", "LawnmowerLeader",
    "LeaderConfig", "LineLeader", "LossConfig", "Matrix", "NoDelay", "NoDisturbance",
    "NoLoss", "Nonlinear5DOFPlant", "ObservationConfig", "ObstacleSpec", "ObstaclesConfig",
    "PaperDisturbance", "PlantConfig", "PositionFixConfig", "RandomObstacles",
    "RelativeSensorConfig", "RewardConfig", "SensingConfig", "UniformDelay", "Vector",
    "VehicleParams", "VelocitySensorConfig", "WavesDisturbance",
    "check_memory", "config_path", "from_mapping", "load_config", "memory_estimate",
    "memory_limit", "parse_yaml", "range_text", "read_yaml", "strict_params", "to_dict",
    "validate",
]


# --------------------------------------------------------------------------------------------
# The scenario's own sections: initial state, graph, formation, reward, observation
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
    """Per-vehicle reward r_i = -(w_f‖e_pi‖ + w_v‖e_vi‖ + w_u‖τ_i/τ_max‖² + w_c·c_i + w_p·h_i)
    + r_T,i.

    c_i: vehicles in contact with i (‖d_ij‖ <= 2 r_c); h_i = Σ_j clip((r_s - ‖d_ij‖) /
    (r_s - 2 r_c), 0, 1), a hinge that grows from 0 at the safety radius to 1 at contact
    (shaping that warns a learner before the collision penalty; off by default). With
    obstacles, w_c also weighs the obstacles i touches (info ``reward_obstacle``).
    r_T,i = -w_T (T - k)(w_f‖e_pi‖ + w_v‖e_vi‖) on the step k an episode terminates (0
    otherwise): the error held for the cycles left to T = ``max_cycles``, as the scores hold
    it. Off by default (the tasks' rewards as registered); set ``termination: 1`` when
    training on a scenario that can terminate (the nonlinear plant's pitch envelope,
    ``terminate_on_collision``): every other term is a penalty, so without it ending the
    episode early is a way out that a learner finds (the grid's method configs
    residual_ppo_jax, mappo_challenge and ippo_challenge set it).
    """

    formation: float = 1.0  # w_f, per metre of formation error
    velocity: float = 0.1  # w_v, per m/s of velocity error
    effort: float = 0.01  # w_u, per unit of normalized squared control
    collision: float = 10.0  # w_c, per pair in contact this step
    proximity: float = 0.0  # w_p, per unit of the proximity hinge
    termination: float = 0.0  # w_T, per cycle an episode loses by terminating (error held)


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
    ``cell_capacity`` (null: off): the vehicles one cell of the cell list holds. With it the
    simulator finds the pairs with a cell list within the sensing radius
    (``Sim(neighbours="cells")``, :func:`uuv_marl.core.neighbors.cell_candidates`): O(N·K)
    work per step instead of O(N²); the slots hold the linked vehicles and the others within
    the sensing radius (a slot with nobody left is empty), ``min_distance`` is capped at the
    sensing radius, and the ``cell_overflow`` info counts the vehicles a full cell left out
    (0: every number equals the all-pairs path's); communication keeps its per-link state on
    the configured graph's links only (without ``lambda2`` when links are range-limited: an
    (N, N) eigensolve); the relative sensor's noise is drawn at the slots' pairs only. It
    needs ``max_neighbors`` < N - 1.
    """

    max_neighbors: Union[None, int] = None
    position_bound: float = 1000.0
    velocity_bound: float = 100.0
    relative_velocity: bool = False
    sensing_radius: Union[None, float] = None
    cell_capacity: Union[None, int] = None

    def sensing(self, safety_radius: float) -> float:
        """The radius within which the slots see other vehicles: sensing_radius or r_s."""
        return safety_radius if self.sensing_radius is None else float(self.sensing_radius)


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
# Loading: merge overrides, resolve a name, build and validate
# --------------------------------------------------------------------------------------------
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
# Validation (the paper's Assumptions 1-3 and the numeric constraints); the ranges of the
# sections above (a component declares its own next to its schema, :mod:`uuv_marl.ranges`)
# --------------------------------------------------------------------------------------------
MAX_CYCLES = 10**9
MAX_VEHICLES = 10**6  # a hard cap before the memory estimate (which is then the real bound)

declare("", {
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
    "observation.cell_capacity": (1, 4096, "(vehicles per cell)", False),
})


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


def _check_shapes(cfg: Config) -> None:
    """The explicit matrices (initial positions and velocities, adjacency, offsets): one row
    per vehicle, of the widths each allows (:func:`_rows`). Skipped while ``dim`` or
    ``n_vehicles`` is itself invalid: :func:`validate` names those next."""
    if cfg.dim not in (2, 3) or not 1 <= cfg.n_vehicles <= MAX_VEHICLES:
        return
    ini, g, f = cfg.initial, cfg.graph, cfg.formation
    for name in ("positions", "velocities"):
        rows = getattr(ini, name)
        if isinstance(rows, tuple):
            _rows(rows, f"initial.{name}", cfg.n_vehicles, (cfg.n_dof,))
    if isinstance(g.adjacency, tuple):
        _rows(g.adjacency, "graph.adjacency", cfg.n_vehicles, (cfg.n_vehicles,))
    if isinstance(f.offsets, tuple):
        _rows(f.offsets, "formation.offsets", cfg.n_vehicles,
              tuple(sorted({2, cfg.n_spatial, cfg.n_dof})))


def validate(cfg: Config) -> None:
    """Check every constraint; raise ConfigError naming the first violated field.

    Order matters: the explicit matrices' row counts and widths first (lengths only: a
    matrix far too large is refused before anything walks its entries), then non-finite
    numbers, then sizes and the memory estimate, then the formation (which allocates N x N
    arrays).
    """
    # imported here: formation imports config for the dataclasses
    from uuv_marl import formation

    _check_shapes(cfg)
    _check_finite(cfg)
    # the name becomes a folder (results/<name>): no path tricks, no megabyte names
    require(0 < len(cfg.name) <= 128 and not set(cfg.name) & set("/\\\0")
            and cfg.name not in (".", ".."), "name", cfg.name,
            "1 to 128 characters, no '/', '\\' or NUL, not '.' or '..' (it names folders)")
    require(cfg.dim in (2, 3), "dim", cfg.dim, "2 or 3")
    require(1 <= cfg.n_vehicles <= MAX_VEHICLES, "n_vehicles", cfg.n_vehicles,
            f"an integer in [1, {MAX_VEHICLES}] (and a fleet that fits in memory)")
    in_range(cfg.dt, "dt")
    require(1 <= cfg.max_cycles <= MAX_CYCLES, "max_cycles", cfg.max_cycles,
            f"an integer in [1, {MAX_CYCLES}]")
    require(cfg.collision_radius > 0, "collision_radius", cfg.collision_radius, "r_c > 0 (m)")
    in_range(cfg.collision_radius, "collision_radius")
    require(cfg.safety_radius > 2 * cfg.collision_radius, "safety_radius", cfg.safety_radius,
            f"r_s > 2 r_c = {2 * cfg.collision_radius} (m)")
    in_range(cfg.safety_radius, "safety_radius")
    _validate_tau_max(cfg)
    obs = cfg.observation
    if obs.max_neighbors is not None:
        if cfg.n_vehicles == 1:
            raise ConfigError("observation.max_neighbors", obs.max_neighbors,
                              "null: a single vehicle (n_vehicles = 1) has no neighbours")
        require(1 <= obs.max_neighbors <= cfg.n_vehicles - 1, "observation.max_neighbors",
                obs.max_neighbors, f"null or an integer in [1, n_vehicles - 1 = "
                f"{cfg.n_vehicles - 1}]")
    in_range(obs.position_bound, "observation.position_bound")
    in_range(obs.velocity_bound, "observation.velocity_bound")
    if obs.sensing_radius is not None:
        in_range(obs.sensing_radius, "observation.sensing_radius")
        require(obs.sensing_radius >= cfg.safety_radius, "observation.sensing_radius",
                obs.sensing_radius, f"null or a radius >= safety_radius = {cfg.safety_radius} m")
    if obs.cell_capacity is not None:
        _validate_cells(cfg)
    check_memory(cfg)  # before anything of size N x N is allocated
    ini = cfg.initial
    for name in ("spread", "noise", "min_separation"):
        in_range(getattr(ini, name), f"initial.{name}")
    if isinstance(ini.positions, str):
        require(ini.positions == "random", "initial.positions", ini.positions,
                "'random' or an explicit list of n_vehicles rows")
    for name in ("positions", "velocities"):
        rows = getattr(ini, name)
        if isinstance(rows, tuple):  # explicit: one row of D finite numbers per vehicle
            in_range(rows, f"initial.{name}")
    g, f = cfg.graph, cfg.formation
    in_range(g.radius, "graph.radius")
    check_seed(g.seed, "graph.seed")
    if isinstance(f.offsets, tuple):
        in_range(f.offsets, "formation.offsets")
    require(f.scale > 0, "formation.scale", f.scale, "> 0")
    in_range(f.scale, "formation.scale")
    built = formation.build(cfg)  # graph, leader access and offsets: Assumptions 1 and 3
    _validate_separation(cfg, built.offsets)
    _validate_leader(cfg)
    for k, term in enumerate(cfg.disturbance):
        _validate_kind(term, cfg, f"disturbance[{k}]")
    for name in ("formation", "velocity", "effort", "collision", "proximity", "termination"):
        weight = getattr(cfg.reward, name)
        require(weight >= 0, f"reward.{name}", weight, "a weight >= 0")
        in_range(weight, f"reward.{name}")
    _validate_kind(cfg.plant, cfg, "plant")
    for name in ("neighbours", "leader"):
        _validate_channel(getattr(cfg.communication, name), f"communication.{name}")
    sense = cfg.sensing
    for part in ("position", "velocity", "relative"):
        section = getattr(sense, part)
        for fld in dataclasses.fields(section):
            if fld.name != "interval":
                in_range(getattr(section, fld.name), f"sensing.{part}.{fld.name}")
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
        in_range(height, f"{path}.height")


def _validate_obstacles(cfg: Config) -> None:
    """Kinds of the dimension, S coordinates, positive radii, a region of S ordered rows, a
    count and a number of observed obstacles in range."""
    obst, s = cfg.obstacles, cfg.n_spatial
    for k, spec in enumerate(obst.fixed):
        path = f"obstacles.fixed[{k}]"
        _validate_obstacle_kind(spec.kind, spec.height, cfg.dim, path)
        require(len(spec.center) == s, f"{path}.center", spec.center,
                f"a list of S = {s} coordinates (m)")
        in_range(spec.center, f"{path}.center")
        in_range(spec.radius, f"{path}.radius")
    rnd = obst.random
    require(0 <= rnd.count <= MAX_OBSTACLES, "obstacles.random.count", rnd.count,
            f"an integer in [0, {MAX_OBSTACLES}]")
    require(obst.count <= MAX_OBSTACLES, "obstacles.fixed", len(obst.fixed),
            f"at most {MAX_OBSTACLES} obstacles in all (with obstacles.random.count)")
    in_range(rnd.radius, "obstacles.random.radius")  # in range even while count is 0
    if rnd.clearance is not None:
        in_range(rnd.clearance, "obstacles.random.clearance")
    if rnd.count:
        kind = OBSTACLE_KINDS[cfg.dim][0] if rnd.kind is None else rnd.kind
        _validate_obstacle_kind(kind, rnd.height, cfg.dim, "obstacles.random")
        require(rnd.radius[0] <= rnd.radius[1], "obstacles.random.radius", rnd.radius,
                "[low, high] with low <= high (m)")
        rows = rnd.region
        require(len(rows) == s and all(len(r) == 2 for r in rows), "obstacles.random.region",
                rows, f"S = {s} rows [low, high] (m), one per spatial axis")
        in_range(rows, "obstacles.random.region")
        require(all(r[0] <= r[1] for r in rows), "obstacles.random.region", rows,
                "rows [low, high] with low <= high (m)")
    if obst.nearest is not None:
        require(1 <= obst.nearest <= max(obst.count, 1), "obstacles.nearest", obst.nearest,
                f"null or an integer in [1, the number of obstacles = {obst.count}]")
    if obst.sensing_radius is not None:
        in_range(obst.sensing_radius, "obstacles.sensing_radius")


def _validate_cells(cfg: Config) -> None:
    """The cell list's preconditions (``observation.cell_capacity``)."""
    obs = cfg.observation
    cap = obs.cell_capacity
    require(isinstance(cap, int) and not isinstance(cap, bool), "observation.cell_capacity",
            cap, "null or an integer (vehicles per cell)")
    in_range(cap, "observation.cell_capacity")
    require(obs.max_neighbors is not None and obs.max_neighbors < cfg.n_vehicles - 1,
            "observation.max_neighbors", obs.max_neighbors,
            f"an integer < n_vehicles - 1 = {cfg.n_vehicles - 1} with observation.cell_capacity "
            "(the cell list fills capped slots: linked first, then the others in range)")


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
        check_vector(typing.cast(Vector, tau), d, "tau_max", positive=True)
    in_range(tau, "tau_max")


def _validate_channel(ch: ChannelConfig, path: str) -> None:
    """Probabilities in [0, 1], a Markov chain that has a stationary law, delays in
    [0, MAX_DELAY_STEPS] steps with min <= max, a range > 0 m."""
    loss = ch.loss
    fields_in_range(loss, f"{path}.loss")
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
        in_range(ch.range, f"{path}.range")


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


def _validate_leader(cfg: Config) -> None:
    leader = cfg.leader
    for name in ("center", "start", "velocity"):
        if hasattr(leader, name):
            value = getattr(leader, name)
            require(len(value) == 3, f"leader.{name}", value, "a list of 3 numbers (x, y, z)")
    for name in ("radius", "period"):
        if hasattr(leader, name):
            require(getattr(leader, name) > 0, f"leader.{name}", getattr(leader, name), "> 0")
    _validate_kind(leader, cfg, "leader")


def _validate_kind(section: Any, cfg: Config, path: str) -> None:
    """A tagged section (leader, disturbance term, plant): its schema's own ``validate(cfg,
    path)`` when it has one (all of its checks, ranges included: the 5-DOF plant, the
    Gauss-Markov, waves and constant terms), else every number field in its range."""
    check = getattr(section, "validate", None)
    if callable(check):
        check(cfg, path)
    else:
        fields_in_range(section, path)
