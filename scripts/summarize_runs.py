#!/usr/bin/env python
"""One line per training run: budget reached, final held-out error, training collisions.

Reads the last row of RUN_DIR/eval.csv (scripts/train_residual.py) and RUN_DIR/baseline.json
of each run and prints the timesteps and wall time reached, the final held-out mean formation
error against the baseline's, and the collision events the run caused during training with
the episodes it ran (the safe-exploration figure: events per 1,000 training episodes). The
last line gives the mean ± std over the runs. ``--json PATH`` also writes the figures of
every run (with what it trained: scenario, base variant — null from scratch —, critic) and
their mean and std.

Example:
    python scripts/summarize_runs.py runs/residual_ppo_safe/seed* runs/residual_ppo_safe/nofilter*
    python scripts/summarize_runs.py runs/ippo_paper/seed0 runs/mappo_paper/seed0 \\
        --json docs/results/marl/paper.json

Bad input (a folder without eval.csv, a run of the older layout without the training
counts): one line ``error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from uuv_marl.agents.config import load_train_config
from uuv_marl.agents.runs import baseline_error, read_csv_rows
from uuv_marl.errors import ConfigError, ScriptParser, script_main
from uuv_marl.io import atomic_write_text, check_output_file, strict_json

#: column -> format of its cells
COLUMNS = {"timesteps": ",.0f", "wall_s": ".0f", "error": ".4f", "baseline": ".4f",
           "change_%": "+.1f", "train_events": ".0f", "train_episodes": ".0f",
           "events_per_1k": ".2f"}


def summarize_run(run: Path) -> dict[str, float]:
    """The figures of one run folder (see the module docstring)."""
    rows = read_csv_rows(run / "eval.csv")
    if not rows:
        raise ConfigError(str(run), "<no eval.csv rows>", "a run folder of "
                          "scripts/train_residual.py with at least one evaluation")
    last = rows[-1]
    if last["train_episodes"] == "":
        raise ConfigError(str(run / "eval.csv"), "<no training counts>", "a run of this version "
                          "(eval.csv with train_collision_events, train_episodes)")
    found = baseline_error(run)
    base = float("nan") if found is None else found
    error, events, episodes = (float(last[k]) for k in
                               ("mean_formation_error", "train_collision_events",
                                "train_episodes"))
    return {"timesteps": float(last["timesteps"]), "wall_s": float(last["wall_s"]),
            "error": error, "baseline": base,
            "change_%": 100 * (error - base) / base if base else float("nan"),
            "train_events": events, "train_episodes": episodes,
            "events_per_1k": 1000 * events / max(episodes, 1.0)}


def trained(run: Path) -> dict[str, object]:
    """What a run trained (from its config.yaml): scenario, trainer, base variant (None from
    scratch), alpha, critic, initial log-std, seed."""
    cfg = load_train_config(run / "config.yaml")
    return {"scenario": cfg.env.config, "trainer": cfg.trainer, "variant": cfg.residual.variant,
            "alpha": cfg.residual.alpha, "critic": cfg.algorithm.critic,
            "log_std_init": cfg.algorithm.log_std_init, "seed": cfg.seed}


def run(argv: list[str] | None = None) -> int:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", type=Path, nargs="+", help="run folders (RUN_DIR)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH",
                   help="also write every run's figures and their mean and std here")
    args = p.parse_args(argv)
    if args.json is not None:
        check_output_file(args.json, "--json")
    table = {str(r): summarize_run(r) for r in args.runs}
    width = max(len(k) for k in table) + 2
    print(f"{'run':<{width}}" + "".join(f"{c:>20}" for c in COLUMNS))
    for name, row in table.items():
        print(f"{name:<{width}}" + "".join(f"{format(row[c], f):>20}"
                                           for c, f in COLUMNS.items()))
    values = np.array([[row[c] for c in COLUMNS] for row in table.values()])
    print(f"{'mean ± std':<{width}}" + "".join(
        f"{format(m, f) + ' ± ' + format(s, f.lstrip('+')):>20}"
        for m, s, f in zip(values.mean(0), values.std(0), COLUMNS.values(), strict=True)))
    if args.json is not None:
        runs = {name: {**row, "trained": trained(Path(name))} for name, row in table.items()}
        atomic_write_text(args.json, strict_json({
            "runs": runs, "mean": dict(zip(COLUMNS, values.mean(0).tolist(), strict=True)),
            "std": dict(zip(COLUMNS, values.std(0).tolist(), strict=True)),
            "command": "python scripts/summarize_runs.py " + " ".join(
                [*map(str, args.runs), "--json", str(args.json)])}))
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
