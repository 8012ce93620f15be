"""scripts/return_check.py: a residual's reward in its own training env against the zero one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.script_helpers import load_script, one_line_error
from uuv_marl.agents.config import load_train_config, with_overrides
from uuv_marl.agents.jax_env import ResidualJaxEnv
from uuv_marl.agents.jax_policy import save_policy
from uuv_marl.agents.runs import write_config

pytest.importorskip("jax")

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path: Path, out_scale: float) -> Path:
    """A run folder of configs/residual_ppo_jax.yaml on a 40-step horizon with a policy whose
    output layer is ``out_scale`` times random weights (0: the zero residual)."""
    cfg = with_overrides(load_train_config(ROOT / "configs" / "residual_ppo_jax.yaml"),
                         env={"config": "challenge_current", "overrides": {"max_cycles": 40}},
                         eval={"after": 0.1}, logging={"run_dir": str(tmp_path)})
    write_config(cfg, tmp_path)
    r = cfg.residual
    env = ResidualJaxEnv(cfg.env_scenario(), r.variant, r.alpha, r.augment, r.action_repeat, 1)
    rng, f, h, d = np.random.default_rng(0), env.obs_size, 8, env.n_dof
    params = {"pi0_w": rng.normal(size=(f, h)), "pi0_b": np.zeros(h),
              "pi1_w": out_scale * rng.normal(size=(h, d)), "pi1_b": np.zeros(d),
              "vf0_w": rng.normal(size=(f, h)), "vf0_b": np.zeros(h),
              "vf1_w": rng.normal(size=(h, 1)), "vf1_b": np.zeros(1),
              "log_std": np.full(d, -1.5)}
    save_policy(tmp_path / "model.npz", params, -np.ones(f), np.ones(f), 0, (h,))
    return tmp_path


def test_a_zero_output_policy_earns_what_the_law_earns(tmp_path: Path) -> None:
    from uuv_marl.agents.jax_policy import load_policy
    from uuv_marl.agents.return_check import decision_rewards

    run = _run(tmp_path, 0.0)
    got = decision_rewards(load_train_config(run / "config.yaml"),
                           load_policy(run / "model.npz"), copies=4, seed=3)
    assert got["trained"] == got["zero"] and got["trained+noise"] == got["zero+noise"]
    assert got["zero"] < 0 and got["zero+noise"] != got["zero"]


def test_a_random_policy_is_measured_against_the_law(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    run = _run(tmp_path, 50.0)  # saturating random residuals: far worse than the law
    out = tmp_path / "check.json"
    assert load_script("return_check").main([str(run), "--copies", "4", "--json",
                                             str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["zero", "trained", "zero+noise",
                                                   "trained+noise"]
    assert "(+0.0 % against zero)" in lines[0] and "-" in lines[1].split("(")[1]
    assert '"reward_per_decision"' in out.read_text()


def test_bad_run_folders_are_one_line_errors(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    main = load_script("return_check").main
    one_line_error(capsys, main, [str(tmp_path)], "run", "config.yaml")
    one_line_error(capsys, main, [str(tmp_path), "--copies", "0"], "--copies")
