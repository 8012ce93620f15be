"""The per-vehicle metrics and the reward terms, one function per term, any backend.

:func:`metrics` gives the info metrics every reward term may read (each (N, B), batch-last):
formation_error ‖e_p‖ and velocity_error ‖e_v‖ (all D channels, as the paper), collisions c_i
the vehicles in contact with i, collision_events the fleet's pairs entering contact this step
(the same for every vehicle), min_distance to the nearest other vehicle (m, capped at
``observation.position_bound``; with the cell list also at the sensing radius: the nearest
vehicle is exact when it is within it, else the radius is reported, a lower bound).

A reward term is a function ``term(sim, state, der, metrics) -> (N, B)``, registered in
:data:`REWARD_TERMS` under its info key (``reward_<name>``, in the order the infos list them);
the reward is the sum of every ``reward_*`` term (:meth:`uuv_marl.core.sim.Sim.total_reward`).
A new built-in term is one function plus one line in :data:`REWARD_TERMS` (the Sim reads the
registry when it is built; ``Sim.info_keys`` then lists the new key).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uuv_marl.core.sim import Derived, Sim, State

Metrics = Mapping[str, Any]
RewardTerm = Callable[["Sim", "State", "Derived", Metrics], Any]

METRIC_KEYS = ("formation_error", "velocity_error", "collisions", "collision_events",
               "min_distance")
"""The keys of :func:`metrics`, in order."""


def _masked_distance(sim: Sim, der: Derived) -> Any:
    """(N, N, B) pair distances with +inf on the diagonal; with the cell list (N, M, B) the
    candidates' (+inf at i and in the empty entries)."""
    if der.cells is not None:
        return der.cells.dist
    return der.dist + sim.self_inf


def _min_distance(sim: Sim, state: State, der: Derived) -> Any:
    """Distance to the nearest other vehicle (N, B), capped (see the module docstring)."""
    xp, n, b = sim.xp, sim.n, state.t.shape[0]
    pb = sim.cfg.observation.position_bound
    if der.cells is not None:  # the candidates beyond the radius are not all the vehicles
        pb = min(pb, sim.sensing_radius)
    return xp.minimum(xp.min(_masked_distance(sim, der), axis=1), pb) if n > 1 else \
        xp.full((n, b), pb, dtype=sim.dtype, device=sim.device)


def _formation_error(sim: Sim, state: State, der: Derived) -> Any:
    """‖e_p‖ over all D channels (N, B)."""
    return sim.xp.sqrt(sim.xp.sum(der.e_p * der.e_p, axis=1))


def _velocity_error(sim: Sim, state: State, der: Derived) -> Any:
    """‖e_v‖ over all D channels (N, B)."""
    return sim.xp.sqrt(sim.xp.sum(der.e_v * der.e_v, axis=1))


def _collisions(sim: Sim, state: State, der: Derived) -> Any:
    """c_i, the vehicles in contact with i (N, B)."""
    return sim.xp.sum(der.contact, axis=1, dtype=sim.dtype)


def _collision_events(sim: Sim, state: State, der: Derived) -> Any:
    """The fleet's pairs entering contact this step, the same for every vehicle (N, B)."""
    return sim.xp.astype(state.new_events, sim.dtype)[None] + sim.zeros((sim.n, 1))


Metric = Callable[["Sim", "State", "Derived"], Any]

METRICS: dict[str, Metric] = {
    "formation_error": _formation_error,
    "velocity_error": _velocity_error,
    "collisions": _collisions,
    "collision_events": _collision_events,
    "min_distance": _min_distance,
}
"""Each metric of METRIC_KEYS by key: ``metric(sim, state, der) -> (N, B)``."""


class LazyMetrics(Mapping[str, Any]):
    """The metrics of one state, each computed on first access (then kept): what
    :func:`metrics` gives when only some are needed (the reward terms read three of five)."""

    def __init__(self, sim: Sim, state: State, der: Derived) -> None:
        self._args = (sim, state, der)
        self._done: dict[str, Any] = {}

    def __getitem__(self, key: str) -> Any:
        if key not in self._done:
            self._done[key] = METRICS[key](*self._args)  # KeyError: no such metric
        return self._done[key]

    def __iter__(self) -> Iterator[str]:
        return iter(METRICS)

    def __len__(self) -> int:
        return len(METRICS)


def metrics(sim: Sim, state: State, der: Derived, lazy: bool = False) -> Metrics:
    """The METRIC_KEYS metrics of ``state``, each (N, B) (see the module docstring).

    Args:
        sim, state, der: the simulator, a state and its derived quantities.
        lazy: a :class:`LazyMetrics` (each computed when first read) instead of a dict of
            all five; the values are the same bits.
    """
    if lazy:
        return LazyMetrics(sim, state, der)
    return {key: fn(sim, state, der) for key, fn in METRICS.items()}


def formation(sim: Sim, state: State, der: Derived, m: Metrics) -> Any:
    """-w_f ‖e_p‖."""
    return -sim.cfg.reward.formation * m["formation_error"]


def velocity(sim: Sim, state: State, der: Derived, m: Metrics) -> Any:
    """-w_v ‖e_v‖."""
    return -sim.cfg.reward.velocity * m["velocity_error"]


def effort(sim: Sim, state: State, der: Derived, m: Metrics) -> Any:
    """-w_u ‖τ/τ_max‖² (each vehicle at its own saturation)."""
    u = state.tau / sim.tau_max
    return -sim.cfg.reward.effort * sim.xp.sum(u * u, axis=1)


def collision(sim: Sim, state: State, der: Derived, m: Metrics) -> Any:
    """-w_c c_i."""
    return -sim.cfg.reward.collision * m["collisions"]


def proximity(sim: Sim, state: State, der: Derived, m: Metrics) -> Any:
    """-w_p h_i, the hinge h_i = Σ_j clip((r_s - d_ij) / (r_s - 2 r_c), 0, 1) inside the
    safety radius (0 at r_s, 1 at contact); zeros when ``reward.proximity`` is 0."""
    cfg, w = sim.cfg, sim.cfg.reward.proximity
    if not w:
        return sim.zeros((sim.n, state.t.shape[0]))
    r_s, r_c = cfg.safety_radius, cfg.collision_radius
    hinge = sim.xp.clip((r_s - _masked_distance(sim, der)) / (r_s - 2 * r_c), 0.0, 1.0)
    return -w * sim.xp.sum(hinge, axis=1)


def termination(sim: Sim, state: State, der: Derived, m: Metrics) -> Any:
    """-w_T (T - k) (w_f ‖e_p‖ + w_v ‖e_v‖) on the step k an episode terminates (a vehicle
    left the pitch envelope, a contact with ``terminate_on_collision``), 0 on every other
    step: the step's error terms held for the T - k cycles left to ``max_cycles``, as the
    scores hold a terminated episode's error. Without it every reward is negative and
    ending an episode early stops the penalties, which a learner exploits (a residual on
    NonlinearBlueROV2-v0 learned to leave the envelope in every episode). Zeros when the
    episode cannot terminate or ``reward.termination`` is 0."""
    w = sim.cfg.reward.termination
    if not w or not sim.can_terminate:
        return sim.zeros((sim.n, state.t.shape[0]))
    xp, held = sim.xp, formation(sim, state, der, m) + velocity(sim, state, der, m)
    left = xp.astype(sim.cfg.max_cycles - state.steps, sim.dtype)
    return xp.where(sim.terminated(state), w * left, 0.0) * held


REWARD_TERMS: dict[str, RewardTerm] = {
    "reward_formation": formation,
    "reward_velocity": velocity,
    "reward_effort": effort,
    "reward_collision": collision,
    "reward_proximity": proximity,
    "reward_termination": termination,
}
"""The reward terms by info key, in the infos' order (see the module docstring)."""


def is_reward(key: str) -> bool:
    """Whether the info term ``key`` is a weighted term of the reward."""
    return key.startswith("reward_")


__all__ = ["METRICS", "METRIC_KEYS", "REWARD_TERMS", "LazyMetrics", "Metrics", "RewardTerm",
           "collision", "effort", "formation", "is_reward", "metrics", "proximity", "termination",
           "velocity"]
