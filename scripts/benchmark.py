#!/usr/bin/env python
"""Score policies on the benchmark suite (uuv_marl.tasks) and write a leaderboard.

Every task (or those given with --tasks) runs as one batch of its held-out episodes; one row
per task with mean formation error, settling time, safety rate, collision events per 1,000
episodes, min separation p5, control effort and chattering (baselines/benchmark.py). Writes
DIR/leaderboard.json and the markdown (DIR/leaderboard.md, or --markdown FILE: a reading
between the <!-- reading --> markers of an existing FILE is kept), atomically, and prints the
markdown.

A --policy is a baseline variant (smdo_apf, ndo_apf+cbf, ...), the path of a trained
residual model .zip (with its training config.yaml next to it, or --model-config), or
module:callable, a factory called with the task's Config that returns a batched policy
(reset(batch, seed=None, mask=None), act(obs (B, N, obs_dim)) -> (B, N, D) in [-1, 1]).

Examples:
    python scripts/benchmark.py --policy smdo_apf
    python scripts/benchmark.py --policy ndo_apf models/residual_ppo_challenge/model.zip \\
        --tasks ChallengeCurrent-v0 PaperFormation2D-v0
    python scripts/benchmark.py --policy my_pkg.policies:make --plugin my_pkg.tasks
    python scripts/benchmark.py --list
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from baselines.benchmark import (
    Builder,
    NotApplicable,
    leaderboard,
    reading_of,
    run_suite,
    to_markdown,
    variant_builder,
)
from baselines.controllers import variant_names
from uuv_marl.config import Config
from uuv_marl.errors import ConfigError, ScriptParser, int_option, script_main
from uuv_marl.io import atomic_write_text, check_output_dir, check_output_file, strict_json
from uuv_marl.plugins import load_plugin
from uuv_marl.tasks import Task, get_task, make_task, task_ids

POLICY_HELP = (f"a variant from {variant_names()}, the path of a residual model .zip, or "
               "module:callable (a factory (cfg) -> batched policy)")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    pre = argparse.ArgumentParser(add_help=False)  # plug-ins first: tasks, variants
    pre.add_argument("--plugin", action="append", default=[])
    for spec in pre.parse_known_args(argv)[0].plugin:
        load_plugin(spec)
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import a plug-in first (registers tasks, variants, kinds)")
    p.add_argument("--policy", nargs="+", default=None, metavar="POLICY", help=POLICY_HELP)
    p.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help="task ids (Name-vK or Name; default: every registered task)")
    p.add_argument("--out", type=Path, default=Path("results/benchmark"),
                   help="folder for leaderboard.json (and leaderboard.md)")
    p.add_argument("--markdown", type=Path, default=None,
                   help="write the markdown here instead of OUT/leaderboard.md")
    p.add_argument("--model-config", type=Path, default=None,
                   help="training YAML of a .zip policy (default: config.yaml next to it)")
    p.add_argument("--episodes", type=int_option(1, 10**6), default=None,
                   help="override every task's episode count (a quick, non-standard run)")
    p.add_argument("--horizon", type=int_option(1, 10**9), default=None,
                   help="override every task's horizon in steps (a quick, non-standard run)")
    p.add_argument("--list", action="store_true", help="list the tasks and exit")
    args = p.parse_args(argv)
    if args.policy is None and not args.list:
        p.error("the following arguments are required: --policy")
    return args


def model_builder(path: Path, config: Path | None) -> Builder:
    """The builder of a trained residual (agents.evaluate): runs a task whose learner spaces
    equal the model's, NotApplicable otherwise."""
    if not path.is_file():
        raise ConfigError("--policy", str(path), "an existing SB3 .zip model file")
    cfg_path = config or path.parent / "config.yaml"
    if not cfg_path.is_file():
        raise ConfigError("--model-config", str(cfg_path), "an existing training YAML "
                          "(default: config.yaml next to the model)")
    from agents.config import load_train_config
    from agents.evaluate import check_spaces, learner_spaces, load_model, residual_policy

    train_cfg = load_train_config(cfg_path)
    model = load_model(path, train_cfg)

    def build(cfg: Config) -> tuple[Config, Any]:
        try:
            check_spaces(model, *learner_spaces(train_cfg, cfg), f"model {path.name}")
        except ConfigError as err:
            raise NotApplicable(f"trained on {train_cfg.scenario().name}; {err}") from None
        return cfg, residual_policy(train_cfg, model, cfg)

    return build


def factory_builder(spec: str) -> Builder:
    """The builder of ``module:callable`` (called with the task's Config)."""
    module_name, _, attr = spec.partition(":")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise ConfigError("--policy", spec, f"an importable module:callable ({err})") from None
    if not callable(factory):
        raise ConfigError("--policy", spec, "module:callable naming a callable")

    def build(cfg: Config) -> tuple[Config, Any]:
        policy = factory(cfg)
        for method in ("reset", "act"):
            if not callable(getattr(policy, method, None)):
                raise ConfigError("--policy", spec, f"a factory whose policy has {method}()")
        return cfg, policy

    return build


def builder(spec: str, model_config: Path | None) -> Builder:
    """A --policy value's builder (ConfigError naming --policy for a bad one)."""
    if spec in variant_names():
        return variant_builder(spec)
    if spec.endswith(".zip"):
        return model_builder(Path(spec), model_config)
    if ":" in spec and all(part.isidentifier() for part in spec.split(":")[0].split(".")):
        return factory_builder(spec)
    raise ConfigError("--policy", spec, POLICY_HELP)


def chosen_tasks(args: argparse.Namespace) -> list[Task]:
    tasks = [get_task(name) for name in (args.tasks or task_ids())]
    changes = {k: v for k, v in (("episodes", args.episodes), ("horizon", args.horizon))
               if v is not None}
    return [make_task(t, **changes) for t in tasks] if changes else tasks


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    tasks = chosen_tasks(args)
    if args.list:
        for t in tasks:
            print(f"{t.id}  ({t.config}, {t.episodes} episodes x {t.horizon} steps)\n"
                  f"    {t.doc}")
        return 0
    out = check_output_dir(args.out, "--out")
    md_path = check_output_file(args.markdown or out / "leaderboard.md", "--markdown")
    policies = {spec: builder(spec, args.model_config) for spec in args.policy}
    command = "python scripts/benchmark.py " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    start = time.perf_counter()

    def report(name: str, task: Task, row: dict) -> None:
        if "skipped" in row:
            print(f"{name:24s} {task.short_id:28s} skipped: {row['skipped']}", flush=True)
            return
        print(f"{name:24s} {task.short_id:28s} e_p {row['mean_formation_error']:.3f} m  "
              f"safe {row['safety_rate']:.3f}  {row['wall_time']:.1f} s", flush=True)

    results = run_suite(tasks, policies, report)
    wall = time.perf_counter() - start
    doc = leaderboard(tasks, results, command)
    doc["wall_time"] = wall
    reading = reading_of(md_path.read_text(encoding="utf-8")) if md_path.is_file() else ""
    markdown = to_markdown(doc, tasks, reading)
    out.mkdir(parents=True, exist_ok=True)
    md_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "leaderboard.json", strict_json(doc, indent=1))
    atomic_write_text(md_path, markdown)
    print(markdown)
    print(f"wall time {wall:.1f} s for {len(policies)} policies x {len(tasks)} tasks; wrote "
          f"{out / 'leaderboard.json'} and {md_path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
