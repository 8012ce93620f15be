#!/usr/bin/env python
"""Train a residual policy on top of the paper's law (PPO, or SAC) from one YAML file.

``trainer: sb3`` (default) trains with Stable-Baselines3 over the batched numpy env;
``trainer: jax`` compiles env, rollout, GAE and PPO update into one JAX program
(configs/residual_ppo_jax.yaml).

Examples:
    python scripts/train_residual.py --config configs/residual_ppo.yaml
    python scripts/train_residual.py --config configs/residual_ppo.yaml --seed 1 \\
        --run-dir runs/residual_ppo/seed1
    python scripts/train_residual.py --config runs/residual_ppo/seed1/config.yaml --resume
    python scripts/train_residual.py --config configs/residual_ppo.yaml --overwrite
    python scripts/train_residual.py --config configs/residual_ppo_jax.yaml --seed 1 \\
        --run-dir runs/residual_ppo_jax/seed1
    python scripts/train_residual.py --config configs/residual_ppo_safe.yaml \\
        --set residual.safety_filter=false \\
        --set residual.sensing_radius=null --run-dir runs/residual_ppo_safe/nofilter0

A non-empty run directory is refused unless --resume (continue it) or --overwrite (replace
the run's files). Bad input: one line ``error: ...`` on stderr and exit status 2.

Writes into ``logging.run_dir``: config.yaml (resolved), scenario.yaml, baseline.json,
eval.csv, tb/ (TensorBoard), checkpoints/latest.zip and the final model.zip (trainer jax:
checkpoints/latest.npz and model.npz + model.json).
Evaluate with ``python scripts/eval_residual.py --model RUN_DIR/model.zip`` (or model.npz).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from typing import Any

from uuv_marl.agents.config import load_train_config, with_overrides, with_settings
from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.io import check_output_dir


@dataclass
class Args:
    """Command line: the YAML, and the few things one changes between runs."""

    config: str
    resume: bool
    overwrite: bool
    seed: int | None
    run_dir: str | None
    total_timesteps: int | None
    set: list[str]


def parse_args(argv: list[str] | None = None) -> Args:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", default="configs/residual_ppo.yaml", help="training YAML")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true",
                      help="continue from RUN_DIR/checkpoints/latest.zip")
    mode.add_argument("--overwrite", action="store_true",
                      help="replace the run in a non-empty RUN_DIR (its run files are removed)")
    p.add_argument("--seed", type=int_option(0, 2**32 - 1), default=None,
                   help="override the YAML's seed")
    p.add_argument("--run-dir", default=None, help="override logging.run_dir")
    p.add_argument("--total-timesteps", type=int_option(1, 10**12), default=None,
                   help="override algorithm.total_timesteps")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (dotted path, YAML value), e.g. "
                        "residual.safety_filter=false; repeatable")
    args = p.parse_args(argv)
    if args.run_dir is not None and not args.run_dir.strip():
        p.error("argument --run-dir: got ''; allowed: a folder path")
    return Args(**vars(args))


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # ---- config: the YAML, then the command-line overrides (validated again)
    cfg = load_train_config(args.config)
    if args.set:
        cfg = with_settings(cfg, args.set)
    if args.seed is not None:
        cfg = with_overrides(cfg, seed=args.seed)
    if args.run_dir is not None:
        cfg = with_overrides(cfg, logging={"run_dir": args.run_dir})
    if args.total_timesteps is not None:
        cfg = with_overrides(cfg, algorithm={"total_timesteps": args.total_timesteps})
    check_output_dir(cfg.logging.run_dir, "logging.run_dir")  # before minutes of training
    if cfg.trainer == "jax" and cfg.jax.devices > 1:  # before JAX starts: one device per core
        flag = f"--xla_force_host_platform_device_count={cfg.jax.devices}"
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()
    # ---- train
    start = time.perf_counter()
    if cfg.trainer == "jax":  # PPO compiled with the env on JAX (agents/jax_train.py)
        from uuv_marl.agents.jax_train import train_jax

        model: Any = train_jax(cfg, resume=args.resume, overwrite=args.overwrite)
        name = "model.npz"
    else:
        from uuv_marl.agents.train import train

        model = train(cfg, resume=args.resume, overwrite=args.overwrite)
        name = "model.zip"
    print(f"trained {cfg.algorithm.name.upper()} ({cfg.trainer}) for {model.num_timesteps} "
          f"steps in {time.perf_counter() - start:.0f} s; model: {cfg.logging.run_dir}/{name}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
