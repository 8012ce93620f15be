"""The benchmark (baselines/benchmark.py, scripts/benchmark.py): rows from the evaluation's
scores, determinism, ranking, the policy kinds and the errors on bad input, on reduced tasks."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uuv_marl import metrics
from uuv_marl.agents.policy_spec import builder
from uuv_marl.baselines.benchmark import (
    NotApplicable,
    leaderboard,
    ranked,
    reading_of,
    run_task,
    to_markdown,
    variant_builder,
)
from uuv_marl.baselines.controllers import ZeroPolicy
from uuv_marl.baselines.evaluation import score_policy
from uuv_marl.config import Config
from uuv_marl.errors import ConfigError
from uuv_marl.tasks import METRICS, Task, make_task

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "residual_ppo_challenge" / "model.zip"
TINY = {"episodes": 3, "horizon": 150, "after": 0.5}


def zero_factory(cfg: Config) -> ZeroPolicy:
    """A module:callable policy for the tests: no control at all."""
    return ZeroPolicy(cfg.n_dof)


def no_act_factory(cfg: Config) -> object:
    """A module:callable whose 'policy' has neither reset nor act."""
    return object()


def script() -> Any:
    spec = importlib.util.spec_from_file_location("benchmark_script",
                                                  ROOT / "scripts" / "benchmark.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def strip_wall(rows: dict) -> dict:
    return {k: v for k, v in rows.items() if k != "wall_time"}


def test_row_is_the_evaluations_scores() -> None:
    task = make_task("PaperFormation2D-v0", **TINY)
    row = run_task(task, variant_builder("smdo_apf"))
    cfg, policy = variant_builder("smdo_apf")(task.scenario())
    scores, _ = score_policy(cfg, policy, task.settings)
    assert row["mean_formation_error"] == scores["mean_formation_error"].mean()
    assert row["tv_rate"] == scores["tv_rate"].mean()
    assert row["settling_time"] == np.median(scores["settling_time"])
    safety = metrics.safety_summary(scores["collision_events"], scores["min_distance"])
    assert row["safety_rate"] == safety["safety_rate"]
    assert row["events_per_1000"] == 1000 * scores["collision_events"].mean()
    assert row["episodes"] == 3 and set(METRICS) <= set(row)


def test_same_seeds_same_numbers_and_other_seeds_other_numbers() -> None:
    task = make_task("ChallengeCurrent-v0", **TINY)
    a = run_task(task, variant_builder("ndo_apf"))
    b = run_task(task, variant_builder("ndo_apf"))
    assert strip_wall(a) == strip_wall(b)
    c = run_task(make_task(task, seed=task.settings.seed + 1), variant_builder("ndo_apf"))
    assert c["mean_formation_error"] != a["mean_formation_error"]


def test_filter_variant_runs_with_relative_velocities() -> None:
    task = make_task("PaperFormation2D-v0", **TINY)
    cfg, policy = variant_builder("smdo+cbf")(task.scenario())
    assert cfg.observation.relative_velocity and policy.variant == "smdo+cbf"
    row = run_task(task, variant_builder("smdo+cbf"))
    assert 0 <= row["filter_rate"] <= 1 and row["infeasible_steps"] >= 0
    assert "filter_rate" not in run_task(task, variant_builder("smdo"))


def test_ranked_follows_the_tasks_rank() -> None:
    task = Task("RankCheck", 0, "paper_2d", doc="d",
                rank=("safety_rate", "mean_formation_error"))
    rows = {"a": {"safety_rate": 0.9, "mean_formation_error": 0.1},
            "b": {"safety_rate": 1.0, "mean_formation_error": 2.0},
            "c": {"safety_rate": 1.0, "mean_formation_error": 1.0},
            "d": {"skipped": "why"}}
    assert ranked(task, rows) == ["c", "b", "a"]


def test_script_writes_a_deterministic_leaderboard(tmp_path: Path, capsys: Any) -> None:
    argv = ["--policy", "smdo_apf", "test_benchmark:zero_factory", "--tasks",
            "PaperFormation2D-v0", "Saturation", "--episodes", "2", "--horizon", "100",
            "--out", str(tmp_path / "a")]
    mod = script()
    assert mod.main(argv) == 0
    doc = json.loads((tmp_path / "a" / "leaderboard.json").read_text())
    md = (tmp_path / "a" / "leaderboard.md").read_text()
    assert set(doc["results"]) == {"smdo_apf", "test_benchmark:zero_factory"}
    assert set(doc["results"]["smdo_apf"]) == {"PaperFormation2D-v0", "Saturation-v0"}
    assert "## Saturation-v0" in md and doc["command"].startswith("python scripts/benchmark.py")
    # a reading between the markers survives a rerun; the numbers are the same
    (tmp_path / "a" / "leaderboard.md").write_text(md.replace(
        "<!-- reading -->\n", "<!-- reading -->\nMy reading.\n"))
    assert mod.main(argv) == 0
    again = json.loads((tmp_path / "a" / "leaderboard.json").read_text())
    for p in doc["results"]:
        for t in doc["results"][p]:
            assert strip_wall(again["results"][p][t]) == strip_wall(doc["results"][p][t])
    md2 = (tmp_path / "a" / "leaderboard.md").read_text()
    assert reading_of(md2) == "My reading." and md2.replace("My reading.\n", "") == md
    # no control is worse than the law on the paper scenario
    r = doc["results"]
    assert r["test_benchmark:zero_factory"]["PaperFormation2D-v0"]["mean_formation_error"] > \
        r["smdo_apf"]["PaperFormation2D-v0"]["mean_formation_error"]
    assert "wall time" in capsys.readouterr().out


def test_update_adds_rows_and_keeps_the_others(tmp_path: Path) -> None:
    """--update runs only the given tasks, keeps the earlier rows bit for bit, orders tasks as
    the registry does, names both commands, and refuses another set of policies."""
    common = ["--episodes", "2", "--horizon", "100", "--out", str(tmp_path)]
    mod = script()
    assert mod.main(["--policy", "smdo_apf", "apf", "--tasks", "Saturation"] + common) == 0
    first = json.loads((tmp_path / "leaderboard.json").read_text())
    assert mod.main(["--policy", "apf", "smdo_apf", "--tasks", "PaperFormation2D", "--update"]
                    + common) == 0
    doc = json.loads((tmp_path / "leaderboard.json").read_text())
    assert list(doc["tasks"]) == ["PaperFormation2D-v0", "Saturation-v0"]  # registry order
    for p in ("smdo_apf", "apf"):
        assert doc["results"][p]["Saturation-v0"] == first["results"][p]["Saturation-v0"]
        assert "mean_formation_error" in doc["results"][p]["PaperFormation2D-v0"]
    assert doc["command"] == first["command"] and doc["wall_time"] == first["wall_time"]
    assert [u["tasks"] for u in doc["updates"]] == [["PaperFormation2D-v0"]]
    md = (tmp_path / "leaderboard.md").read_text()
    assert "# then the rows of PaperFormation2D-v0 by:" in md and "--update" in md
    with pytest.raises(ConfigError, match="--policy"):
        mod.run(["--policy", "smdo_apf", "--tasks", "Saturation", "--update"] + common)


def test_single_policy_markdown_has_one_row_per_task() -> None:
    tasks = [make_task("PaperFormation2D-v0", **TINY), make_task("Saturation-v0", **TINY)]
    results = {"smdo_apf": {t.short_id: run_task(t, variant_builder("smdo_apf"))
                            for t in tasks}}
    md = to_markdown(leaderboard(tasks, results, "cmd"), tasks)
    body = [line for line in md.splitlines() if line.startswith("| PaperFormation2D-v0")
            or line.startswith("| Saturation-v0")]
    assert len(body) == 2 and all(line.count("|") == len(METRICS) + 2 for line in body)


@pytest.mark.parametrize("argv, match", [
    (["--policy", "smdo_apf", "--tasks", "NoSuchTask-v0"], "error: task: got 'NoSuchTask-v0'"),
    (["--policy", "smdo_apff"], "error: --policy: got 'smdo_apff'"),
    (["--policy", "missing/model.zip"], "error: --policy: got 'missing/model.zip'"),
    (["--policy", "no_such_module:make"], "error: --policy: got 'no_such_module:make'"),
    (["--policy", "numpy:pi"], "error: --policy: got 'numpy:pi'"),
    (["--policy", "smdo_apf", "--episodes", "0"], "error: argument --episodes"),
    (["--tasks", "Saturation"], "error: the following arguments are required: --policy"),
])
def test_bad_input_is_one_error_line(argv: list[str], match: str, tmp_path: Path,
                                     capsys: Any) -> None:
    try:
        code = script().main(argv + ["--out", str(tmp_path)])
    except SystemExit as stop:  # argparse's errors (ScriptParser: one line, status 2)
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith(match) and err.count("\n") == 1
    assert not (tmp_path / "leaderboard.json").exists()


def test_factory_policy_must_have_reset_and_act() -> None:
    build = builder("test_benchmark:no_act_factory")
    with pytest.raises(ConfigError, match="--policy: got 'test_benchmark:no_act_factory'"):
        build(make_task("PaperFormation2D-v0", **TINY).scenario())


def test_shipped_residual_runs_where_its_spaces_fit() -> None:
    pytest.importorskip("stable_baselines3")
    build = builder(str(MODEL))
    challenge = make_task("ChallengeCurrent-v0", episodes=2, horizon=100, after=0.5)
    row = run_task(challenge, build)
    assert "skipped" not in row and np.isfinite(row["mean_formation_error"])
    skipped = run_task(make_task("PaperFormation2D-v0", **TINY), build)
    assert skipped["skipped"].startswith("its spaces differ from the model's")
    with pytest.raises(NotApplicable):
        build(make_task("PaperFormation3D-v0", **TINY).scenario())
