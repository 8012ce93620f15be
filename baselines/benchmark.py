"""Score policies on the benchmark tasks (:mod:`uuv_marl.tasks`): the leaderboard engine of
``scripts/benchmark.py``.

Each task runs as one batch of its ``episodes`` held-out copies through
:func:`uuv_marl.baselines.evaluation.score_policy` (the evaluation's rollout and scores,
:func:`uuv_marl.metrics.summarize` and :func:`uuv_marl.metrics.safety_summary`), so a
leaderboard number is the number ``eval_baseline.py`` would print for the same scenario and
seeds. A policy is given as a builder ``build(cfg) -> (run_cfg, policy)``: ``cfg`` is the
task's scenario, ``run_cfg`` what the policy runs on (the ``+cbf`` variants observe relative
velocities, an observation-only change), ``policy`` any batched policy (``reset(batch,
seed=None, mask=None)``, ``act(obs (B, N, obs_dim)) -> (B, N, D)`` in [-1, 1]). A builder
raises :class:`NotApplicable` for a task the policy cannot run (a learned model trained on
other spaces); the row then says why.

One leaderboard row per (policy, task), with the metrics of :data:`uuv_marl.tasks.METRICS`:
``mean_formation_error`` (IAE of the fleet-mean formation error / duration, m, mean over
episodes), ``settling_time`` (median over episodes of the time the fleet-mean error enters
the task's band for good, s; inf: never), ``safety_rate`` (share of episodes without a
collision event), ``events_per_1000`` (collision events per 1,000 episodes),
``min_distance_p5`` (5th percentile over episodes of the smallest pair distance, m),
``control_effort`` (∫‖τ‖² dt, mean over vehicles and episodes, m²/s³), ``tv_rate``
(chattering: total variation of τ per second, m/s³) and ``terminated`` (share of episodes
that ended early). Rows of a policy behind the safety filter also carry its figures
(:data:`FILTER_KEYS`) in the JSON; rows of a task with obstacles carry the obstacle figures
(:func:`uuv_marl.metrics.obstacle_summary`: ``obstacle_safety_rate``,
``obstacle_events_per_1000``, ``min_obstacle_distance_p5``), in the JSON and in an
``Obstacles`` table of the markdown.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from uuv_marl import metrics
from uuv_marl.baselines.controllers import FormationController, variant_names
from uuv_marl.baselines.evaluation import check_series_memory, observing_for, score_policy
from uuv_marl.config import Config, check_memory
from uuv_marl.errors import require
from uuv_marl.tasks import METRICS, OBSTACLE_METRICS, RANKABLE, Task

Builder = Callable[[Config], tuple[Config, Any]]
Row = dict[str, Any]

#: the markdown formats of the metrics
FORMATS: dict[str, str] = {
    "mean_formation_error": "{:.3f}", "settling_time": "{:.2f}", "safety_rate": "{:.3f}",
    "events_per_1000": "{:.1f}", "min_distance_p5": "{:.3f}", "control_effort": "{:.0f}",
    "tv_rate": "{:.1f}", "terminated": "{:.2f}",
}
#: the safety filter's per-episode figures (uuv_marl.baselines.safety.figures), in the JSON rows of
#: a policy that has them: share of vehicle-steps changed, mean ‖Δu‖, infeasible vehicle-steps,
#: vehicle-steps outside the guarantee (a pair in range that can no longer stop)
FILTER_KEYS = ("filter_rate", "filter_delta", "infeasible_steps", "unstoppable_steps")
#: the reading block of a markdown leaderboard, kept when the file is rewritten
READING = ("<!-- reading -->", "<!-- /reading -->")


class NotApplicable(Exception):
    """A policy cannot run a task (its message says why)."""


def variant_builder(variant: str) -> Builder:
    """The builder of a baseline variant (:data:`uuv_marl.baselines.controllers.VARIANTS`, with
    ``+cbf``); ConfigError naming ``variants`` for an unknown one."""
    require(variant in variant_names(), "variants", variant, f"one of {variant_names()}")

    def build(cfg: Config) -> tuple[Config, Any]:
        run_cfg = observing_for(cfg, [variant])
        return run_cfg, FormationController(run_cfg, variant)

    return build


def row_of(scores: Mapping[str, np.ndarray]) -> Row:
    """The leaderboard metrics of one task's per-episode scores (see the module docstring)."""
    row: Row = {}
    for key in ("mean_formation_error", "control_effort", "tv_rate", "terminated"):
        vals = np.asarray(scores[key], dtype=np.float64)
        row[key] = float(vals.mean())
        row[key + "_std"] = float(vals.std())
    row["settling_time"] = float(np.median(scores["settling_time"]))
    row["settled"] = float(np.isfinite(scores["settling_time"]).mean())
    safety = metrics.safety_summary(scores["collision_events"], scores["min_distance"])
    row.update({k: safety[k] for k in ("safety_rate", "events_per_1000", "min_distance_p5")})
    if "obstacle_events" in scores:  # a task with obstacles: their contacts, apart
        row.update(metrics.obstacle_summary(scores["obstacle_events"],
                                            scores["min_obstacle_distance"]))
    if "cell_overflow" in scores:  # the cell list: vehicles its full cells left out (0: exact)
        row["cell_overflow"] = float(np.sum(scores["cell_overflow"]))
    for key in FILTER_KEYS:  # a policy behind the safety filter: what the filter did
        if key in scores:
            row[key] = float(np.mean(scores[key]))
    return row


def check_task_memory(cfg: Config, episodes: int, streamed: bool = False) -> None:
    """ConfigError unless one batch of ``episodes`` copies of ``cfg`` fits in memory: the
    fleet (:func:`uuv_marl.config.check_memory`) and, unless ``streamed``, its recorded
    series."""
    check_memory(cfg, episodes)
    if not streamed:
        check_series_memory(cfg, episodes, 1)


def run_task(task: Task, build: Builder, streamed: bool = False) -> Row:
    """One leaderboard row: ``build``'s policy on the task's episodes (one batch), with
    ``episodes`` and ``wall_time`` (s, building included); ``{"skipped": reason}`` when the
    builder raises :class:`NotApplicable`. ``streamed``: score each sample as it comes and
    record no series (:func:`uuv_marl.baselines.evaluation.score_policy`): the same row to
    rounding, in O(B·N²) memory."""
    start = time.perf_counter()
    cfg = task.scenario()
    try:
        run_cfg, policy = build(cfg)
    except NotApplicable as why:
        return {"skipped": str(why)}
    check_task_memory(run_cfg, task.episodes, streamed)
    scores, _ = score_policy(run_cfg, policy, task.settings, streamed=streamed)
    return {**row_of(scores), "episodes": task.episodes,
            "wall_time": time.perf_counter() - start}


def run_suite(tasks: Sequence[Task], policies: Mapping[str, Builder],
              report: Callable[[str, Task, Row], None] | None = None
              ) -> dict[str, dict[str, Row]]:
    """``{policy: {task short id: row}}`` for every policy on every task, in order;
    ``report(policy, task, row)`` after each row."""
    out: dict[str, dict[str, Row]] = {}
    for name, build in policies.items():
        out[name] = {}
        for task in tasks:
            row = run_task(task, build)
            out[name][task.short_id] = row
            if report is not None:
                report(name, task, row)
    return out


def leaderboard(tasks: Sequence[Task], results: Mapping[str, Mapping[str, Row]],
                command: str) -> dict[str, Any]:
    """The JSON document of a suite run: the command, each task's definition and the rows."""
    return {
        "command": command,
        "metrics": {k: {"header": h, "unit": u, "better": b} for k, (h, u, b) in METRICS.items()},
        "tasks": {t.short_id: {"id": t.id, "config": t.config, "overrides": dict(t.overrides),
                               "horizon": t.horizon, "seconds": t.horizon * t.scenario().dt,
                               **dataclasses.asdict(t.settings), "rank": list(t.rank),
                               "doc": t.doc}
                  for t in tasks},
        "results": {p: dict(rows) for p, rows in results.items()},
    }


def ranked(task: Task, rows: Mapping[str, Row]) -> list[str]:
    """The policies that ran ``task``, best first by ``task.rank`` (ties keep input order)."""
    def key(name: str) -> tuple[float, ...]:
        r = rows[name]
        return tuple(r[m] if RANKABLE[m][2] == "min" else -r[m] for m in task.rank)

    return sorted((p for p in rows if "skipped" not in rows[p]), key=key)


def _cell(key: str, row: Row) -> str:
    value = row[key]
    return FORMATS[key].format(value) if np.isfinite(value) else "never"


def _header() -> list[str]:
    return [f"{h} [{u}]" if u else h for h, u, _ in METRICS.values()]


def _table(head: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + \
        ["| " + " | ".join(r) + " |" for r in body]


def to_markdown(doc: Mapping[str, Any], tasks: Sequence[Task], reading: str = "") -> str:
    """A markdown leaderboard: the command, the tasks, then one table per policy (one row
    per task) when there is one policy, else an overview (mean formation error / safety
    rate, policies x tasks) and one table per task (policies ranked by the task's
    ``rank``). ``reading``: text kept between the :data:`READING` markers."""
    results = doc["results"]
    names = list(results)
    lines = ["# Leaderboard", "", "Produced by", "", "```bash", doc["command"], "```", "",
             READING[0]] + ([reading.strip("\n")] if reading.strip() else []) + \
        [READING[1], "", "## Tasks", ""]
    lines += _table(["task", "scenario", "episodes", "horizon [s]", "ranked by", "what makes "
                     "it hard"],
                    [[f"`{t.id}`", f"`{t.config}`" + (" + overrides" if t.overrides else ""),
                      str(t.episodes), f"{doc['tasks'][t.short_id]['seconds']:g}",
                      ", ".join(t.rank), t.doc] for t in tasks])
    if len(names) == 1:
        rows = results[names[0]]
        lines += ["", f"## `{names[0]}`", ""]
        lines += _table(["task"] + _header(),
                        [[t.short_id] + (["skipped: " + rows[t.short_id]["skipped"]]
                                         + [""] * (len(METRICS) - 1)
                                         if "skipped" in rows[t.short_id]
                                         else [_cell(k, rows[t.short_id]) for k in METRICS])
                         for t in tasks])
        return "\n".join(lines + _obstacle_lines(results, tasks)) + "\n"
    lines += ["", "## Overview: mean formation error [m] / safety rate", ""]
    lines += _table(["policy"] + [t.short_id for t in tasks],
                    [[f"`{p}`"] + ["—" if "skipped" in results[p][t.short_id] else
                                   f"{_cell('mean_formation_error', results[p][t.short_id])}"
                                   f" / {_cell('safety_rate', results[p][t.short_id])}"
                                   for t in tasks] for p in names])
    for t in tasks:
        rows = {p: results[p][t.short_id] for p in names}
        lines += ["", f"## {t.short_id}", "", f"Ranked by {', '.join(t.rank)}.", ""]
        lines += _table(["policy"] + _header(),
                        [[f"`{p}`"] + [_cell(k, rows[p]) for k in METRICS]
                         for p in ranked(t, rows)])
        skipped = [p for p in names if "skipped" in rows[p]]
        if skipped:
            lines += [""] + [f"Not run: `{p}` ({rows[p]['skipped']})." for p in skipped]
    return "\n".join(lines + _obstacle_lines(results, tasks)) + "\n"


def _obstacle_lines(results: Mapping[str, Mapping[str, Row]], tasks: Sequence[Task]
                    ) -> list[str]:
    """The markdown's ``Obstacles`` table (policy, task, the obstacle figures) of the rows
    that have them; [] when none does."""
    formats = ("{:.3f}", "{:.1f}", "{:.3f}")
    body = [[f"`{p}`", t.short_id] + [f.format(r[k]) for f, k in
                                      zip(formats, OBSTACLE_METRICS, strict=True)]
            for t in tasks for p, rows in results.items()
            if "obstacle_events_per_1000" in (r := rows[t.short_id])]
    if not body:
        return []
    return ["", "## Obstacles", "", "Vehicle-obstacle contacts (signed distance to the surface "
            "<= r_c), counted apart from the vehicle-vehicle collisions above.", ""] + \
        _table(["policy", "task"] + [f"{h} [{u}]" if u else h
                                     for h, u, _ in OBSTACLE_METRICS.values()], body)


def reading_of(text: str) -> str:
    """The text between the :data:`READING` markers of an existing leaderboard ("" if
    none)."""
    start, end = text.find(READING[0]), text.find(READING[1])
    if start < 0 or end < start:
        return ""
    return text[start + len(READING[0]):end].strip("\n")
