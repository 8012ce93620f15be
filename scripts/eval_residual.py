#!/usr/bin/env python
"""Evaluate a trained residual against the pure baseline on the same held-out seeds.

Both policies run as one batch of ``--episodes`` copies (default: the run's eval.episodes,
at least 32) of the run's randomized scenario, with the same seed, so copy i of each sees the
same start and currents. Prints the eval_baseline table for both and the differences.

With several ``--model`` paths (e.g. one per training seed) each is evaluated in turn and a
last line gives the mean ± std over the models of the headline numbers.

Examples:
    python scripts/eval_residual.py --model runs/residual_ppo/seed0/model.zip
    python scripts/eval_residual.py --model runs/residual_ppo/seed*/model.zip
    python scripts/eval_residual.py --model M.zip --config configs/residual_ppo.yaml --json out.json
    python scripts/eval_residual.py --model models/residual_ppo_challenge/model.zip \\
        --set env.overrides.n_vehicles=8 --set "env.overrides.graph={adjacency: ring}" \\
        --set "env.overrides.formation={offsets: ring}" \\
        --set "env.overrides.observation={max_neighbors: 3}" --safety-filter
    python scripts/eval_residual.py --model runs/residual_ppo_jax/seed0/model.npz
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uuv_marl.agents.config import load_train_config, with_settings
from uuv_marl.agents.evaluate import MODEL_FILES, compare, differences, load_model
from uuv_marl.baselines.evaluation import aggregate, format_table
from uuv_marl.errors import ConfigError, ScriptParser, float_option, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_file, strict_json


@dataclass
class Args:
    model: list[Path]
    config: Path | None
    episodes: int | None
    seed: int | None
    json: Path | None
    safety_filter: bool = False
    sensing_radius: float | None = None
    set: list[str] = dataclasses.field(default_factory=list)
    wide: bool = False


def parse_args(argv: list[str] | None = None) -> Args:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", type=Path, nargs="+", required=True,
                   help="model file(s): SB3 .zip or JAX-trainer .npz; load only models you "
                        "trust or made (docs/SECURITY.md)")
    p.add_argument("--config", type=Path, default=None,
                   help="training YAML (default: config.yaml next to each model)")
    p.add_argument("--episodes", type=int_option(32, 10**6), default=None,
                   help="held-out copies (>= 32)")
    p.add_argument("--seed", type=int_option(0, 2**64 - 1), default=None,
                   help="held-out base seed (>= 0)")
    p.add_argument("--json", type=Path, default=None, help="also write the summary here")
    p.add_argument("--safety-filter", action="store_true",
                   help="also evaluate both behind the safety filter (baseline+cbf, "
                        "residual+cbf; baselines/safety.py) on the same copies")
    p.add_argument("--sensing-radius", type=float_option(0.0, 1e4, low_open=True), default=None,
                   help="with --safety-filter: the vehicles see each other within this radius "
                        "(m, >= r_s; default r_s); the learner still sees its trained view")
    p.add_argument("--wide", action="store_true",
                   help="print every score column (default: the main comparisons)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one key of the training config (dotted path, YAML value), "
                        "e.g. a scenario the model was not trained on: "
                        "env.overrides.n_vehicles=8; repeatable")
    args = p.parse_args(argv)
    if args.sensing_radius is not None and not args.safety_filter:
        p.error(f"argument --sensing-radius: got {args.sensing_radius}; allowed: only with "
                "--safety-filter (the filter's range)")
    return Args(**vars(args))


def evaluate_one(path: Path, args: Args) -> dict:
    """Evaluate one model; returns its summary (raises ConfigError on bad input)."""
    # ---- config and model (a model from another config is a clear error)
    cfg = load_train_config(args.config or path.parent / "config.yaml")
    if args.set:
        cfg = with_settings(cfg, args.set)
    settings = cfg.settings(args.episodes, args.seed)
    if settings.episodes < 32:
        raise ConfigError("--episodes", settings.episodes, "at least 32 held-out copies")
    model = load_model(path, cfg)
    # ---- the two rollouts (same copies) and the table
    scores = compare(cfg, model, settings, safety=args.safety_filter,
                     sensing_radius=args.sensing_radius)
    summary = aggregate(scores)
    for name, s in scores.items():
        m = s["mean_formation_error"]
        summary[name]["mean_formation_error"] = {"mean": float(m.mean()), "std": float(m.std()),
                                                 "values": m.tolist()}
    print(f"{path}: {cfg.scenario().name}, {settings.episodes} held-out copies, seed "
          f"{settings.seed}; residual alpha={cfg.residual.alpha}, k={cfg.residual.action_repeat}"
          f", variant {cfg.residual.variant or 'none: from scratch'}")
    print(format_table(summary, wide=args.wide))
    print("residual - baseline:")
    print(differences(summary))
    return summary


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # refused before the first (long) evaluation: a missing model, config or --json place
    for path in args.model:
        if not path.is_file():
            raise ConfigError("--model", str(path), MODEL_FILES)
        cfg_path = args.config or path.parent / "config.yaml"
        if not cfg_path.is_file():
            raise ConfigError("--config", str(cfg_path), "an existing training YAML (default: "
                              "config.yaml next to the model)")
    if args.json is not None:
        check_output_file(args.json, "--json")
    results = {}
    for path in args.model:
        results[str(path)] = evaluate_one(path, args)
    if len(results) > 1:  # ---- over models (training seeds)
        def over(name: str, key: str) -> np.ndarray:
            return np.array([r[name][key]["mean"] for r in results.values()])

        base, res = over("baseline", "mean_formation_error"), over("residual",
                                                                   "mean_formation_error")
        cut = 100 * (1 - res / base)
        print(f"over {len(results)} models: mean formation error residual "
              f"{res.mean():.4f} ± {res.std():.4f} m vs baseline {base.mean():.4f} m; "
              f"reduction {cut.mean():.1f} ± {cut.std():.1f} %; collision events residual "
              f"{over('residual', 'collision_events').mean():.3f} vs baseline "
              f"{over('baseline', 'collision_events').mean():.3f} per episode")
    if args.json is not None:  # strict JSON: a "never" settling time is null + non_finite
        atomic_write_text(args.json, strict_json(results, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
