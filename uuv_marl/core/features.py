"""World features behind one interface: what communication, sensing and obstacles share.

A world feature is a part of the scenario that keeps its own state and changes what the
vehicles observe, what the infos report or when an episode ends (:mod:`uuv_marl.core.comm`,
:mod:`uuv_marl.core.sensing`, :mod:`uuv_marl.core.obstacles`). It subclasses :class:`Feature`
and overrides only the hooks it needs; :class:`uuv_marl.core.sim.Sim` builds the enabled ones
from its registry ``uuv_marl.core.sim.FEATURES`` (name -> ``build(sim) -> Feature | None``,
None where the config leaves the feature off) and calls every hook in a loop over them, in the
registry's order. A new feature is one file (the subclass) plus one registry line.

Hooks (``sim`` is the calling :class:`~uuv_marl.core.sim.Sim`; arrays batch-last, any
namespace ``sim.xp``; every hook is a pure function of its arguments, so a step jits):

- state: :meth:`Feature.place` (at reset, before the derived quantities: what they depend
  on, e.g. the obstacles), :meth:`Feature.start` (at reset, after them), :meth:`Feature.step`
  (after each physics step). The feature's state lives in ``State.<field>`` (the built-in
  ones: ``comm``, ``sense``, ``obst``) or, for a feature without a field of its own, in
  ``State.extra[name]``; :meth:`Feature.get` / :meth:`Feature.put` read and write it. The
  partial reset and the JAX pytree see it like every other field (arrays, tuples, dicts).
- derived: :meth:`Feature.derive` adds to :class:`~uuv_marl.core.sim.Derived`.
- observation: providers return None when the feature does not provide the quantity, and the
  first feature that returns something wins (else the truth): :meth:`Feature.own` (what a
  vehicle measures of itself), :meth:`Feature.leader_view`, :meth:`Feature.neighbour_view`,
  :meth:`Feature.relative_view`; :meth:`Feature.head` adds head fields of the observation
  table (:mod:`uuv_marl.obs`; a field of size 0 that no feature writes is left empty).
- infos and end: :meth:`Feature.terms` adds per-vehicle info terms (N, B) named in
  ``info_keys`` (a ``reward_*`` term is added to the reward), :meth:`Feature.terminated`
  ends copies (B,) (set ``can_terminate``), :meth:`Feature.bounds` adds keyword arguments of
  the observation Box (:meth:`uuv_marl.obs.ObsLayout.bounds`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

if TYPE_CHECKING:
    from uuv_marl.core.sim import Derived, Sim, State


class LeaderView(NamedTuple):
    """What each vehicle observes of the leader: p, v (N, D, B) its position (less the
    vehicle's offset) and velocity errors, a (1 or N, D, B) the leader's acceleration, all
    clipped to the observation bounds; flag (N, 1, B) θ_i (times the link being up); age (N,
    0 or 1, B) s the age of the leader information (θ_i times it)."""

    p: Any
    v: Any
    a: Any
    flag: Any
    age: Any


class NeighbourView(NamedTuple):
    """What each vehicle's K slots know of their neighbours, (N, K, ·, B): link (N, K, 1, B)
    the link to the slot's vehicle (0/1), p, v (N, K, D, B) that vehicle's leader errors as i
    knows them, age (N, K, 0 or 1, B) s the age of that knowledge."""

    link: Any
    p: Any
    v: Any
    age: Any


class RelativeView(NamedTuple):
    """What each vehicle's proximity sensor sees in its K slots: dist (N, K, 1, B) m, rel (N,
    K, S, B) d_ij m, rel_v (N, K, S, B) v_i - v_j m/s (None when the layout has no relative
    velocities)."""

    dist: Any
    rel: Any
    rel_v: Any


class Slots(NamedTuple):
    """How the slots pick their vehicles: gather(x (N, F, B)) -> (N, K, F, B) at the slots'
    vehicles j, pairs(x (N, N, ·, B)) -> (N, K, F, B) at the slots' pairs (i, j), link (N, K,
    1, B) the configured graph's link in each slot; with the cell list (``Sim.cells``)
    edges(x (N, L, ·, B)) -> (N, K, F, B) at each slot's entry among i's L links
    (``Sim.cell_linked``; an unlinked slot gets entry 0: mask it with ``link``), None
    otherwise; index (N, K, B) int64 the slots' vehicles j with capped slots (None when the
    slots hold every other vehicle in index order)."""

    gather: Callable[[Any], Any]
    pairs: Callable[[Any], Any]
    link: Any
    edges: Callable[[Any], Any] | None = None
    index: Any = None


class Feature:
    """A world feature (see the module docstring): every hook's default does nothing."""

    name: ClassVar[str] = ""
    """The key of the feature in ``uuv_marl.core.sim.FEATURES``."""
    field: ClassVar[str | None] = None
    """The State field holding its state (None: ``State.extra[name]``)."""
    info_keys: tuple[str, ...] = ()
    """The keys :meth:`terms` adds to the infos, in order."""
    can_terminate: bool = False
    """Whether :meth:`terminated` can ever be true."""

    # ------------------------------------------------------------------ state
    def get(self, state: State) -> Any:
        """This feature's part of ``state``."""
        if self.field is not None:
            return getattr(state, self.field)
        return state.extra[self.name]

    def put(self, state: State, value: Any) -> State:
        """``state`` with this feature's part replaced by ``value``."""
        if self.field is not None:
            return state._replace(**{self.field: value})
        return state._replace(extra={**(state.extra or {}), self.name: value})

    def place(self, sim: Sim, state: State) -> State:
        """At reset, before ``sim.derive``: the state with this feature's part set (only for
        what the derived quantities read)."""
        return state

    def start(self, sim: Sim, state: State, der: Derived) -> State:
        """At reset, after ``sim.derive``: the state with this feature's part set."""
        return state

    def step(self, sim: Sim, old: State, new: State, der: Derived) -> State:
        """After the physics step from ``old`` to ``new`` (``der`` derived from ``new``):
        ``new`` with this feature's part advanced."""
        return new

    def derive(self, sim: Sim, state: State, der: Derived) -> Derived:
        """``der`` with this feature's derived quantities."""
        return der

    # ------------------------------------------------------------------ observation
    def own(self, sim: Sim, state: State) -> tuple[Any, Any] | None:
        """What each vehicle measures of its own position and velocity, (N, D, B) each, or
        None (the truth)."""
        return None

    def leader_view(self, sim: Sim, state: State, der: Derived,
                    own: tuple[Any, Any]) -> LeaderView | None:
        """The vehicles' view of the leader, or None (the true, instantaneous one)."""
        return None

    def neighbour_view(self, sim: Sim, state: State, der: Derived,
                       slots: Slots) -> NeighbourView | None:
        """The slots' view of the neighbours, or None (the true, instantaneous one)."""
        return None

    def relative_view(self, sim: Sim, state: State, der: Derived,
                      slots: Slots) -> RelativeView | None:
        """The slots' proximity sensing, or None (the true geometry)."""
        return None

    def head(self, sim: Sim, state: State, der: Derived,
             own: tuple[Any, Any]) -> dict[str, Any]:
        """Head fields of the observation, each (N, size, B)."""
        return {}

    def bounds(self) -> dict[str, float]:
        """Keyword arguments of :meth:`uuv_marl.obs.ObsLayout.bounds` for this feature."""
        return {}

    # ------------------------------------------------------------------ infos and end
    def terms(self, sim: Sim, state: State, der: Derived) -> dict[str, Any]:
        """The ``info_keys`` terms, each (N, B)."""
        return {}

    def terminated(self, sim: Sim, state: State) -> Any:
        """(B,) bool copies this feature ends, or None (none)."""
        return None


FeatureBuilder = Callable[["Sim"], "Feature | None"]
"""``build(sim)``: the feature of the scenario ``sim.cfg``, or None where it is off."""


def clip(xp: Any, x: Any, bound: Any) -> Any:
    """x clipped to ±bound (two-sided, as the observation's sources are)."""
    return xp.minimum(xp.maximum(x, -bound), bound)


def provided(features: tuple[Feature, ...], hook: str, *args: Any) -> Any:
    """The first non-None result of ``feature.<hook>(*args)`` over ``features`` (None if
    none provides it)."""
    for feature in features:
        value = getattr(feature, hook)(*args)
        if value is not None:
            return value
    return None


__all__ = ["Feature", "FeatureBuilder", "LeaderView", "NeighbourView", "RelativeView", "Slots",
           "clip", "provided"]
