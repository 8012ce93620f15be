"""scripts/summarize_runs.py: the last eval.csv row of each run, the training collisions per
1,000 episodes, and a clear error for a run without the training counts."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from uuv_marl.agents.runs import EVAL_FIELDS, write_csv_rows

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "summarize_runs.py"


def _script():
    spec = importlib.util.spec_from_file_location("summarize_runs", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _run(folder: Path, events: int, episodes: int, error: float) -> Path:
    folder.mkdir()
    rows = [dict.fromkeys(EVAL_FIELDS, 1.0) | {"timesteps": t, "mean_formation_error": e,
                                               "train_collision_events": c,
                                               "train_episodes": n}
            for t, e, c, n in ((100, 0.9, 0, 10), (200, error, events, episodes))]
    write_csv_rows(folder / "eval.csv", rows)
    (folder / "baseline.json").write_text(json.dumps({"mean_formation_error": {"mean": 0.5}}))
    return folder


def test_last_row_and_rates(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    mod = _script()
    row = mod.summarize_run(_run(tmp_path / "a", events=6, episodes=2000, error=0.4))
    assert row["timesteps"] == 200 and row["events_per_1k"] == 3.0
    assert row["change_%"] == pytest.approx(-20.0)
    _run(tmp_path / "b", events=0, episodes=1000, error=0.6)
    assert mod.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1].split()[:3] == ["mean", "±", "std"] and "1.50 ± 1.50" in out[-1]


def test_run_without_training_counts_is_named(tmp_path: Path,
                                               capsys: pytest.CaptureFixture) -> None:
    mod = _script()
    old = tmp_path / "old"
    old.mkdir()
    (old / "eval.csv").write_text(",".join(EVAL_FIELDS[:-2]) + "\n" + ",".join(
        ["1"] * (len(EVAL_FIELDS) - 2)) + "\n")
    assert mod.main([str(old)]) == 2
    assert "no training counts" in capsys.readouterr().err


def test_json_names_what_each_run_trained(tmp_path: Path) -> None:
    mod = _script()
    config = (SCRIPT.parents[1] / "configs" / "mappo_challenge.yaml").read_text()
    for name, error in (("s0", 4.0), ("s1", 6.0)):
        (_run(tmp_path / name, events=1, episodes=10, error=error) / "config.yaml").write_text(
            config)
    out = tmp_path / "marl.json"
    assert mod.main([str(tmp_path / "s0"), str(tmp_path / "s1"), "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["runs"][str(tmp_path / "s1")]["trained"] == {
        "scenario": "challenge_current", "trainer": "jax", "variant": None, "alpha": 1.0,
        "critic": "central", "log_std_init": -0.5, "seed": 0}
    assert data["mean"]["error"] == 5.0 and data["std"]["error"] == 1.0
    assert data["command"].endswith(f"--json {out}")
