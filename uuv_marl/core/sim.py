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
    env_step(state, action)        -> StepOut    the whole RL step with same-step autoreset
    autoreset(state, done)         -> State      reset only if some copy is done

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

from typing import Any, NamedTuple

import numpy as np

from uuv_marl.config import START_DRAWS, Config
from uuv_marl.core import backend, rng
from uuv_marl.core.comm import Comm, algebraic_connectivity
from uuv_marl.core.disturbances import build_terms, quadrature, streams
from uuv_marl.core.leaders import Leader, leader_state
from uuv_marl.core.obstacles import Obstacles, ObstacleState, surface
from uuv_marl.core.plants import PLANTS
from uuv_marl.core.sensing import Sensing
from uuv_marl.errors import ConfigError
from uuv_marl.formation import build
from uuv_marl.obs import ObsLayout

INFO_KEYS = (
    "formation_error", "velocity_error", "collisions", "collision_events", "min_distance",
    "reward_formation", "reward_velocity", "reward_effort", "reward_collision",
    "reward_proximity", "out_of_envelope",
)
"""Per-vehicle numeric info keys, the same at reset and at every step."""

COMM_INFO_KEYS = (
    "links_up", "messages_received", "message_age", "leader_link_up", "leader_message_age",
    "lambda2",
)
"""The info keys added when communication is enabled (``Sim.info_keys``): links_up the
links of i in the current graph (configured graph within the communication range);
messages_received the neighbour messages newer than the held ones that reached i this step;
message_age the mean age (s) of the messages i holds from its configured neighbours;
leader_link_up θ_i and the leader within range; leader_message_age θ_i times the age (s) of
i's leader message; lambda2 the algebraic connectivity λ2 of the current graph (the same for
every vehicle of a copy)."""

OBSTACLE_INFO_KEYS = (
    "obstacle_contact", "obstacle_events", "min_obstacle_distance", "reward_obstacle",
)
"""The info keys added when obstacles are enabled (``Sim.info_keys``): obstacle_contact the
obstacles i is in contact with (signed distance to the surface <= r_c); obstacle_events the
fleet's vehicle-obstacle pairs entering contact this step (the same for every vehicle);
min_obstacle_distance the signed distance from i to the nearest obstacle surface (m, capped at
position_bound); reward_obstacle -w_c times obstacle_contact (added to the reward)."""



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
    centres, radii, contacts, new contact events), None when obstacles are off.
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


class Derived(NamedTuple):
    """Quantities derived from a State: leader p/v/a (D, B); e_p, e_v (N, D, B); rel (N, N, S,
    B) spatial d_ij = p_i - p_j; dist (N, N, B); contact (N, N, B) bool; with obstacles
    obst_distance (N, O, B) the signed distance to each obstacle's surface (m) and
    obst_normal (N, O, S, B) the outward normal there (None without obstacles)."""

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


class StepOut(NamedTuple):
    """One RL step: state after autoreset; obs (N, F, B) of the new state; reward (N, B);
    terminated, truncated, done (B,) bool; infos (N, B) per INFO_KEYS; final_obs (N, F, B)
    the observation before autoreset (equal to obs where not done; None when not asked for);
    last_state the state before autoreset."""

    state: State
    obs: Any
    reward: Any
    terminated: Any
    truncated: Any
    done: Any
    infos: dict[str, Any]
    final_obs: Any
    last_state: State


def _clip(xp: Any, x: Any, bound: Any) -> Any:
    return xp.minimum(xp.maximum(x, -bound), bound)


class Sim:
    """Pure simulator functions of ``cfg`` on namespace ``xp`` (see the module docstring).

    Args:
        cfg: a validated Config.
        xp: an array namespace (:func:`uuv_marl.core.backend.namespace`); default numpy.
        dtype: the floating dtype of the state and outputs (default float64).
        device: the device of the arrays (torch/JAX), default the backend's.
    """

    def __init__(self, cfg: Config, xp: Any = None, dtype: Any = None,
                 device: Any = None) -> None:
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
        self.obs_low, self.obs_high = self.layout.bounds(
            cfg.observation.velocity_bound, cfg.observation.position_bound, self.tau_max_np,
            self.sensing_radius, cfg.observation.velocity_bound, cfg.max_cycles * self.dt)
        c = self._const
        self.offsets = c(self.formation.offsets[:, :, None])  # (N, D, 1)
        self.theta = c(self.formation.leader_access[:, None, None])  # (N, 1, 1)
        self.tau_max = c(self.vehicle_tau_max_np[:, :, None])  # (N, D, 1)
        self.adj_flat = c(adj.reshape(-1))
        self.slot_pair = backend.asarray(xp, pair.reshape(-1), xp.int64, device)
        self.slot_others = backend.asarray(xp, self.others_np.reshape(-1), xp.int64, device)
        self.slot_link = c(link[:, :, None, None])  # (N, K, 1, 1) uncapped
        self.linked_others = c(link[:, :, None])  # (N, N-1, 1) for the capped ordering
        self.others_idx = backend.asarray(xp, self.others_np[:, :, None], xp.int64, device)
        self.off_diag = backend.asarray(xp, ~np.eye(n, dtype=bool)[:, :, None], device=device)
        self.upper = backend.asarray(xp, np.triu(np.ones((n, n), dtype=bool), 1)[:, :, None],
                                     device=device)
        self.others_np.setflags(write=False)
        self.comm = (Comm(cfg, adj, self.formation.leader_access, xp, self.dtype, device,
                          self.dt) if cfg.communication.enabled else None)
        self.info_keys = INFO_KEYS + (COMM_INFO_KEYS if self.comm else ())
        self.sense = Sensing(cfg, self.dtype) if cfg.sensing.enabled else None
        self.obstacles: Obstacles | None = None
        if self.comm:
            self.base_degree = c(np.maximum(adj.sum(axis=1), 1.0)[:, None])  # (N, 1)
            self.adj_pairs = c(adj[:, :, None])  # (N, N, 1)
            lap = np.diag(adj.sum(axis=1)) - adj
            self.lambda2_fixed = float(np.linalg.eigvalsh(lap)[1]) if n > 1 else 0.0
        self.self_inf = c(np.where(np.eye(n, dtype=bool), np.inf, 0.0)[:, :, None])
        ini = cfg.initial
        if isinstance(ini.positions, str):  # the formation slots around the leader's start
            xnp = backend.namespace("numpy")
            lp = leader_state(cfg.leader, xnp.zeros(1), self.dim, xnp)[0][:, 0]
            base = lp + self.formation.offsets
        else:
            base = np.broadcast_to(np.asarray(ini.positions, dtype=np.float64), (n, d))
        self.start_base = c(np.ascontiguousarray(base)[:, :, None])  # (N, D, 1)
        if cfg.obstacles.enabled:
            self.obstacles = Obstacles(cfg, np.asarray(base)[:, :self.s], xp, self.dtype,
                                       device)
            self.info_keys = self.info_keys + OBSTACLE_INFO_KEYS
            self.obs_low, self.obs_high = self.layout.bounds(
                cfg.observation.velocity_bound, cfg.observation.position_bound,
                self.tau_max_np, self.sensing_radius, cfg.observation.velocity_bound,
                cfg.max_cycles * self.dt, self.obstacles.range)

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
        if self.obstacles is not None:
            new = new._replace(obst=self.obstacles.start(xp, ekey, p0))
        der = self.derive(new)
        sense = None if self.sense is None else self.sense.start(xp, ekey, p0)
        new = new._replace(contact=der.contact, sense=sense)
        if self.comm is not None:
            new = new._replace(comm=self.comm.start(xp, ekey, p0, der, self.own(new)))
        return new

    def reset(self, state: State, mask: Any) -> State:
        """Start the next episode of the copies where ``mask`` (B,) is True; others unchanged."""
        xp = self.xp
        mask = backend.asarray(xp, mask, xp.bool, self.device)
        fresh = self._start(state)

        def pick(new: Any, old: Any) -> Any:
            if new is None:
                return None
            return xp.where(mask, new, old)

        return State(*(tuple(pick(a, b) for a, b in zip(new_f, old_f, strict=True))
                       if isinstance(new_f, tuple) else pick(new_f, old_f)
                       for new_f, old_f in zip(fresh, state, strict=True)))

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
            dist = self._pairs(p)[1] + self.self_inf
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
        if self.sense is not None:
            new = new._replace(sense=self.sense.step(xp, state.sense, new.ekey, steps, p))
        if self.comm is not None:
            new = new._replace(comm=self.comm.step(xp, state.comm, new.ekey, steps, p, der,
                                                   self.own(new)))
        if self.obstacles is not None:
            new = new._replace(obst=self.obstacles.step(xp, state.obst, der.obst_distance))
        entered = xp.logical_and(der.contact, xp.logical_not(state.contact))
        events = xp.sum(xp.logical_and(entered, self.upper), axis=(0, 1), dtype=xp.int64)
        return new._replace(contact=der.contact, new_events=events), der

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

    def derive(self, state: State) -> Derived:
        """Leader state, tracking errors, pair geometry and contacts of ``state``."""
        xp = self.xp
        lp, lv, la = self.leader(xp, state.t)
        e_p = state.p - lp[None] - self.offsets
        e_v = state.v - lv[None]
        rel, dist = self._pairs(state.p)
        contact = xp.logical_and(dist <= 2.0 * self.cfg.collision_radius, self.off_diag)
        if self.obstacles is None:
            return Derived(lp, lv, la, e_p, e_v, rel, dist, contact)
        sd, normal = self._obstacle_surface(state, state.p)
        return Derived(lp, lv, la, e_p, e_v, rel, dist, contact, sd, normal)

    def _obstacle_surface(self, state: State, p: Any) -> tuple[Any, Any]:
        """Signed distances (N, O, B) and normals (N, O, S, B) from positions p (N, D, B) to
        the obstacles of ``state``."""
        assert self.obstacles is not None
        obst = ObstacleState(*state.obst)
        return surface(self.xp, p[:, :self.s], obst.center, obst.radius, self.obstacles.geo)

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
        truth without sensing, else the held position fix and the noisy, biased velocity
        (:mod:`uuv_marl.core.sensing`)."""
        if self.sense is None:
            return state.p, state.v
        return self.sense.own(self.xp, state.sense, state.ekey, state.steps, state.p, state.v)

    def slot_indices(self, der: Derived) -> Any:
        """(N, K, B) int64 index j of the vehicle in each observation slot (capped K only:
        linked vehicles first, then the nearest, stable for ties)."""
        xp, n = self.xp, self.n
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
        xp, n, k = self.xp, self.n, self.layout.n_slots
        b = state.t.shape[0]
        ocfg = self.cfg.observation
        pb, vb = ocfg.position_bound, ocfg.velocity_bound
        p_own, v_own = self.own(state)
        if self.sense is None:
            e_p, e_v = _clip(xp, der.e_p, pb), _clip(xp, der.e_v, vb)
        else:
            e_p = _clip(xp, p_own - der.leader_p[None] - self.offsets, pb)
            e_v = _clip(xp, v_own - der.leader_v[None], vb)
        theta = self.theta
        if self.comm is None:
            lead_p, lead_v, lead_a = e_p, e_v, _clip(xp, der.leader_a, vb)[None]
            age: Any = xp.zeros((n, 0, b), dtype=self.dtype, device=self.device)
        else:
            ld = self.comm.split(state.comm)[1]
            msg, d = ld.held[:, 0], self.d  # (N, 3D, B): p_l, v_l, g_l as last received
            lead_p = _clip(xp, p_own - msg[:, :d] - self.offsets, pb)
            lead_v = _clip(xp, v_own - msg[:, d:2 * d], vb)
            lead_a = _clip(xp, msg[:, 2 * d:], vb)
            age = theta * self.comm.leader.age(xp, ld, state.steps, self.dt)
            theta = theta * xp.astype(ld.up, self.dtype)
        head = {
            "own_velocity": _clip(xp, v_own, vb),
            "last_control": _clip(xp, state.tau, self.tau_max),
            "leader_flag": theta,
            "leader_pos_error": theta * lead_p,
            "leader_vel_error": theta * lead_v,
            "leader_acceleration": theta * lead_a,
            "leader_age": age,
        } | self._obstacle_fields(state, der, p_own, b)
        slots: dict[str, Any] = {}
        if k:
            slots = self._slot_fields(state, der, e_p, e_v, b)
        return self.layout.assemble(xp, head, slots, n, b, out)

    def _obstacle_fields(self, state: State, der: Derived, p_own: Any, b: int
                         ) -> dict[str, Any]:
        """The obstacle fields of the head, each (N, size, B) (size 0 without obstacles):
        the nearest obstacles as the vehicle sees them from its own (measured) position."""
        xp, n = self.xp, self.n
        if self.obstacles is None:
            empty = xp.zeros((n, 0, b), dtype=self.dtype, device=self.device)
            return {"obstacle_flag": empty, "obstacle_distance": empty, "obstacle_normal": empty}
        if self.sense is None:
            sd, normal = der.obst_distance, der.obst_normal
        else:
            sd, normal = self._obstacle_surface(state, p_own)
        flag, dist, normal = self.obstacles.observed(xp, sd, normal)
        return {"obstacle_flag": flag, "obstacle_distance": dist,
                "obstacle_normal": xp.reshape(normal, (n, -1, b))}

    def _slot_fields(self, state: State, der: Derived, e_p: Any, e_v: Any,
                     b: int) -> dict[str, Any]:
        """The neighbour-slot fields, each (N, K, size, B) (see :mod:`uuv_marl.obs`)."""
        xp, n, k = self.xp, self.n, self.layout.n_slots
        if self.capped:
            j = self.slot_indices(der)  # (N, K, B)
            pair = xp.arange(n, dtype=xp.int64, device=self.device)[:, None, None] * n + j
            flat = xp.reshape(pair, (n * k, 1, b))
            link = xp.reshape(xp.take(self.adj_flat, xp.reshape(pair, (-1,)), axis=0),
                              (n, k, 1, b))

            def gather(x: Any) -> Any:  # x (N, F, B) -> (N, K, F, B) at the slots' j
                idx = xp.reshape(j, (n * k, 1, b))
                return xp.reshape(xp.take_along_axis(x, idx, axis=0), (n, k, x.shape[1], b))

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

        if self.comm is None:
            other_p, other_v = gather(e_p), gather(e_v)
            age = xp.zeros((n, k, 0, b), dtype=self.dtype, device=self.device)
        else:
            ocfg, d = self.cfg.observation, self.d
            nb = self.comm.split(state.comm)[0]
            held = nb.held  # (N, N, 2D, B): p_j, v_j as i last received them
            other_p = pairs(_clip(xp, held[:, :, :d] - der.leader_p[None, None]
                                  - self.offsets[None], ocfg.position_bound))
            other_v = pairs(_clip(xp, held[:, :, d:] - der.leader_v[None, None],
                                  ocfg.velocity_bound))
            age = pairs(self.comm.neighbours.age(xp, nb, state.steps, self.dt)) * link
            link = pairs(xp.astype(nb.up, self.dtype))
        s, rel_v = self.s, None
        if self.sense is None:
            dist = gather_pair(xp.reshape(der.dist, (n * n, 1, b)))  # (N, K, 1, B)
            rel = gather_pair(xp.reshape(der.rel, (n * n, s, b)))
            if self.layout.rel_velocity:
                rel_v = e_v[:, None, :s] - gather(e_v[:, :s])
        else:  # the relative sensor: noisy d_ij and v_i - v_j per ordered pair
            true_v = (state.v[:, None, :s] - state.v[None, :, :s]
                      if self.layout.rel_velocity else None)
            rel, rel_v = self.sense.relative(xp, state.ekey, state.steps, der.rel, true_v)
            rel = pairs(rel)
            if rel_v is not None:
                rel_v = _clip(xp, pairs(rel_v), 2 * self.cfg.observation.velocity_bound)
            dist = xp.sqrt(xp.sum(rel * rel, axis=2))[:, :, None]
        near = xp.astype(dist <= self.sensing_radius, self.dtype)
        return {
            "link": link,
            "rel_pos_error": (e_p[:, None] - other_p) * link,
            "rel_vel_error": (e_v[:, None] - other_v) * link,
            "near": near,
            "rel_position": rel * near,
            "rel_velocity": (rel_v * near if self.layout.rel_velocity else
                             xp.zeros((n, k, 0, b), dtype=self.dtype, device=self.device)),
            "age": age,
        }

    # ------------------------------------------------------------------ reward
    def reward_terms(self, state: State, der: Derived) -> dict[str, Any]:
        """Per-vehicle metrics and weighted reward terms, each (N, B) (INFO_KEYS).

        formation/velocity error ‖e_p‖, ‖e_v‖ (all D channels, as the paper); collisions c_i
        the vehicles in contact with i; collision_events the fleet's pairs entering contact this
        step (the same for every vehicle); min_distance to the nearest other vehicle (capped at
        position_bound); rewards -w_f‖e_p‖, -w_v‖e_v‖, -w_u‖τ/τ_max‖², -w_c c_i, -w_p h_i.
        """
        xp, w, cfg = self.xp, self.cfg.reward, self.cfg
        n, b = self.n, state.t.shape[0]
        form = xp.sqrt(xp.sum(der.e_p * der.e_p, axis=1))
        vel = xp.sqrt(xp.sum(der.e_v * der.e_v, axis=1))
        u = state.tau / self.tau_max
        effort = xp.sum(u * u, axis=1)
        coll = xp.sum(der.contact, axis=1, dtype=self.dtype)
        masked = der.dist + self.self_inf
        pb = cfg.observation.position_bound
        min_d = xp.minimum(xp.min(masked, axis=1), pb) if n > 1 else \
            xp.full((n, b), pb, dtype=self.dtype, device=self.device)
        events = xp.astype(state.new_events, self.dtype)[None] + self.zeros((n, 1))
        if w.proximity:  # hinge inside the safety radius: 0 at r_s, 1 at contact (2 r_c)
            r_s, r_c = cfg.safety_radius, cfg.collision_radius
            hinge = xp.clip((r_s - masked) / (r_s - 2 * r_c), 0.0, 1.0)
            prox = -w.proximity * xp.sum(hinge, axis=1)
        else:
            prox = self.zeros((n, b))
        return {
            "formation_error": form,
            "velocity_error": vel,
            "collisions": coll,
            "collision_events": events,
            "min_distance": min_d,
            "reward_formation": -w.formation * form,
            "reward_velocity": -w.velocity * vel,
            "reward_effort": -w.effort * effort,
            "reward_collision": -w.collision * coll,
            "reward_proximity": prox,
            "out_of_envelope": xp.astype(state.out_of_envelope, self.dtype),
        } | (self._comm_terms(state) if self.comm is not None else {}) \
            | (self._obstacle_terms(state, der) if self.obstacles is not None else {})

    def _obstacle_terms(self, state: State, der: Derived) -> dict[str, Any]:
        """The OBSTACLE_INFO_KEYS terms, each (N, B)."""
        xp = self.xp
        obst = ObstacleState(*state.obst)
        contact = xp.sum(obst.contact, axis=1, dtype=self.dtype)
        pb = self.cfg.observation.position_bound
        return {
            "obstacle_contact": contact,
            "obstacle_events": xp.astype(obst.events, self.dtype)[None] + self.zeros((self.n, 1)),
            "min_obstacle_distance": xp.minimum(xp.min(der.obst_distance, axis=1), pb),
            "reward_obstacle": -self.cfg.reward.collision * contact,
        }

    def _comm_terms(self, state: State) -> dict[str, Any]:
        """The COMM_INFO_KEYS terms, each (N, B)."""
        xp, comm = self.xp, self.comm
        assert comm is not None
        nb, ld = comm.split(state.comm)
        if comm.ranged:  # (N, B): the same for every vehicle of a copy
            lam = xp.astype(algebraic_connectivity(xp, nb.up), self.dtype)[None] \
                + self.zeros((self.n, 1))
        else:
            lam = self.zeros((self.n, state.t.shape[0])) + self.lambda2_fixed
        age = comm.neighbours.age(xp, nb, state.steps, self.dt)
        return {
            "links_up": xp.sum(xp.astype(nb.up, self.dtype), axis=1),
            "messages_received": xp.sum(xp.astype(nb.fresh, self.dtype), axis=1),
            "message_age": xp.sum(age * self.adj_pairs, axis=1) / self.base_degree,
            "leader_link_up": self.theta[:, 0] * xp.astype(ld.up, self.dtype)[:, 0],
            "leader_message_age": self.theta[:, 0] * comm.leader.age(xp, ld, state.steps,
                                                                      self.dt)[:, 0],
            "lambda2": lam,
        }

    @staticmethod
    def total_reward(terms: dict[str, Any]) -> Any:
        """r = the sum of the weighted terms (with obstacles, their collision term too)."""
        total = (terms["reward_formation"] + terms["reward_velocity"] + terms["reward_effort"]
                 + terms["reward_collision"] + terms["reward_proximity"])
        return total + terms["reward_obstacle"] if "reward_obstacle" in terms else total

    @property
    def can_terminate(self) -> bool:
        """Whether :meth:`terminated` can ever be true (the nonlinear plant's envelope, or
        ``terminate_on_collision``)."""
        return self.plant.can_terminate or bool(self.cfg.terminate_on_collision)

    def terminated(self, state: State) -> Any:
        """(B,) bool: a vehicle left the pitch envelope, or (terminate_on_collision) a contact
        (with another vehicle or an obstacle)."""
        xp = self.xp
        ended = xp.any(state.out_of_envelope, axis=0)
        if self.cfg.terminate_on_collision:
            ended = xp.logical_or(ended, xp.any(state.contact, axis=(0, 1)))
            if self.obstacles is not None:
                ended = xp.logical_or(ended, xp.any(ObstacleState(*state.obst).contact,
                                                    axis=(0, 1)))
        return ended

    def truncated(self, state: State) -> Any:
        """(B,) bool: the episode reached max_cycles."""
        return state.steps >= self.cfg.max_cycles

    # ------------------------------------------------------------------ the RL step
    def scale_action(self, action: Any) -> Any:
        """Normalized actions (N, D, B) -> τ_i = τ_max,i ⊙ clip(a_i, -1, 1), each vehicle
        at its own saturation (``Config.vehicle_tau_max``)."""
        return self.xp.clip(action, -1.0, 1.0) * self.tau_max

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

    def env_step(self, state: State, action: Any, final_obs: bool = True) -> StepOut:
        """Step under normalized actions (N, D, B), score, observe, autoreset ended copies.

        Ended copies start their next episode in the same call. ``final_obs``: also return
        the observation before the autoreset (equal to ``obs`` where not done); without it
        ``final_obs`` is None and a caller that needs it computes ``observe_state(last_state)``
        only when some copy is done (one observation less per step on JAX). Pure: on JAX this
        whole function jits into one program.
        """
        xp = self.xp
        last, der = self.step_derive(state, self.scale_action(action))
        terms = self.reward_terms(last, der)
        reward = self.total_reward(terms)
        terminated = self.terminated(last)
        truncated = xp.logical_and(self.truncated(last), xp.logical_not(terminated))
        done = xp.logical_or(terminated, truncated)
        state = self.autoreset(last, done)
        obs = self.observe(last, der) if state is last else self.observe_state(state)
        final = None
        if final_obs:
            if state is last:  # numpy/torch without an ended copy
                final = obs
            elif backend.is_jax(xp):
                final = xp.where(done, self.observe(last, der), obs)
            else:
                final = self.observe(last, der)
        return StepOut(state, obs, reward, terminated, truncated, done, terms, final, last)


def initial_keys(seeds: Any) -> np.ndarray:
    """(B,) int64 copy keys from a list of B ``np.random.SeedSequence``."""
    return np.array([s.generate_state(1, np.uint64)[0] for s in seeds],
                    dtype=np.uint64).view(np.int64)


__all__ = ["COMM_INFO_KEYS", "INFO_KEYS", "OBSTACLE_INFO_KEYS", "Derived", "Sim", "State",
           "StepOut", "initial_keys"]
