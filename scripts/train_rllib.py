#!/usr/bin/env python
"""Residual PPO on Ray RLlib from the training YAML: one machine, or a Ray cluster.

The same ``configs/residual_ppo.yaml`` as ``scripts/train_residual.py`` (SB3): the residual
env on top of the paper's law, one policy shared by every vehicle, PPO with the YAML's
hyperparameters mapped to RLlib's (the table is in ``agents/rllib.py``).

Examples:
    python scripts/train_rllib.py --iterations 1                  # local Ray, 2 env runners
    python scripts/train_rllib.py --num-env-runners 6 --num-cpus 8
    RAY_ADDRESS=HEAD_IP:6379 python scripts/train_rllib.py --num-env-runners 64   # cluster

Without ``RAY_ADDRESS`` a local Ray is started; with it, the script joins that cluster
(``ray.init(address="auto")``). Cluster steps: docs/GUIDE.md. Writes into RUN_DIR
(default ``logging.run_dir`` + ``_rllib``): config.yaml (resolved), progress.csv (one row per
iteration) and checkpoint/ (``Algorithm.save_to_path``; restore with
``Algorithm.from_checkpoint``). RUN_DIR is locked for the run (``RUN_DIR/.lock``, the lock of
the other trainers, :class:`uuv_marl.agents.runs.RunLock`): a second trainer on it is refused.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import ray
import torch

from uuv_marl.agents.config import TrainConfig, load_train_config, with_overrides
from uuv_marl.agents.rllib import (
    episode_return,
    init_ray,
    iterations_for,
    ppo_config,
    ppo_settings,
    register_envs,
)
from uuv_marl.agents.runs import RunLock, write_config
from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_dir

FIELDS = ("iteration", "env_steps", "agent_steps", "episodes", "episode_return_mean",
          "return_per_vehicle", "wall_s")


@dataclass
class Args:
    """Command line: the YAML, the iteration budget and the parallelism."""

    config: str
    iterations: int | None
    num_env_runners: int
    num_cpus: int | None
    seed: int | None
    run_dir: str | None


def parse_args(argv: list[str] | None = None) -> Args:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", default="configs/residual_ppo.yaml", help="training YAML")
    p.add_argument("--iterations", type=int_option(1, 10**9), default=None,
                   help="training iterations (default: algorithm.total_timesteps' worth)")
    p.add_argument("--num-env-runners", type=int_option(0, 10**5), default=2,
                   help="RLlib env runners (sampling actors, one CPU each; 0: sample here)")
    p.add_argument("--num-cpus", type=int_option(1, 10**6), default=None,
                   help="CPUs of the local Ray (ignored with RAY_ADDRESS)")
    p.add_argument("--seed", type=int_option(0, 2**32 - 1), default=None,
                   help="override the YAML's seed")
    p.add_argument("--run-dir", default=None,
                   help="output folder (default: logging.run_dir + '_rllib')")
    return Args(**vars(p.parse_args(argv)))


def _count(value: Any) -> int:
    """A step counter of the results: a number, or one number per agent (summed)."""
    return int(sum(value.values()) if isinstance(value, dict) else value or 0)


def progress_row(iteration: int, result: dict[str, Any], n_agents: int, wall: float
                 ) -> dict[str, Any]:
    """One progress.csv row from a ``train()`` result."""
    runners = result.get("env_runners", {})
    ret = episode_return(result)
    return {"iteration": iteration,
            "env_steps": _count(runners.get("num_env_steps_sampled_lifetime")),
            "agent_steps": _count(runners.get("num_agent_steps_sampled_lifetime")),
            "episodes": _count(runners.get("num_episodes_lifetime")),
            "episode_return_mean": ret, "return_per_vehicle": ret / n_agents,
            "wall_s": round(wall, 2)}


def _return_text(row: dict[str, Any]) -> str:
    if math.isnan(row["episode_return_mean"]):
        return "episode return n/a (no episode finished yet)"
    return (f"episode return {row['episode_return_mean']:.2f} "
            f"(per vehicle {row['return_per_vehicle']:.2f})")


def csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(FIELDS))
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = load_train_config(args.config)
    if args.seed is not None:
        cfg = with_overrides(cfg, seed=args.seed)
    given = args.run_dir or cfg.logging.run_dir + "_rllib"
    check_output_dir(given, "--run-dir")  # before Ray starts: the user's path in the error
    run_dir = Path(given).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    # the run-directory lock of the other trainers, before Ray starts: a second trainer on
    # this folder is refused at once instead of interleaving progress.csv and checkpoint/
    with RunLock(run_dir):
        return _train(cfg, args, run_dir)


def _train(cfg: TrainConfig, args: Args, run_dir: Path) -> int:
    """The run of :func:`run` in its created, locked ``run_dir``."""
    write_config(cfg, run_dir)
    n_agents = cfg.scenario().n_vehicles
    iterations = iterations_for(cfg, n_agents) if args.iterations is None else args.iterations
    settings = ppo_settings(cfg, args.num_env_runners)
    if settings.unmapped:
        print(f"not mapped to RLlib (no equivalent): {', '.join(settings.unmapped)}")
    torch.set_num_threads(cfg.torch_threads)  # the learner runs in this process

    where = init_ray(max(args.num_cpus or os.cpu_count() or 1, args.num_env_runners))
    register_envs()
    algo = ppo_config(cfg, args.num_env_runners).build_algo()
    print(f"RLlib PPO on Ray ({where}): {args.num_env_runners} env runners x "
          f"{settings.num_envs_per_env_runner} envs, batch "
          f"{settings.training['train_batch_size_per_learner']} env steps, "
          f"{iterations} iterations")
    start, rows = time.time(), []
    limit = cfg.algorithm.max_wall_minutes
    for it in range(1, iterations + 1):
        row = progress_row(it, algo.train(), n_agents, time.time() - start)
        rows.append(row)
        atomic_write_text(run_dir / "progress.csv", csv_text(rows))
        print(f"iter {it:4d}  env steps {row['env_steps']:8d}  episodes {row['episodes']:5d}  "
              f"{_return_text(row)}  {row['wall_s']:.0f} s", flush=True)
        if limit is not None and time.time() - start > 60.0 * limit:
            print(f"stopping: algorithm.max_wall_minutes = {limit} reached")
            break
    checkpoint = algo.save_to_path(str(run_dir / "checkpoint"))
    algo.stop()
    if where != "existing":
        ray.shutdown()
    print(f"checkpoint: {checkpoint}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
