"""Trace every collision behind the safety filter to the assumption of its guarantee that failed.

The filter (:mod:`uuv_marl.baselines.safety`) guarantees, in continuous time, that no pair
comes closer than D_s = 2 r_c + buffer when four assumptions hold for the pair from the
moment it enters the sensing range r_sense until it leaves (:data:`ASSUMPTIONS`):

- ``entry``: it enters the range able to stop, h = sqrt(2 a (d − D_s)) + ḋ ≥ 0 at d =
  r_sense, i.e. it closes no faster than sqrt(2 a (r_sense − D_s)) (a = 2 a_v, the pair's
  braking authority). A range shorter than the braking distance at the fleet's speeds
  breaks it: :func:`entry_speed` and :func:`sensing_radius_for` give the bound both ways.
- ``estimate``: each vehicle's disturbance-estimation error along the pair's normal stays
  within the margin δ, |nᵀ(ω_i − ω̂_i)| ≤ δ.
- ``feasible``: each vehicle's filter problem (its half-spaces and ±τ_max) is feasible at
  every step (otherwise it brakes along its worst constraint, no longer exact).
- ``slots``: each vehicle observes every other vehicle within r_sense (the observation has
  K slots; a vehicle beyond the K nearest is not constrained).

What is left when all four hold is the discretization (zero-order hold over dt), which the
buffer is meant to absorb: an event with no violated assumption is reported as
``discrete``. :func:`audit` runs a policy behind the filter on held-out episodes, exactly as
:func:`uuv_marl.baselines.evaluation.score_policy` does (same scenario, seeds and step order,
so its event count equals the evaluation's ``collision_events``), and checks the four
assumptions pair by pair with the true states and disturbances, which the filter does not
see. Every contact onset (a pair's distance falling below 2 r_c) becomes an event naming the
assumptions the pair violated since it last entered the range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from uuv_marl.baselines.evaluation import episode_seeds
from uuv_marl.baselines.law import vehicle_limits
from uuv_marl.baselines.safety import SafetyParams, pair_braking
from uuv_marl.config import Config
from uuv_marl.fleet import Fleet
from uuv_marl.obs import ObsLayout
from uuv_marl.tasks import EvalSettings

#: the guarantee's assumptions (see the module docstring), in the order they are checked
ASSUMPTIONS: dict[str, str] = {
    "entry": "entered the sensing range able to stop (closing speed <= sqrt(2 a (r_sense - D_s)))",
    "estimate": "estimation error along the pair's normal within the margin delta",
    "feasible": "every filter problem of the pair's vehicles feasible",
    "slots": "every vehicle within r_sense in an observation slot",
}


def braking(params: SafetyParams, cfg: Config) -> tuple[float, float]:
    """(a, D_s): a pair's braking authority (m/s², 2 a_v, a_v = brake_fraction times the
    fleet's smallest spatial τ_max) and the safe distance (m) of the filter."""
    return pair_braking(params, vehicle_limits(cfg), cfg.n_spatial, cfg.collision_radius)


def entry_speed(params: SafetyParams, cfg: Config, r_sense: float) -> float:
    """The fastest closing speed (m/s) at which a pair entering ``r_sense`` can still stop
    before D_s: sqrt(2 a (r_sense − D_s))."""
    a, d_s = braking(params, cfg)
    return math.sqrt(2.0 * a * max(r_sense - d_s, 0.0))


def sensing_radius_for(params: SafetyParams, cfg: Config, closing_speed: float) -> float:
    """The shortest sensing range (m) from which a pair closing at ``closing_speed`` m/s can
    stop before D_s: D_s + v² / (2 a)."""
    a, d_s = braking(params, cfg)
    return d_s + closing_speed ** 2 / (2.0 * a)


class _Pairs:
    """The per-pair bookkeeping of one batch: in range / in contact at the previous step, and
    the assumptions violated since the pair last entered the range."""

    def __init__(self, batch: int, n: int) -> None:
        shape = (batch, n, n)
        self.in_range = np.zeros(shape, bool)
        self.contact = np.zeros(shape, bool)
        self.flags = {k: np.zeros(shape, bool) for k in ASSUMPTIONS}
        self.closing = np.zeros(shape)  # m/s, closing speed at entry
        self.fastest = 0.0  # m/s, the fastest closing speed of any pair entering the range
        self.worst = np.zeros(shape)  # m/s^2, largest |n^T e| of either vehicle since entry


def _step(pairs: _Pairs, p: np.ndarray, v: np.ndarray, err: np.ndarray,
          infeasible: np.ndarray, seen: np.ndarray, alive: np.ndarray, r_sense: float,
          r_c: float, margin: float, v_entry: float) -> list[tuple[int, int, int]]:
    """Update the bookkeeping with one step's true states (B, N, S), estimation errors
    (B, N, S), infeasible vehicles (B, N) and observed neighbour counts (B, N); the contact
    onsets (b, i, j), i < j, of the copies still running."""
    n = p.shape[1]
    dp = p[:, :, None] - p[:, None]  # (B, N, N, S): p_i - p_j
    d = np.sqrt((dp * dp).sum(-1))
    off = ~np.eye(n, dtype=bool)
    unit = dp / np.where(d > 0, d, 1.0)[..., None]
    ddot = (unit * (v[:, :, None] - v[:, None])).sum(-1)
    in_range = (d <= r_sense) & off
    entered = in_range & ~pairs.in_range
    for flag in pairs.flags.values():
        flag[entered] = False
    pairs.worst[entered] = 0.0
    pairs.closing[entered] = -ddot[entered]
    if entered.any():
        pairs.fastest = max(pairs.fastest, float((-ddot[entered]).max()))
    pairs.flags["entry"] |= entered & (-ddot > v_entry)
    along = np.abs((unit * err[:, :, None]).sum(-1))  # |n^T e_i| (B, N, N)
    both = np.maximum(along, along.transpose(0, 2, 1))
    pairs.worst = np.where(in_range, np.maximum(pairs.worst, both), pairs.worst)
    pairs.flags["estimate"] |= in_range & (both > margin)
    pairs.flags["feasible"] |= in_range & (infeasible[:, :, None] | infeasible[:, None])
    missed = in_range.sum(-1) > seen  # (B, N): a vehicle in range without a slot
    pairs.flags["slots"] |= in_range & (missed[:, :, None] | missed[:, None])
    contact = (d <= 2.0 * r_c) & off  # uuv_marl.metrics.in_collision
    onset = contact & ~pairs.contact & np.triu(off)[None] & alive[:, None, None]
    pairs.in_range, pairs.contact = in_range, contact
    return [(int(b), int(i), int(j)) for b, i, j in np.argwhere(onset)]


def audit(cfg: Config, policy: Any, settings: EvalSettings, params: SafetyParams,
          batch: int = 256, progress: Callable[[int, int], None] | None = None
          ) -> dict[str, Any]:
    """Run ``policy`` (behind the filter: its ``filter_last`` is the last step's
    :class:`uuv_marl.baselines.safety.Filtered`) on the held-out episodes of ``settings`` in
    batches of ``batch`` and trace its contact events (module docstring).

    Returns ``{"episodes", "events", "counts", "entry_speed", "r_sense", "fastest_entry",
    "r_sense_needed"}``: each event ``{"episode", "seed", "step", "time" (s), "pair",
    "closing_speed" (m/s, at entry), "estimation_error" (the largest |nᵀe| since entry,
    m/s²), "violated": [assumption names, or "discrete"]}``; ``counts`` the events per
    assumption; ``entry_speed`` the braking bound (m/s) at ``r_sense`` (m);
    ``fastest_entry`` the fastest closing speed of any pair entering the range (m/s) and
    ``r_sense_needed`` the range from which it could have stopped (m).
    """
    seeds = episode_seeds(settings)
    r_sense = cfg.observation.sensing(cfg.safety_radius)
    v_entry = entry_speed(params, cfg, r_sense)
    s = cfg.n_spatial
    layout = ObsLayout.of(cfg)
    events: list[dict[str, Any]] = []
    fastest = 0.0
    for start in range(0, len(seeds), batch):
        chunk = seeds[start:start + batch]
        fleet = Fleet(cfg, len(chunk))
        fleet.reset(seed=chunk)
        policy.reset(len(chunk))
        pairs = _Pairs(len(chunk), cfg.n_vehicles)
        alive = np.ones(len(chunk), bool)
        for k in range(cfg.max_cycles + 1):
            obs = fleet.observe(np.float64)
            action = policy.act(obs)
            last = policy.filter_last
            seen = layout.split(obs).near.sum(-1)
            est = policy.estimate if policy.estimate is not None else 0.0
            err = (fleet.scored_disturbance() - est)[..., :s]
            for b, i, j in _step(pairs, fleet.p[..., :s], fleet.v[..., :s], err,
                                 np.asarray(last.infeasible), seen, alive, r_sense,
                                 cfg.collision_radius, params.margin, v_entry):
                violated = [a for a, f in pairs.flags.items() if f[b, i, j]]
                events.append({"episode": start + b, "seed": chunk[b], "step": k,
                               "time": k * cfg.dt,
                               "pair": [i, j], "closing_speed": float(pairs.closing[b, i, j]),
                               "estimation_error": float(pairs.worst[b, i, j]),
                               "violated": violated or ["discrete"]})
            if k < cfg.max_cycles:
                fleet.step(action)
                alive &= ~fleet.terminated
        fastest = max(fastest, pairs.fastest)
        if progress is not None:
            progress(start + len(chunk), len(seeds))
    counts = {a: 0 for a in (*ASSUMPTIONS, "discrete")}
    for e in events:
        for a in e["violated"]:
            counts[a] += 1
    return {"episodes": len(seeds), "events": events, "counts": counts,
            "entry_speed": v_entry, "r_sense": r_sense, "fastest_entry": fastest,
            "r_sense_needed": sensing_radius_for(params, cfg, fastest)}
