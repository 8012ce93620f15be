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
    python scripts/benchmark.py --policy smdo_apf ndo_apf --tasks ObstacleField --update \\
        --out docs/leaderboard --markdown docs/LEADERBOARD.md   # add one task's rows
    python scripts/benchmark.py --list
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from uuv_marl.agents.policy_spec import builder, policy_parser
from uuv_marl.baselines.benchmark import (
    FORMATS,
    check_task_memory,
    leaderboard,
    reading_of,
    run_suite,
    to_markdown,
)
from uuv_marl.errors import ArtifactError, ConfigError, int_option, require, script_main
from uuv_marl.io import (
    atomic_write_text,
    check_output_dir,
    check_output_file,
    read_json_file,
    read_text_file,
    strict_json,
)
from uuv_marl.tasks import (
    MIN_HELD_OUT_SEED,
    Task,
    get_task,
    held_out_seeds,
    shortened,
    task_ids,
)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = policy_parser(__doc__, argv, many=True)
    p.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help="task ids (Name-vK or Name; default: every registered task)")
    p.add_argument("--out", type=Path, default=Path("results/benchmark"),
                   help="folder for leaderboard.json (and leaderboard.md)")
    p.add_argument("--markdown", type=Path, default=None,
                   help="write the markdown here instead of OUT/leaderboard.md")
    p.add_argument("--episodes", type=int_option(1, 10**6), default=None,
                   help="override every task's episode count (a quick, non-standard run)")
    p.add_argument("--horizon", type=int_option(1, 10**9), default=None,
                   help="override every task's horizon in steps (a quick, non-standard run; "
                        "the estimation error is then scored over at most the second half)")
    p.add_argument("--update", action="store_true",
                   help="add (or replace) the rows of these tasks in an existing "
                        "OUT/leaderboard.json run with the same policies, keeping its other "
                        "rows; the markdown names the first command and each update")
    p.add_argument("--list", action="store_true", help="list the tasks and exit")
    args = p.parse_args(argv)
    if args.policy is None and not args.list:
        p.error("the following arguments are required: --policy")
    return args


def chosen_tasks(args: argparse.Namespace) -> list[Task]:
    """The tasks to run (``--tasks``, default every registered one) with ``--horizon`` and
    ``--episodes`` applied; ConfigError naming the option (``--episodes`` before
    ``--horizon``; the task id when neither is given) when a task's batch cannot fit in
    memory, and naming ``--episodes`` when that many held-out seeds reach below
    :data:`uuv_marl.tasks.MIN_HELD_OUT_SEED` (seeds training copies may use)."""
    out = []
    for t in (get_task(name) for name in (args.tasks or task_ids())):
        t = shortened(t, horizon=args.horizon)
        episodes = t.episodes if args.episodes is None else args.episodes
        try:  # before the first rollout (and before the seeds of a huge count are drawn)
            check_task_memory(t.scenario(), episodes)
        except ConfigError as err:
            field, value = (("--episodes", episodes) if args.episodes is not None else
                            ("--horizon", args.horizon) if args.horizon is not None else
                            (t.short_id, episodes))
            raise ConfigError(field, value, f"{t.short_id}: {err.field}: {err.allowed}") \
                from None
        if args.episodes is not None:
            _check_seeds(t, episodes)
            t = shortened(t, episodes=episodes)
        out.append(t)
    return out


def _check_seeds(task: Task, episodes: int) -> None:
    """ConfigError naming ``--episodes`` unless the first ``episodes`` held-out seeds of
    ``task`` are all >= :data:`uuv_marl.tasks.MIN_HELD_OUT_SEED`; it says how many are."""
    seeds = held_out_seeds(task.settings.seed, episodes)
    low = next((i for i, s in enumerate(seeds) if s < MIN_HELD_OUT_SEED), None)
    if low is not None:
        raise ConfigError("--episodes", episodes,
                          f"at most {low} for {task.short_id}: the held-out seed of its "
                          f"episode {low + 1} would be {seeds[low]} < {MIN_HELD_OUT_SEED}, a "
                          "seed training copies may use")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _row_ok(row: Any) -> bool:
    """A leaderboard row: ``{"skipped": why}`` or a number for every metric."""
    if not isinstance(row, dict):
        return False
    return isinstance(row.get("skipped"), str) or all(_number(row.get(k)) for k in FORMATS)


def _shape_problem(doc: Any) -> str | None:
    """What makes ``doc`` no leaderboard.json of this script (None: it is one)."""
    if not isinstance(doc, dict):
        return "the top level is not an object"
    for key, kind in (("command", str), ("tasks", dict), ("results", dict)):
        if not isinstance(doc.get(key), kind):
            return f'"{key}" is missing or not a {kind.__name__}'
    if not _number(doc.get("wall_time")):
        return '"wall_time" is missing or not a number'
    for policy, rows in doc["results"].items():
        if not isinstance(rows, dict) or set(rows) != set(doc["tasks"]):
            return f'"results.{policy}" does not hold one row per task of "tasks"'
        bad = [t for t, row in rows.items() if not _row_ok(row)]
        if bad:
            return f'"results.{policy}.{bad[0]}" is not a row of numbers or {{"skipped"}}'
    updates = doc.get("updates", [])
    if not isinstance(updates, list) or not all(
            isinstance(u, dict) and isinstance(u.get("command"), str)
            and isinstance(u.get("tasks"), list) for u in updates):
        return '"updates" is not a list of {"command", "tasks", "wall_time"}'
    return None


def earlier_run(path: Path, policies: list[str]) -> dict[str, Any]:
    """The leaderboard JSON that ``--update`` extends; ConfigError unless it exists, is a
    leaderboard.json of this script (ArtifactError naming what is wrong) and was run with
    exactly ``policies``."""
    if not path.is_file():
        raise ConfigError("--update", str(path), "an existing leaderboard.json in --out")
    what = "a leaderboard.json written by scripts/benchmark.py"
    doc = read_json_file(path, what)
    problem = _shape_problem(doc)
    if problem:
        raise ArtifactError(str(path), f"<{problem}>", what)
    require(sorted(doc["results"]) == sorted(policies), "--policy", " ".join(policies),
            f"the policies of {path}: {' '.join(doc['results'])}")
    return dict(doc)


def updated(previous: dict[str, Any], tasks: list[Task], results: dict[str, dict],
            command: str, wall: float) -> tuple[list[Task], dict[str, Any]]:
    """``previous`` with the rows of ``tasks`` added or replaced: every task in registry
    order, the first run's command and wall time, and this update appended to ``updates``."""
    ran = {t.short_id for t in tasks}
    known = set(previous["tasks"]) | ran
    order = [t for t in task_ids() if t in known]
    require(len(order) == len(known), "--update", sorted(known - set(order)),
            "tasks that are registered (uuv_marl.tasks)")
    every = [get_task(t) for t in order]
    merged = {p: {t.short_id: (results[p] if t.short_id in ran else rows)[t.short_id]
                  for t in every} for p, rows in previous["results"].items()}
    doc = leaderboard(every, merged, previous["command"])
    doc["wall_time"] = previous["wall_time"]
    doc["updates"] = [u for u in previous.get("updates", []) if set(u["tasks"]) - ran] + \
        [{"command": command, "tasks": sorted(ran), "wall_time": wall}]
    return every, doc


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

    previous = earlier_run(out / "leaderboard.json", list(policies)) if args.update else None
    reading = (reading_of(read_text_file(md_path, "a UTF-8 markdown file (its reading is kept)"))
               if md_path.is_file() else "")
    results = run_suite(tasks, policies, report)
    wall, n_ran = time.perf_counter() - start, len(tasks)
    if previous is None:
        doc = leaderboard(tasks, results, command)
        doc["wall_time"] = wall
        shown = doc
    else:
        tasks, doc = updated(previous, tasks, results, command, wall)
        shown = {**doc, "command": "\n".join(
            [doc["command"]] + [f"# then the rows of {', '.join(u['tasks'])} by:\n{u['command']}"
                                for u in doc["updates"]])}
    markdown = to_markdown(shown, tasks, reading)
    out.mkdir(parents=True, exist_ok=True)
    md_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "leaderboard.json", strict_json(doc, indent=1))
    atomic_write_text(md_path, markdown)
    print(markdown)
    print(f"wall time {wall:.1f} s for {len(policies)} policies x {n_ran} tasks; wrote "
          f"{out / 'leaderboard.json'} and {md_path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
