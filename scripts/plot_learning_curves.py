#!/usr/bin/env python
"""Learning curves of residual runs, and optionally the held-out comparison, in one figure.

Reads RUN_DIR/eval.csv (written by scripts/train_residual.py at every evaluation) and
RUN_DIR/baseline.json (the baseline on the same held-out copies) of each run, and draws one
line per run plus the baseline level and the -30 % target. With ``--eval`` (JSON files of
scripts/eval_residual.py, one per held-out set) two more panels compare the law and each
model on those sets: mean formation error (mean ± std over episodes) and collision events per
1,000 episodes — the results on one page.

``--x timesteps wall_s`` draws the curves against both, side by side; ``--reference
LABEL=JSON`` adds a horizontal line at the mean held-out error of the models in an
eval_residual.py JSON (e.g. a shipped residual result, docs/results/), ``--target 0`` drops the
-30 % line and ``--log-y`` uses a log scale (runs from scratch span orders of magnitude).

Example:
    python scripts/plot_learning_curves.py runs/residual_ppo/seed* \\
        --eval runs/residual_ppo/eval.json runs/residual_ppo/eval256.json \\
        --out runs/residual_ppo/curves.png
    python scripts/plot_learning_curves.py runs/residual_ppo/seed0 runs/residual_ppo_jax/seed* \\
        --x wall_s --out runs/curves_wall.png
    python scripts/plot_learning_curves.py runs/ippo_challenge/seed0 runs/mappo_challenge/seed0 \\
        --x timesteps wall_s --log-y --target 0 \\
        --reference "residual PPO (14 min)=docs/results/residual_ppo/eval.json" \\
        --out docs/results/marl/challenge.png
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402

from uuv_marl.agents.runs import baseline_error, read_csv_rows  # noqa: E402
from uuv_marl.errors import ConfigError, ScriptParser, script_main  # noqa: E402
from uuv_marl.io import atomic_write_bytes, check_output_file  # noqa: E402


def read_run(run: Path, x: str = "timesteps"
             ) -> tuple[list[float], list[float], list[float], float | None]:
    """(x: timesteps or wall_s, mean formation error, collision events, baseline error) of
    one run, through the one checked reader of eval.csv (``runs.read_csv_rows``: finite
    numbers >= 0, naming the file, line and column otherwise)."""
    path = run / "eval.csv"
    if not path.is_file():
        raise ConfigError(str(run), "<no eval.csv>", "a run folder of scripts/train_residual.py "
                          "(with eval.csv)")
    rows = read_csv_rows(path)
    columns = (x, "mean_formation_error", "collision_events")
    xs, err, coll = ([float(r[c]) for r in rows] for c in columns)
    return xs, err, coll, baseline_error(run)


def figure_format(path: Path) -> str:
    """The image format ``path``'s suffix names (``.png``, ``.pdf``, ``.svg``, ``.jpg``, ...);
    ConfigError naming ``--out`` for a suffix matplotlib cannot write."""
    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in formats:
        raise ConfigError("--out", str(path), "a file whose suffix names a format matplotlib "
                          f"writes: {', '.join('.' + f for f in sorted(formats))}")
    return suffix


def check_log_y(run: Path, errors: list[float], references: list[tuple[str, float]]) -> None:
    """``--log-y``: every formation error of ``run`` and every reference level > 0
    (ConfigError naming the file and line, or the reference)."""
    for i, value in enumerate(errors):
        if value <= 0:
            raise ConfigError(f"{run / 'eval.csv'}: line {i + 2}, mean_formation_error", value,
                              "> 0 with --log-y (a log scale has no place for it)")
    for label, level in references:
        if level <= 0:
            raise ConfigError("--reference", f"{label}={level}", "> 0 with --log-y")


def read_eval(path: Path) -> tuple[str, dict[str, dict[str, dict[str, float]]]]:
    """(label, {policy: {score: {mean, std, n}}}) of an eval_residual JSON: the baseline
    once, then each model by its run folder's name."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        out: dict[str, dict[str, dict[str, float]]] = {}
        for model, both in data.items():
            if model == "non_finite":  # strict_json's list of null (inf) entries
                continue
            for who, summary in (("law", both["baseline"]), (Path(model).parent.name,
                                                              both["residual"])):
                out.setdefault(who, {k: {"mean": summary[k]["mean"], "std": summary[k]["std"],
                                         "n": len(summary[k]["values"])}
                                     for k in ("mean_formation_error", "collision_events")})
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ConfigError(str(path), "<unreadable>",
                          f"a --json file of scripts/eval_residual.py ({err})") from None
    if not out:
        raise ConfigError(str(path), "{}", "at least one evaluated model")
    n = next(iter(out.values()))["mean_formation_error"]["n"]
    return f"{n} held-out episodes", out


def read_reference(text: str) -> tuple[str, float]:
    """``LABEL=JSON`` -> (label, the mean over the JSON's models of their held-out mean
    formation error); ConfigError names a malformed option or file."""
    label, sep, path = text.partition("=")
    if not sep or not label.strip() or not path.strip():
        raise ConfigError("--reference", text, "LABEL=PATH of an eval_residual.py --json file")
    _, policies = read_eval(Path(path))
    models = [v["mean_formation_error"]["mean"] for who, v in policies.items() if who != "law"]
    if not models:
        raise ConfigError(path, "<no model>", "an eval_residual.py JSON with a model")
    return label.strip(), sum(models) / len(models)


def comparison(ax_err: Any, ax_col: Any, evals: list[tuple[str, dict]]) -> None:
    """Grouped bars: one group per held-out set, one bar per policy (the law first)."""
    policies = list(dict.fromkeys(p for _, e in evals for p in e))
    width = 0.8 / len(policies)
    for j, who in enumerate(policies):
        xs = [i + (j - (len(policies) - 1) / 2) * width for i in range(len(evals))]
        err = [e.get(who, {}).get("mean_formation_error", {}) for _, e in evals]
        col = [e.get(who, {}).get("collision_events", {}) for _, e in evals]
        color = "k" if who == "law" else None
        ax_err.bar(xs, [x.get("mean", float("nan")) for x in err], width,
                   yerr=[x.get("std", 0.0) for x in err], capsize=2, label=who, color=color,
                   alpha=0.6 if who == "law" else 0.9)
        ax_col.bar(xs, [1000 * x.get("mean", float("nan")) for x in col], width, color=color,
                   alpha=0.6 if who == "law" else 0.9)
    for ax in (ax_err, ax_col):
        ax.set_xticks(range(len(evals)), [label for label, _ in evals], fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    ax_err.set_ylabel("mean formation error [m]")
    ax_err.set_title("held-out comparison", fontsize=9)
    ax_err.legend(fontsize=7)
    ax_col.set_ylabel("collision events\nper 1,000 episodes")


def curves(ax: Any, axc: Any, names: list[str], runs: list[tuple], references: list,
           target: float) -> None:
    """One run per line (error above, collision events below), the baseline's level, the
    target line and the references."""
    base = None
    for name, (steps, err, coll, b) in zip(names, runs, strict=True):
        base = b if b is not None else base
        ax.plot(steps, err, marker="o", ms=3, label=name)
        axc.plot(steps, coll, marker="o", ms=3)
    if base is not None:
        ax.axhline(base, color="k", ls="--", label=f"baseline (paper's law) {base:.3f} m")
        if target:
            ax.axhline((1 - target / 100) * base, color="g", ls=":",
                       label=f"target: -{target:g} %")
    styles = ("-.", (0, (1, 1)), (0, (5, 1)))
    for i, (label, level) in enumerate(references):
        ax.axhline(level, color="tab:purple", ls=styles[i % len(styles)],
                   label=f"{label} {level:.3f} m")
    ax.set_ylabel("mean formation error [m]\n(IAE / duration, held-out)")
    axc.set_ylabel("collision events\n(held-out, per eval)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    axc.grid(alpha=0.3)


def run(argv: list[str] | None = None) -> int:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run folders with eval.csv")
    p.add_argument("--out", type=Path, required=True,
                   help="image path; its suffix names the format (.png, .pdf, .svg, .jpg, ...)")
    p.add_argument("--eval", type=Path, nargs="+", default=[], metavar="JSON",
                   help="eval_residual.py --json files: add the held-out comparison panels")
    p.add_argument("--x", choices=["timesteps", "wall_s"], nargs="+", default=["timesteps"],
                   help="the curves' x axis: sub-env decisions (default) or training wall "
                        "seconds (to compare trainers, e.g. sb3 and jax); both: side by side")
    p.add_argument("--reference", action="append", default=[], metavar="LABEL=JSON",
                   help="a horizontal line at the mean held-out error of the models of an "
                        "eval_residual.py --json file; repeatable")
    p.add_argument("--target", type=float, default=30.0,
                   help="draw the -PCT %% line below the baseline (default 30; 0: none)")
    p.add_argument("--log-y", action="store_true", help="log scale for the formation error")
    p.add_argument("--title", default="learning curves (held-out episodes during training)")
    args = p.parse_args(argv)
    check_output_file(args.out, "--out")
    fmt = figure_format(args.out)
    if not 0 <= args.target < 100:
        p.error(f"argument --target: got {args.target:g}; allowed: 0 <= PCT < 100")
    xs = list(dict.fromkeys(args.x))
    # every input is read before anything is drawn
    runs = {x: [read_run(r, x) for r in args.runs] for x in xs}
    evals = [read_eval(path) for path in args.eval]
    references = [read_reference(text) for text in args.reference]
    if args.log_y:
        for run_dir, (_, errors, _, _) in zip(args.runs, runs[xs[0]], strict=True):
            check_log_y(run_dir, errors, references)
    cols = len(xs) + bool(evals)
    fig = plt.figure(figsize=(7 * len(xs) + 5 * bool(evals), 6))
    grid = fig.add_gridspec(2, cols, height_ratios=[3, 1],
                            width_ratios=[3] * len(xs) + ([2] if evals else []))
    if evals:
        comparison(fig.add_subplot(grid[0, -1]), fig.add_subplot(grid[1, -1]), evals)
    names = [r.name for r in args.runs]
    if len(set(names)) < len(names):  # e.g. seed0 of two trainers: name the parent folder too
        names = [f"{r.parent.name}/{r.name}" for r in args.runs]
    for col, x in enumerate(xs):
        ax = fig.add_subplot(grid[0, col])
        axc = fig.add_subplot(grid[1, col], sharex=ax)
        curves(ax, axc, names, runs[x], references, args.target)
        if args.log_y:
            ax.set_yscale("log")
        ax.set_title(args.title, fontsize=9)
        axc.set_xlabel("timesteps (sub-env decisions)" if x == "timesteps"
                       else "training wall time [s] (evaluations and compilation included)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=120)
    plt.close(fig)
    atomic_write_bytes(args.out, buf.getvalue())
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
