#!/usr/bin/env python
"""Score one residual model, unchanged, on fleets of 16, 32 and 64 vehicles, against the law.

The model (a JAX trainer's model.npz with its training config.yaml next to it, or
--model-config) and the law it was trained on (its training config's residual.variant,
or the paper's law for a run from scratch; --law replaces it) run on the same held-out
episodes of each fleet, each also behind the safety filter (``+cbf``): four rows per
fleet. Only a model that reads any number of neighbour slots (``algorithm.policy:
deepsets``, agents/set_policy.py) runs on fleets of another size than its training's; an
MLP model's rows say why they were skipped.

The fleets (:func:`fleet_task`): N = 16 is the registered task Fleet16-v0 itself (16 UUVs on
formation_3d, a 4x4 grid at 1.5 m spacing, a fixed random geometric graph of radius 0.6 and
seed 0 where only vehicle 0 receives the leader, K = N - 1 slots, 32 episodes of 3000 steps,
held-out seed 1408). Any other N is that task with ``n_vehicles: N`` — the square preset
places N vehicles on a ceil(sqrt(N))-column grid at the same 1.5 m spacing (N = 64: 8 x 8;
N = 32: 6 columns, the last row short) — and the graph's radius scaled by sqrt(16 / N), which
keeps the expected degree of a random geometric graph (~ N r^2) near Fleet16's (mean degree
8.75 at N = 16, 11.2 at 32, 11.9 at 64); same seeds, randomization and horizon. The table
gives the mean formation error (m), its change against the law alone (the law+cbf row for
the +cbf rows), the collision events over all episodes and the safety rate (the scores of
scripts/benchmark.py); --json writes every row's metrics atomically. --streamed scores each
sample as it comes instead of recording the episodes (the same scores to rounding), which
lets N = 64 run its 32 episodes in a few GB.

Examples:
    python scripts/eval_fleet_sizes.py --model runs/residual_deepsets/seed0/model.npz
    python scripts/eval_fleet_sizes.py --model M.npz --sizes 16 32 --episodes 8 --horizon 500 \\
        --json results/fleet_sizes.json        # a quick, non-standard run
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from uuv_marl.agents.policy_spec import builder
from uuv_marl.baselines.benchmark import run_task
from uuv_marl.baselines.controllers import FILTER_SUFFIX, VARIANTS
from uuv_marl.errors import ConfigError, ScriptParser, int_option, require, script_main
from uuv_marl.io import atomic_write_text, check_output_file, strict_json
from uuv_marl.tasks import Task, get_task, make_task, shortened

#: the fleet every size is built from, and its size
BASE_TASK, BASE_SIZE = "Fleet16-v0", 16
#: the largest fleet this script builds (the pairwise terms grow as N^2)
MAX_SIZE = 256


def fleet_task(n: int) -> Task:
    """Fleet16-v0 at ``n`` vehicles (module docstring): the task itself for 16, else its
    grid with ``n`` slots and its graph's radius scaled by sqrt(16 / n); not registered."""
    base = get_task(BASE_TASK)
    if n == BASE_SIZE:
        return base
    graph = dict(base.overrides["graph"])
    graph["radius"] = graph["radius"] * math.sqrt(BASE_SIZE / n)
    overrides = dict(base.overrides, n_vehicles=n, graph=graph)
    doc = (f"{BASE_TASK} at {n} vehicles: its {base.overrides['formation']} grid with {n} "
           f"slots, its random geometric graph's radius scaled by sqrt({BASE_SIZE} / {n}) to "
           f"{graph['radius']:.3g} (the same expected degree); the same seeds and horizon")
    return make_task(dataclasses.replace(base, name=f"Fleet{n}", overrides=overrides, doc=doc))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", type=Path, required=True,
                   help="a JAX trainer's model.npz (load only models you trust or made: "
                        "docs/SECURITY.md)")
    p.add_argument("--model-config", type=Path, default=None,
                   help="its training YAML (default: config.yaml next to the model)")
    p.add_argument("--law", default=None, choices=sorted(VARIANTS), metavar="VARIANT",
                   help="the law to compare with (default: the model's base law)")
    p.add_argument("--sizes", nargs="+", type=int_option(2, MAX_SIZE), default=[16, 32, 64],
                   metavar="N", help="fleet sizes (default: 16 32 64)")
    p.add_argument("--episodes", type=int_option(1, 10**6), default=None,
                   help="override every fleet's episode count (a quick, non-standard run)")
    p.add_argument("--horizon", type=int_option(1, 10**9), default=None,
                   help="override every fleet's horizon in steps (a quick, non-standard run)")
    p.add_argument("--streamed", action="store_true",
                   help="score each sample as it comes and record no series: O(B N^2) "
                        "memory whatever the horizon (N = 64 on 32 episodes: the recorded "
                        "rollout needs ~20 GB); the same scores to rounding")
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    return p.parse_args(argv)


def base_law(model: Path, config: Path | None) -> str:
    """The law under the model: its training config's reference variant."""
    from uuv_marl.agents.config import load_train_config, reference_variant

    path = config or model.parent / "config.yaml"
    if not path.is_file():
        raise ConfigError("--model-config", str(path), "an existing training YAML (default: "
                          "config.yaml next to the model)")
    return reference_variant(load_train_config(path))


def table(results: dict[str, dict[str, dict[str, Any]]], names: dict[str, str]) -> str:
    """The printed table: one line per fleet and policy."""
    w = max(len(name) for name in names.values())
    head = (f"{'fleet':6s} {'policy':{w}s} {'formation error [m]':>20s} {'vs law':>8s} "
            f"{'collisions':>10s} {'safety rate':>11s} {'episodes':>8s}")
    lines = [head, "-" * len(head)]
    for fleet, rows in results.items():
        for key, row in rows.items():
            if "skipped" in row:
                lines.append(f"{fleet:6s} {names[key]:{w}s} skipped: {row['skipped']}")
                continue
            law = rows["law" + FILTER_SUFFIX if key.endswith(FILTER_SUFFIX) else "law"]
            err = row["mean_formation_error"]
            ref = law.get("mean_formation_error")
            rel = "" if key.startswith("law") or not ref else f"{100 * (err / ref - 1):+.1f}%"
            events = row["events_per_1000"] * row["episodes"] / 1000
            lines.append(f"{fleet:6s} {names[key]:{w}s} {err:20.3f} {rel:>8s} {events:10.0f} "
                         f"{row['safety_rate']:11.3f} {row['episodes']:8d}")
    return "\n".join(lines)


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.json is not None:
        check_output_file(args.json, "--json")
    model = str(args.model)
    require(model.endswith(".npz"), "--model", model, "a JAX trainer's model.npz")
    law = args.law or base_law(args.model, args.model_config)
    specs = {"law": law, "law" + FILTER_SUFFIX: law + FILTER_SUFFIX,
             "model": model, "model" + FILTER_SUFFIX: model + FILTER_SUFFIX}
    policies = {key: builder(spec, args.model_config) for key, spec in specs.items()}
    names = {"law": law, "law" + FILTER_SUFFIX: law + FILTER_SUFFIX, "model": "model",
             "model" + FILTER_SUFFIX: "model" + FILTER_SUFFIX}
    tasks = {f"N={n}": shortened(fleet_task(n), args.episodes, args.horizon)
             for n in dict.fromkeys(args.sizes)}
    print(f"model {model} against {law}: "
          + ", ".join(f"{fleet} ({t.episodes} episodes x {t.horizon} steps)"
                      for fleet, t in tasks.items()), flush=True)
    start = time.perf_counter()
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for fleet, task in tasks.items():
        results[fleet] = {}
        for key, build in policies.items():
            row = run_task(task, build, streamed=args.streamed)
            results[fleet][key] = row
            done = row.get("skipped") or f"e_p {row['mean_formation_error']:.3f} m"
            print(f"{fleet:6s} {names[key]:14s} {done}", flush=True)
    wall = time.perf_counter() - start
    print(table(results, names))
    print(f"wall time {wall:.1f} s")
    if args.json is not None:
        doc = {"command": "python scripts/eval_fleet_sizes.py " + " ".join(
                   shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)),
               "model": model, "law": law, "policies": specs, "wall_time": wall,
               "scoring": "streamed" if args.streamed else "recorded",
               "fleets": {fleet: {"task": t.name, "config": t.config,
                                  "overrides": dict(t.overrides), "episodes": t.episodes,
                                  "horizon": t.horizon, "seed": t.settings.seed, "doc": t.doc}
                          for fleet, t in tasks.items()},
               "results": results}
        atomic_write_text(args.json, strict_json(doc, indent=1))
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
