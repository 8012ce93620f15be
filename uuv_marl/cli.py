"""``uuv-marl <command> [options]``: the programs of ``scripts/`` from the installed package.

Each command is the ``main(argv)`` of one module of :mod:`uuv_marl.scripts` (in a checkout the
folder ``scripts/``, where ``python scripts/<module>.py`` runs the same code); its options are
that program's (``uuv-marl <command> --help``). Exit status: the program's (0 done, 2 bad
input with one line ``error: ...``, see :mod:`uuv_marl.errors`).

    uuv-marl eval                      # the paper's comparisons (scripts/eval_baseline.py)
    uuv-marl benchmark --policy smdo_apf
    uuv-marl train --config residual_ppo_jax
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["COMMANDS", "main"]

#: command -> (module of uuv_marl.scripts, one line of help), in the order ``--help`` lists them
COMMANDS: dict[str, tuple[str, str]] = {
    "eval": ("eval_baseline", "the paper's comparisons: every baseline variant, one table"),
    "benchmark": ("benchmark", "score policies on the benchmark tasks, write a leaderboard"),
    "train": ("train_residual", "train a residual policy (PPO/SAC on SB3, or PPO on JAX)"),
    "grid": ("train_grid", "train and score methods on every task: the learned leaderboard"),
    "eval-residual": ("eval_residual", "a trained residual against its law, held-out seeds"),
    "fleet-sizes": ("eval_fleet_sizes", "one residual model on fleets of 16, 32, 64 vehicles"),
    "error-budget": ("error_budget", "where the formation error comes from"),
    "summarize": ("summarize_runs", "one line per training run"),
    "plot": ("plot_learning_curves", "learning curves of training runs as a PNG"),
    "record": ("record", "one episode of a policy as a GIF or MP4"),
    "train-rllib": ("train_rllib", "residual PPO on Ray RLlib"),
    "bench": ("bench", "throughput against peers measured in the same run"),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"  {name.ljust(width)}  {text}" for name, (_, text) in COMMANDS.items()]
    return ("usage: uuv-marl <command> [options]   (uuv-marl <command> --help)\n\ncommands:\n"
            + "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    """Run ``uuv-marl <command> ...``; unknown commands exit 2 naming the allowed ones."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if args[0] not in COMMANDS:
        print(f"error: command: got {args[0]!r}; allowed: {list(COMMANDS)}", file=sys.stderr)
        return 2
    module, _ = COMMANDS[args[0]]
    program = importlib.import_module(f"uuv_marl.scripts.{module}")
    # argparse names the program after argv[0]: "uuv-marl eval" in usage and help
    saved, sys.argv = sys.argv, [f"uuv-marl {args[0]}", *args[1:]]
    try:
        return int(program.main(args[1:]))
    finally:
        sys.argv = saved


if __name__ == "__main__":
    sys.exit(main())
