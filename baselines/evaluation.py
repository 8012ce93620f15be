"""Score the baseline variants on a scenario: the engine behind ``scripts/eval_baseline.py``.

Each variant runs as one batch of ``episodes`` copies. With one episode the scenario is the
config exactly (the paper's deterministic run); with more, every copy gets randomized initial
positions (Gaussian noise of ``init_noise`` m) and an extra per-vehicle Gauss-Markov current of
stationary std ``current_sigma`` (m/s^2, correlation time 10 s) on top of the configured
disturbance, seeded per copy. All scores come from :func:`uuv_marl.metrics.summarize`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from uuv_marl import metrics
from uuv_marl.baselines import safety
from uuv_marl.baselines.controllers import (
    FILTER_SUFFIX,
    FormationController,
    StackedPolicy,
    variant_names,
)
from uuv_marl.baselines.rollout import rollout, streamed_rollout
from uuv_marl.config import Config, load_config, memory_limit
from uuv_marl.errors import ConfigError, require
from uuv_marl.streaming import Scorer
from uuv_marl.tasks import EvalSettings, held_out_seeds, randomize

__all__ = ["EvalSettings", "evaluate", "evaluate_streamed", "score_policy", "scenario"]

#: The variants the default evaluation runs, in table order.
DEFAULT_VARIANTS: tuple[str, ...] = ("smdo_apf", "smdo", "ndo_apf", "sto_apf", "apf", "none")

#: (key, column header, unit, format) of the results table, in order.
COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("settling_time", "settle", "s", "{:.2f}"),
    ("final_formation_error", "e_p final", "m", "{:.3f}"),
    ("iae_formation", "IAE e_p", "m·s", "{:.2f}"),
    ("mean_formation_error", "e_p mean", "m", "{:.3f}"),
    ("final_velocity_error", "e_v final", "m/s", "{:.3f}"),
    ("min_distance", "d_min", "m", "{:.3f}"),
    ("collision_events", "collisions", "", "{:.1f}"),
    ("estimation_rms", "est. RMS", "m/s²", "{:.3f}"),
    ("control_effort", "∫‖τ‖²", "m²/s³", "{:.0f}"),
    ("tv_rate", "TV(τ)/s", "m/s³", "{:.1f}"),
    ("tau_peak", "max|τ|", "m/s²", "{:.1f}"),
    ("terminated", "ended", "", "{:.2f}"),
    ("filter_rate", "filtered", "", "{:.4f}"),
    ("filter_delta", "‖Δu‖", "m/s²", "{:.4f}"),
    ("infeasible_steps", "infeasible", "", "{:.1f}"),
    ("wall_time", "wall", "s", "{:.2f}"),
)
#: (key, header, unit, format) of the obstacle scores, printed (after COLUMNS) only when a
#: variant has them (a scenario with obstacles)
OBSTACLE_COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("min_obstacle_distance", "d_obst", "m", "{:.3f}"),
    ("obstacle_events", "obst. hits", "", "{:.1f}"),
)
#: (key, header, unit, format) of the fleet-level safety figures (metrics.safety_summary),
#: printed after COLUMNS; each is stored as {"value": x} (one number over the episodes)
SAFETY_COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("safety_rate", "safe", "", "{:.3f}"),
    ("events_per_1000", "events/1k", "", "{:.1f}"),
    ("min_distance_p5", "d_min p5", "m", "{:.3f}"),
)
#: the same for the obstacle figures (metrics.obstacle_summary), only with obstacles
OBSTACLE_SAFETY_COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("obstacle_events_per_1000", "obst./1k", "", "{:.1f}"),
    ("min_obstacle_distance_p5", "d_obst p5", "m", "{:.3f}"),
)


def scenario(cfg: Config, settings: EvalSettings) -> Config:
    """The config to run: ``cfg`` itself for one episode, randomized for several
    (:func:`uuv_marl.tasks.randomize`)."""
    if settings.episodes == 1:
        return cfg
    return randomize(cfg, settings.init_noise, settings.current_sigma)


def run_config(cfg: Config, variants: Sequence[str], settings: EvalSettings) -> Config:
    """The scenario an evaluation of ``variants`` runs (:func:`scenario`, then
    :func:`observing_for`)."""
    return observing_for(scenario(cfg, settings), variants)


def observing_for(cfg: Config, variants: Sequence[str]) -> Config:
    """``cfg`` with ``observation.relative_velocity`` on when a variant uses the safety
    filter (an observation-only change: the other variants read the same fields and act the
    same); ConfigError naming ``variants`` for an unknown one."""
    for v in variants:
        require(v in variant_names(), "variants", v, f"names from {variant_names()}")
    return with_relative_velocity(cfg) if any(v.endswith(FILTER_SUFFIX) for v in variants) \
        else cfg


def with_relative_velocity(cfg: Config) -> Config:
    """``cfg`` observing the relative velocities the safety filter reads (itself if it
    already does)."""
    if cfg.observation.relative_velocity:
        return cfg
    return load_config(cfg, observation={"relative_velocity": True})


def scorer_for(cfg: Config, settings: EvalSettings, xp: Any = np, hold: bool = True,
               device: Any = None) -> Scorer:
    """The streaming scorer of a whole episode of ``cfg`` (``max_cycles + 1`` samples) with
    ``settings``' band and estimation start: what :func:`score_series` computes, sample by
    sample."""
    return Scorer(xp, cfg.n_vehicles, cfg.max_cycles + 1, cfg.dt, settings.band,
                  cfg.collision_radius, after=settings.after, hold=hold, device=device)


def score_series(cfg: Config, series: dict[str, np.ndarray], settings: EvalSettings,
                 observer: bool) -> dict[str, np.ndarray]:
    """Per-copy scores (B,) of a rollout's series (see
    :func:`uuv_marl.baselines.rollout.rollout`)."""
    cells = "pair_min" in series  # the cell list's pair scores (rollout), not all pairs of p
    keys = ("e_p", "e_v", "tau") + (() if cells else ("p",)) \
        + (("omega_hat", "omega") if observer else ()) \
        + (("obstacle_distance",) if "obstacle_distance" in series else ())
    scores = metrics.summarize({k: series[k] for k in keys}, cfg.dt, band=settings.band,
                               r_c=cfg.collision_radius, after=settings.after,
                               n_spatial=cfg.n_spatial)
    if cells:
        scores["min_distance"] = series["pair_min"].min(axis=0)
        scores["collision_events"] = series["pair_events"].sum(axis=0)
        scores["cell_overflow"] = series["cell_overflow"].sum(axis=0).astype(np.float64)
    duration = (series["e_p"].shape[0] - 1) * cfg.dt
    scores["mean_formation_error"] = scores["iae_formation"] / duration
    scores["tau_peak"] = np.abs(series["tau"]).max(axis=(0, 2, 3))
    scores["terminated"] = np.isfinite(series["ended"]).astype(np.float64)
    return scores


def filter_scores(policy: Any, n_vehicles: int) -> dict[str, np.ndarray]:
    """Per-copy safety-filter scores (:func:`uuv_marl.baselines.safety.figures`) of a policy with a
    ``filter_stats`` attribute (a ``+cbf`` controller, a residual behind the filter) after a
    rollout; {} without one."""
    st = getattr(policy, "filter_stats", None)
    return {} if not st else safety.figures(st, n_vehicles)


def score_policy(cfg: Config, policy: Any, settings: EvalSettings,
                 observer: bool | None = None, progress: Any = None, streamed: bool = False
                 ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Roll out any batched policy on ``settings.episodes`` copies and score it: the per-copy
    scores and the recorded series.

    ``observer``: score the disturbance estimate; None: if the policy reports one
    (``policy.estimate`` is not None after the rollout).
    ``streamed``: score every sample as it comes
    (:func:`uuv_marl.baselines.rollout.streamed_rollout`) and record no series (``{}``):
    memory O(B·N²) whatever the horizon, the same scores to rounding.
    """
    start = time.perf_counter()
    if streamed:
        scores = streamed_rollout(cfg, policy, scorer_for(cfg, settings), settings.episodes,
                                  seed=episode_seeds(settings), observer=observer,
                                  progress=progress)
        series: dict[str, np.ndarray] = {}
    else:
        series = rollout(cfg, policy, settings.episodes, seed=episode_seeds(settings),
                         progress=progress)
        if observer is None:
            observer = getattr(policy, "estimate", None) is not None
        scores = score_series(cfg, series, settings, observer)
    scores.update(filter_scores(policy, cfg.n_vehicles))
    scores["wall_time"] = np.full(settings.episodes, time.perf_counter() - start)
    return scores, series


def episode_seeds(settings: EvalSettings) -> list[int]:
    """The per-copy seeds of an evaluation: the same for every policy compared
    (:func:`uuv_marl.tasks.held_out_seeds`)."""
    return held_out_seeds(settings.seed, settings.episodes)


#: the recorded series per copy and step: p, e_p, e_v, tau, omega, omega_hat (N, D) and
#: leader_p (D,), held twice at the end (the lists and their stacked arrays)
SERIES_COPIES = 2


def series_bytes(cfg: Config, copies: int) -> int:
    """Bytes the recorded rollout of :func:`evaluate` needs for ``copies`` copies."""
    per_step = (6 * cfg.n_vehicles + 1) * cfg.n_dof * 8
    return SERIES_COPIES * (cfg.max_cycles + 1) * copies * per_step


def check_series_memory(cfg: Config, episodes: int, variants: int) -> None:
    """ConfigError naming ``episodes`` when the recorded series of ``episodes`` × ``variants``
    copies would not fit in :func:`uuv_marl.config.memory_limit` (the streamed evaluation,
    :func:`evaluate_streamed`, needs no series)."""
    need, limit = series_bytes(cfg, episodes * variants), memory_limit()
    if need > limit:
        most = int(limit // series_bytes(cfg, variants))
        raise ConfigError("episodes", episodes,
                          f"at most {most} for the recorded rollout of {variants} variants × "
                          f"{cfg.max_cycles} steps (its series need about {need / 2**30:.3g} "
                          f"GiB, the limit is {limit / 2**30:.3g} GiB); the streamed "
                          "evaluation keeps no series (eval_baseline.py --backend numpy|jax|"
                          "torch)")


def evaluate(cfg: Config, variants: Sequence[str], settings: EvalSettings,
             progress: Any = None) -> tuple[dict[str, dict[str, np.ndarray]],
                                            dict[str, dict[str, np.ndarray]]]:
    """Scores and copy-0 series of every variant, all variants in one batched rollout.

    Variant k drives copies [k·E, (k+1)·E) of one fleet (E = episodes), each block with the
    same per-copy seeds, so every variant meets the same initial states and disturbances.
    ``wall_time`` is the variant's own controller time plus its share of the fleet's.
    """
    run_cfg = run_config(cfg, variants, settings)
    e = settings.episodes
    check_series_memory(run_cfg, e, len(variants))
    policies = [FormationController(run_cfg, v) for v in variants]
    stacked = StackedPolicy(policies)
    start = time.perf_counter()
    series = rollout(run_cfg, stacked, e * len(variants), seed=episode_seeds(settings) *
                     len(variants), progress=progress)
    total = time.perf_counter() - start
    shared = (total - sum(stacked.seconds)) / len(variants)
    scores, traces = {}, {}
    for k, (v, policy) in enumerate(zip(variants, policies, strict=True)):
        block = {key: (a if key == "t" else a[:, k * e:(k + 1) * e] if a.ndim > 1
                       else a[k * e:(k + 1) * e]) for key, a in series.items()}
        scores[v] = score_series(run_cfg, block, settings, policy.observer is not None)
        scores[v].update(filter_scores(policy, run_cfg.n_vehicles))
        scores[v]["wall_time"] = np.full(e, stacked.seconds[k] + shared)
        traces[v] = {key: (a if key in ("t", "ended") else a[:, 0]) for key, a in block.items()}
    return scores, traces


Scores = dict[str, dict[str, np.ndarray]]


def evaluate_streamed(cfg: Config, variants: Sequence[str], settings: EvalSettings,
                      backend: str = "numpy", dtype: str = "float64", traces: bool = True,
                      progress: Any = None) -> tuple[Scores, Scores]:
    """:func:`evaluate` on the compiled closed loop
    (:class:`uuv_marl.baselines.compiled.ClosedLoop`) with streamed scores
    (:mod:`uuv_marl.streaming`): no series is recorded, so memory stays O(B·N²) whatever the episode
    length, and on JAX the step is one jitted program.

    The same copies, seeds and scores as :func:`evaluate` (equal to rounding in float64).
    ``traces``: the copy-0 series for the figures, from a recorded numpy float64 rollout of
    copy 0 alone (batch == singles: the same episode the batch ran). ``wall_time`` is the
    whole streamed run, compilation included, the same for every variant.
    """
    from uuv_marl.baselines.compiled import ClosedLoop  # the backends load only when asked for

    run_cfg = run_config(cfg, variants, settings)
    e = settings.episodes
    start = time.perf_counter()
    loop = ClosedLoop(run_cfg, list(variants), e * len(variants), backend, dtype)
    scorer = scorer_for(run_cfg, settings, loop.xp, hold=loop.sim.can_terminate,
                        device=loop.sim.device)
    blocks = loop.score(episode_seeds(settings) * len(variants), scorer, progress)
    wall = time.perf_counter() - start
    scores = {}
    for v, block in zip(variants, blocks, strict=True):
        block["wall_time"] = np.full(e, wall)
        scores[v] = block
    if not traces:
        return scores, {}
    policies = [FormationController(run_cfg, v) for v in variants]
    series = rollout(run_cfg, StackedPolicy(policies), len(variants),
                     seed=episode_seeds(settings)[:1] * len(variants))
    return scores, {v: {key: (a if key == "t" else a[:, k] if a.ndim > 1 else a[k:k + 1])
                        for key, a in series.items()} for k, v in enumerate(variants)}


def aggregate(scores: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, dict]]:
    """Mean, std and the per-copy values of every score (NaN where a score is absent), and
    the fleet-level safety figures (:func:`uuv_marl.metrics.safety_summary`) as
    ``{"value": x}``."""
    out: dict[str, dict[str, dict]] = {}
    for variant, s in scores.items():
        out[variant] = {}
        for key, *_ in COLUMNS + OBSTACLE_COLUMNS:
            if key not in s:
                continue
            vals = np.asarray(s[key], dtype=np.float64)
            with np.errstate(invalid="ignore"):  # inf (never settled) gives a NaN std
                std = float(vals.std())
            out[variant][key] = {"mean": float(vals.mean()), "std": std,
                                 "values": vals.tolist()}
        if "collision_events" in s and "min_distance" in s:
            safety = metrics.safety_summary(s["collision_events"], s["min_distance"])
            out[variant].update({k: {"value": v} for k, v in safety.items()})
        if "obstacle_events" in s and "min_obstacle_distance" in s:
            obst = metrics.obstacle_summary(s["obstacle_events"], s["min_obstacle_distance"])
            out[variant].update({k: {"value": v} for k, v in obst.items()})
    return out


#: the keys of the default (narrow) table: the paper's comparisons (settling, formation and
#: velocity error, separation and collisions, the observer's estimation error, chattering),
#: then the safety filter's figures and the obstacles' when a variant has them. Everything
#: else is in ``wide=True`` (``--wide``) and in the results files.
BRIEF_KEYS: tuple[str, ...] = (
    "settling_time", "final_formation_error", "mean_formation_error", "final_velocity_error",
    "min_distance",
    "collision_events", "estimation_rms", "tv_rate", "filter_rate", "filter_delta",
    "min_obstacle_distance", "obstacle_events",
)


def format_table(summary: dict[str, dict[str, dict]], wide: bool = False) -> str:
    """A fixed-width text table: one row per variant with the means, and with several
    episodes a row below it with the standard deviations (±).

    Two header lines (name, then unit). ``wide=False`` prints :data:`BRIEF_KEYS` only; either
    way a column that is empty in every row (a filter figure when no variant has the filter)
    is left out, and the obstacle columns appear only on a scenario with obstacles.
    """
    obstacles = any("obstacle_events" in s for s in summary.values())
    columns = COLUMNS + (OBSTACLE_COLUMNS if obstacles else ())
    safety_columns = SAFETY_COLUMNS + (OBSTACLE_SAFETY_COLUMNS if obstacles else ())
    if not wide:
        columns = tuple(c for c in columns if c[0] in BRIEF_KEYS)
        safety_columns = tuple(c for c in safety_columns if c[0] in BRIEF_KEYS)
    columns = tuple(c for c in columns if any(c[0] in s for s in summary.values()))
    safety_columns = tuple(c for c in safety_columns if any(c[0] in s for s in summary.values()))
    names = ["variant"] + [h for _, h, _, _ in columns + safety_columns]
    units = [""] + [f"[{u}]" if u else "" for _, _, u, _ in columns + safety_columns]
    rows = []
    for variant, s in summary.items():
        row, spread = [variant], [""]  # means; the std's row below them with several episodes
        for key, _, _, fmt in columns:
            if key not in s:
                row.append("—")
                spread.append("")
                continue
            m, sd, n = s[key]["mean"], s[key]["std"], len(s[key]["values"])
            row.append(fmt.format(m) if np.isfinite(m) else "never")
            show = n > 1 and key != "wall_time" and np.isfinite(sd) and np.isfinite(m)
            spread.append("±" + fmt.format(sd) if show else "")
        row += [fmt.format(s[key]["value"]) if key in s else "—"
                for key, _, _, fmt in safety_columns]
        spread += [""] * len(safety_columns)
        rows += [row, spread] if any(spread) else [row]
    table = [names, units] + rows
    widths = [max(len(r[i]) for r in table) for i in range(len(names))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in table]
    return "\n".join(lines[:2] + ["-" * max(map(len, lines))] + lines[2:])
