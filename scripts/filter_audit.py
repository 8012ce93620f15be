#!/usr/bin/env python
"""Trace every collision of a policy behind the safety filter to the assumption that failed.

Runs ``--policy`` (a ``<variant>+cbf``, or a trained residual ``model.zip+cbf`` /
``model.npz+cbf``) on held-out episodes and checks, pair by pair with the true states and
disturbances, the four assumptions of the filter's guarantee (``uuv_marl.baselines.
filter_audit``): entry into the sensing range able to stop, estimation error within the
margin, feasible filter problems, every vehicle in range observed. Prints the braking
bound (the fastest closing speed a pair entering the range can stop from), every contact
event with the assumptions its pair violated (``discrete`` when none did), and the counts.

The scenario is the model's training scenario (``--model-config``, default config.yaml next
to the model; its ``controller.safety`` settings included) randomized as its held-out
evaluation, or ``--config`` for a variant; ``--sensing-radius`` sets the range of the
filter's neighbour slots.

Example (the README's settings for the shipped residual, a seed set of its own):
    python scripts/filter_audit.py --policy models/residual_ppo_challenge/model.zip+cbf \\
        --model-config configs/residual_ppo_cbf.yaml --sensing-radius 2.0 \\
        --episodes 4096 --seed 40000 --json docs/results/filter_audit/shipped_r2.json

Bad input: one line ``error: ...`` and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from uuv_marl.errors import ConfigError, ScriptParser, float_option, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_file, strict_json


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--policy", required=True,
                   help="<variant>+cbf, or a residual model.zip+cbf / model.npz+cbf")
    p.add_argument("--model-config", type=Path, default=None,
                   help="training YAML of a model (default: config.yaml next to it)")
    p.add_argument("--config", default="challenge_current",
                   help="scenario of a variant (default challenge_current)")
    p.add_argument("--task", default=None,
                   help="a registered task (e.g. HeterogeneousFleet-v0): its scenario, "
                        "horizon and held-out episodes (count, seed, randomization) for the "
                        "policy, variant or model; --episodes / --seed replace its own")
    p.add_argument("--episodes", type=int_option(1, 10**6), default=None,
                   help="held-out episodes (default 1024, or the task's)")
    p.add_argument("--seed", type=int_option(0, 2**63), default=None,
                   help="base seed of the held-out episodes (SeedSequence words; default "
                        "40000, or the task's)")
    p.add_argument("--sensing-radius", type=float_option(0.0), default=None,
                   help="range of the filter's neighbour slots (m; default r_s)")
    p.add_argument("--margin", type=float_option(0.0), default=None,
                   help="the filter's margin delta (m/s^2; default: the scenario's "
                        "controller.safety.margin)")
    p.add_argument("--batch", type=int_option(1, 10**5), default=256,
                   help="episodes run at once")
    p.add_argument("--json", type=Path, default=None, help="write the events and counts here")
    return p.parse_args(argv)


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.json is not None:
        check_output_file(args.json, "--json")
    spec = args.policy
    if not spec.endswith("+cbf"):
        raise ConfigError("--policy", spec, "a policy behind the safety filter: <variant>+cbf, "
                          "model.zip+cbf or model.npz+cbf")
    from uuv_marl.agents.policy_spec import builder
    from uuv_marl.baselines.evaluation import scenario, with_relative_velocity
    from uuv_marl.baselines.filter_audit import ASSUMPTIONS, audit
    from uuv_marl.baselines.safety import safety_params
    from uuv_marl.config import load_config
    from uuv_marl.tasks import EvalSettings

    model = spec[:-4]
    episodes = 1024 if args.episodes is None else args.episodes
    seed = 40000 if args.seed is None else args.seed
    if args.task is not None:
        from uuv_marl.tasks import get_task

        task = get_task(args.task)
        base = task.base()
        settings = dataclasses.replace(
            task.settings, **{k: v for k, v in (("episodes", args.episodes),
                                                 ("seed", args.seed)) if v is not None})
        seed = settings.seed
    elif model.endswith((".zip", ".npz")):
        from uuv_marl.agents.config import load_train_config

        train_cfg = load_train_config(args.model_config or Path(model).parent / "config.yaml")
        base, settings = train_cfg.scenario(), train_cfg.settings(episodes, seed)
    else:
        base, settings = load_config(args.config), EvalSettings(episodes, seed)
    cfg = with_relative_velocity(scenario(base, settings))
    if args.sensing_radius is not None:
        cfg = load_config(cfg, observation={"sensing_radius": args.sensing_radius})
    if args.margin is not None:
        safety = dict(cfg.controller.get("safety") or {}, margin=args.margin)
        cfg = load_config(cfg, controller={"safety": safety})
    run_cfg, policy = builder(spec, args.model_config)(cfg)
    params = safety_params(run_cfg.controller.get("safety"))
    start = time.perf_counter()
    report = audit(run_cfg, policy, settings, params, args.batch,
                   progress=lambda done, total: print(f"  {done}/{total} episodes",
                                                      file=sys.stderr, flush=True))
    wall = time.perf_counter() - start
    print(f"{spec} on {run_cfg.name}: {report['episodes']} held-out episodes (seed "
          f"{seed}), sensing range {report['r_sense']:g} m: a pair entering it can stop "
          f"when closing at <= {report['entry_speed']:.2f} m/s; the fastest entry closed at "
          f"{report['fastest_entry']:.2f} m/s, stoppable from {report['r_sense_needed']:.2f} m; "
          f"{wall:.0f} s")
    for e in report["events"]:
        print(f"  event: episode {e['episode']} (seed {e['seed']}) t = {e['time']:.2f} s, pair "
              f"{tuple(e['pair'])}, entered closing at {e['closing_speed']:.2f} m/s, "
              f"estimation error up to {e['estimation_error']:.2f} m/s^2 (margin "
              f"{params.margin:g}); violated: "
              f"{', '.join(e['violated'])}")
    counts = report["counts"]
    print(f"{len(report['events'])} events; " + ", ".join(
        f"{k}: {v}" for k, v in counts.items()) + " (an event may violate several)")
    for k, text in ASSUMPTIONS.items():
        print(f"  {k:9s} {text}")
    if args.json is not None:
        atomic_write_text(args.json, strict_json({
            **report, "policy": spec, "scenario": run_cfg.name, "seed": seed,
            "wall_s": wall, "assumptions": ASSUMPTIONS,
            "command": "python scripts/filter_audit.py " + " ".join(
                argv if argv is not None else sys.argv[1:])}))
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
