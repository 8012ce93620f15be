"""Residual training (uuv_marl.agents.train / uuv_marl.agents.config / uuv_marl.agents.evaluate)
end to end, kept short.

- a short PPO run trains, checkpoints, saves, reloads and evaluates (and --resume continues);
- the same seed gives the same first updates, bit for bit;
- bad input: a missing or malformed config key, a model from another config, give clear errors.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from uuv_marl.agents.config import as_dict, load_train_config, train_config, with_overrides
from uuv_marl.agents.evaluate import compare, load_model
from uuv_marl.agents.train import make_env, make_model, train
from uuv_marl.baselines.evaluation import EvalSettings
from uuv_marl.errors import ConfigError

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "residual_ppo.yaml"


def _small(run_dir: Path, **algorithm) -> object:
    cfg = load_train_config(CONFIG)
    return with_overrides(
        cfg,
        env={"config": "challenge_current", "overrides": {"max_cycles": 100}},
        algorithm={"total_timesteps": 2048, "copies": 2, "max_wall_minutes": None,
                   "hyperparameters": dict(cfg.algorithm.hyperparameters, n_steps=32,
                                           batch_size=256, n_epochs=2), **algorithm},
        eval={"episodes": 4, "every": 1024, "after": 0.5},
        logging={"run_dir": str(run_dir), "checkpoint_every": 1024, "progress_bar": False,
                 "tensorboard": False})


def test_train_save_reload_evaluate_resume(tmp_path: Path) -> None:
    cfg = _small(tmp_path / "run")
    model = train(cfg)
    run = tmp_path / "run"
    for name in ("model.zip", "config.yaml", "scenario.yaml", "baseline.json", "eval.csv",
                 "checkpoints/latest.zip", "checkpoints/latest.json"):
        assert (run / name).is_file(), name
    assert not list(run.rglob("*.tmp"))  # atomic writes leave no temporaries
    assert len((run / "eval.csv").read_text().splitlines()) >= 3  # header, periodic, final
    # the resolved config reloads to the same config
    assert load_train_config(run / "config.yaml") == cfg
    loaded = load_model(run / "model.zip", cfg)
    obs = np.zeros((3,) + model.observation_space.shape, np.float32)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])
    scores = compare(cfg, loaded, EvalSettings(episodes=4, seed=123, after=0.5))
    assert set(scores) == {"baseline", "residual"}
    assert np.isfinite(scores["residual"]["mean_formation_error"]).all()
    # behind the safety filter: the learner reads the layout it was trained on
    safe = compare(cfg, loaded, EvalSettings(episodes=4, seed=123, after=0.5), safety=True)
    assert set(safe) == {"baseline", "residual", "baseline+cbf", "residual+cbf"}
    np.testing.assert_array_equal(safe["residual"]["iae_formation"],
                                  scores["residual"]["iae_formation"])
    rate = safe["residual+cbf"]["filter_rate"]
    assert np.all((rate >= 0.0) & (rate <= 1.0))
    assert np.all(safe["residual+cbf"]["infeasible_steps"] >= 0)
    # --resume continues from the checkpoint up to a larger budget
    more = with_overrides(cfg, algorithm={"total_timesteps": 3072})
    resumed = train(more, resume=True)
    assert resumed.num_timesteps >= 3072


def test_training_behind_the_filter_counts_events_and_resumes(tmp_path: Path) -> None:
    import json

    from uuv_marl.agents.runs import read_csv_rows

    cfg = _small(tmp_path / "safe")
    cfg = with_overrides(cfg, residual=dict(as_dict(cfg)["residual"], safety_filter=True,
                                            sensing_radius=2.0))
    env = make_env(cfg)
    vec = env.venv.env  # VecNormalize -> BatchedVecEnv -> ResidualVectorEnv
    assert vec.safety is not None and vec.cfg.observation.relative_velocity
    assert env.observation_space == make_env(_small(tmp_path / "x")).observation_space
    train(cfg)
    run = tmp_path / "safe"
    rows = read_csv_rows(run / "eval.csv")
    state = json.loads((run / "checkpoints" / "latest.json").read_text())
    # cumulative, never decreasing, and the checkpoint holds the last count
    episodes = [int(r["train_episodes"]) for r in rows]
    assert episodes == sorted(episodes) and episodes[-1] == state["train_episodes"] > 0
    # copy-steps: decisions per vehicle x repeat (max_cycles is a multiple of the repeat)
    n = vec.n_agents
    assert state["train_physics_steps"] == state["timesteps"] // n * cfg.residual.action_repeat
    assert state["train_episodes"] == state["train_physics_steps"] // 100
    scenario = yaml.safe_load((run / "scenario.yaml").read_text())
    assert scenario["observation"]["sensing_radius"] == 2.0
    # a resumed run counts on from its checkpoint
    more = with_overrides(cfg, algorithm={"total_timesteps": 3072})
    train(more, resume=True)
    again = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert again["train_episodes"] > state["train_episodes"]
    # sensing radius below r_s: the training key is named
    with pytest.raises(ConfigError, match="residual.sensing_radius"):
        with_overrides(cfg, residual=dict(as_dict(cfg)["residual"], sensing_radius=0.1))


def test_same_seed_same_first_updates(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch.set_num_threads(1)
    cfg = _small(tmp_path / "x", total_timesteps=512)
    scratch = tmp_path / "tmp"  # SB3's default logger would leave <tmp>/SB3-<date> folders
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))

    def params() -> list[torch.Tensor]:
        env = make_env(cfg)
        model = make_model(cfg, env, None)
        model.learn(512)
        return [p.detach().clone() for p in model.policy.parameters()]

    a, b = params(), params()
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    c = make_model(with_overrides(cfg, seed=cfg.seed + 1), make_env(cfg), None)
    c.learn(512)
    assert not all(torch.equal(x, y) for x, y in zip(a, c.policy.parameters(), strict=True))
    assert list(scratch.glob("SB3-*")) == []  # no logger folder without TensorBoard


def _data() -> dict:
    return yaml.safe_load(CONFIG.read_text())


def test_missing_key_names_it() -> None:
    data = _data()
    del data["residual"]["alpha"]
    with pytest.raises(ConfigError, match=r"config\.residual\.alpha.*required"):
        train_config(data)
    data = _data()
    del data["algorithm"]
    with pytest.raises(ConfigError, match=r"config\.algorithm"):
        train_config(data)


@pytest.mark.parametrize("section,key,value,field", [
    ("residual", "alpha", "big", "config.residual.alpha"),
    ("residual", "alpha", -0.1, "residual.alpha"),
    ("algorithm", "name", "dqn", "algorithm.name"),
    ("algorithm", "copies", 1.5, "config.algorithm.copies"),
    ("algorithm", "hyperparameters", {"learnin_rate": 1e-3},
     "algorithm.hyperparameters.learnin_rate"),
    ("residual", "variant", "pid", "residual.variant"),
    ("eval", "unknown", 1, "config.eval.unknown"),
    ("env", "config", "no_such_scenario", "config"),
    ("residual", "sensing_radius", 2.0, "residual.sensing_radius"),  # without the filter
])
def test_malformed_key_names_it(section: str, key: str, value: object, field: str) -> None:
    data = _data()
    data[section][key] = value
    with pytest.raises(ConfigError) as err:
        train_config(data)
    assert err.value.field.startswith(field) or field in str(err.value)


def test_model_from_another_config_is_a_clear_error(tmp_path: Path) -> None:
    cfg = _small(tmp_path / "run")
    model = make_model(cfg, make_env(cfg), None)
    path = tmp_path / "m.zip"
    model.save(path)
    other = with_overrides(cfg, residual=dict(as_dict(cfg)["residual"], augment=False))
    with pytest.raises(ConfigError, match="observation space.*another config"):
        load_model(path, other)
    with pytest.raises(ConfigError, match="--model"):
        load_model(tmp_path / "missing.zip", cfg)


def test_eval_script_reports_mismatch(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "eval_residual", CONFIG.parents[1] / "scripts" / "eval_residual.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses in the script resolve their module
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    cfg = _small(tmp_path / "run")
    model = make_model(cfg, make_env(cfg), None)
    model.save(tmp_path / "m.zip")
    other = dict(as_dict(cfg), env={"config": "paper_3d", "overrides": {}})
    (tmp_path / "other.yaml").write_text(yaml.safe_dump(other))
    rc = mod.main(["--model", str(tmp_path / "m.zip"), "--config", str(tmp_path / "other.yaml"),
                   "--episodes", "32"])
    assert rc == 2
    assert "another config" in capsys.readouterr().err


def test_settings_override_dotted_keys_and_name_bad_ones() -> None:
    from uuv_marl.agents.config import with_settings

    cfg = load_train_config(CONFIG)
    out = with_settings(cfg, ["residual.alpha=0.25", "env.overrides.n_vehicles=8",
                              "env.overrides.graph={adjacency: ring}",
                              "env.overrides.formation={offsets: ring}",
                              "env.overrides.observation={max_neighbors: 3}"])
    assert out.residual.alpha == 0.25 and out.scenario().n_vehicles == 8
    assert out.scenario().observation.max_neighbors == 3
    for bad, field in (("residual.alpha", "--set"), ("residual.alpha.x=1", "--set"),
                       ("residual.alpha=-1", "residual.alpha"),
                       ("residual.nope=1", "config.residual.nope")):
        with pytest.raises(ConfigError) as err:
            with_settings(cfg, [bad])
        assert err.value.field.startswith(field), (bad, err.value.field)


def test_settings_read_numbers_and_words_as_the_config_files_do() -> None:
    # YAML 1.1 (PyYAML) reads 1e-3 as a string, 010 as 8 and yes as True
    from uuv_marl.agents.config import with_settings

    cfg = load_train_config(CONFIG)
    out = with_settings(cfg, ["algorithm.hyperparameters.learning_rate=1e-3",
                              "algorithm.copies=08"])
    assert out.algorithm.hyperparameters["learning_rate"] == 1e-3
    assert out.algorithm.copies == 8
    with pytest.raises(ConfigError) as err:
        with_settings(cfg, ["residual.safety_filter=yes"])  # a word, not a boolean
    assert err.value.field.endswith("residual.safety_filter") and err.value.value == "yes"
