#!/usr/bin/env python
"""Reproduce the paper's comparisons: every baseline variant on a scenario, one table.

With no arguments: the paper's 3-D scenario (configs/paper_3d.yaml), all variants, one
deterministic episode, the table printed, results and figures written to results/paper_3d/.

Examples:
    python scripts/eval_baseline.py
    python scripts/eval_baseline.py --config paper_2d
    python scripts/eval_baseline.py --episodes 32 --variants smdo_apf ndo_apf apf
    python scripts/eval_baseline.py --config configs/challenge_current.yaml --out /tmp/ch
    python scripts/eval_baseline.py --episodes 1024 --backend jax        # streamed, compiled
    python scripts/eval_baseline.py --plugin docs/examples/eso_observer.py --variants eso_apf
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from pathlib import Path

from tqdm import tqdm

from uuv_marl.baselines import figures
from uuv_marl.baselines.controllers import FILTER_SUFFIX, variant_names
from uuv_marl.baselines.evaluation import (
    COLUMNS,
    DEFAULT_VARIANTS,
    EvalSettings,
    aggregate,
    check_series_memory,
    evaluate,
    evaluate_streamed,
    format_table,
    scenario,
)
from uuv_marl.config import check_memory, load_config, to_dict
from uuv_marl.errors import ConfigError, ScriptParser, float_option, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_dir, csv_value, strict_json
from uuv_marl.metrics import SAFETY_KEYS
from uuv_marl.plugins import load_plugins_of


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    load_plugins_of(argv)  # first: they may register variants that --variants then accepts
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import a plug-in first (a module name or a .py file that registers "
                        "components, e.g. docs/examples/eso_observer.py); repeatable")
    p.add_argument("--config", default="paper_3d", help="bundled config name or YAML path")
    p.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS),
                   choices=variant_names(), metavar="VARIANT",
                   help=f"variants to run (default: the six without the safety filter). "
                        f"Choices: {variant_names()}")
    p.add_argument("--episodes", "--seeds", type=int_option(1, 10**6), default=1,
                   dest="episodes",
                   help="copies run as one batch; >1 randomizes initial state and currents")
    p.add_argument("--seed", type=int_option(0, 2**64 - 1), default=0,
                   help="base seed of the batch (>= 0)")
    p.add_argument("--init-noise", type=float_option(0.0, 1e4), default=1.0,
                   help="std of initial position noise with --episodes > 1 (m)")
    p.add_argument("--current-sigma", type=float_option(0.0, 1e4), default=0.1,
                   help="std of the added Gauss-Markov current with --episodes > 1 (m/s^2)")
    p.add_argument("--band", type=float_option(0.0, 1e6, low_open=True), default=1.0,
                   help="settling band on e_p (m, > 0)")
    p.add_argument("--after", type=float_option(0.0, 1e9), default=5.0,
                   help="estimation error is scored after this time (s)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default results/<config name>)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--wide", action="store_true",
                   help="print every score column (the default table holds the paper's "
                        "comparisons; results.csv and results.json always hold everything)")
    p.add_argument("--backend", choices=("numpy", "jax", "torch"), default=None,
                   help="score on the compiled closed loop on this backend, streaming the "
                        "scores instead of recording the series (memory O(copies) whatever "
                        "the length; the figures re-run copy 0 alone in numpy). Default: the "
                        "recorded numpy rollout")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="precision of --backend (default float64)")
    p.add_argument("--sensing-radius", type=float_option(0.0, 1e4, low_open=True), default=None,
                   help="observation.sensing_radius (m, >= r_s): how far the vehicles see each "
                        "other (the +cbf variants' filter; the APF acts within r_s only)")
    p.add_argument("--feedforward", action="store_true",
                   help="turn on the leader-acceleration feedforward (an option beyond the paper)")
    args = p.parse_args(argv)
    if args.dtype != "float64" and args.backend is None:
        p.error(f"argument --dtype: got {args.dtype}; allowed: float64 without --backend "
                "(the recorded rollout is float64)")
    if len(set(args.variants)) != len(args.variants):
        p.error(f"argument --variants: got {args.variants}; allowed: each variant once")
    if args.sensing_radius is not None and not any(v.endswith(FILTER_SUFFIX)
                                                   for v in args.variants):
        p.error(f"argument --sensing-radius: got {args.sensing_radius}; allowed: only with a "
                f"'{FILTER_SUFFIX}' variant (the safety filter's range; the other variants' "
                "APF acts within r_s whatever the sensing radius)")
    return args


def write_results(out: Path, summary: dict, meta: dict) -> None:
    """results.json (everything, strict JSON) and results.csv (means and stds, then the
    fleet-level safety figures), atomically.

    A non-finite score (a settling time of "never" is inf) is null in results.json, with its
    path and meaning under ``non_finite``; results.csv spells it inf / -inf / nan, the tokens
    float(), numpy and pandas read back.
    """
    atomic_write_text(out / "results.json", strict_json({"meta": meta, "results": summary},
                                                        indent=2))
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["variant"] + [f"{k}_{stat}" for k, *_ in COLUMNS for stat in ("mean", "std")]
                    + list(SAFETY_KEYS))
    for variant, s in summary.items():
        row = [variant]
        for key, *_ in COLUMNS:
            row += [csv_value(s[key]["mean"]), csv_value(s[key]["std"])] if key in s else ["", ""]
        row += [csv_value(s[key]["value"]) if key in s else "" for key in SAFETY_KEYS]
        writer.writerow(row)
    atomic_write_text(out / "results.csv", buf.getvalue())


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    cfg = load_config(args.config)
    if args.feedforward:
        cfg = load_config(cfg, controller=dict(cfg.controller, feedforward=True))
    if args.sensing_radius is not None:
        cfg = load_config(cfg, observation={"sensing_radius": args.sensing_radius})
    # everything that can be refused is refused before the rollouts
    out = check_output_dir(args.out or Path("results") / cfg.name, "--out")
    duration = cfg.max_cycles * cfg.dt
    if args.after >= duration:
        raise ConfigError("--after", args.after, f"a time before the end of the episode, "
                          f"{duration:g} s (max_cycles x dt)")
    check_memory(cfg, args.episodes * len(args.variants))  # all variants run as one batch
    if args.backend is None:
        try:
            check_series_memory(scenario(cfg, EvalSettings(episodes=args.episodes)),
                                args.episodes, len(args.variants))
        except ConfigError as err:
            raise ConfigError("--episodes", err.value, err.allowed) from None
    settings = EvalSettings(episodes=args.episodes, seed=args.seed, init_noise=args.init_noise,
                            current_sigma=args.current_sigma, band=args.band, after=args.after)
    with tqdm(total=cfg.max_cycles + 1, desc="rollouts", unit="step", disable=None,
              leave=False) as bar:
        if args.backend is None:
            scores, traces = evaluate(cfg, args.variants, settings, progress=bar)
        else:
            scores, traces = evaluate_streamed(cfg, args.variants, settings, args.backend,
                                               args.dtype, traces=not args.no_figures,
                                               progress=bar)
    summary = aggregate(scores)
    meta = {"config": to_dict(cfg), "settings": vars(settings) if hasattr(settings, "__dict__")
            else {}, "variants": list(args.variants), "argv": sys.argv[1:],
            "engine": {"backend": args.backend or "numpy-recorded", "dtype": args.dtype}}
    write_results(out, summary, meta)
    paths = [] if args.no_figures else figures.write_all(traces, cfg, out)
    episodes = f"{args.episodes} episodes (mean ± std)" if args.episodes > 1 else "1 episode"
    engine = ("recorded numpy rollout" if args.backend is None else
              f"streamed closed loop on {args.backend} {args.dtype}")
    print(f"{cfg.name}: {cfg.n_vehicles} UUVs, {cfg.dim}-D, {cfg.max_cycles} steps of "
          f"{cfg.dt} s, {episodes},\n{engine}; settling band {args.band} m, estimation error "
          f"after {args.after} s")
    print(format_table(summary, wide=args.wide))
    print(f"wrote {out / 'results.json'}, {out / 'results.csv'}"
          + "".join(f", {p.name}" for p in paths))
    print(f"total wall time {time.perf_counter() - start:.2f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
