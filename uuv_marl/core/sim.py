"""The simulator as pure functions over explicit state, written once for numpy, JAX and torch.

``Sim(cfg, xp)`` binds a validated Config to an array namespace (:mod:`uuv_marl.core.backend`):
it precomputes the constant arrays (offsets, graph, slot indices, bounds) and exposes pure
functions of explicit state, with no hidden state of their own:

    init(keys)                     -> State      new episodes for B copies (int64 keys (B,))
    reset(state, mask)             -> State      partial reset where mask (B,) is True
    step(state, tau)               -> State      advance dt under physical controls (N, D, B)
    derive(state)                  -> Derived    leader, errors, pair geometry, contacts
    observe(state, der)            -> (N, F, B)  per-vehicle observations (uuv_marl.obs layout)
    reward_terms(state, der)       -> dict of (N, B) per-vehicle metrics and reward terms
    outputs(state, der)            -> Transition what the RL interface reports of a state
    transition(state, action)      -> Transition the non-resetting RL step
    env_step(state, action)        -> StepOut    transition + same-step autoreset
    autoreset(state, done)         -> State      reset only if some copy is done

World features (communication, sensing, obstacles: :mod:`uuv_marl.core.features`) are built
from :data:`FEATURES` and called in a loop; reward terms come from
:data:`uuv_marl.core.rewards.REWARD_TERMS`.

Layout: every array is batch-last, copies on the last axis — (N, D, B) for vehicle
quantities, (N, N, B) for pairs, (B,) per copy — because the hot loops then run over
contiguous copies (measured faster on CPU) and a partial reset is a plain ``xp.where(mask,
new, old)`` broadcast on the last axis. The public views (:mod:`uuv_marl.fleet`, the envs)
transpose to (B, N, ·); an on-device learner can consume (N, F, B) directly.

Randomness: each copy has an int64 key (from its seed); episode e of a copy draws from
``ekey = splitmix(key ^ splitmix(e))`` with counter-based draws (:mod:`uuv_marl.core.rng`), so
every random number is a pure function of (seed, episode, step, index): a batch equals single
runs bit for bit, and a compiled step needs no generator object.

Units: positions m (angles rad), velocities m/s, τ and ω m/s^2, t s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar

import numpy as np

from uuv_marl.core import backend, neighbors, rng
from uuv_marl.core.comm import COMM_INFO_KEYS, Comm
from uuv_marl.core.disturbances import build_terms, quadrature, streams
from uuv_marl.core.features import (
    Feature,
    FeatureBuilder,
    LeaderView,
    NeighbourView,
    RelativeView,
    Slots,
    clip,
    provided,
)
from uuv_marl.core.leaders import Leader, leader_state
from uuv_marl.core.obstacles import OBSTACLE_INFO_KEYS, Obstacles
from uuv_marl.core.plants import PLANTS
from uuv_marl.core.rewards import METRIC_KEYS, REWARD_TERMS, is_reward, metrics
from uuv_marl.core.sensing import Sensing
from uuv_marl.errors import ConfigError
from uuv_marl.formation import build, largest_degree
from uuv_marl.obs import HEAD, ObsLayout

if TYPE_CHECKING:
    from uuv_marl.config import Config

#: the fleet's redraws of random initial positions at reset (config.validate refuses a
#: min_separation that this many draws would almost surely not meet)
START_DRAWS = 1000

INFO_KEYS = (
    "formation_error", "velocity_error", "collisions", "collision_events", "min_distance",
    "reward_formation", "reward_velocity", "reward_effort", "reward_collision",
    "reward_proximity", "reward_termination", "out_of_envelope",
)
"""Per-vehicle numeric info keys, the same at reset and at every step."""

NEIGHBOURS = ("search", "all_pairs", "cells")
"""How :class:`Sim` finds the pairs it needs (``Sim(neighbours=...)``): ``"search"`` (the
default) computes the pair distances only (``Derived.rel`` is None) and picks the capped
observation slots with :func:`uuv_marl.core.neighbors.search` (O(N) per vehicle, not a
sort); ``"all_pairs"`` is the reference: the (N, N, S, B) differences in ``Derived.rel`` and
a stable argsort of every row. Both give the same numbers (tests/test_neighbors.py).
``"cells"`` (the default when the config sets ``observation.cell_capacity``) finds them
with a cell list within the sensing radius (:func:`uuv_marl.core.neighbors.cell_candidates`):
``Derived.dist`` and ``rel`` are None, ``Derived.cells`` holds each vehicle's candidates,
``Derived.contact`` is (N, M, B) over them and ``State.contact`` (N, 1, B) (i in contact with
anyone); O(N·K) per step. It equals the all-pairs path wherever the nearest vehicle is
within the sensing radius and no cell is full (``cell_overflow`` 0): tests/test_cells.py."""

CELL_INFO_KEYS = ("cell_overflow",)
"""The info key added with the cell list: the vehicles of the copy that a full cell left out
(the same for every vehicle of a copy; 0: the step's numbers are exact)."""

FEATURES: dict[str, FeatureBuilder] = {
    "sensing": Sensing.build,
    "communication": Comm.build,
    "obstacles": Obstacles.build,
}
"""The world features by name, ``build(sim) -> Feature | None`` (None: off in this config), in
the order ``Sim`` calls their hooks (sensing first: the others read the measured state; the
infos list their keys in this order). A new feature is one file and one line here
(:mod:`uuv_marl.core.features`)."""


class State(NamedTuple):
    """The explicit state of B copies (batch-last). A pytree for JAX.

    p, v, tau, v_prev: (N, D, B) positions, velocities, last applied control, velocity before
    the last step. t (B,) s; steps, key, episode, ekey (B,) int64; dist: one entry per
    disturbance term (its random state or None); contact (N, N, B) bool; new_events (B,)
    int64 (pairs entering contact in the last step); nu (N, 5, B) body velocities and
    out_of_envelope (N, B) bool of the nonlinear plant (zeros for the double integrator);
    comm: the communication channels' state (:class:`uuv_marl.core.comm.Comm`: the flat
    tuple of both channels' :class:`~uuv_marl.core.comm.ChannelState`), None when
    communication is off; sense: the sensors' state (:class:`uuv_marl.core.sensing.Sensing`:
    the held position fix (N, S, B) in a 1-tuple), None when sensing is off; obst: the
    obstacles (the fields of :class:`uuv_marl.core.obstacles.ObstacleState` as a tuple:
    centres, radii, contacts, new contact events), None when obstacles are off; extra: a dict of
    every other world feature's state by name (:meth:`uuv_marl.core.features.Feature.get`),
    None when no such feature is active.
    """

    p: Any
    v: Any
    tau: Any
    v_prev: Any
    t: Any
    steps: Any
    key: Any
    episode: Any
    ekey: Any
    dist: tuple[Any, ...]
    contact: Any
    new_events: Any
    nu: Any
    out_of_envelope: Any
    comm: Any = None
    sense: Any = None
    obst: Any = None
    extra: Any = None


class Derived(NamedTuple):
    """Quantities derived from a State: leader p/v/a (D, B); e_p, e_v (N, D, B); rel (N, N, S,
    B) spatial d_ij = p_i - p_j (None with the neighbour search, ``Sim.neighbours ==
    "search"``: :func:`uuv_marl.core.neighbors.pair_differences` of ``state.p`` gives it);
    dist (N, N, B); contact (N, N, B) bool; with obstacles
    obst_distance (N, O, B) the signed distance to each obstacle's surface (m) and
    obst_normal (N, O, S, B) the outward normal there (None without obstacles); with the cell
    list (``Sim.neighbours == "cells"``) dist and rel are None, cells is the
    :class:`uuv_marl.core.neighbors.Cells` of the state (M candidates per vehicle within the
    sensing radius), contact (N, M, B) is over those candidates and slots the
    :class:`uuv_marl.core.neighbors.Neighbours` of the observation's K slots
    (:func:`uuv_marl.core.neighbors.cell_search`); both None without the cell list."""

    leader_p: Any
    leader_v: Any
    leader_a: Any
    e_p: Any
    e_v: Any
    rel: Any
    dist: Any
    contact: Any
    obst_distance: Any = None
    obst_normal: Any = None
    cells: Any = None
    slots: Any = None


class Transition(NamedTuple):
    """What the RL interface reports of a state (:meth:`Sim.outputs`), e.g. the state after
    one non-resetting step (:meth:`Sim.transition`). Batch-last, B copies, N vehicles:

    state: the :class:`State`; derived: its :class:`Derived`; obs (N, F, B) the per-vehicle
    observations (:mod:`uuv_marl.obs` layout; with ``out``: that (B, N, F) array);
    reward (N, B) the sum of the weighted ``reward_*`` terms; terms: dict of (N, B) per
    ``Sim.info_keys`` (metrics in m, m/s, counts; reward terms), or per the keys the caller
    asked for (``infos`` of :meth:`Sim.outputs`; none in the lean step); terminated (B,) bool a
    vehicle left the pitch envelope or (``terminate_on_collision``) a contact; truncated (B,)
    bool the episode reached ``max_cycles`` and did not terminate; done = terminated or
    truncated; nonfinite (N, B) int64 the NaN or inf entries of each vehicle's action, which
    acted as 0 (:meth:`Sim.scale_action`; None at a reset).
    """

    state: State
    derived: Derived
    obs: Any
    reward: Any
    terms: dict[str, Any]
    terminated: Any
    truncated: Any
    done: Any
    nonfinite: Any = None


class StepOut(NamedTuple):
    """One RL step (:meth:`Sim.env_step`): state after autoreset; obs (N, F, B) of the new
    state; reward (N, B); terminated, truncated, done (B,) bool; infos (N, B) per
    ``Sim.info_keys`` (or per the ``infos`` asked of :meth:`Sim.env_step`); final_obs (N, F,
    B) the observation before autoreset (equal to obs where not done; None when not asked
    for); last_state the state before autoreset; derived
    the :class:`Derived` of ``state`` (the returned one); nonfinite (N, B) the non-finite
    action entries that acted as 0 (:attr:`Transition.nonfinite`). With ``out``, obs is that
    (B, N, F) array and final_obs a (B, N, F) array of its dtype."""

    state: State
    obs: Any
    reward: Any
    terminated: Any
    truncated: Any
    done: Any
    infos: dict[str, Any]
    final_obs: Any
    last_state: State
    derived: Any = None
    nonfinite: Any = None


F = TypeVar("F", bound=Feature)


class Sim:
    """Pure simulator functions of ``cfg`` on namespace ``xp`` (see the module docstring).

    Args:
        cfg: a validated Config.
        xp: an array namespace (:func:`uuv_marl.core.backend.namespace`); default numpy.
        dtype: the floating dtype of the state and outputs (default float64).
        device: the device of the arrays (torch/JAX), default the backend's.
        neighbours: ``"search"``, ``"all_pairs"`` (the reference) or ``"cells"`` (the cell
            list, needs ``observation.cell_capacity``) (:data:`NEIGHBOURS`); None (default):
            ``"cells"`` when the config sets a cell capacity, else ``"search"``.
    """

    def __init__(self, cfg: Config, xp: Any = None, dtype: Any = None,
                 device: Any = None, neighbours: str | None = None) -> None:
        capacity = cfg.observation.cell_capacity
        if neighbours is None:
            neighbours = "search" if capacity is None else "cells"
        if neighbours not in NEIGHBOURS:
            raise ValueError(f"neighbours: got {neighbours!r}; allowed: one of {NEIGHBOURS}")
        if neighbours == "cells" and capacity is None:
            raise ValueError("neighbours: got 'cells'; allowed: 'cells' only with a config "
                             "that sets observation.cell_capacity (it is null here)")
        self.neighbours = neighbours
        self.xp = xp = backend.namespace("numpy") if xp is None else xp
        self.cfg = cfg
        self.dtype = xp.float64 if dtype is None else dtype
        self.device = device
        self.n, self.d, self.s, self.dim = cfg.n_vehicles, cfg.n_dof, cfg.n_spatial, cfg.dim
        self.dt = float(cfg.dt)
        self.formation = build(cfg)
        self.terms = build_terms(cfg)
        self.leader = Leader(cfg.leader, self.dim, xp, self.dtype, device)
        self.streams = streams(cfg)
        self.plant = PLANTS[cfg.plant.kind](cfg, self.dt)
        if backend.name_of(xp) not in self.plant.backends:
            raise ValueError(f"plant.kind: got {cfg.plant.kind!r} on backend "
                             f"{backend.name_of(xp)!r}; allowed: this plant runs on "
                             f"{list(self.plant.backends)}")
        n, d = self.n, self.d
        self.layout = ObsLayout.of(cfg)
        self.sensing_radius = cfg.observation.sensing(cfg.safety_radius)
        # each vehicle's own saturation (N, D); the fleet's largest per channel bounds the Box
        self.vehicle_tau_max_np = cfg.vehicle_tau_max
        self.tau_max_np = self.vehicle_tau_max_np.max(axis=0)  # (D,)
        others = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.int64)
        self.others_np = others.reshape(n, max(n - 1, 0))
        self.capped = self.layout.n_slots < n - 1
        adj = self.formation.adjacency
        pair = np.arange(n)[:, None] * n + self.others_np  # flat (i, j) of each slot
        link = adj.reshape(-1)[pair]
        c = self._const
        self.offsets = c(self.formation.offsets[:, :, None])  # (N, D, 1)
        self.theta = c(self.formation.leader_access[:, None, None])  # (N, 1, 1)
        self.tau_max = c(self.vehicle_tau_max_np[:, :, None])  # (N, D, 1)
        self.adj_flat = c(adj.reshape(-1))
        self.slot_pair = backend.asarray(xp, pair.reshape(-1), xp.int64, device)
        self.slot_others = backend.asarray(xp, self.others_np.reshape(-1), xp.int64, device)
        self.slot_link = c(link[:, :, None, None])  # (N, K, 1, 1) uncapped
        self.linked_others = c(link[:, :, None])  # (N, N-1, 1) for the capped ordering
        self.slot_priority = c(neighbors.priority(adj))  # (N, N, 1) linked first (search)
        self.others_idx = backend.asarray(xp, self.others_np[:, :, None], xp.int64, device)
        self.off_diag = backend.asarray(xp, ~np.eye(n, dtype=bool)[:, :, None], device=device)
        self.upper = backend.asarray(xp, np.triu(np.ones((n, n), dtype=bool), 1)[:, :, None],
                                     device=device)
        self.others_np.setflags(write=False)
        self.cells = neighbours == "cells"
        if self.cells:
            self._cell_constants(adj, int(capacity or 0))
        self.self_inf = c(np.where(np.eye(n, dtype=bool), np.inf, 0.0)[:, :, None])
        ini = cfg.initial
        if isinstance(ini.positions, str):  # the formation slots around the leader's start
            xnp = backend.namespace("numpy")
            lp = leader_state(cfg.leader, xnp.zeros(1), self.dim, xnp)[0][:, 0]
            base = lp + self.formation.offsets
        else:
            base = np.broadcast_to(np.asarray(ini.positions, dtype=np.float64), (n, d))
        self.start_base = c(np.ascontiguousarray(base)[:, :, None])  # (N, D, 1)
        self.start_np = np.array(base)  # (N, D) host copy (the obstacles' clearance)
        self.rewards = tuple(REWARD_TERMS.items())
        self.features = tuple(f for f in (make(self) for make in FEATURES.values())
                              if f is not None)
        self.comm: Comm | None = self.feature(Comm)
        self.sense: Sensing | None = self.feature(Sensing)
        self.obstacles: Obstacles | None = self.feature(Obstacles)
        self.info_keys = (METRIC_KEYS + tuple(k for k, _ in self.rewards) + ("out_of_envelope",)
                          + tuple(k for f in self.features for k in f.info_keys)
                          + (CELL_INFO_KEYS if self.cells else ()))
        bounds: dict[str, float] = {}
        for f in self.features:
            bounds |= f.bounds()
        self.obs_low, self.obs_high = self.layout.bounds(
            cfg.observation.velocity_bound, cfg.observation.position_bound, self.tau_max_np,
            self.sensing_radius, cfg.observation.velocity_bound, cfg.max_cycles * self.dt,
            **bounds)

    def _cell_constants(self, adj: np.ndarray, capacity: int) -> None:
        """The cell list's constants: capacity C, the grid, each vehicle's linked vehicles
        (N, L) ascending (padded with its own index) and the links flat at i (N + 1) + j."""
        xp, n = self.xp, self.n
        self.cell_capacity = capacity
        self.cell_grid = neighbors.cell_grid(n, self.s)
        deg = largest_degree(adj)
        linked = np.repeat(np.arange(n, dtype=np.int64)[:, None], deg, axis=1)
        valid = np.zeros((n, deg), dtype=bool)
        for i in range(n):
            js = np.flatnonzero(adj[i])
            linked[i, :len(js)], valid[i, :len(js)] = js, True
        k, m = self.layout.n_slots, 2**self.s * capacity
        if k > deg + m:
            raise ConfigError("observation.max_neighbors", k,
                              f"at most {deg + m} with observation.cell_capacity = {capacity} "
                              f"(the largest degree {deg} + 2^S C = {m} candidates)")
        self.cell_linked = backend.asarray(xp, linked, xp.int64, self.device)
        self.cell_linked_valid = backend.asarray(xp, valid, device=self.device)
        flat = np.concatenate([adj > 0, np.zeros((n, 1), dtype=bool)], axis=1).reshape(-1)
        self.cell_links = backend.asarray(xp, flat, device=self.device)

    def feature(self, kind: type[F]) -> F | None:
        """The active feature of class ``kind`` (None when the config leaves it off)."""
        return next((f for f in self.features if isinstance(f, kind)), None)

    def __getstate__(self) -> dict[str, Any]:  # namespaces are modules: pickle their name
        state = dict(self.__dict__)
        state["xp"] = backend.name_of(self.xp)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state["xp"] = backend.namespace(state["xp"])
        self.__dict__.update(state)

    def _const(self, x: np.ndarray) -> Any:
        # a fresh writable host copy: torch warns on (and may alias) read-only numpy views
        return backend.asarray(self.xp, np.array(x, dtype=np.float64), self.dtype, self.device)

    # ------------------------------------------------------------------ helpers
    def zeros(self, shape: tuple[int, ...], dtype: Any = None) -> Any:
        return self.xp.zeros(shape, dtype=self.dtype if dtype is None else dtype,
                             device=self.device)

    # ------------------------------------------------------------------ reset
    def init(self, keys: Any) -> State:
        """A state of B = len(keys) copies, each at the start of its first episode.

        keys: (B,) int64 copy keys (:func:`initial_keys` makes them from seed sequences).
        """
        xp = self.xp
        keys = backend.asarray(xp, keys, xp.int64, self.device)
        b = keys.shape[0]
        zero = self.zeros((self.n, self.d, b))
        blank = State(
            p=zero, v=zero, tau=zero, v_prev=zero, t=self.zeros((b,)),
            steps=self.zeros((b,), xp.int64), key=keys, episode=self.zeros((b,), xp.int64) - 1,
            ekey=keys, dist=tuple(None if not term.random else zero for term in self.terms),
            contact=self.zeros((self.n, self.n, b), xp.bool),
            new_events=self.zeros((b,), xp.int64), nu=zero,
            out_of_envelope=self.zeros((self.n, b), xp.bool))
        return self._start(blank)

    def _start(self, state: State) -> State:
        """Every copy of ``state`` at the start of its next episode."""
        xp = self.xp
        b = state.key.shape[0]
        episode = state.episode + 1
        ekey = rng.splitmix64(xp, state.key ^ rng.splitmix64(xp, episode))
        p0 = self._initial_positions(ekey)
        ini = self.cfg.initial
        if ini.velocities is None:
            v0 = self.zeros((self.n, self.d, b))
        else:
            vel = np.broadcast_to(np.asarray(ini.velocities, dtype=np.float64), (self.n, self.d))
            v0 = xp.broadcast_to(self._const(vel[:, :, None]), (self.n, self.d, b))
        dist = tuple(term.reset(xp, ekey, j, self.dtype)
                     for j, term in zip(self.streams, self.terms, strict=True))
        zero = self.zeros((self.n, self.d, b))
        nu, oob = self.plant.start(xp, p0, v0)
        new = state._replace(p=p0, v=v0, tau=zero, v_prev=v0, t=self.zeros((b,)),
                             steps=self.zeros((b,), xp.int64), episode=episode, ekey=ekey,
                             dist=dist, nu=nu, out_of_envelope=oob,
                             new_events=self.zeros((b,), xp.int64))
        for f in self.features:  # what the derived quantities read (the obstacles)
            new = f.place(self, new)
        der = self.derive(new)
        for f in self.features:
            new = f.start(self, new, der)
        return new._replace(contact=self.contact_state(der))

    def contact_state(self, der: Derived) -> Any:
        """``State.contact`` of a state with derived quantities ``der``: ``der.contact``
        (N, N, B), or with the cell list (N, 1, B) whether i touches any other vehicle."""
        if self.cells:
            return self.xp.any(der.contact, axis=1, keepdims=True)
        return der.contact

    def reset(self, state: State, mask: Any) -> State:
        """Start the next episode of the copies where ``mask`` (B,) is True; others unchanged."""
        xp = self.xp
        mask = backend.asarray(xp, mask, xp.bool, self.device)
        fresh = self._start(state)

        def pick(new: Any, old: Any) -> Any:  # every array of a field (tuples, dicts, None)
            if new is None:
                return None
            if isinstance(new, tuple):
                return tuple(pick(a, b) for a, b in zip(new, old, strict=True))
            if isinstance(new, dict):
                return {k: pick(v, old[k]) for k, v in new.items()}
            return xp.where(mask, new, old)

        return State(*(pick(new_f, old_f) for new_f, old_f in zip(fresh, state, strict=True)))

    def _initial_positions(self, ekey: Any) -> Any:
        """(N, D, B) start positions: explicit, or formation slots + uniform spread, redrawn
        until every pair is at least ``initial.min_separation`` apart."""
        xp, ini, n, d, s = self.xp, self.cfg.initial, self.n, self.d, self.s
        b = ekey.shape[0]
        base = xp.broadcast_to(self.start_base, (n, d, b))
        random_start = isinstance(ini.positions, str) and ini.spread > 0
        if not (random_start or ini.noise > 0):
            return base

        def trial(i: Any) -> Any:
            counter = 2 * i - 2 * START_DRAWS  # negative: a range the steps never use
            jitter = self.zeros((n, s, b))
            if random_start:
                u = rng.uniform(xp, ekey, counter, (n, s), self.dtype)
                jitter = ini.spread * (2.0 * u - 1.0)
            if ini.noise > 0:
                jitter = jitter + ini.noise * rng.normal(xp, ekey, counter + 1, (n, s),
                                                         self.dtype)
            if s < d:
                jitter = xp.concat([jitter, self.zeros((n, d - s, b))], axis=1)
            return base + jitter

        def ok(p: Any) -> Any:
            if n < 2:
                return xp.ones((b,), dtype=xp.bool, device=self.device)
            if self.cells and ini.min_separation > 0:  # a copy with a full cell: redrawn
                near = neighbors.cell_candidates(xp, p, s, ini.min_separation,
                                                 self.cell_capacity, self.cell_grid)
                return xp.logical_and(xp.min(xp.min(near.dist, axis=0), axis=0)
                                      >= ini.min_separation, near.overflow == 0)
            if self.cells:
                return xp.ones((b,), dtype=xp.bool, device=self.device)
            dist = self._distances(p) + self.self_inf
            return xp.min(xp.min(dist, axis=0), axis=0) >= ini.min_separation

        first = trial(0)
        init = (backend.asarray(xp, 1, xp.int64, self.device), first, ok(first))

        def cond(val: Any) -> Any:
            i, _, good = val
            return xp.logical_and(i < START_DRAWS, xp.logical_not(xp.all(good)))

        def body(val: Any) -> Any:
            i, p, good = val
            cand = trial(i)
            p = xp.where(good, p, cand)
            return i + 1, p, xp.logical_or(good, ok(cand))

        _, p, good = backend.while_loop(xp, cond, body, init)
        if not backend.is_jax(xp) and not bool(xp.all(good)):
            raise ConfigError(
                "initial.min_separation", ini.min_separation,
                f"a value that {n} vehicles drawn with spread {ini.spread} m can satisfy "
                f"({START_DRAWS} draws failed)")
        return p

    # ------------------------------------------------------------------ dynamics
    def step(self, state: State, tau: Any) -> State:
        """Advance every copy by dt under physical controls τ (N, D, B) m/s^2: see
        :meth:`step_derive`."""
        return self.step_derive(state, tau)[0]

    def step_derive(self, state: State, tau: Any) -> tuple[State, Derived]:
        """Advance every copy by dt under physical controls τ (N, D, B) m/s^2 (within ±τ_max);
        returns the new state and its derived quantities (computed once for both).

        The disturbance integrals ∫ω and ∫(h - s) ω(t + s) ds come from the Gauss-Legendre
        quadrature of the disturbance terms; the plant kind (:mod:`uuv_marl.core.plants`)
        turns them and τ into the new state (the double integrator exactly, by zero-order
        hold).
        """
        xp, dt = self.xp, self.dt
        nodes, dist = self.disturbance_nodes(state)
        dv, dp = quadrature(nodes, dt)
        p, v, nu, oob = self.plant.step(xp, state, tau, dv, dp)
        steps = state.steps + 1
        new = state._replace(p=p, v=v, tau=tau, v_prev=state.v, steps=steps,
                             t=xp.astype(steps, self.dtype) * dt,  # no drift from additions
                             dist=dist, nu=nu, out_of_envelope=oob)
        der = self.derive(new)
        for f in self.features:
            new = f.step(self, state, new, der)
        events = self._entered(state, der)
        return new._replace(contact=self.contact_state(der), new_events=events), der

    def _entered(self, old: State, der: Derived) -> Any:
        """(B,) int64 the pairs i < j in contact in ``der`` that were not in ``old``. With the
        cell list the old contact of each candidate pair is recomputed from ``old.p`` (the
        formula ``derive`` applied to it: the same bits as a stored (N, N) contact)."""
        xp = self.xp
        if not self.cells:
            entered = xp.logical_and(der.contact, xp.logical_not(old.contact))
            return xp.sum(xp.logical_and(entered, self.upper), axis=(0, 1), dtype=xp.int64)
        index = der.cells.index
        b = index.shape[-1]

        def count(_: Any) -> Any:
            was = neighbors.candidate_distances(xp, old.p, index, self.s) \
                <= 2.0 * self.cfg.collision_radius
            upper = index > xp.arange(self.n, dtype=xp.int64, device=self.device)[:, None, None]
            entered = xp.logical_and(xp.logical_and(der.contact, xp.logical_not(was)), upper)
            return xp.sum(entered, axis=(0, 1), dtype=xp.int64)

        def none(_: Any) -> Any:
            return self.zeros((b,), xp.int64)

        return backend.cond(xp, xp.any(der.contact), count, none, None)  # rare: contacts

    def disturbance_nodes(self, state: State) -> tuple[list[Any], tuple[Any, ...]]:
        """The configured disturbance summed over its terms at the step's 3 Gauss nodes
        (each (N, D, B) m/s^2, or 0.0 without terms) and the terms' states at the step's end
        (what :meth:`step_derive` integrates; the random terms draw here)."""
        nodes: list[Any] = [0.0, 0.0, 0.0]
        dist = []
        for j, term in enumerate(self.terms):
            vals, new = term.nodes(self.xp, state.dist[j], state.t, self.dt, state.ekey,
                                   state.steps, self.streams[j])
            nodes = [a + v for a, v in zip(nodes, vals, strict=True)]
            dist.append(new)
        return nodes, tuple(dist)

    # ------------------------------------------------------------------ derived
    def _pairs(self, p: Any) -> tuple[Any, Any]:
        """Spatial d_ij = p_i - p_j (N, N, S, B) and ‖d_ij‖ (N, N, B) of positions (N, D, B)."""
        s = self.s
        rel = p[:, None, :s] - p[None, :, :s]
        return rel, self.xp.sqrt(self.xp.sum(rel * rel, axis=2))

    def _distances(self, p: Any) -> Any:
        """‖d_ij‖ (N, N, B) of positions (N, D, B) (without the differences when searching)."""
        if self.neighbours == "search":
            return neighbors.pair_distances(self.xp, p, self.s)
        return self._pairs(p)[1]

    def derive(self, state: State) -> Derived:
        """Leader state, tracking errors, pair geometry and contacts of ``state``."""
        xp = self.xp
        lp, lv, la = self.leader(xp, state.t)
        e_p = state.p - lp[None] - self.offsets
        e_v = state.v - lv[None]
        cells = slots = None
        if self.cells:
            rel = dist = None
            cells = neighbors.cell_candidates(xp, state.p, self.s, self.sensing_radius,
                                              self.cell_capacity, self.cell_grid)
            contact = cells.dist <= 2.0 * self.cfg.collision_radius  # +inf at i and empty
            slots = neighbors.cell_search(xp, state.p, cells, self.layout.n_slots, self.s,
                                          self.sensing_radius, self.cell_linked,
                                          self.cell_linked_valid, self.cell_links)
        else:
            if self.neighbours == "search":
                rel, dist = None, neighbors.pair_distances(xp, state.p, self.s)
            else:
                rel, dist = self._pairs(state.p)
            contact = xp.logical_and(dist <= 2.0 * self.cfg.collision_radius, self.off_diag)
        der = Derived(lp, lv, la, e_p, e_v, rel, dist, contact, cells=cells, slots=slots)
        for f in self.features:
            der = f.derive(self, state, der)
        return der

    def omega(self, state: State) -> Any:
        """The configured disturbance ω(t) of every vehicle now, (N, D, B) m/s^2 (for scores;
        never observed)."""
        total: Any = self.zeros((self.n, self.d, state.t.shape[0]))
        for j, term in enumerate(self.terms):
            total = total + term.value(self.xp, state.dist[j], state.t)
        return total

    def lumped_disturbance(self, state: State) -> Any:
        """The disturbance the observers face over the last step, (N, D, B) m/s^2:
        (v_k - v_{k-1}) / dt - τ_{k-1}, the mean of ω over the step for the double integrator;
        with the nonlinear plant everything the linearization got wrong (model error,
        current, saturation) plus the external forces. Zero before the first step."""
        return (state.v - state.v_prev) / self.dt - state.tau

    def scored_disturbance(self, state: State) -> Any:
        """What an observer's estimate is scored against, (N, D, B) m/s^2: the lumped
        disturbance for a plant that sets ``lumped`` (:mod:`uuv_marl.core.plants`), else ω."""
        return self.lumped_disturbance(state) if self.plant.lumped else self.omega(state)

    def own(self, state: State) -> tuple[Any, Any]:
        """What each vehicle measures of its own position and velocity, (N, D, B) each: the
        truth (``state.p``, ``state.v`` themselves) unless a feature measures them (sensing:
        the held position fix and the noisy, biased velocity, :mod:`uuv_marl.core.sensing`)."""
        measured = provided(self.features, "own", self, state)
        return (state.p, state.v) if measured is None else measured

    def slot_indices(self, der: Derived) -> Any:
        """(N, K, B) int64 index j of the vehicle in each observation slot (capped K only:
        linked vehicles first, then the nearest, stable for ties)."""
        xp, n = self.xp, self.n
        if self.cells:
            return der.slots.index
        if self.neighbours == "search":
            key = neighbors.ordering_key(xp, der.dist, self.slot_priority)
            return neighbors.smallest(xp, key, self.layout.n_slots)
        d = xp.take(xp.reshape(der.dist, (n * n, -1)), self.slot_pair, axis=0)
        key = xp.reshape(d, (n, n - 1, -1)) - 1e12 * self.linked_others
        order = xp.argsort(key, axis=1, stable=True)[:, : self.layout.n_slots]
        return xp.take_along_axis(xp.broadcast_to(self.others_idx, key.shape), order, axis=1)

    # ------------------------------------------------------------------ observation
    def observe(self, state: State, der: Derived, out: Any = None) -> Any:
        """Per-vehicle observations (N, F, B) in ``self.dtype``, inside the Box bounds.

        Sources are clipped to the sensor range before they are combined, so every entry lies
        in the Box without a final clip. Layout: :mod:`uuv_marl.obs`. ``out``: a (B, N, F)
        array (numpy or torch) to write straight into, in its dtype (returned).

        With communication, the leader fields come from the leader message i holds (θ_i
        times the leader's link being up), and the slots' relative errors from the message
        of j that i holds, ê_pj = p̂_j - p_l - ε_j and ê_vj = v̂_j - v_l: the leader's
        state cancels in e_pi - ê_pj = p_i - ε_i - (p̂_j - ε_j), so lossless instantaneous
        links give the observation without communication bit for bit.

        With sensing, every own quantity is the vehicle's measurement (:meth:`own`: its
        position fix and velocity sensor), the neighbour terms are the neighbours' own
        measurements (what they send), and the proximity slots see the relative sensor.
        """
        xp, n = self.xp, self.n
        b = state.t.shape[0]
        ocfg = self.cfg.observation
        pb, vb = ocfg.position_bound, ocfg.velocity_bound
        own = self.own(state)
        p_own, v_own = own
        e_p = clip(xp, p_own - der.leader_p[None] - self.offsets, pb)
        e_v = clip(xp, v_own - der.leader_v[None], vb)
        lead = provided(self.features, "leader_view", self, state, der, own)
        if lead is None:  # the true leader, instantaneous
            lead = LeaderView(e_p, e_v, clip(xp, der.leader_a, vb)[None], self.theta,
                              self.zeros((n, 0, b)))
        empty = self.zeros((n, 0, b))
        head = dict.fromkeys((f.name for f in HEAD), empty) | {
            "own_velocity": clip(xp, v_own, vb),
            "last_control": clip(xp, state.tau, self.tau_max),
            "leader_flag": lead.flag,
            "leader_pos_error": lead.flag * lead.p,
            "leader_vel_error": lead.flag * lead.v,
            "leader_acceleration": lead.flag * lead.a,
            "leader_age": lead.age,
        }
        for f in self.features:
            head |= f.head(self, state, der, own)
        slots: dict[str, Any] = {}
        if self.layout.n_slots:
            slots = self._slot_fields(state, der, e_p, e_v, b)
        return self.layout.assemble(xp, head, slots, n, b, out)

    def _slots(self, der: Derived, b: int) -> Slots:
        """How the observation slots pick their vehicles (capped K: per copy, by
        :meth:`slot_indices`; else every other vehicle in index order)."""
        xp, n, k = self.xp, self.n, self.layout.n_slots
        j = None
        if self.capped:
            j = self.slot_indices(der)  # (N, K, B)
            pair = xp.arange(n, dtype=xp.int64, device=self.device)[:, None, None] * n + j
            flat = xp.reshape(pair, (n * k, 1, b))
            link = xp.reshape(xp.take(self.adj_flat, xp.reshape(pair, (-1,)), axis=0),
                              (n, k, 1, b))

            def gather(x: Any) -> Any:  # x (N, F, B) -> (N, K, F, B) at the slots' j
                return neighbors.gather(xp, x, j)

            def gather_pair(x: Any) -> Any:  # x (N*N, F, B) -> (N, K, F, B)
                return xp.reshape(xp.take_along_axis(x, flat, axis=0), (n, k, x.shape[1], b))
        else:
            link = self.slot_link

            def gather(x: Any) -> Any:
                return xp.reshape(xp.take(x, self.slot_others, axis=0), (n, k, x.shape[1], b))

            def gather_pair(x: Any) -> Any:
                return xp.reshape(xp.take(x, self.slot_pair, axis=0), (n, k, x.shape[1], b))

        def pairs(x: Any) -> Any:  # (N, N, F, B) or (N, N, B) -> (N, K, F, B) at the slots
            return gather_pair(xp.reshape(x, (n * n, -1, b)))

        return Slots(gather, pairs, link, self._edges(j) if self.cells else None, j)

    def _edges(self, j: Any) -> Callable[[Any], Any]:
        """The cell list's :attr:`Slots.edges` of slots ``j`` (N, K, B): each slot's entry
        among its vehicle's L links (``cell_linked``; 0 where the slot is not linked)."""
        xp, n = self.xp, self.n
        lk, real = self.cell_linked, self.cell_linked_valid  # (N, L)
        width = lk.shape[1]
        hit = xp.logical_and(lk[:, None, :, None] == j[:, :, None, :], real[:, None, :, None])
        pos = xp.argmax(xp.astype(hit, xp.int64), axis=2)  # (N, K, B); no hit: 0
        flat = xp.arange(n, dtype=xp.int64, device=self.device)[:, None, None] * width + pos
        k, b = j.shape[1], j.shape[2]

        def edges(x: Any) -> Any:  # x (N, L, F, B) -> (N, K, F, B)
            rows = xp.reshape(x, (n * width, -1, b))
            got = xp.take_along_axis(rows, xp.reshape(flat, (n * k, 1, b)), axis=0)
            return xp.reshape(got, (n, k, rows.shape[1], b))

        return edges

    def _slot_fields(self, state: State, der: Derived, e_p: Any, e_v: Any,
                     b: int) -> dict[str, Any]:
        """The neighbour-slot fields, each (N, K, size, B) (see :mod:`uuv_marl.obs`)."""
        xp, n, k, s = self.xp, self.n, self.layout.n_slots, self.s
        sl = self._slots(der, b)
        nb = provided(self.features, "neighbour_view", self, state, der, sl)
        if nb is None:  # the neighbours' true errors, instantaneous
            nb = NeighbourView(sl.link, sl.gather(e_p), sl.gather(e_v),
                               self.zeros((n, k, 0, b)))
        rv = provided(self.features, "relative_view", self, state, der, sl)
        if rv is None and der.slots is not None:  # the cell list's slots: their geometry
            rv = RelativeView(der.slots.dist[:, :, None], der.slots.rel,
                              e_v[:, None, :s] - sl.gather(e_v[:, :s])
                              if self.layout.rel_velocity else None)
        if rv is None:  # the true geometry, d_ij of the slots only when searching
            rel = (sl.pairs(der.rel) if der.rel is not None else
                   state.p[:, None, :s] - sl.gather(state.p[:, :s]))
            rv = RelativeView(sl.pairs(der.dist), rel,
                              e_v[:, None, :s] - sl.gather(e_v[:, :s])
                              if self.layout.rel_velocity else None)
        near = xp.astype(rv.dist <= self.sensing_radius, self.dtype)
        return {
            "link": nb.link,
            "rel_pos_error": (e_p[:, None] - nb.p) * nb.link,
            "rel_vel_error": (e_v[:, None] - nb.v) * nb.link,
            "near": near,
            "rel_position": rv.rel * near,
            "rel_velocity": (rv.rel_v * near if self.layout.rel_velocity else
                             self.zeros((n, k, 0, b))),
            "age": nb.age,
        }

    # ------------------------------------------------------------------ reward
    def reward_terms(self, state: State, der: Derived,
                     keys: tuple[str, ...] | None = None) -> dict[str, Any]:
        """Per-vehicle metrics and weighted reward terms, each (N, B), keyed by
        ``info_keys``: the metrics of :func:`uuv_marl.core.rewards.metrics`, the registered
        reward terms (:data:`uuv_marl.core.rewards.REWARD_TERMS`: by default -w_f‖e_p‖,
        -w_v‖e_v‖, -w_u‖τ/τ_max‖², -w_c c_i, -w_p h_i), out_of_envelope, then every active
        feature's terms.

        ``keys`` (:meth:`info_selection`): only these and every ``reward_*`` term (what the
        reward sums), in the same order; the metrics the terms read are computed, the others
        not (None: all ``info_keys``). The values are the same bits either way.
        """
        if keys is None:
            wanted: Any = None
            m = metrics(self, state, der)
        else:
            wanted = set(keys)
            m = metrics(self, state, der, lazy=True)
        terms: dict[str, Any] = {}
        for key in METRIC_KEYS:
            if wanted is None or key in wanted:
                terms[key] = m[key]
        for key, term in self.rewards:
            terms[key] = term(self, state, der, m)
        if wanted is None or "out_of_envelope" in wanted:
            terms["out_of_envelope"] = self.xp.astype(state.out_of_envelope, self.dtype)
        for f in self.features:
            if wanted is None or any(is_reward(k) or k in wanted for k in f.info_keys):
                terms |= f.terms(self, state, der)
        if self.cells and (wanted is None or "cell_overflow" in wanted):
            terms["cell_overflow"] = self.xp.astype(der.cells.overflow, self.dtype)[None] \
                + self.zeros((self.n, 1))
        return terms

    def info_selection(self, infos: Any = True) -> tuple[str, ...] | None:
        """The info keys a caller asks for, checked: ``True`` (or None) all ``info_keys``
        (returned as None, the full step), ``False`` none (the lean step: the reward alone),
        or an iterable of keys of ``info_keys`` (in ``info_keys``' order). ConfigError naming
        ``infos`` for anything else."""
        if infos is None or infos is True:
            return None
        if infos is False:
            return ()
        if isinstance(infos, str) or not hasattr(infos, "__iter__"):
            raise ConfigError("infos", infos, "True (all info keys), False (none) or a list "
                              f"of keys of {list(self.info_keys)}")
        asked = list(infos)
        bad = [k for k in asked if k not in self.info_keys]
        if bad:
            raise ConfigError("infos", bad, f"keys of {list(self.info_keys)} (or True / "
                              "False)")
        return tuple(k for k in self.info_keys if k in asked)

    @staticmethod
    def total_reward(terms: dict[str, Any]) -> Any:
        """r = the sum of the weighted ``reward_*`` terms, in their order (with obstacles,
        their collision term too)."""
        total: Any = None
        for key, value in terms.items():  # a left fold: the same bits as a + b + c ...
            if is_reward(key):
                total = value if total is None else total + value
        return total

    @property
    def can_terminate(self) -> bool:
        """Whether :meth:`terminated` can ever be true (the nonlinear plant's envelope,
        ``terminate_on_collision``, or a feature that ends episodes)."""
        return (self.plant.can_terminate or bool(self.cfg.terminate_on_collision)
                or any(f.can_terminate for f in self.features))

    def terminated(self, state: State) -> Any:
        """(B,) bool: a vehicle left the pitch envelope, or (terminate_on_collision) a contact
        (with another vehicle or, through its feature, an obstacle)."""
        xp = self.xp
        ended = xp.any(state.out_of_envelope, axis=0)
        if self.cfg.terminate_on_collision:
            ended = xp.logical_or(ended, xp.any(state.contact, axis=(0, 1)))
        for f in self.features:
            more = f.terminated(self, state)
            if more is not None:
                ended = xp.logical_or(ended, more)
        return ended

    def truncated(self, state: State) -> Any:
        """(B,) bool: the episode reached max_cycles."""
        return state.steps >= self.cfg.max_cycles

    # ------------------------------------------------------------------ the RL step
    def scale_action(self, action: Any) -> Any:
        """Normalized actions (N, D, B) -> τ_i = τ_max,i ⊙ clip(a_i, -1, 1), each vehicle
        at its own saturation (``Config.vehicle_tau_max``). A NaN or inf entry acts as 0 (no
        thrust) instead of poisoning the state: the eager views refuse one before it gets
        here, a compiled step cannot, so it is neutralized and counted
        (:meth:`nonfinite_entries`). Finite actions give the same bits as without the check."""
        xp = self.xp
        action = backend.zero_nonfinite(xp, action)
        return xp.clip(action, -1.0, 1.0) * self.tau_max

    def nonfinite_entries(self, action: Any) -> Any:
        """(N, B) int64: how many entries of each vehicle's action (N, D, B) are NaN or inf."""
        xp = self.xp
        return xp.sum(xp.astype(xp.logical_not(xp.isfinite(action)), xp.int64), axis=1)

    def observe_state(self, state: State) -> Any:
        """``observe(state, derive(state))``."""
        return self.observe(state, self.derive(state))

    def autoreset(self, state: State, done: Any) -> State:
        """``reset(state, done)`` where any copy is done, else ``state`` (a ``lax.cond`` on
        JAX around the state only: a conditional that also carried the observation measured
        3x slower on CPU)."""
        xp = self.xp
        if backend.is_jax(xp):
            import jax
            return jax.lax.cond(xp.any(done), lambda st: self.reset(st, done), lambda st: st,
                                state)
        return self.reset(state, done) if bool(xp.any(done)) else state

    def outputs(self, state: State, der: Derived | None = None, out: Any = None,
                infos: tuple[str, ...] | None = None) -> Transition:
        """What the RL interface reports of ``state`` (``der``: its :meth:`derive`, computed
        when None): observation, reward terms and reward, termination and truncation (see
        :class:`Transition`); the one place these are composed, after a step and at a reset.

        ``out``: a (B, N, F) numpy/torch array the observation is written into
        (:meth:`observe`). ``infos``: the info keys of ``terms`` (:meth:`info_selection`;
        None: all ``info_keys``; ``()``: none, the lean step); the reward is the same bits.
        """
        xp = self.xp
        der = self.derive(state) if der is None else der
        terms = self.reward_terms(state, der, infos)
        reward = self.total_reward(terms)
        if infos is not None:
            terms = {k: terms[k] for k in infos}
        terminated = self.terminated(state)
        truncated = xp.logical_and(self.truncated(state), xp.logical_not(terminated))
        return Transition(state, der, self.observe(state, der, out=out), reward, terms,
                          terminated, truncated, xp.logical_or(terminated, truncated))

    def transition(self, state: State, action: Any, out: Any = None,
                   infos: tuple[str, ...] | None = None) -> Transition:
        """One non-resetting RL step of every copy, Gymnasium-style.

        Args:
            state: the current :class:`State` (B copies, batch-last).
            action: normalized actions (N, D, B) in [-1, 1] (values outside are clipped;
                NaN or inf act as 0 and are counted in ``nonfinite``): τ_i = τ_max,i ⊙
                clip(a_i, -1, 1) m/s^2 (rad/s^2 on the angular channels), world frame, each
                vehicle at its own saturation
                (:meth:`scale_action`, the one place actions are scaled).
            out: optional (B, N, F) numpy/torch array the observation is written into.
            infos: the info keys of ``terms`` (:meth:`info_selection`): None (default) all
                ``info_keys``, ``()`` none (the lean step; the reward is the same bits).

        Returns:
            :class:`Transition` of the state after dt: obs (N, F, B) (each vehicle's own
            row, :mod:`uuv_marl.obs`), reward (N, B), terms (N, B) per ``info_keys``,
            terminated / truncated / done (B,) bool. A copy that ended stays ended: the
            caller resets it (:meth:`env_step` does, in the same call). Pure: jits on JAX.
        """
        tr = self.outputs(*self.step_derive(state, self.scale_action(action)), out=out,
                          infos=infos)
        return tr._replace(nonfinite=self.nonfinite_entries(action))

    def env_step(self, state: State, action: Any, final_obs: bool = True,
                 out: Any = None, infos: tuple[str, ...] | None = None) -> StepOut:
        """:meth:`transition` under normalized actions (N, D, B), then :meth:`autoreset`:
        ended copies start their next episode in the same call (the one autoreset; like
        Brax's ``AutoResetWrapper`` around a plain step).

        ``final_obs``: also return the observation before the autoreset (equal to ``obs``
        where not done); without it ``final_obs`` is None and a caller that needs it computes
        ``observe_state(last_state)`` only when some copy is done (one observation less per
        step on JAX). ``out``: a (B, N, F) numpy/torch array ``obs`` is written into
        (``final_obs`` is then a copy of the pre-reset one where a copy ended). ``infos``:
        the keys of ``StepOut.infos`` (:meth:`info_selection`; None: all ``info_keys``,
        ``()``: none, the lean step: observation, reward and flags are the same bits). Pure:
        on JAX this whole function jits into one program.
        """
        xp = self.xp
        tr = self.transition(state, action, out=out, infos=infos)
        last = tr.state
        state = self.autoreset(last, tr.done)
        final = tr.obs if final_obs else None
        if state is last:  # numpy/torch without an ended copy
            obs, der = tr.obs, tr.derived
        else:
            der = self.derive(state)
            if out is not None and final_obs:
                final = xp.asarray(tr.obs, copy=True)
            obs = self.observe(state, der, out=out)
            if final_obs and backend.is_jax(xp):
                final = xp.where(tr.done, tr.obs, obs)
        return StepOut(state, obs, tr.reward, tr.terminated, tr.truncated, tr.done, tr.terms,
                       final, last, der, tr.nonfinite)


def initial_keys(seeds: Any) -> np.ndarray:
    """(B,) int64 copy keys from a list of B ``np.random.SeedSequence``."""
    return np.array([s.generate_state(1, np.uint64)[0] for s in seeds],
                    dtype=np.uint64).view(np.int64)


__all__ = ["CELL_INFO_KEYS", "COMM_INFO_KEYS", "FEATURES", "INFO_KEYS", "NEIGHBOURS",
           "OBSTACLE_INFO_KEYS", "Derived", "Sim", "State", "StepOut", "Transition", "initial_keys"]
