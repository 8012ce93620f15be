#!/usr/bin/env python
"""Where the formation error comes from: the law and a trained residual, on held-out seeds.

Examples:
    python scripts/error_budget.py --config configs/residual_ppo_safe.yaml
    python scripts/error_budget.py --config configs/residual_ppo_safe.yaml \\
        --model runs/residual_ppo_safe/seed0/model.zip --episodes 64

Runs the training config's law (``residual.variant`` with its scenario's controller section,
e.g. the feedforward) and, with ``--model``, the residual on top of it (behind the safety
filter when the config trains with it) on the same held-out copies, and prints each one's
error budget (baselines/diagnostics.py): the part of the mean formation error from the
transient, from saturated steps, from steps with the current beyond the observer's gain K,
and the rest, each with the share of vehicle-steps it covers. Bad input: one line
``error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from uuv_marl.agents.config import load_train_config, reference_variant
from uuv_marl.agents.evaluate import load_model, residual_policy
from uuv_marl.baselines.controllers import FILTER_SUFFIX, FormationController, controller_config
from uuv_marl.baselines.diagnostics import error_budget, format_budget
from uuv_marl.baselines.evaluation import score_policy
from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.residual import ResidualPolicy


@dataclass
class Args:
    config: str
    model: str | None
    episodes: int | None
    seed: int | None


def parse_args(argv: list[str] | None = None) -> Args:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", required=True, help="training YAML (its scenario and law)")
    p.add_argument("--model", default=None, help="a residual model.zip trained with --config")
    p.add_argument("--episodes", type=int_option(1, 4096), default=None,
                   help="held-out episodes (default: the config's eval.episodes)")
    p.add_argument("--seed", type=int_option(0, 2**64 - 1), default=None,
                   help="held-out seed (default: the config's eval.seed)")
    return Args(**vars(p.parse_args(argv)))


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = load_train_config(args.config)
    settings = cfg.settings(args.episodes, args.seed)
    env_cfg = cfg.env_scenario()
    variant = reference_variant(cfg) + (FILTER_SUFFIX if cfg.residual.safety_filter else "")
    policies: dict[str, FormationController | ResidualPolicy] = {
        variant: FormationController(env_cfg, variant)}
    if args.model:
        policies["residual" + (FILTER_SUFFIX if cfg.residual.safety_filter else "")] = \
            residual_policy(cfg, load_model(args.model, cfg), env_cfg,
                            safety=cfg.residual.safety_filter)
    observer = controller_config(env_cfg).observer("smdo")
    gain = np.asarray(observer.K)
    budgets, scores = {}, {}
    for name, policy in policies.items():
        sc, series = score_policy(env_cfg, policy, settings)
        scores[name] = float(sc["mean_formation_error"].mean())
        budgets[name] = error_budget(series, env_cfg.dt, env_cfg.vehicle_tau_max, gain,
                                     settings.after, env_cfg.n_spatial)
    print(f"{args.config}: {settings.episodes} held-out episodes (seed {settings.seed}); "
          f"transient = t < {settings.after:g} s, saturated = a spatial |tau| at tau_max "
          f"= {env_cfg.tau_max}, beyond gain = a spatial |omega| > K = {gain}")
    print(format_budget(budgets))
    for name, value in scores.items():
        print(f"  {name}: mean formation error {value:.4f} m (the budget's total)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
