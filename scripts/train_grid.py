#!/usr/bin/env python
"""Train and score every method of a grid on every task: the learned leaderboard.

Each cell (task, method, seed) of ``configs/grid.yaml`` (or ``--grid PATH``) is trained with
the JAX trainer for the grid's sample budget and scored on the task's own held-out episodes
(``uuv_marl.agents.grid``); the cells run as Ray tasks, on this machine's cores (``--workers``)
or on a cluster (``--address``). The grid is resumable: a finished cell is read back, an
interrupted one continues from its checkpoint. One line per finished cell; then the
statistics of every finished cell (``uuv_marl.agents.grid_stats``: IQM with 95 % stratified
bootstrap confidence intervals and performance profiles, as rliable defines them) are printed
and, with ``--markdown`` / ``--json``, written.

Examples:
    python scripts/train_grid.py                                  # the whole grid
    python scripts/train_grid.py --methods residual --seeds 0 1 --tasks ChallengeCurrent
    python scripts/train_grid.py --tasks MessageDelay --methods mappo --seeds 0 --show-config
    python scripts/train_grid.py --summarize --markdown docs/LEARNED.md \\
        --json docs/learned/grid.json --figure docs/learned/curves.png
    python scripts/train_grid.py --address ray://head:10001 --out /shared/grid

Bad input (an unknown task or method, a damaged grid file): one line ``error: ...`` and exit
status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_dir, check_output_file, strict_json


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--grid", default="grid", help="grid YAML (default: the bundled grid)")
    p.add_argument("--out", type=Path, default=Path("runs/grid"),
                   help="folder of the cells (default runs/grid)")
    p.add_argument("--tasks", nargs="+", default=None, help="only these tasks")
    p.add_argument("--methods", nargs="+", default=None, help="only these methods")
    p.add_argument("--seeds", nargs="+", type=int_option(0, 10**6), default=None,
                   help="only these seeds (default: each method's seeds)")
    p.add_argument("--workers", type=int_option(0, 4096), default=os.cpu_count() or 1,
                   help="local Ray workers, one CPU each (0: no Ray, one cell at a time)")
    p.add_argument("--address", default=None, help="a Ray cluster to run on")
    p.add_argument("--show-config", action="store_true",
                   help="print the training config of each selected cell (YAML) and stop")
    p.add_argument("--summarize", action="store_true",
                   help="train nothing: the statistics of the finished cells")
    p.add_argument("--leaderboard", type=Path, default=Path("docs/leaderboard/leaderboard.json"),
                   help="the analytical leaderboard JSON the learned rows are compared with")
    p.add_argument("--markdown", type=Path, default=None, help="write the report here")
    p.add_argument("--json", type=Path, default=None, help="write the statistics here")
    p.add_argument("--figure", type=Path, default=None,
                   help="write the learning curves here (PNG)")
    return p.parse_args(argv)


def line(cell: Any, score: dict[str, Any]) -> str:
    rows = "  ".join(f"{name} {row.get('mean_formation_error', float('nan')):.3f} m "
                     f"safe {row.get('safety_rate', float('nan')):.3f}"
                     for name, row in score["rows"].items())
    return (f"{cell.task:26s} {cell.method:9s} seed {cell.seed}: {rows}  "
            f"({score['timesteps']:,} steps, {score['train_wall_s']:.0f}+"
            f"{score['score_wall_s']:.0f} s)")


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from uuv_marl.agents import grid_stats
    from uuv_marl.agents.grid import cell_config, cells, collect, load_grid, run_grid

    grid = load_grid(args.grid)
    todo = cells(grid, args.tasks, args.methods, args.seeds)
    if args.show_config:
        import yaml

        from uuv_marl.agents.config import as_dict

        for cell in todo:
            print(f"# {cell.task} {cell.method} seed {cell.seed}")
            print(yaml.safe_dump(as_dict(cell_config(grid, cell, args.out)), sort_keys=False))
        return 0
    for path, option in ((args.markdown, "--markdown"), (args.json, "--json"),
                         (args.figure, "--figure")):
        if path is not None:
            check_output_file(path, option)
    board = grid_stats.load_leaderboard(args.leaderboard)
    if not args.summarize:
        check_output_dir(args.out, "--out")
        start = time.perf_counter()
        # a cell's budget depends on its method only (the grid's, or the method's set:)
        one_per_method = {c.method: c for c in todo}.values()
        budgets = sorted({cell_config(grid, c, args.out).algorithm.total_timesteps
                          for c in one_per_method})
        print(f"{len(todo)} cells, budget {' / '.join(f'{b:,}' for b in budgets)} timesteps "
              "each, "
              f"{'cluster ' + args.address if args.address else f'{args.workers} workers'}",
              flush=True)
        run_grid(args.grid, todo, args.out, args.workers, args.address,
                 report=lambda c, s: print(line(c, s), flush=True))
        print(f"grid done in {time.perf_counter() - start:.0f} s", flush=True)
    stats = grid_stats.statistics(grid, collect(grid, args.out), board, args.out)
    print(grid_stats.text_table(stats))
    command = "python scripts/train_grid.py " + " ".join(argv if argv is not None
                                                          else sys.argv[1:])
    stats["command"] = command.strip()
    if args.json is not None:
        atomic_write_text(args.json, strict_json(stats))
        print(f"wrote {args.json}")
    if args.figure is not None:
        grid_stats.plot_curves(stats, args.figure)
        print(f"wrote {args.figure}")
    if args.markdown is not None:
        atomic_write_text(args.markdown, grid_stats.markdown(stats))
        print(f"wrote {args.markdown}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
