"""Communication channels: message loss, delay and range of the links, any backend.

A channel carries messages from S senders to R receivers over the links of a fixed 0/1
matrix (R, S): the neighbour channel (senders and receivers the N vehicles, links the
configured graph A, message = the sender's position and velocity (2D)) and the leader's
broadcast (one sender, links θ, message = the leader's position, velocity and acceleration
(3D)). At every step k each sender sends its message of that step on every link that exists
(``range``: the two ends at most ``range`` m apart; else always); a message is lost
(Bernoulli, or a Gilbert-Elliott chain per link) or delivered at step k + d (``delay``: d
fixed, or uniform per message). A receiver acts on the newest message it has received
(zero-order hold), so its message age (k - send step) dt grows by dt per step until a newer
message arrives. At reset every receiver holds every sender's message of step 0 (age 0).

State (:class:`ChannelState`, batch-last, part of the simulator's State so a step jits):
the held message and its send step per link, the senders' messages of the last H = max delay
+ 1 steps (a ring buffer, slot k mod H) and, per link, the send step of the newest message
arriving at each of the next H steps (a ring buffer, -1 none), the Gilbert-Elliott state per
link, the links that exist now and the links that delivered a newer message this step.

Randomness: counter-based draws (:mod:`uuv_marl.core.rng`) from the key
``splitmix(ekey ^ COMM_STREAM)`` (a stream of its own: the disturbance and start draws are
unchanged), counter ``step * DRAWS_PER_STEP + 3 c + {0: chain, 1: loss, 2: delay}`` for
channel c (0 neighbours, 1 leader), and ``-1 - c`` for the chain's stationary start.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, Union

import array_api_compat
import numpy as np

from uuv_marl import ranges, schema
from uuv_marl.core import backend, neighbors, rng
from uuv_marl.core.features import Feature, LeaderView, NeighbourView, Slots, clip

if TYPE_CHECKING:
    from uuv_marl.config import Config
    from uuv_marl.core.sim import Derived, Sim, State


# --------------------------------------------------------------------------------------------
# The schema of the ``communication`` section (off by default): message loss, delay and range
# of the neighbour links and of the leader's broadcast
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
LOSS_KINDS: dict[str, type] = schema.tagged_union(LossConfig)
DELAY_KINDS: dict[str, type] = schema.tagged_union(DelayConfig)
LOSS_KINDS.update(none=NoLoss, bernoulli=BernoulliLoss, gilbert_elliott=GilbertElliottLoss)
DELAY_KINDS.update(none=NoDelay, fixed=FixedDelay, uniform=UniformDelay)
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


ranges.declare("communication", {
    "neighbours.loss.*": (0.0, 1.0, "(a probability)", False),
    "leader.loss.*": (0.0, 1.0, "(a probability)", False),
    "neighbours.range": (0.0, 1e7, "m", True),
    "leader.range": (0.0, 1e7, "m", True),
})
# --------------------------------------------------------------------------------------------

COMM_STREAM = 0x636F6D6D  # "comm"
DRAWS_PER_STEP = 8  # counters per step: 3 per channel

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


class ChannelState(NamedTuple):
    """One channel's state for B copies, R receivers, S senders, F message entries, H ring
    slots: held (R, S, F, B) newest message received per link; stamp (R, S, B) int64 its
    send step; hist (H, S, F, B) the messages sent at the last H steps (slot k mod H);
    arrival (H, R, S, B) int64 send step of the newest message arriving at each of the next
    H steps (slot k mod H, -1 none), both None without delay (H = 1); bad (R, S, B) bool
    Gilbert-Elliott state (None for the other loss kinds); up (R, S, B) bool the link exists
    now; fresh (R, S, B) bool a newer message arrived at this step."""

    held: Any
    stamp: Any
    hist: Any
    arrival: Any
    bad: Any
    up: Any
    fresh: Any


class Channel:
    """The pure functions of one channel (see the module docstring).

    Args:
        cfg: the channel's config section.
        links: (R, S) 0/1 host matrix of the links that can exist.
        index: the channel's number c in the counter layout.
        xp, dtype, device: the simulator's namespace (used here to build the constants; the
            methods take it as an argument, so a channel pickles), floating dtype and device.
        senders: None (dense: every array per link is (R, S, ·, B)) or (R, L) int64 the
            sender of each of a receiver's L link entries (sparse, the cell list's channel:
            the per-link arrays are (R, L, ·, B), the entries where ``links`` is 0 padding);
            the same draws per link as the dense channel (its element r S + s).
    """

    def __init__(self, cfg: ChannelConfig, links: np.ndarray, index: int, xp: Any,
                 dtype: Any, device: Any, senders: np.ndarray | None = None) -> None:
        self.cfg, self.index, self.dtype, self.device = cfg, index, dtype, device
        self.r, self.s = links.shape
        self.h = cfg.max_delay + 1
        self.slots = backend.asarray(xp, np.arange(self.h, dtype=np.int64)[:, None, None, None],
                                     xp.int64, device)
        self.sparse = senders is not None
        if senders is None:
            self.links = backend.asarray(xp, np.array(links[:, :, None] > 0), device=device)
            sender = np.arange(self.s, dtype=np.int64)[None, :, None]
            self.width = self.s
        else:
            real = links[np.arange(self.r)[:, None], senders] > 0  # (R, L)
            self.links = backend.asarray(xp, np.array(real[:, :, None]), device=device)
            sender = np.array(senders, dtype=np.int64)[:, :, None]
            self.width = senders.shape[1]
            self.element = backend.asarray(  # the dense draw's element of each link
                xp, np.arange(self.r, dtype=np.int64)[:, None, None] * self.s + sender,
                xp.int64, device)
            self.senders = backend.asarray(xp, np.array(senders, dtype=np.int64), xp.int64,
                                           device)
        self.sender = backend.asarray(xp, sender, xp.int64, device)

    def _uniform(self, xp: Any, key: Any, counter: Any) -> Any:
        if self.sparse:
            return rng.uniform_at(xp, key, counter, self.element, xp.float64)
        return rng.uniform(xp, key, counter, (self.r, self.s), xp.float64)

    def at_links(self, xp: Any, content: Any) -> Any:
        """The senders' messages ``content`` (S, F, B) on every link: (1, S, F, B) dense (a
        broadcast), (R, L, F, B) sparse (a gather)."""
        if not self.sparse:
            return content[None]
        r, w = self.senders.shape
        flat = xp.take(content, xp.reshape(self.senders, (-1,)), axis=0)
        return xp.reshape(flat, (r, w, *content.shape[1:]))

    def exists(self, xp: Any, dist: Any) -> Any:
        """(R, S, B) bool: the links that exist at distances ``dist`` (R, S, B) m (sparse:
        (R, L, B))."""
        if self.cfg.range is None:
            return xp.broadcast_to(self.links, dist.shape)
        return xp.logical_and(self.links, dist <= self.cfg.range)

    def start(self, xp: Any, key: Any, content: Any, dist: Any) -> ChannelState:
        """Every receiver holding every sender's message ``content`` (S, F, B) of step 0."""
        b = key.shape[0]
        held = xp.broadcast_to(self.at_links(xp, content),
                               (self.r, self.width, *content.shape[1:]))
        stamp = xp.zeros((self.r, self.width, b), dtype=xp.int64, device=self.device)
        hist = arrival = None  # no ring buffers without delay: a sent message arrives now
        if self.h > 1:
            hist = xp.broadcast_to(content[None], (self.h, *content.shape))
            arrival = xp.zeros((self.h, self.r, self.width, b), dtype=xp.int64,
                               device=self.device) - 1
        bad = None
        loss = self.cfg.loss
        if isinstance(loss, GilbertElliottLoss):  # the stationary law P(B) = p_gb/(p_gb+p_bg)
            bad = self._uniform(xp, key, -1 - self.index) < loss.p_gb / (loss.p_gb + loss.p_bg)
        up = self.exists(xp, dist)
        return ChannelState(held, stamp, hist, arrival, bad, up, up)

    def step(self, xp: Any, st: ChannelState, key: Any, steps: Any, content: Any,
             dist: Any) -> ChannelState:
        """The channel after the senders sent ``content`` (S, F, B) at step ``steps`` (B,)
        with the ends ``dist`` (R, S, B) m apart: send, schedule, deliver, hold."""
        h = self.h
        base = steps * DRAWS_PER_STEP + 3 * self.index
        up = self.exists(xp, dist)
        bad, loss = st.bad, self.cfg.loss
        if isinstance(loss, GilbertElliottLoss):
            u = self._uniform(xp, key, base)
            bad = xp.where(bad, u >= loss.p_bg, u < loss.p_gb)
            u = self._uniform(xp, key, base + 1)
            lost = xp.where(bad, u < loss.loss_bad, u < loss.loss_good)
            sent = xp.logical_and(up, xp.logical_not(lost))
        elif isinstance(loss, BernoulliLoss):
            lost = self._uniform(xp, key, base + 1) < loss.rate
            sent = xp.logical_and(up, xp.logical_not(lost))
        else:
            sent = up
        if h == 1:  # the ring buffers below with one slot, in short
            held = xp.where(sent[:, :, None], self.at_links(xp, content), st.held)
            return ChannelState(held, xp.where(sent, steps, st.stamp), None, None, bad, up,
                                sent)
        delay = self.cfg.delay
        if isinstance(delay, UniformDelay):
            width = delay.max_steps - delay.min_steps + 1
            u = xp.floor(self._uniform(xp, key, base + 2) * width)
            d = delay.min_steps + xp.minimum(xp.astype(u, xp.int64), width - 1)
        else:
            d = delay.steps if isinstance(delay, FixedDelay) else 0
        now = steps % h  # (B,) this step's ring slot
        here = self.slots == now  # (H, 1, 1, B)
        hist = xp.where(here, content[None], st.hist)
        due = xp.logical_and(self.slots == (steps + d) % h, sent[None])
        arrival = xp.where(due, steps, st.arrival)  # pending entries were sent earlier
        arrived = xp.max(xp.where(here, arrival, -1), axis=0)  # (R, S, B)
        fresh = arrived > st.stamp
        src = xp.where(fresh, arrived % h, 0) * self.s + self.sender  # flat (slot, sender)
        flat = xp.reshape(hist, (h * self.s, hist.shape[2], hist.shape[3]))
        idx = xp.reshape(src, (self.r * self.width, 1, src.shape[-1]))
        got = xp.reshape(xp.take_along_axis(flat, idx, axis=0), st.held.shape)
        held = xp.where(fresh[:, :, None], got, st.held)
        stamp = xp.where(fresh, arrived, st.stamp)
        arrival = xp.where(here, -1, arrival)
        return ChannelState(held, stamp, hist, arrival, bad, up, fresh)

    def age(self, xp: Any, st: ChannelState, steps: Any, dt: float) -> Any:
        """(R, S, B) age (s) of the held messages at step ``steps`` (B,)."""
        return xp.astype(steps - st.stamp, self.dtype) * dt


class Comm(Feature):
    """The neighbour channel and the leader's broadcast of a scenario (any backend), the
    communication world feature (:mod:`uuv_marl.core.features`).

    The simulator's ``State.comm`` is the flat tuple of both channels' states (neighbours
    first), so the partial reset and the pytree code see one level of arrays. The methods
    take the namespace ``xp`` (or the Sim) as an argument (so a Comm pickles with its Sim).
    """

    name = "communication"
    field = "comm"
    info_keys: tuple[str, ...] = COMM_INFO_KEYS

    def __init__(self, cfg: Config, adjacency: np.ndarray, leader_access: np.ndarray, xp: Any,
                 dtype: Any, device: Any, dt: float, linked: np.ndarray | None = None
                 ) -> None:
        comm = cfg.communication
        self.dt, self.d, self.s = dt, cfg.n_dof, cfg.n_spatial
        self.neighbours = Channel(comm.neighbours, adjacency, 0, xp, dtype, device, linked)
        self.leader = Channel(comm.leader, leader_access[:, None], 1, xp, dtype, device)
        self.ranged = comm.neighbours.range is not None
        self.sparse = linked is not None
        if self.sparse and self.ranged:  # λ2 of the current graph: an (N, N) eigensolve
            self.info_keys = tuple(k for k in COMM_INFO_KEYS if k != "lambda2")
        n = adjacency.shape[0]

        def c(x: np.ndarray) -> Any:
            return backend.asarray(xp, np.array(x, dtype=np.float64), dtype, device)

        self.base_degree = c(np.maximum(adjacency.sum(axis=1), 1.0)[:, None])  # (N, 1)
        self.adj_pairs = (self.neighbours.links if self.sparse  # (N, L, 1) or (N, N, 1)
                          else c(adjacency[:, :, None]))
        self.lambda2_fixed = 0.0  # λ2 of the configured graph: the infos' without a range
        if n > 1 and not self.ranged:
            lap = np.diag(adjacency.sum(axis=1)) - adjacency
            self.lambda2_fixed = float(np.linalg.eigvalsh(lap)[1])

    @classmethod
    def build(cls, sim: Sim) -> Comm | None:
        """The communication of ``sim``'s scenario, None when it is off."""
        if not sim.cfg.communication.enabled:
            return None
        linked = backend.to_numpy(sim.cell_linked) if sim.cells else None  # sparse links
        return cls(sim.cfg, sim.formation.adjacency, sim.formation.leader_access, sim.xp,
                   sim.dtype, sim.device, sim.dt, linked)

    @staticmethod
    def key(xp: Any, ekey: Any) -> Any:
        """The communication draws' key of episode keys ``ekey`` (B,)."""
        return rng.splitmix64(xp, ekey ^ COMM_STREAM)

    def split(self, comm: tuple[Any, ...]) -> tuple[ChannelState, ChannelState]:
        k = len(ChannelState._fields)
        return ChannelState(*comm[:k]), ChannelState(*comm[k:])

    def _inputs(self, xp: Any, p: Any, der: Any, sent: tuple[Any, Any]
                ) -> tuple[Any, Any, Any, Any]:
        s = self.s
        lead = xp.concat([der.leader_p, der.leader_v, der.leader_a], axis=0)[None]  # (1, 3D, B)
        gap = p[:, :s] - der.leader_p[None, :s]
        lead_dist = xp.sqrt(xp.sum(gap * gap, axis=1))[:, None]  # (N, 1, B)
        dist = der.dist
        if self.sparse:  # the links' ends only, (N, L, B), the pair distances' bits
            ch = self.neighbours
            index = xp.broadcast_to(ch.senders[:, :, None], (*ch.senders.shape, p.shape[-1]))
            dist = neighbors.candidate_distances(xp, p, index, s)
        return xp.concat(sent, axis=1), dist, lead, lead_dist

    def start(self, sim: Sim, state: State, der: Derived) -> State:
        """Both channels at step 0 of new episodes: every receiver holds the messages of
        step 0 (the true positions for the ranges, each vehicle sending what it measures of
        itself, ``sim.own``)."""
        xp = sim.xp
        key = self.key(xp, state.ekey)
        mine, dist, lead, lead_dist = self._inputs(xp, state.p, der, sim.own(state))
        return self.put(state, (*self.neighbours.start(xp, key, mine, dist),
                                *self.leader.start(xp, key, lead, lead_dist)))

    def step(self, sim: Sim, old: State, new: State, der: Derived) -> State:
        """Both channels after the messages of step ``new.steps`` were sent."""
        xp = sim.xp
        key = self.key(xp, new.ekey)
        nb, ld = self.split(old.comm)
        mine, dist, lead, lead_dist = self._inputs(xp, new.p, der, sim.own(new))
        return self.put(new, (*self.neighbours.step(xp, nb, key, new.steps, mine, dist),
                              *self.leader.step(xp, ld, key, new.steps, lead, lead_dist)))

    def leader_view(self, sim: Sim, state: State, der: Derived,
                    own: tuple[Any, Any]) -> LeaderView:
        """The leader as i last received it: errors from the held leader message, θ_i
        times the leader's link being up, the message's age."""
        xp, d, ocfg = sim.xp, sim.d, sim.cfg.observation
        ld = self.split(state.comm)[1]
        msg = ld.held[:, 0]  # (N, 3D, B): p_l, v_l, g_l as last received
        p_own, v_own = own
        return LeaderView(clip(xp, p_own - msg[:, :d] - sim.offsets, ocfg.position_bound),
                          clip(xp, v_own - msg[:, d:2 * d], ocfg.velocity_bound),
                          clip(xp, msg[:, 2 * d:], ocfg.velocity_bound),
                          sim.theta * xp.astype(ld.up, sim.dtype),
                          sim.theta * self.leader.age(xp, ld, state.steps, sim.dt))

    def neighbour_view(self, sim: Sim, state: State, der: Derived,
                       slots: Slots) -> NeighbourView:
        """The neighbours as i last received them: ê_pj = p̂_j - p_l - ε_j, ê_vj = v̂_j - v_l
        from the held messages, the links up now, the messages' ages."""
        xp, d, ocfg = sim.xp, sim.d, sim.cfg.observation
        nb = self.split(state.comm)[0]
        held = nb.held  # (N, N or L, 2D, B): p_j, v_j as i last received them
        pairs = self._slot_pairs(slots)
        offsets = sim.offsets[None]  # (1, N, D, 1): the sender's; sparse: at each link
        if self.sparse:
            senders = self.neighbours.senders
            offsets = xp.reshape(xp.take(sim.offsets, xp.reshape(senders, (-1,)), axis=0),
                                 (*senders.shape, sim.d, 1))
        other_p = pairs(clip(xp, held[:, :, :d] - der.leader_p[None, None]
                             - offsets, ocfg.position_bound))
        other_v = pairs(clip(xp, held[:, :, d:] - der.leader_v[None, None],
                             ocfg.velocity_bound))
        age = pairs(self.neighbours.age(xp, nb, state.steps, sim.dt)) * slots.link
        return NeighbourView(pairs(xp.astype(nb.up, sim.dtype)), other_p, other_v, age)

    def _slot_pairs(self, slots: Slots) -> Any:
        """The per-link arrays at the slots: ``slots.pairs`` (dense), or ``slots.edges``
        masked by the slot's link (sparse: an unlinked slot reads 0)."""
        edges = slots.edges
        if not self.sparse or edges is None:
            return slots.pairs

        def pairs(x: Any) -> Any:
            return edges(x) * slots.link

        return pairs

    def terms(self, sim: Sim, state: State, der: Derived) -> dict[str, Any]:
        """The COMM_INFO_KEYS terms, each (N, B)."""
        xp, n = sim.xp, sim.n
        nb, ld = self.split(state.comm)
        age = self.neighbours.age(xp, nb, state.steps, self.dt)
        terms = {
            "links_up": xp.sum(xp.astype(nb.up, sim.dtype), axis=1),
            "messages_received": xp.sum(xp.astype(nb.fresh, sim.dtype), axis=1),
            "message_age": xp.sum(age * self.adj_pairs, axis=1) / self.base_degree,
            "leader_link_up": sim.theta[:, 0] * xp.astype(ld.up, sim.dtype)[:, 0],
            "leader_message_age": sim.theta[:, 0] * self.leader.age(xp, ld, state.steps,
                                                                     self.dt)[:, 0],
        }
        if "lambda2" not in self.info_keys:  # sparse and range-limited: an (N, N) eigensolve
            return terms
        if self.ranged:  # (N, B): the same for every vehicle of a copy
            lam = xp.astype(algebraic_connectivity(xp, nb.up), sim.dtype)[None] \
                + sim.zeros((n, 1))
        else:
            lam = sim.zeros((n, state.t.shape[0])) + self.lambda2_fixed
        return terms | {"lambda2": lam}


def algebraic_connectivity(xp: Any, up: Any) -> Any:
    """λ2 of the Laplacian L = diag(A 1) - A of the undirected graphs ``up`` (N, N, B) bool,
    float64 (B,): 0 for a disconnected graph (and for N = 1; the rounding of the
    eigensolver's zero is clipped to 0, never negative)."""
    n, _, b = up.shape
    dev = array_api_compat.device(up)
    if n < 2:
        return xp.zeros((b,), dtype=xp.float64, device=dev)
    a = xp.astype(up, xp.float64)
    deg = xp.sum(a, axis=1)  # (N, B)
    lap = xp.eye(n, dtype=xp.float64, device=dev)[:, :, None] * deg[:, None, :] - a
    return xp.maximum(xp.linalg.eigvalsh(xp.permute_dims(lap, (2, 0, 1)))[:, 1], 0.0)


__all__ = ["COMM_INFO_KEYS", "COMM_STREAM", "Channel", "ChannelState", "Comm",
           "algebraic_connectivity"]
