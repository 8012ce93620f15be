"""Statistics of a grid's finished cells: interquartile means with stratified-bootstrap
confidence intervals and performance profiles, after Agarwal et al., "Deep Reinforcement
Learning at the Edge of the Statistical Precipice" (NeurIPS 2021).

The method's definitions, as their library ``rliable`` computes them, written here in numpy
because rliable 1.2 does not install cleanly beside this project's pins (it needs
``arch < 8``, and arch 7 fails to import under pandas 3; arch 8 dropped the
``random_state`` argument rliable passes):

- **IQM**: the mean of the middle 50 % of the scores, ``scipy.stats.trim_mean(x, 0.25)`` of
  all runs × tasks (rliable's ``aggregate_iqm``).
- **Stratified bootstrap**: each replicate resamples the runs of every task with
  replacement, task by task (the tasks are the strata); the 95 % interval is the 2.5th and
  97.5th percentile of the statistic over the replicates (rliable's ``percentile`` method).
- **Performance profile**: the fraction of (run, task) scores above τ, over a range of τ, with
  the same bootstrap's interval.

Scores. Each learned row of a cell is compared with its task's best analytical entry: the
top-ranked policy of the analytical leaderboard (``docs/leaderboard/leaderboard.json``; every
baseline variant, with and without the safety filter, ranked by the task's ``rank``). The
normalized score of a run on a task is the **improvement** ``1 - e / e_best`` of its mean
formation error ``e`` over the best entry's ``e_best`` (0: as good as the best law; 0.15:
the "beat the best law" target; negative: worse). A task is **solved** by a row when the
IQM of its errors is at most 85 % of ``e_best`` and its mean safety rate is at least the best
entry's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uuv_marl.agents.runs import baseline_error, read_csv_rows
from uuv_marl.baselines.benchmark import ranked
from uuv_marl.baselines.controllers import variant_names
from uuv_marl.errors import ConfigError
from uuv_marl.io import atomic_write_bytes, from_strict_json
from uuv_marl.tasks import get_task

#: the share of the best analytical entry's error a solved task reaches at most
SOLVED_FRACTION = 0.85
#: bootstrap replicates and their seed (the intervals are reproducible)
REPS, BOOT_SEED = 2000, 0
#: the thresholds τ of the performance profiles (improvement over the best law)
TAUS = np.round(np.arange(-0.5, 0.81, 0.05), 2)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of every entry (scipy.stats.trim_mean(scores, 0.25, axis=None))."""
    x = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


def _replicates(matrix: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """(reps, runs, tasks): the runs of each task (column) resampled with replacement."""
    runs, tasks = matrix.shape
    idx = np.random.default_rng(seed).integers(0, runs, size=(reps, runs, tasks))
    return matrix[idx, np.arange(tasks)]


def iqm_interval(matrix: np.ndarray, reps: int = REPS, seed: int = BOOT_SEED
                 ) -> tuple[float, float, float]:
    """(IQM, low, high) of a (runs, tasks) score matrix: the 95 % stratified-bootstrap
    percentile interval; NaN bounds with fewer than 2 runs (resampling one run per task
    gives the point itself, not an interval)."""
    if matrix.shape[0] < 2:
        return iqm(matrix), math.nan, math.nan
    samples = _replicates(matrix, reps, seed).reshape(reps, -1)
    samples.sort(axis=1)
    cut = int(0.25 * samples.shape[1])
    stats = samples[:, cut:samples.shape[1] - cut].mean(axis=1)
    low, high = np.percentile(stats, [2.5, 97.5])
    return iqm(matrix), float(low), float(high)


def profile(matrix: np.ndarray, taus: np.ndarray = TAUS, reps: int = REPS,
            seed: int = BOOT_SEED) -> dict[str, list[float]]:
    """The performance profile of a (runs, tasks) matrix: for each τ the fraction of scores
    above it, with its 95 % stratified-bootstrap interval."""
    frac = (matrix[..., None] > taus).mean(axis=(0, 1))
    if matrix.shape[0] < 2:  # no interval from one run per task
        nan = [math.nan] * len(taus)
        return {"tau": taus.tolist(), "fraction": frac.tolist(), "low": nan, "high": nan}
    boot = (_replicates(matrix, reps, seed)[..., None] > taus).mean(axis=(1, 2))
    low, high = np.percentile(boot, [2.5, 97.5], axis=0)
    return {"tau": taus.tolist(), "fraction": frac.tolist(), "low": low.tolist(),
            "high": high.tolist()}


def load_leaderboard(path: Path) -> dict[str, Any]:
    """The analytical leaderboard JSON (scripts/benchmark.py --out); ConfigError naming the
    file when it cannot be read."""
    try:
        board = from_strict_json(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ConfigError("--leaderboard", str(path), f"a leaderboard JSON of "
                          f"scripts/benchmark.py ({err})") from None
    if not isinstance(board.get("results"), Mapping):
        raise ConfigError("--leaderboard", str(path), "a leaderboard JSON with 'results'")
    return board


def best_law(board: Mapping[str, Any], task_id: str) -> tuple[str, dict[str, Any]]:
    """The task's top-ranked analytical entry on the leaderboard: (policy, row)."""
    rows = {p: r[task_id] for p, r in board["results"].items()
            if p in variant_names() and task_id in r and "skipped" not in r[task_id]}
    if not rows:
        raise ConfigError("--leaderboard", task_id, "a leaderboard with analytical rows of "
                          "every task of the grid")
    name = ranked(get_task(task_id), rows)[0]
    return name, rows[name]


def curves(cells: Sequence[Any], out: Path) -> dict[str, Any]:
    """The learning curve of a task and method: every seed's validation error (m) at each
    evaluation of its eval.csv, their IQM at the evaluations all seeds have, and the law's
    error on the same validation episodes (baseline.json)."""
    seeds = {}
    for c in cells:
        rows = read_csv_rows(c.folder(out) / "eval.csv")
        seeds[c.seed] = [(int(float(r["timesteps"])), float(r["mean_formation_error"]))
                         for r in rows]
    common = sorted(set.intersection(*(set(t for t, _ in v) for v in seeds.values())))
    at = {s: dict(v) for s, v in seeds.items()}
    law = baseline_error(cells[0].folder(out)) if cells else None
    return {"timesteps": common,
            "iqm": [iqm(np.array([at[s][t] for s in at])) for t in common],
            "seeds": {str(s): v for s, v in seeds.items()}, "law": law}


def plot_curves(stats: Mapping[str, Any], path: Path) -> None:
    """One panel per task: each method's seeds (thin) and IQM (thick) validation error
    against timesteps on a log scale, and the law's level (dashed); written atomically as a
    PNG."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t, e in stats["tasks"].items() if e.get("curves")]
    if not tasks:
        raise ConfigError("--figure", str(path), "finished cells to draw (there are none)")
    cols = min(4, len(tasks))
    rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, task_id in zip(axes.flat, tasks, strict=False):
        for i, (method, c) in enumerate(stats["tasks"][task_id]["curves"].items()):
            colour = f"C{i}"
            for points in c["seeds"].values():
                ax.plot(*zip(*points, strict=True), color=colour, lw=0.6, alpha=0.5)
            ax.plot(c["timesteps"], c["iqm"], color=colour, lw=2, label=method)
            if c["law"] is not None:
                ax.axhline(c["law"], color=colour, ls="--", lw=1)
        ax.set_yscale("log")  # from scratch and residual rows span orders of magnitude
        ax.set_title(task_id, fontsize=9)
        ax.set_xlabel("timesteps", fontsize=8)
        ax.set_ylabel("validation error [m]", fontsize=8)
        ax.legend(fontsize=7)
    for ax in axes.flat[len(tasks):]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def statistics(grid: Any, scores: Mapping[Any, Mapping[str, Any]],
               board: Mapping[str, Any], out: Path | None = None) -> dict[str, Any]:
    """The report of the finished cells (see the module docstring): per task the best law,
    its solved threshold and every learned row's per-seed errors, IQM and interval; per row
    name the aggregate IQM of the improvement over tasks whose seeds are complete, and its
    performance profile; the learning curves when ``out`` (the cells' folder) is given."""
    per_task: dict[str, Any] = {}
    for task_id in grid.tasks:
        law, law_row = best_law(board, task_id)
        entry: dict[str, Any] = {"best_law": law, "best_error": law_row["mean_formation_error"],
                                 "best_safety_rate": law_row["safety_rate"],
                                 "solved_below": SOLVED_FRACTION
                                 * law_row["mean_formation_error"], "rows": {}}
        found = sorted((c for c in scores if c.task == task_id), key=lambda c: c.seed)
        names = sorted({n for c in found for n in scores[c]["rows"]})
        for name in names:
            runs = [(c.seed, scores[c]["rows"][name]) for c in found
                    if name in scores[c]["rows"]]
            errors = np.array([r["mean_formation_error"] for _, r in runs])
            safety = np.array([r["safety_rate"] for _, r in runs])
            improvement = 1.0 - errors / entry["best_error"]
            point, low, high = iqm_interval(errors[:, None])
            walls = [scores[c]["train_wall_s"] + scores[c]["score_wall_s"] for c in found
                     if name in scores[c]["rows"]]
            entry["rows"][name] = {
                "seeds": [s for s, _ in runs], "errors": errors.tolist(),
                "safety_rates": safety.tolist(), "improvement": improvement.tolist(),
                "iqm_error": point, "ci_error": [low, high],
                "iqm_improvement": 1.0 - point / entry["best_error"],
                "mean_safety_rate": float(safety.mean()),
                "events_per_1000": float(np.mean([r["events_per_1000"] for _, r in runs])),
                "solved": bool(point <= entry["solved_below"]
                               and safety.mean() >= entry["best_safety_rate"]),
                "wall_s": float(np.mean(walls)),
            }
        if out is not None:
            methods = sorted({c.method for c in found})
            entry["curves"] = {m: curves([c for c in found if c.method == m], out)
                               for m in methods}
        per_task[task_id] = entry
    return {"tasks": per_task, "aggregate": _aggregate(per_task), "runs": provenance(scores),
            "solved_fraction": SOLVED_FRACTION, "bootstrap": {"reps": REPS, "seed": BOOT_SEED}}


def provenance(scores: Mapping[Any, Mapping[str, Any]]) -> dict[str, Any]:
    """Where the cells come from and what they cost: the cells per commit they were trained
    at (``score.json``'s ``commit``; "unknown" outside a git checkout), the cells per machine
    they were trained on (``machine``; "not recorded" for cells older than the field) and the
    median, least, most and total wall seconds of training and of scoring per run."""
    commits: dict[str, int] = {}
    machines: dict[str, int] = {}
    for score in scores.values():
        for counts, key in ((commits, score.get("commit") or "unknown"),
                            (machines, score.get("machine") or "not recorded")):
            counts[key] = counts.get(key, 0) + 1
    out: dict[str, Any] = {"cells": len(scores), "commits": commits, "machines": machines}
    for part in ("train_wall_s", "score_wall_s"):
        walls = np.array([float(s[part]) for s in scores.values()])
        out[part] = ({"median": float(np.median(walls)), "min": float(walls.min()),
                      "max": float(walls.max()), "total": float(walls.sum())}
                     if walls.size else None)
    return out


def _aggregate(per_task: Mapping[str, Any]) -> dict[str, Any]:
    """Per row name: the IQM of the improvement over the tasks it ran (each task's first k
    seeds, k the fewest any of them has), its interval and performance profile."""
    out: dict[str, Any] = {}
    names = sorted({n for e in per_task.values() for n in e["rows"]})
    for name in names:
        tasks = [t for t, e in per_task.items() if name in e["rows"]]
        k = min(len(per_task[t]["rows"][name]["errors"]) for t in tasks)
        matrix = np.array([per_task[t]["rows"][name]["improvement"][:k] for t in tasks]).T
        point, low, high = iqm_interval(matrix)
        out[name] = {"tasks": tasks, "seeds_per_task": k, "iqm_improvement": point,
                     "ci": [low, high], "profile": profile(matrix),
                     "solved": sum(per_task[t]["rows"][name]["solved"] for t in tasks)}
    return out


def _provenance_lines(runs: Mapping[str, Any] | None) -> list[str]:
    """The markdown paragraph of :func:`provenance` (nothing without cells)."""
    if not runs or not runs["cells"]:
        return []
    at = ", ".join(f"`{c[:12]}` ({n})" for c, n in sorted(runs["commits"].items()))
    machines = runs.get("machines", {})
    on = "" if set(machines) <= {"not recorded"} else " on " + ", ".join(
        f"{m} ({n})" for m, n in sorted(machines.items())) + \
        " (another CPU trains another model from the same commit and seed)"
    t, sc = runs["train_wall_s"], runs["score_wall_s"]
    return [f"{runs['cells']} cells, trained at commit {at}{on}. Wall time per run (the "
            f"machine's load varies): training median {t['median']:.0f} s ({t['min']:.0f}–"
            f"{t['max']:.0f} s), scoring median {sc['median']:.0f} s ({sc['min']:.0f}–"
            f"{sc['max']:.0f} s); {(t['total'] + sc['total']) / 3600:.1f} h of runs in all.",
            ""]


def _pct(x: float) -> str:
    return "—" if math.isnan(x) else f"{100 * x:+.1f} %"


def _num(x: float, fmt: str = ".3f") -> str:
    return "—" if math.isnan(x) else format(x, fmt)


def text_table(stats: Mapping[str, Any]) -> str:
    """The per-task table: best law, then each learned row's IQM error [95 % CI], its change
    against the best law, safety and seeds."""
    lines = [f"{'task':26s} {'best law':13s} {'error':>7s}  row            "
             f"{'IQM error [95% CI]':>24s} {'vs best':>9s} {'safe':>6s} seeds"]
    for task_id, e in stats["tasks"].items():
        head = f"{task_id:26s} {e['best_law']:13s} {e['best_error']:7.3f}"
        if not e["rows"]:
            lines.append(head + "  (no finished cell)")
        for i, (name, r) in enumerate(e["rows"].items()):
            ci = f"{r['iqm_error']:.3f} [{_num(r['ci_error'][0])}, {_num(r['ci_error'][1])}]"
            lines.append(f"{head if i == 0 else ' ' * len(head)}  {name:14s} {ci:>24s} "
                         f"{_pct(-r['iqm_improvement']):>9s} {r['mean_safety_rate']:6.3f} "
                         f"{len(r['seeds'])}{' solved' if r['solved'] else ''}")
    for name, a in stats["aggregate"].items():
        lines.append(f"aggregate {name}: IQM improvement over the best law "
                     f"{_pct(a['iqm_improvement'])} [{_pct(a['ci'][0])}, {_pct(a['ci'][1])}] "
                     f"on {len(a['tasks'])} tasks x {a['seeds_per_task']} seeds; solved "
                     f"{a['solved']}/{len(a['tasks'])}")
    return "\n".join(lines)


def markdown(stats: Mapping[str, Any], profile_taus: Sequence[float] = (0.0, 0.15, 0.3)
             ) -> str:
    """The report as markdown: the per-task table, the aggregates and the profiles at a few τ."""
    out = ["# Learned leaderboard", "", f"Produced by `{stats.get('command', '')}`.", "",
           "Columns: the task's best analytical entry and its mean formation error (m); for "
           "each learned row the IQM over training seeds of its mean formation error on the "
           "task's held-out episodes with the 95 % stratified-bootstrap interval, the change "
           "against the best entry, the mean safety rate and the seeds finished. Solved: IQM "
           f"error at most {100 * stats['solved_fraction']:.0f} % of the best entry's, safety "
           "rate at least its (uuv_marl.agents.grid_stats).", "",
           *_provenance_lines(stats.get("runs")),
           "| task | best law | error [m] | solved below [m] | row | IQM error [m] (95 % CI) | "
           "vs best | safety rate | seeds | solved |", "|---|---|---|---|---|---|---|---|---|---|"]
    for task_id, e in stats["tasks"].items():
        if not e["rows"]:
            out.append(f"| {task_id} | {e['best_law']} | {e['best_error']:.3f} | "
                       f"{e['solved_below']:.3f} | — | not run yet | | | 0 | |")
        for name, r in e["rows"].items():
            out.append(f"| {task_id} | {e['best_law']} | {e['best_error']:.3f} | "
                       f"{e['solved_below']:.3f} | {name} | "
                       f"{r['iqm_error']:.3f} ({_num(r['ci_error'][0])}–{_num(r['ci_error'][1])})"
                       f" | {_pct(-r['iqm_improvement'])} | {r['mean_safety_rate']:.3f} | "
                       f"{len(r['seeds'])} | {'yes' if r['solved'] else 'no'} |")
    out += ["", "**Aggregates** (IQM of the improvement 1 − e / e_best over runs × tasks, "
            "each task's first k seeds):", "",
            "| row | tasks | k | IQM improvement (95 % CI) | solved | "
            + " | ".join(f"P(improvement > {t:g})" for t in profile_taus) + " |",
            "|---|---|---|---|---|" + "---|" * len(profile_taus)]
    for name, a in stats["aggregate"].items():
        prof = a["profile"]
        cells = []
        for t in profile_taus:
            i = int(np.argmin(np.abs(np.asarray(prof["tau"]) - t)))
            cells.append(f"{prof['fraction'][i]:.2f} ({_num(prof['low'][i], '.2f')}–"
                         f"{_num(prof['high'][i], '.2f')})")
        out.append(f"| {name} | {len(a['tasks'])} | {a['seeds_per_task']} | "
                   f"{_pct(a['iqm_improvement'])} ({_pct(a['ci'][0])} – {_pct(a['ci'][1])}) | "
                   f"{a['solved']}/{len(a['tasks'])} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
