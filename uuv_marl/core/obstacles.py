"""Static obstacles: geometry, placement, contacts and the nearest ones, any backend.

An obstacle is a ball (a sphere in 3-D, a circle in 2-D) or, in 3-D, a vertical cylinder
(axis along z through its centre's x, y; infinite, or ``height`` m tall with flat caps
centred on the centre's z). For vehicle positions p (N, S, B) and O obstacles of centres
(O, S, B) and radii (O, B), :func:`surface` gives the signed distance from each vehicle to
each obstacle's surface (N, O, B) (negative inside) and the outward unit normal at the
nearest surface point (N, O, S, B): p = q + sd n with q that point (:func:`nearest_point`).
For a ball sd = ‖p - c‖ - R; for an infinite cylinder the same on the horizontal axes; a
finite cylinder is the exact signed distance of the capped solid (side, cap or rim). A
vehicle exactly on a centre (or axis) gets the normal +x.

Contact: sd <= r_c (the vehicle's collision radius), per vehicle-obstacle pair; an event is a
pair entering contact (counted apart from the vehicle-vehicle ones).

Placement (``obstacles.random``): at every reset each random obstacle draws its centre
uniformly in the region and its radius uniformly in [low, high] from the key
``splitmix(ekey ^ OBST_STREAM)`` (a stream of its own: the other draws are unchanged), trial
t at counter t; with ``clearance`` a candidate whose surface comes closer than it to a
vehicle's start slot or to the leader's path (a polyline, horizontal distance for a cylinder)
is redrawn, up to ``PLACEMENT_DRAWS`` times (then a ConfigError on numpy/torch; on JAX the
last candidate stays, as a compiled reset cannot raise).

Layout batch-last as the rest of the core; the namespace ``xp`` is an argument of every
method, so an Obstacles pickles with its Sim.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, Union

import numpy as np

from uuv_marl import ranges
from uuv_marl.core import backend, rng
from uuv_marl.core.features import Feature
from uuv_marl.core.leaders import leader_state
from uuv_marl.errors import ConfigError
from uuv_marl.schema import Matrix

if TYPE_CHECKING:
    from uuv_marl.config import Config, ObservationConfig
    from uuv_marl.core.sim import Derived, Sim, State


# --------------------------------------------------------------------------------------------
# The schema of the ``obstacles`` section (off by default): static spheres / vertical cylinders
# (3-D) and circles (2-D), given or placed at random per episode
# --------------------------------------------------------------------------------------------
#: obstacle kinds per dimension: a ball (sphere in 3-D, circle in 2-D) or a vertical cylinder
OBSTACLE_KINDS: dict[int, tuple[str, ...]] = {3: ("sphere", "cylinder"), 2: ("circle",)}
#: candidate draws per random obstacle before its clearance counts as unsatisfiable
PLACEMENT_DRAWS = 64
#: instants at which the leader's path is sampled for the placement clearance (a polyline)
PATH_SAMPLES = 256
MAX_OBSTACLES = 4096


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


ranges.declare("obstacles", {
    "fixed.center": (-ranges.POSITION, ranges.POSITION, "m", False),
    "fixed.radius": (0.0, 1e4, "m", True),
    "fixed.height": (0.0, 1e5, "m", True),
    "random.radius": (0.0, 1e4, "m", True),
    "random.region": (-ranges.POSITION, ranges.POSITION, "m", False),
    "random.height": (0.0, 1e5, "m", True),
    "random.clearance": (0.0, 1e4, "m", False),
    "sensing_radius": (0.0, 1e4, "m", True),
})
# --------------------------------------------------------------------------------------------

OBST_STREAM = 0x6F627374  # "obst"

OBSTACLE_INFO_KEYS = (
    "obstacle_contact", "obstacle_events", "min_obstacle_distance", "reward_obstacle",
)
"""The info keys added when obstacles are enabled (``Sim.info_keys``): obstacle_contact the
obstacles i is in contact with (signed distance to the surface <= r_c); obstacle_events the
fleet's vehicle-obstacle pairs entering contact this step (the same for every vehicle);
min_obstacle_distance the signed distance from i to the nearest obstacle surface (m, capped at
position_bound); reward_obstacle -w_c times obstacle_contact (added to the reward)."""


class ObstacleState(NamedTuple):
    """The obstacles of B copies: center (O, S, B) m, radius (O, B) m, contact (N, O, B)
    bool (sd <= r_c), events (B,) int64 vehicle-obstacle pairs entering contact in the last
    step. ``State.obst`` holds these four as a plain tuple (the partial reset rebuilds it)."""

    center: Any
    radius: Any
    contact: Any
    events: Any


class Geometry(NamedTuple):
    """Per-obstacle constants: radial (O, S, 1) 1 on the axes of the radial distance (all
    for a ball, x and y for a cylinder); half (O, 1) half height of a capped cylinder (0
    otherwise); capped (O, 1) bool; any_capped whether some obstacle has caps; first (S, 1)
    the fallback normal +x; up (S, 1) the unit vector +z (S = 3) or zeros."""

    radial: Any
    half: Any
    capped: Any
    any_capped: bool
    first: Any
    up: Any


def _norm(xp: Any, x: Any, axis: int) -> Any:
    return xp.sqrt(xp.sum(x * x, axis=axis))


def surface(xp: Any, p: Any, center: Any, radius: Any, geo: Geometry) -> tuple[Any, Any]:
    """Signed distance (N, O, B) m and outward normal (N, O, S, B) from points p (N, S, B)
    to the surfaces of obstacles ``center`` (O, S, B), ``radius`` (O, B)."""
    diff = p[:, None] - center[None]  # (N, O, S, B)
    rad = diff * geo.radial[None]
    rho = _norm(xp, rad, 2)  # (N, O, B)
    pos = rho > 0
    safe = xp.where(pos, rho, xp.ones_like(rho))
    e_r = xp.where(pos[:, :, None], rad / safe[:, :, None], geo.first)
    dr = rho - radius[None]
    if not geo.any_capped:
        return dr, e_r
    z = diff[:, :, -1]
    dz = xp.abs(z) - geo.half[None]
    sgn = xp.where(z >= 0, 1.0, -1.0)
    out_r, out_z = xp.maximum(dr, 0.0), xp.maximum(dz, 0.0)
    outside = xp.sqrt(out_r * out_r + out_z * out_z)
    corner = xp.logical_and(dr > 0, dz > 0)  # nearest point on the rim
    safe_o = xp.where(corner, outside, xp.ones_like(outside))
    n_rim = (out_r[:, :, None] * e_r + (out_z * sgn)[:, :, None] * geo.up) / safe_o[:, :, None]
    n_flat = xp.where((dz > dr)[:, :, None], sgn[:, :, None] * geo.up, e_r)
    n_cap = xp.where(corner[:, :, None], n_rim, n_flat)
    sd_cap = outside + xp.minimum(xp.maximum(dr, dz), 0.0)
    return (xp.where(geo.capped[None], sd_cap, dr),
            xp.where(geo.capped[None, :, None], n_cap, e_r))


def nearest_point(p: Any, sd: Any, normal: Any) -> Any:
    """The nearest surface points (N, O, S, B): q = p - sd n."""
    return p[:, None] - sd[:, :, None] * normal


def segment_distance(xp: Any, x: Any, a: Any, b: Any, radial: Any) -> Any:
    """Distance (K, B) from points x (K, S, B) to the nearest of Q segments [a, b] (Q, S, 1),
    on the axes where ``radial`` (S, 1) is 1 (a zero-length segment is a point)."""
    rel = (x[:, None] - a[None]) * radial  # (K, Q, S, B)
    ab = (b - a) * radial  # (Q, S, 1)
    length2 = xp.sum(ab * ab, axis=1)  # (Q, 1)
    t = xp.sum(rel * ab[None], axis=2) / xp.where(length2 > 0, length2, 1.0)  # (K, Q, B)
    t = xp.clip(t, 0.0, 1.0)
    d = _norm(xp, rel - t[:, :, None] * ab[None], 2)
    return xp.min(d, axis=1)


class Obstacles(Feature):
    """The pure functions of a scenario's obstacles (see the module docstring), the obstacle
    world feature (:mod:`uuv_marl.core.features`).

    Args:
        cfg: a validated Config with ``obstacles.enabled``.
        start: (N, S) host array, the vehicles' start slots (for the placement clearance).
        xp, dtype, device: the simulator's namespace (used here for the constants), floating
            dtype and device.
    """

    name = "obstacles"
    field = "obst"
    info_keys = OBSTACLE_INFO_KEYS

    def __init__(self, cfg: Config, start: np.ndarray, xp: Any, dtype: Any,
                 device: Any) -> None:
        ocfg = cfg.obstacles
        self.can_terminate = bool(cfg.terminate_on_collision)  # a contact ends the episode
        self.weight, self.bound = cfg.reward.collision, cfg.observation.position_bound
        self.dtype, self.device = dtype, device
        self.n, self.s, self.o, self.m = cfg.n_vehicles, cfg.n_spatial, ocfg.count, ocfg.observed
        self.r_c = float(cfg.collision_radius)
        self.range = ocfg.sensing(cfg.observation, cfg.safety_radius)
        s, rnd = self.s, ocfg.random
        self.random_kind = OBSTACLE_KINDS[cfg.dim][0] if rnd.kind is None else rnd.kind
        specs = [(o.kind, o.height) for o in ocfg.fixed] + [(self.random_kind, rnd.height)] \
            * rnd.count
        radial = np.ones((self.o, s))
        half = np.zeros((self.o, 1))
        capped = np.zeros((self.o, 1), dtype=bool)
        for k, (kind, height) in enumerate(specs):
            if kind == "cylinder":
                radial[k, -1] = 0.0
                if height is not None:
                    half[k, 0], capped[k, 0] = 0.5 * height, True
        first, up = np.zeros((s, 1)), np.zeros((s, 1))
        first[0, 0] = 1.0
        if s == 3:
            up[2, 0] = 1.0
        def c(x: np.ndarray) -> Any:
            return backend.asarray(xp, np.array(x, dtype=np.float64), dtype, device)

        self.geo = Geometry(c(radial[:, :, None]), c(half), backend.asarray(xp, capped,
                            device=device), bool(capped.any()), c(first), c(up))
        self.n_fixed = len(ocfg.fixed)
        if self.n_fixed:
            self.fixed_center = c(np.array([o.center for o in ocfg.fixed])[:, :, None])
            self.fixed_radius = c(np.array([o.radius for o in ocfg.fixed])[:, None])
        self.count, self.clearance = rnd.count, rnd.clearance
        if self.count:
            region = np.asarray(rnd.region, dtype=np.float64).reshape(s, 2)
            self.low, self.width = c(region[:, :1]), c(region[:, 1:] - region[:, :1])
            self.r_low, self.r_width = float(rnd.radius[0]), float(rnd.radius[1] - rnd.radius[0])
            self.random_radial = c(radial[-1][:, None])  # (S, 1): the random kind's axes
        if self.count and self.clearance is not None:
            times = np.linspace(0.0, cfg.max_cycles * cfg.dt, PATH_SAMPLES)
            xnp = backend.namespace("numpy")
            path = np.asarray(leader_state(cfg.leader, xnp.asarray(times), cfg.dim, xnp)[0])
            path = path[:s].T  # (P, S)
            a = np.concatenate([path[:-1], start])  # start slots: zero-length segments
            b = np.concatenate([path[1:], start])
            self.seg_a, self.seg_b = c(a[:, :, None]), c(b[:, :, None])

    @classmethod
    def build(cls, sim: Sim) -> Obstacles | None:
        """The obstacles of ``sim``'s scenario, None when there are none."""
        if not sim.cfg.obstacles.enabled:
            return None
        return cls(sim.cfg, sim.start_np[:, :sim.s], sim.xp, sim.dtype, sim.device)

    @staticmethod
    def key(xp: Any, ekey: Any) -> Any:
        """The placement draws' key of episode keys ``ekey`` (B,)."""
        return rng.splitmix64(xp, ekey ^ OBST_STREAM)

    def place(self, sim: Sim, state: State) -> State:
        """The obstacles of new episodes (keys ``state.ekey``) for the vehicles at their
        start ``state.p``: ``State.obst`` (no event at reset)."""
        return self.put(state, self.initial(sim.xp, state.ekey, state.p))

    def initial(self, xp: Any, ekey: Any, p: Any) -> tuple[Any, Any, Any, Any]:
        """The obstacles of new episodes (keys ``ekey`` (B,)) for vehicles at p (N, D, B):
        the :class:`ObstacleState` fields as a tuple (no event at reset)."""
        b = ekey.shape[0]
        centers, radii = [], []
        if self.n_fixed:
            centers.append(xp.broadcast_to(self.fixed_center, (self.n_fixed, self.s, b)))
            radii.append(xp.broadcast_to(self.fixed_radius, (self.n_fixed, b)))
        if self.count:
            c, r = self._place(xp, self.key(xp, ekey))
            centers.append(c)
            radii.append(r)
        center = centers[0] if len(centers) == 1 else xp.concat(centers, axis=0)
        radius = radii[0] if len(radii) == 1 else xp.concat(radii, axis=0)
        sd, _ = surface(xp, p[:, :self.s], center, radius, self.geo)
        events = xp.zeros((b,), dtype=xp.int64, device=self.device)
        return center, radius, sd <= self.r_c, events

    def _place(self, xp: Any, key: Any) -> tuple[Any, Any]:
        """Centres (C, S, B) and radii (C, B) of the random obstacles (module docstring)."""
        s, cnt = self.s, self.count
        b = key.shape[0]

        def trial(i: Any) -> tuple[Any, Any]:
            u = rng.uniform(xp, key, i, (cnt, s + 1), self.dtype)
            return self.low + self.width * u[:, :s], self.r_low + self.r_width * u[:, s]

        def ok(c: Any, r: Any) -> Any:
            if self.clearance is None:
                return xp.ones((cnt, b), dtype=xp.bool, device=self.device)
            d = segment_distance(xp, c, self.seg_a, self.seg_b, self.random_radial)
            return d - r >= self.clearance

        first = trial(backend.asarray(xp, 0, xp.int64, self.device))
        init = (backend.asarray(xp, 1, xp.int64, self.device), *first, ok(*first))

        def cond(val: Any) -> Any:
            i, _, _, good = val
            return xp.logical_and(i < PLACEMENT_DRAWS, xp.logical_not(xp.all(good)))

        def body(val: Any) -> Any:
            i, c, r, good = val
            cc, cr = trial(i)
            c = xp.where(good[:, None], c, cc)
            r = xp.where(good, r, cr)
            return i + 1, c, r, xp.logical_or(good, ok(cc, cr))

        _, c, r, good = backend.while_loop(xp, cond, body, init)
        if not backend.is_jax(xp) and not bool(xp.all(good)):
            raise ConfigError(
                "obstacles.random.clearance", self.clearance,
                f"a clearance that {cnt} obstacles of radius up to {self.r_low + self.r_width}"
                f" m in the region can keep from the start slots and the leader's path "
                f"({PLACEMENT_DRAWS} draws failed)")
        return c, r

    def step(self, sim: Sim, old: State, new: State, der: Derived) -> State:
        """The obstacles' state after a step whose vehicles are at the signed distances
        ``der.obst_distance`` (N, O, B): the new contacts and the pairs that entered contact."""
        xp = sim.xp
        st = ObstacleState(*old.obst)
        contact = der.obst_distance <= self.r_c
        entered = xp.logical_and(contact, xp.logical_not(st.contact))
        return self.put(new, (st.center, st.radius, contact,
                              xp.sum(entered, axis=(0, 1), dtype=xp.int64)))

    def surface_of(self, sim: Sim, state: State, p: Any) -> tuple[Any, Any]:
        """Signed distances (N, O, B) and normals (N, O, S, B) from positions p (N, D, B) to
        the obstacles of ``state``."""
        obst = ObstacleState(*state.obst)
        return surface(sim.xp, p[:, :self.s], obst.center, obst.radius, self.geo)

    def derive(self, sim: Sim, state: State, der: Derived) -> Derived:
        """``der`` with the true signed distances and normals to every obstacle."""
        sd, normal = self.surface_of(sim, state, state.p)
        return der._replace(obst_distance=sd, obst_normal=normal)

    def head(self, sim: Sim, state: State, der: Derived,
             own: tuple[Any, Any]) -> dict[str, Any]:
        """The obstacle fields of the head, each (N, size, B): the nearest obstacles as the
        vehicle sees them from its own position (measured, when a feature measures it)."""
        xp, n = sim.xp, self.n
        sd, normal = der.obst_distance, der.obst_normal
        if own[0] is not state.p:  # a measured position: the obstacles seen from there
            sd, normal = self.surface_of(sim, state, own[0])
        flag, dist, normal = self.observed(xp, sd, normal)
        return {"obstacle_flag": flag, "obstacle_distance": dist,
                "obstacle_normal": xp.reshape(normal, (n, -1, normal.shape[-1]))}

    def bounds(self) -> dict[str, float]:
        """The obstacle distances of the Box: ±``range``."""
        return {"obstacle_range": self.range}

    def terms(self, sim: Sim, state: State, der: Derived) -> dict[str, Any]:
        """The OBSTACLE_INFO_KEYS terms, each (N, B)."""
        xp = sim.xp
        obst = ObstacleState(*state.obst)
        contact = xp.sum(obst.contact, axis=1, dtype=sim.dtype)
        return {
            "obstacle_contact": contact,
            "obstacle_events": xp.astype(obst.events, sim.dtype)[None] + sim.zeros((self.n, 1)),
            "min_obstacle_distance": xp.minimum(xp.min(der.obst_distance, axis=1), self.bound),
            "reward_obstacle": -self.weight * contact,
        }

    def terminated(self, sim: Sim, state: State) -> Any:
        """(B,) bool a vehicle in contact with an obstacle, with ``terminate_on_collision``
        (else None)."""
        if not self.can_terminate:
            return None
        return sim.xp.any(ObstacleState(*state.obst).contact, axis=(0, 1))

    def observed(self, xp: Any, sd: Any, normal: Any) -> tuple[Any, Any, Any]:
        """The observation's obstacle slots from sd (N, O, B) and normals (N, O, S, B): flag
        (N, M, B) (1 within the obstacle sensing range), signed distance (N, M, B) clipped to
        ±range, normal (N, M, S, B), zero where the flag is 0. With M < O the slots hold the
        nearest M (stable for ties), else every obstacle in index order."""
        if self.m < self.o:
            order = xp.argsort(sd, axis=1, stable=True)[:, :self.m]
            sd = xp.take_along_axis(sd, order, axis=1)
            idx = xp.broadcast_to(order[:, :, None], (self.n, self.m, self.s, sd.shape[-1]))
            normal = xp.take_along_axis(normal, idx, axis=1)
        flag = xp.astype(sd <= self.range, self.dtype)
        dist = xp.clip(sd, -self.range, self.range) * flag
        return flag, dist, normal * flag[:, :, None]


__all__ = ["OBSTACLE_INFO_KEYS", "OBST_STREAM", "Geometry", "ObstacleState", "Obstacles",
           "nearest_point", "segment_distance", "surface"]
