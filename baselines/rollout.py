"""Batched closed-loop rollouts: a policy driving a Fleet, recording the time series to score.

One rollout runs B copies at once (seeds, randomized initial conditions) with the same code as
the environments; the recorded series feed :func:`uuv_marl.metrics.summarize`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from uuv_marl.config import Config
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet, SeedLike
from uuv_marl.streaming import Sample, Scorer, Totals


def cell_pairs(fleet: Fleet, first: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pair scores of a fleet on the cell list now, each (B,): the smallest pair distance
    (m, capped at the sensing radius), the pairs entering contact (``first``: every pair in
    contact; else the last step's events, ``Fleet.new_events``) and the vehicles a full cell
    left out."""
    sim, der = fleet.sim, fleet.der
    cells = der.cells
    nearest = np.minimum(cells.dist.min(axis=(0, 1)), sim.sensing_radius)
    if first:
        upper = cells.index > np.arange(sim.n)[:, None, None]
        events = (der.contact & upper).sum(axis=(0, 1))
    else:
        events = fleet.new_events
    return nearest, np.asarray(events, dtype=np.int64), np.asarray(cells.overflow)


def closed_loop_samples(fleet: Fleet, policy: Any, seed: SeedLike, steps: int,
                        progress: Any = None) -> Iterator[tuple[int, Any]]:
    """The samples of a closed loop, the one loop of :func:`rollout` and
    :func:`streamed_rollout`: reset the fleet and the policy, then for k = 0, ..., ``steps``
    the policy acts on the fleet's observation, ``(k, action)`` is yielded (the fleet at
    sample k, the action it applies next), and the fleet steps (k < ``steps``)."""
    fleet.reset(seed=seed)
    policy.reset(fleet.batch)
    for k in range(steps + 1):
        action = policy.act(fleet.observe(np.float64))
        yield k, action
        if k < steps:
            fleet.step(action)
        if progress is not None:
            progress.update(1)


def rollout(cfg: Config, policy: Any, batch: int = 1, seed: SeedLike = 0,
            steps: int | None = None, record: bool = True,
            progress: Any = None) -> dict[str, np.ndarray]:
    """Run ``policy`` on ``batch`` copies for ``steps`` (default ``cfg.max_cycles``).

    Returns time series with a leading axis T = steps + 1 (the reset state included, control
    series aligned so that ``tau[k]`` is the control applied over [t_k, t_{k+1}); its last row
    repeats the final command): ``t`` (T,), ``p``, ``e_p``, ``e_v``, ``tau``, ``omega``,
    ``omega_hat`` (T, B, N, D), ``leader_p`` (T, B, D), with obstacles ``obstacle_distance``
    (T, B, N, O) (signed distances to the surfaces, m), and ``ended`` (B,): the time a copy
    terminated (inf if it ran to the end). After a copy terminates its series hold their
    values at termination (the error at failure is held, so the scores penalize it).
    With the cell list (``observation.cell_capacity``) the pairs are scored from the fleet's
    own pair search instead of all pairs of ``p``: ``pair_min`` (T, B) the smallest pair
    distance (m, capped at the sensing radius: :func:`uuv_marl.core.rewards.metrics`),
    ``pair_events`` (T, B) the pairs entering contact at each sample (those in contact at
    the first sample included, 0 after termination: what the scores count from ``p``) and
    ``cell_overflow`` (T, B) the vehicles a full cell left out (0: exact).
    ``omega`` is what the estimates are scored against (:meth:`Fleet.scored_disturbance`:
    ω(t), or the lumped disturbance for a plant that sets ``lumped``). With
    ``record=False`` only the final state is returned (for benchmarks).
    """
    fleet = Fleet(cfg, batch)
    steps = cfg.max_cycles if steps is None else steps
    keys = ("p", "e_p", "e_v", "tau", "omega", "omega_hat")
    obstacles = fleet.obstacle_distance is not None
    cells = fleet.sim.cells
    extra = ("leader_p",) + (("obstacle_distance",) if obstacles else ()) + \
        (("pair_min", "pair_events", "cell_overflow") if cells else ())
    series: dict[str, list[np.ndarray]] = {k: [] for k in keys + extra}
    zero = np.zeros((batch, cfg.n_vehicles, cfg.n_dof))
    end = np.full(batch, steps, dtype=np.int64)
    for k, action in closed_loop_samples(fleet, policy, seed, steps, progress):
        if k > 0:  # the step into sample k ended the copy
            end = np.where((end == steps) & fleet.terminated, k, end)
        if record:
            est = getattr(policy, "estimate", None)
            series["p"].append(fleet.p)
            series["e_p"].append(fleet.e_p)
            series["e_v"].append(fleet.e_v)
            series["omega"].append(fleet.scored_disturbance())
            series["omega_hat"].append(zero if est is None else est)
            series["leader_p"].append(fleet.leader_p)
            if fleet.obstacle_distance is not None:
                series["obstacle_distance"].append(fleet.obstacle_distance)
            if cells:
                for key, value in zip(("pair_min", "pair_events", "cell_overflow"),
                                      cell_pairs(fleet, first=k == 0), strict=True):
                    series[key].append(value)
            series["tau"].append(fleet.scale_action(action))
    if not record:
        return {"p": fleet.p, "e_p": fleet.e_p, "e_v": fleet.e_v}
    hold = np.minimum(np.arange(steps + 1)[:, None], end[None, :])  # (T, B)
    copies = np.arange(batch)[None, :]
    out = {k: np.stack(v)[hold, copies] for k, v in series.items()}
    if cells:  # a held sample enters no contact
        out["pair_events"] = np.where(np.arange(steps + 1)[:, None] <= end[None, :],
                                      out["pair_events"], 0)
    out["t"] = np.arange(steps + 1) * cfg.dt
    out["ended"] = np.where(end < steps, end * cfg.dt, np.inf)
    return out


def streamed_rollout(cfg: Config, policy: Any, scorer: Scorer, batch: int = 1,
                     seed: SeedLike = 0, observer: bool | None = None,
                     progress: Any = None) -> dict[str, np.ndarray]:
    """:func:`rollout` + :func:`uuv_marl.metrics.summarize` of any batched policy without
    recording a series: every sample is streamed into ``scorer`` (a numpy
    :class:`uuv_marl.streaming.Scorer` of ``cfg.max_cycles + 1`` samples), so memory stays
    O(B·N²) whatever the episode length.

    The same copies, samples and termination hold as :func:`rollout` (the policy acts on
    every sample, the final one included; a terminated copy holds its terminal sample), and
    the same (B,) scores as :func:`uuv_marl.baselines.evaluation.score_series`, equal to
    rounding (summation order): ``scorer.result``.
    ``observer``: score the estimate (``policy.estimate``, zero where it is None); None: if
    the policy reports one after the rollout, as for the recorded series.
    The cell list (``observation.cell_capacity``) is refused: its pairs are scored from the
    fleet's own search by the recorded :func:`rollout`.
    """
    if cfg.observation.cell_capacity is not None:
        raise ConfigError("observation.cell_capacity", cfg.observation.cell_capacity,
                          "None for the streamed scores (the cell list's pair scores come "
                          "from the recorded rollout)")
    if scorer.n_samples != cfg.max_cycles + 1:
        raise ConfigError("scorer.n_samples", scorer.n_samples,
                          f"cfg.max_cycles + 1 = {cfg.max_cycles + 1}")
    fleet = Fleet(cfg, batch)
    sim, steps = fleet.sim, cfg.max_cycles
    zero = np.zeros((cfg.n_vehicles, cfg.n_dof, batch))
    acc: Totals | None = None
    for k, action in closed_loop_samples(fleet, policy, seed, steps, progress):
        est = getattr(policy, "estimate", None)
        der = fleet.der
        sample = Sample(der.e_p, der.e_v, np.moveaxis(fleet.scale_action(action), 0, -1),
                        sim.scored_disturbance(fleet.sim_state),
                        zero if est is None else np.moveaxis(np.asarray(est), 0, -1),
                        der.dist, der.contact, der.obst_distance)
        # a copy ending at the last step counts as run to the end, as in rollout's ``ended``
        acc = scorer.update(scorer.init(sample) if acc is None else acc, sample,
                            fleet.terminated if k < steps else None)
    if observer is None:
        observer = getattr(policy, "estimate", None) is not None
    assert acc is not None  # steps + 1 >= 1 samples were taken
    return scorer.result(acc, observer)
