#!/usr/bin/env python
"""Does a JAX-trained residual earn more than its base law in its own training env?

Runs the run's training env (its scenario, base law, α, action repeat, dtype) for one horizon
on ``--copies`` fresh copies with the zero residual (the law alone) and with the trained
policy's mean action, each also with the policy's exploration noise, and prints the mean
reward per vehicle decision of each and the trained policy's change against the zero residual
(``uuv_marl.agents.return_check``). A residual that loses on the held-out scores but gains
here was trained on something the evaluation does not reward; one that loses here too was
made worse by its optimizer.

Example:
    python scripts/return_check.py runs/grid/MessageLoss30-v0/residual/seed0
    python scripts/return_check.py RUN --copies 128 --seed 7 --json check.json

Bad input (a folder without config.yaml or model.npz, a run of the SB3 trainer): one line
``error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uuv_marl.agents.config import load_train_config
from uuv_marl.agents.jax_policy import load_policy
from uuv_marl.errors import ConfigError, ScriptParser, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_file, strict_json


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a run folder of the JAX trainer (config.yaml, "
                   "model.npz)")
    p.add_argument("--copies", type=int_option(1, 4096), default=64,
                   help="fresh copies of the training env (default 64)")
    p.add_argument("--seed", type=int_option(0, 2**32 - 1), default=0,
                   help="their reset seed and the noise draws' (default 0)")
    p.add_argument("--json", type=Path, help="also write the figures here")
    return p.parse_args(argv)


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = check_output_file(args.json, "--json") if args.json else None
    for name in ("config.yaml", "model.npz"):
        if not (args.run / name).is_file():
            raise ConfigError("run", str(args.run), f"a run folder of the JAX trainer with "
                              f"{name}")
    cfg = load_train_config(args.run / "config.yaml")
    if cfg.trainer != "jax":
        raise ConfigError("run", str(args.run), f"a run of the JAX trainer (trainer: jax); "
                          f"this one is trainer: {cfg.trainer}")
    policy = load_policy(args.run / "model.npz")
    from uuv_marl.agents.return_check import decision_rewards

    rewards = decision_rewards(cfg, policy, args.copies, args.seed)
    zero = rewards["zero"]
    for name, value in rewards.items():
        change = 100 * (value - zero) / abs(zero) if zero else float("nan")
        print(f"{name:14s} reward per decision {value:10.3f}  ({change:+.1f} % against zero)")
    if out is not None:
        atomic_write_text(out, strict_json({"run": str(args.run), "copies": args.copies,
                                            "seed": args.seed, "reward_per_decision": rewards}))
    return 0


def main(argv: list[str] | None = None) -> int:
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
