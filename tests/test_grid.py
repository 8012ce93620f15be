"""The learned leaderboard's grid (uuv_marl.agents.grid) and its statistics (grid_stats)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from uuv_marl.agents import grid as grid_mod
from uuv_marl.agents import grid_stats
from uuv_marl.agents.config import as_dict, load_train_config, with_overrides
from uuv_marl.agents.jax_train import train_jax
from uuv_marl.baselines.benchmark import ranked
from uuv_marl.baselines.controllers import variant_names
from uuv_marl.config import to_dict
from uuv_marl.errors import ArtifactError, ConfigError
from uuv_marl.tasks import get_task, held_out_seeds, make_task

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "docs" / "leaderboard" / "leaderboard.json"


def test_every_law_is_the_tasks_top_ranked_analytical_variant_without_the_filter() -> None:
    grid = grid_mod.load_grid()
    board = grid_stats.load_leaderboard(BOARD)
    for task_id, entry in grid.tasks.items():
        rows = {p: r[task_id] for p, r in board["results"].items()
                if p in variant_names() and not p.endswith("+cbf")}
        assert entry.law == ranked(get_task(task_id), rows)[0], task_id


def _write(tmp_path: Path, **changes: object) -> Path:
    data = yaml.safe_load((ROOT / "configs" / "grid.yaml").read_text())
    data.update(changes)
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(("changes", "field"), [
    ({"budget": 0}, "grid.budget"),
    ({"colour": 1}, "grid.colour"),
    ({"tasks": {"NoSuchTask-v0": {"law": "smdo_apf"}}}, "task"),
    ({"tasks": {"Fleet16-v0": {"law": "smdo_apf+cbf"}}}, "grid.tasks.Fleet16-v0.law"),
    ({"tasks": {"Fleet16": {"law": "smdo_apf"}}}, "grid.tasks"),
    ({"methods": {"residual": {"config": "residual_ppo_jax", "seeds": 0, "authority": 2.0}}},
     "grid.methods.residual.seeds"),
    ({"methods": {"residual": {"config": "residual_ppo_jax", "seeds": 1}}},
     "grid.methods.residual.authority"),
])
def test_a_bad_grid_is_refused_naming_the_field(tmp_path: Path, changes: dict,
                                                field: str) -> None:
    with pytest.raises(ConfigError) as err:
        grid_mod.load_grid(_write(tmp_path, **changes))
    assert err.value.field.startswith(field), err.value


def test_cells_come_seed_by_seed_and_restrictions_are_checked() -> None:
    grid = grid_mod.load_grid()
    todo = grid_mod.cells(grid, methods=["residual", "mappo"])
    assert len(todo) == len(grid.tasks) * (5 + 3)
    first_seed_one = next(i for i, c in enumerate(todo) if c.seed == 1)
    assert {c.task for c in todo[:first_seed_one]} == set(grid.tasks)
    assert grid_mod.cells(grid, ["ChallengeCurrent"], ["ippo"], [7]) == [
        grid_mod.Cell("ChallengeCurrent-v0", "ippo", 7)]
    with pytest.raises(ConfigError, match="--methods"):
        grid_mod.cells(grid, methods=["dqn"])
    fewer = dataclasses.replace(grid, tasks={k: v for k, v in grid.tasks.items()
                                             if k != "Fleet16-v0"})
    with pytest.raises(ConfigError, match="--tasks"):
        grid_mod.cells(fewer, tasks=["Fleet16"])


def test_a_cell_trains_on_its_tasks_scenario_with_the_grids_budget(tmp_path: Path) -> None:
    grid = grid_mod.load_grid()
    task = get_task("PaperFormation3D-v0")
    cfg = grid_mod.cell_config(grid, grid_mod.Cell(task.short_id, "residual", 3), tmp_path)
    # + the method's reward override
    want = to_dict(task.scenario(reward={"proximity": 2.0, "termination": 1.0}))
    assert to_dict(cfg.run_scenario()) == want
    assert cfg.residual.variant == "smdo_apf" and cfg.seed == 3
    assert cfg.residual.alpha == pytest.approx(2.0 / 60.0)  # 2 m/s^2 of tau_max = 60
    assert cfg.algorithm.total_timesteps == grid.budget and cfg.algorithm.max_wall_minutes is None
    assert cfg.logging.run_dir == str(tmp_path / task.short_id / "residual" / "seed3")
    validation = held_out_seeds(cfg.eval.seed, cfg.eval.episodes)
    assert not set(validation) & set(task.seeds())
    scratch = grid_mod.cell_config(grid, grid_mod.Cell(task.short_id, "mappo", 0), tmp_path)
    assert scratch.residual.variant is None and scratch.algorithm.critic == "central"
    ablation = grid_mod.Grid(grid.budget, 1, grid.validation, {"mappo_local": grid_mod.Method(
        "mappo_challenge", 1, 4.0, ("algorithm.critic=local",))}, grid.tasks)
    local = grid_mod.cell_config(ablation, grid_mod.Cell(task.short_id, "mappo_local", 0),
                                 tmp_path)
    assert local.algorithm.critic == "local"
    assert grid_mod.digest(local) != grid_mod.digest(scratch)


def test_a_tasks_own_sensing_range_reaches_its_filter_never_its_learner(tmp_path: Path) -> None:
    """HeterogeneousFleet-v1 senses within 3 m for the safety filter: the learner trains on
    the r_s view the scorers give it (policy_spec.model_builder: ``unfiltered``), i.e. on
    v0's scenario, and a run behind the filter sees the task's 3 m."""
    from uuv_marl.agents.evaluate import learner_spaces
    from uuv_marl.residual import unfiltered

    grid = grid_mod.load_grid()
    v1, v0 = get_task("HeterogeneousFleet-v1"), get_task("HeterogeneousFleet-v0")
    cfg = grid_mod.cell_config(grid, grid_mod.Cell(v1.short_id, "residual", 0), tmp_path)
    reward = {"proximity": 2.0, "termination": 1.0}
    assert to_dict(cfg.env_scenario()) == to_dict(v0.scenario(reward=reward))
    scored = learner_spaces(cfg, unfiltered(v1.scenario(reward=reward)))[0]
    assert learner_spaces(cfg, cfg.run_scenario())[0] == scored
    filtered = with_overrides(cfg, trainer="sb3", residual={"safety_filter": True},
                              jax={"stagger_starts": False})
    assert filtered.filter_radius() == 3.0
    assert filtered.env_scenario().observation.sensing_radius == 3.0
    assert filtered.run_scenario().observation.sensing_radius is None


def _tiny_grid(tmp_path: Path) -> Path:
    """A grid of one task and method whose training takes seconds."""
    base = load_train_config("residual_ppo_jax")
    hp = dict(base.algorithm.hyperparameters, n_steps=2, batch_size=32, n_epochs=1)
    tiny = with_overrides(base, algorithm={"copies": 8, "hyperparameters": hp})
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(as_dict(tiny)))
    return _write(tmp_path, budget=64, curve_points=1, validation={"episodes": 2, "seed": 10000},
                  methods={"residual": {"config": str(tmp_path / "tiny.yaml"), "seeds": 2,
                                        "authority": 2.0}},
                  tasks={"ChallengeCurrent-v0": {"law": "sto_apf"}})


@pytest.fixture
def small_tasks(monkeypatch: pytest.MonkeyPatch) -> None:
    """The grid's tasks with 2 held-out episodes of 60 steps (scoring in seconds)."""
    monkeypatch.setattr(grid_mod, "get_task",
                        lambda t: make_task(get_task(t), episodes=2, horizon=60, after=0.1))


def test_the_grid_runs_scores_and_resumes_without_redoing_a_cell(
        tmp_path: Path, small_tasks: None, monkeypatch: pytest.MonkeyPatch) -> None:
    path, out = _tiny_grid(tmp_path), tmp_path / "out"
    grid = grid_mod.load_grid(path)
    todo = grid_mod.cells(grid)
    scores = grid_mod.run_grid(path, todo, out, workers=0)
    assert set(scores) == set(todo)
    for cell, score in scores.items():
        assert set(score["rows"]) == {"residual", "residual+cbf"}
        assert score["rows"]["residual"]["episodes"] == 2
        assert score["digest"] == grid_mod.digest(grid_mod.cell_config(grid, cell, out))
        assert (cell.folder(out) / "model.npz").is_file()
        assert score["machine"] == grid_mod.machine() and "jaxlib" in score["machine"]
    first = grid_mod.read_score(todo[0].folder(out))

    def no_training(*args: object, **kwargs: object) -> None:
        raise AssertionError("a finished cell was trained again")

    monkeypatch.setattr("uuv_marl.agents.jax_train.train_jax", no_training)
    assert grid_mod.run_grid(path, todo, out, workers=0) == scores  # read back
    (todo[0].folder(out) / "score.json").unlink()  # trained, not scored: scored, not trained
    again = grid_mod.run_grid(path, todo[:1], out, workers=0)[todo[0]]
    def timeless(rows: dict) -> dict:
        return {k: {m: v for m, v in r.items() if m != "wall_time"} for k, r in rows.items()}

    assert timeless(again["rows"]) == timeless(first["rows"]) and again["resumed"]
    changed = _write(tmp_path, **{**yaml.safe_load(path.read_text()), "budget": 128})
    with pytest.raises(ArtifactError, match="another --out"):
        grid_mod.run_grid(changed, todo, out, workers=0)
    # a method whose own budget is past the grid's (configs/grid_ablations.yaml's
    # mappo_stagger_40m): a copy of a finished cell without its score trains on, not scored
    data = {**yaml.safe_load(path.read_text()), "budget": 64}
    data["methods"]["longer"] = {**data["methods"]["residual"], "seeds": 1,
                                 "set": ["algorithm.total_timesteps=128"]}
    longer = tmp_path / "longer.yaml"
    longer.write_text(yaml.safe_dump(data))
    cell = grid_mod.Cell(todo[0].task, "longer", 0)
    shutil.copytree(todo[0].folder(out), cell.folder(out))
    (cell.folder(out) / "score.json").unlink()
    monkeypatch.setattr("uuv_marl.agents.jax_train.train_jax", train_jax)
    score = grid_mod.run_grid(longer, [cell], out, workers=0)[cell]
    assert score["resumed"] and score["timesteps"] >= 128 > first["timesteps"]


def test_the_ray_path_runs_every_pending_cell_in_workers(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    import os

    def fake_cell(grid_path: str, cell: grid_mod.Cell, out: str) -> dict:
        """What a worker returns, without training (a local function: Ray ships it by
        value, the test module is not importable in the workers)."""
        import os

        return {"cell": {"task": cell.task, "method": cell.method, "seed": cell.seed},
                "worker": os.getpid()}

    path = _tiny_grid(tmp_path)
    todo = grid_mod.cells(grid_mod.load_grid(path))
    seen: list[grid_mod.Cell] = []
    scores = grid_mod.run_grid(path, todo, tmp_path / "out", workers=1,
                               report=lambda c, s: seen.append(c), remote=fake_cell)
    assert set(scores) == set(todo) == set(seen)
    assert all(s["worker"] != os.getpid() for s in scores.values())  # ran in Ray workers
    assert all(s["cell"]["seed"] == c.seed for c, s in scores.items())


def test_a_ray_task_reads_the_grid_and_runs_its_cell(tmp_path: Path, small_tasks: None) -> None:
    path, out = _tiny_grid(tmp_path), tmp_path / "out"
    cell = grid_mod.cells(grid_mod.load_grid(path))[0]
    score = grid_mod._remote_cell(str(path), cell, str(out))
    assert score["cell"] == {"task": cell.task, "method": cell.method, "seed": cell.seed}
    assert grid_mod.read_score(cell.folder(out)) is not None


def test_a_damaged_score_is_named(tmp_path: Path) -> None:
    (tmp_path / "score.json").write_text("{not json")
    with pytest.raises(ArtifactError, match="score.json"):
        grid_mod.read_score(tmp_path)
    (tmp_path / "score.json").write_text('{"cell": {}}')
    with pytest.raises(ArtifactError, match="digest"):
        grid_mod.read_score(tmp_path)


def test_iqm_is_the_25_percent_trimmed_mean() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    x = np.random.default_rng(1).normal(size=(7, 5))
    assert grid_stats.iqm(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25, axis=None))
    assert grid_stats.iqm(np.array([0.0, 1.0, 2.0, 100.0])) == pytest.approx(1.5)


def test_the_stratified_bootstrap_resamples_runs_within_each_task() -> None:
    x = np.random.default_rng(2).normal(size=(5, 4))
    point, low, high = grid_stats.iqm_interval(x)
    assert low <= point <= high and low < high
    assert grid_stats.iqm_interval(x) == (point, low, high)  # seeded: reproducible
    # runs identical within each task: every replicate is the matrix itself
    same = np.tile(np.array([[0.1, 0.2, 0.3, 0.9]]), (5, 1))
    p, lo, hi = grid_stats.iqm_interval(same)
    assert lo == pytest.approx(p) and hi == pytest.approx(p)
    # one run per task: no interval (not a zero-width one)
    p, lo, hi = grid_stats.iqm_interval(x[:1])
    assert p == pytest.approx(grid_stats.iqm(x[:1])) and np.isnan(lo) and np.isnan(hi)


def test_the_performance_profile_falls_with_tau() -> None:
    x = np.random.default_rng(3).uniform(-0.5, 0.8, size=(5, 6))
    prof = grid_stats.profile(x)
    frac = np.asarray(prof["fraction"])
    assert np.all(np.diff(frac) <= 0) and frac[0] == 1.0 and frac[-1] <= 1.0
    assert np.all(np.asarray(prof["low"]) <= frac + 1e-12)
    assert np.all(frac <= np.asarray(prof["high"]) + 1e-12)


def test_statistics_compare_with_the_tasks_best_entry(tmp_path: Path) -> None:
    grid = grid_mod.Grid(1, 1, grid_mod.Validation(2, 10000), {},
                         {"ChallengeCurrent-v0": grid_mod.TaskEntry("sto_apf")})
    board = grid_stats.load_leaderboard(BOARD)
    law, row = grid_stats.best_law(board, "ChallengeCurrent-v0")
    best = row["mean_formation_error"]
    scores = {grid_mod.Cell("ChallengeCurrent-v0", "residual", s): {
        "rows": {"residual": {"mean_formation_error": best * f, "safety_rate": 1.0,
                              "events_per_1000": 0.0}},
        "train_wall_s": 10.0 * (s + 1), "score_wall_s": 1.0, "commit": "ab" * 20 if s else None,
        **({"machine": "CPU X"} if s == 2 else {})}
        for s, f in enumerate([0.5, 0.6, 0.7])}
    stats = grid_stats.statistics(grid, scores, board)
    runs = stats["runs"]  # where the cells come from and what they cost
    assert runs["commits"] == {"ab" * 20: 2, "unknown": 1}
    assert runs["machines"] == {"CPU X": 1, "not recorded": 2}
    assert runs["train_wall_s"] == {"median": 20.0, "min": 10.0, "max": 30.0, "total": 60.0}
    assert "3 cells, trained at commit `abababababab` (2), `unknown` (1) on CPU X (1), " \
        "not recorded (2)" in grid_stats.markdown(stats)
    entry = stats["tasks"]["ChallengeCurrent-v0"]
    assert entry["best_law"] == law and entry["solved_below"] == pytest.approx(0.85 * best)
    r = entry["rows"]["residual"]
    assert r["iqm_error"] == pytest.approx(0.6 * best) and r["solved"]
    assert stats["aggregate"]["residual"]["iqm_improvement"] == pytest.approx(0.4)
    assert "ChallengeCurrent-v0" in grid_stats.markdown(stats)
    assert "solved" in grid_stats.text_table(stats)


def test_the_script_names_a_bad_option(capsys: pytest.CaptureFixture[str]) -> None:
    from uuv_marl.scripts import train_grid

    assert train_grid.main(["--methods", "dqn", "--summarize"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --methods") and "Traceback" not in err


def test_the_script_shows_a_cells_training_config(capsys: pytest.CaptureFixture[str]) -> None:
    from uuv_marl.scripts import train_grid

    assert train_grid.main(["--tasks", "MessageDelay", "--methods", "mappo", "--seeds", "0",
                            "--show-config"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["env"]["config"] == "comm_delay" and shown["residual"]["variant"] is None
    assert shown["algorithm"]["total_timesteps"] == grid_mod.load_grid().budget


def test_the_script_scores_a_finished_cells_missing_row_without_training_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The training path of the script on a committed MAPPO cell as it was scored before
    learners from scratch were also scored behind the filter (its ``mappo+cbf`` row taken
    out): the row is added again, the same numbers as the committed one, the rest of its
    score stays, nothing is trained."""
    from uuv_marl.io import strict_json
    from uuv_marl.scripts import train_grid

    def no_training(*args: object, **kwargs: object) -> None:
        raise AssertionError("a finished cell was trained again")

    monkeypatch.setattr("uuv_marl.agents.jax_train.train_jax", no_training)
    cell = Path("ChallengeCurrent-v0") / "mappo" / "seed0"
    shutil.copytree(ROOT / "docs" / "learned" / "cells" / cell, tmp_path / cell)
    committed = grid_mod.read_score(tmp_path / cell)
    assert committed is not None and set(committed["rows"]) == {"mappo", "mappo+cbf"}
    before = {k: v for k, v in committed.items() if k != "rows_added"}
    before["rows"] = {"mappo": committed["rows"]["mappo"]}
    (tmp_path / cell / "score.json").write_text(strict_json(before))
    assert train_grid.main(["--tasks", "ChallengeCurrent", "--methods", "mappo",
                            "--seeds", "0", "--workers", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    budget = grid_mod.load_grid().budget
    assert out.startswith(f"1 cells, budget {budget:,} timesteps each, 0 workers\n")
    assert "seed 0: mappo " in out and "mappo+cbf" in out and "grid done" in out
    after = grid_mod.read_score(tmp_path / cell)
    assert after is not None and set(after["rows"]) == {"mappo", "mappo+cbf"}
    assert after["rows"]["mappo"] == before["rows"]["mappo"]
    assert set(after["rows_added"]) == {"mappo+cbf"}
    kept = {k: v for k, v in before.items() if k not in ("rows", "score_wall_s")}
    assert {k: after[k] for k in kept} == kept
    assert after["score_wall_s"] > before["score_wall_s"]
    filtered = after["rows"]["mappo+cbf"]
    assert "filter_rate" in filtered and "filter_rate" not in before["rows"]["mappo"]
    # the same numbers (to the float32 policy's summation order: threads may differ)
    expected = {k: v for k, v in committed["rows"]["mappo+cbf"].items() if k != "wall_time"}
    assert {k: v for k, v in filtered.items() if k != "wall_time"} == pytest.approx(
        expected, rel=1e-6, abs=1e-9)
    # read back now: nothing left to score
    assert grid_mod.missing_rows(after, "mappo") == []


@pytest.mark.parametrize(("grid_file", "cells", "report"), [
    (None, "docs/learned/cells", "docs/LEARNED.md"),
    ("configs/grid_residual_screen.yaml", "docs/results/residual_screen",
     "docs/results/residual_screen/SCREEN.md"),
    ("configs/grid_synchronized.yaml", "docs/results/grid_synchronized/cells",
     "docs/results/grid_synchronized/SYNCHRONIZED.md"),
    ("configs/grid_ablations.yaml", "docs/results/mappo_ablations/cells",
     "docs/results/mappo_ablations/ABLATIONS.md"),
])
def test_docs_learned_is_what_the_committed_cells_give(grid_file: str | None, cells: str,
                                                       report: str) -> None:
    """docs/LEARNED.md (and the residual screen's report) regenerate from their committed
    cells (each cell's score.json, eval.csv and baseline.json) and the analytical
    leaderboard: no quoted number goes stale."""
    grid = grid_mod.load_grid(ROOT / grid_file) if grid_file else grid_mod.load_grid()
    folder = ROOT / cells
    stats = grid_stats.statistics(grid, grid_mod.collect(grid, folder),
                                  grid_stats.load_leaderboard(BOARD), folder)
    text = (ROOT / report).read_text(encoding="utf-8")
    stats["command"] = text.split("`")[1]
    assert grid_stats.markdown(stats) == text
