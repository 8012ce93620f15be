"""Learning from scratch with trainer jax: IPPO and MAPPO (residual.variant null), kept short.

- from scratch the base is zero: a zero action applies no control at all, and any action is
  the whole control τ = τ_max ⊙ clip(a, -1, 1) (α = 1), in training and in evaluation;
- MAPPO's critic reads the content of the PettingZoo env's ``state()`` (Fleet.state) for
  every copy, at the final state of a copy that ended too, normalized by running statistics
  of exactly the states it saw;
- a tiny MAPPO run writes the run directory with the paper's law as its baseline, resumes
  bit for bit, and its saved policy evaluates; the IPPO config trains through the same code;
- config errors name the field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

jax = pytest.importorskip("jax")

from tiny_runs import tiny_jax  # noqa: E402

from uuv_marl import load_config  # noqa: E402
from uuv_marl.agents.config import REFERENCE_VARIANT, load_train_config, with_overrides  # noqa: E402
from uuv_marl.agents.evaluate import base_controller, compare, load_model, score  # noqa: E402
from uuv_marl.agents.jax_env import ResidualJaxEnv  # noqa: E402
from uuv_marl.agents.jax_policy import load_policy  # noqa: E402
from uuv_marl.agents.jax_ppo import mlp  # noqa: E402
from uuv_marl.agents.jax_train import make_learner, train_jax  # noqa: E402
from uuv_marl.agents.runs import read_csv_rows  # noqa: E402
from uuv_marl.baselines.controllers import FormationController, ZeroPolicy  # noqa: E402
from uuv_marl.baselines.evaluation import EvalSettings  # noqa: E402
from uuv_marl.core import backend  # noqa: E402
from uuv_marl.envs import formation_v0  # noqa: E402
from uuv_marl.errors import ArtifactError, ConfigError  # noqa: E402
from uuv_marl.fleet import Fleet  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _numpy_state(state: object) -> object:
    return jax.tree_util.tree_map(np.asarray, state)


def test_from_scratch_the_action_is_the_whole_control() -> None:
    cfg = load_config("challenge_current", max_cycles=12)
    b, n, d = 3, cfg.n_vehicles, cfg.n_dof
    env = ResidualJaxEnv(cfg, None, alpha=1.0, augment=False, action_repeat=4, batch=b,
                         dtype="float64")
    tau_max = np.asarray(env.sim.tau_max_np)
    rng = np.random.default_rng(1)
    with backend.x64(env.xp):
        carry = env.reset(3)
        decide = jax.jit(env.decide)
        carry, _ = decide(carry, np.zeros((b, n, d), np.float32))
        np.testing.assert_array_equal(np.asarray(carry.state.tau), 0.0)  # no law underneath
        np.testing.assert_array_equal(np.asarray(carry.base), 0.0)
        action = rng.uniform(-1.5, 1.5, (b, n, d)).astype(np.float32)
        carry, _ = decide(carry, action)
    applied = np.transpose(np.clip(action.astype(np.float64), -1, 1), (1, 2, 0)) * tau_max[:, None]
    np.testing.assert_array_equal(np.asarray(carry.state.tau), applied)
    assert env.obs_size == Fleet(cfg, 1).layout.size  # nothing appended from scratch
    # evaluation: the zero policy under the learner, the paper's law as the reference
    scratch = load_train_config(CONFIGS / "ippo_challenge.yaml")
    base = base_controller(scratch, cfg)
    assert isinstance(base, ZeroPolicy)
    base.reset(2)
    np.testing.assert_array_equal(base.act(np.ones((2, n, env.obs_size))), 0.0)
    assert REFERENCE_VARIANT == "smdo_apf"


def test_the_central_critic_reads_the_env_state() -> None:
    cfg = load_config("paper_3d", max_cycles=8)  # decision 2 ends every episode
    b, n, d = 3, cfg.n_vehicles, cfg.n_dof
    env = ResidualJaxEnv(cfg, None, 1.0, False, 4, b, "float64", central=True)
    fleet = Fleet(cfg, b)
    assert env.state_size == formation_v0.parallel_env(cfg).state_space.shape[0]
    rng = np.random.default_rng(0)
    with backend.x64(env.xp):
        carry = env.reset(5)
        decide = jax.jit(env.decide)
        for step in range(2):
            carry, out = decide(carry, rng.uniform(-1, 1, (b, n, d)).astype(np.float32))
            fleet.sim_state = _numpy_state(carry.state)
            fleet._refresh()
            np.testing.assert_array_equal(np.asarray(env.global_state(carry)), fleet.state())
            if step == 0:  # no copy ended: the final state is the next state
                np.testing.assert_array_equal(np.asarray(out.final_state), fleet.state())
        assert np.asarray(out.done).all()
        # an ended copy's final state is the state before its reset: the leader at t = 0.08 s
        lp, _, _ = fleet.sim.leader(np, np.full(b, 8 * cfg.dt))
        final = np.asarray(out.final_state)
        np.testing.assert_allclose(final[:, 3 * n * d:3 * n * d + d], lp.T.astype(np.float32),
                                   rtol=1e-6)
        assert not np.array_equal(final, np.asarray(env.global_state(carry)))
    # the PettingZoo env's state() is the first copy of Fleet.state()
    pz = formation_v0.parallel_env(cfg)
    pz.reset(seed=0)
    np.testing.assert_array_equal(pz.state(), pz.fleet.state()[0])


def _tiny(config: str, run_dir: Path, total: int) -> object:
    return tiny_jax(load_train_config(CONFIGS / config), run_dir, total,
                    {"config": "paper_3d", "overrides": {"max_cycles": 60}}, copies=2,
                    n_steps=4, batch_size=16, every=32, episodes=2, after=0.2, net_arch=[16])


def test_tiny_mappo_run_resumes_bit_for_bit(tmp_path: Path) -> None:
    # samples per iteration: 4 decisions x 2 copies x 4 vehicles = 32
    straight = train_jax(_tiny("mappo_paper.yaml", tmp_path / "a", 64))
    srms = np.asarray(straight.state.state_rms)
    assert srms.shape == (3, 3 * 4 * 5 + 2 * 5)
    np.testing.assert_allclose(srms[0], 1e-4 + 2 * 4 * 2)  # 2 iterations x 4 decisions x 2
    assert straight.policy.params["vf0_w"].shape == (70, 16)  # the critic reads the state
    assert straight.policy.params["vf1_w"].shape == (16, 4)  # one value per vehicle
    run = tmp_path / "a"
    assert [int(r["timesteps"]) for r in read_csv_rows(run / "eval.csv")] == [32, 64]
    cfg = _tiny("mappo_paper.yaml", run, 64)
    settings = EvalSettings(episodes=2, seed=cfg.eval.seed, after=0.2, init_noise=1.0,
                            current_sigma=0.1)
    law = score(cfg.run_scenario(), FormationController(cfg.run_scenario(), "smdo_apf"),
                settings)
    import json
    baseline = json.loads((run / "baseline.json").read_text())
    assert baseline["mean_formation_error"]["mean"] == pytest.approx(
        float(law["mean_formation_error"].mean()), rel=1e-12)  # the paper's law
    policy = load_model(run / "model.npz", cfg)
    scores = compare(cfg, policy, settings)
    np.testing.assert_array_equal(scores["baseline"]["iae_formation"], law["iae_formation"])
    assert np.isfinite(scores["residual"]["mean_formation_error"]).all()
    train_jax(_tiny("mappo_paper.yaml", tmp_path / "b", 32))
    resumed = train_jax(_tiny("mappo_paper.yaml", tmp_path / "b", 64), resume=True)
    for key, value in straight.policy.params.items():
        np.testing.assert_array_equal(resumed.policy.params[key], value, err_msg=key)
    np.testing.assert_array_equal(np.asarray(resumed.state.state_rms), srms)


def test_observation_normalization_trains_saves_and_evaluates(tmp_path: Path) -> None:
    """algorithm.normalize_observation: the running statistics of the learner observation
    are updated every decision, saved with the model and applied by its numpy policy (its
    actions those of the JAX network on the normalized rows); resume keeps them."""
    cfg = tiny_jax(load_train_config(CONFIGS / "ippo_paper.yaml"), tmp_path / "a", 64,
                   {"config": "paper_3d", "overrides": {"max_cycles": 60}}, copies=2,
                   n_steps=4, batch_size=16, every=32, episodes=2, after=0.2, net_arch=[16],
                   normalize_observation=True)
    run = train_jax(cfg)
    orms = np.asarray(run.state.obs_rms)
    f = make_learner(cfg).env.obs_size
    assert orms.shape == (3, f)
    np.testing.assert_allclose(orms[0], 1e-4 + 2 * 4 * 2 * 4)  # iterations x decisions x rows
    model = load_policy(tmp_path / "a" / "model.npz")
    np.testing.assert_allclose(model.params["obs_std"], np.sqrt(orms[2] + 1e-8), rtol=1e-6)
    rows = np.random.default_rng(0).normal(0, 20, (5, f)).astype(np.float32)
    scaled = np.clip((rows - orms[1]) / np.sqrt(orms[2] + 1e-8), -10, 10).astype(np.float32)
    want = np.clip(mlp(np, model.params, "pi", scaled), -1, 1)
    np.testing.assert_allclose(model.predict(rows)[0], want, rtol=1e-5, atol=1e-6)
    assert '"normalize_observation": true' in (tmp_path / "a" / "model.json").read_text()
    train_jax(with_overrides(cfg, algorithm={"total_timesteps": 32},
                             logging={"run_dir": str(tmp_path / "b")}))
    resumed = train_jax(with_overrides(cfg, logging={"run_dir": str(tmp_path / "b")}),
                        resume=True)
    np.testing.assert_array_equal(np.asarray(resumed.state.obs_rms), orms)
    with pytest.raises(ConfigError, match="policy mlp"):
        with_overrides(cfg, algorithm={"policy": "deepsets"})
    bad = dict(np.load(tmp_path / "a" / "model.npz"))
    bad["obs_std"] = -bad["obs_std"]
    np.savez(tmp_path / "a" / "model.npz", **bad)
    with pytest.raises(ArtifactError, match="obs_std"):
        load_policy(tmp_path / "a" / "model.npz")


def test_ippo_config_trains_a_local_critic() -> None:
    cfg = _tiny("ippo_paper.yaml", Path("unused"), 32)
    ppo = make_learner(cfg)
    assert ppo.env.from_scratch and not ppo.central
    with backend.x64(ppo.env.xp):
        state = ppo.init()
        assert state.state_rms is None
        before = {k: np.asarray(v) for k, v in state.params.items()}
        state, metrics = ppo.iteration(state)
    assert before["vf0_w"].shape == (ppo.env.obs_size, 16)
    assert np.isfinite(float(metrics["value_loss"]))
    assert not np.array_equal(np.asarray(state.params["pi0_w"]), before["pi0_w"])


@pytest.mark.parametrize(("setting", "field"), [
    ({"residual": {"alpha": 1.5}}, "residual.alpha"),
    ({"residual": {"augment": True}}, "residual.augment"),
    ({"residual": {"variant": "zero"}}, "residual.variant"),
    ({"trainer": "sb3", "jax": {}}, "residual.variant"),
    ({"algorithm": {"critic": "global"}}, "algorithm.critic"),
    ({"algorithm": {"reward": "fleet"}}, "algorithm.reward"),
])
def test_config_errors_name_the_field(setting: dict, field: str) -> None:
    cfg = load_train_config(CONFIGS / "mappo_challenge.yaml")
    with pytest.raises(ConfigError) as info:
        with_overrides(cfg, **setting)
    assert info.value.field == field


def test_the_team_reward_is_the_fleet_mean_of_the_own_rewards() -> None:
    cfg = load_config("challenge_current", max_cycles=12)
    b, n, d = 3, cfg.n_vehicles, cfg.n_dof
    action = np.random.default_rng(2).uniform(-1, 1, (b, n, d)).astype(np.float32)
    rewards = []
    for team in (False, True):
        env = ResidualJaxEnv(cfg, "smdo_apf", 0.5, True, 4, b, "float64", team=team)
        with backend.x64(env.xp):
            carry = env.reset(3)
            _, decision = jax.jit(env.decide)(carry, action)
        rewards.append(np.asarray(decision.reward))  # (B, N)
    own, team_reward = rewards
    assert np.ptp(own, axis=1).min() > 0  # the vehicles' own rewards differ
    np.testing.assert_allclose(team_reward, np.repeat(own.mean(axis=1, keepdims=True), n, 1),
                               rtol=1e-12)
    with pytest.raises(ConfigError, match="team reward runs with trainer jax"):
        with_overrides(load_train_config(CONFIGS / "residual_ppo.yaml"),
                       algorithm={"reward": "team"})


def test_a_central_critic_with_trainer_sb3_is_refused() -> None:
    cfg = load_train_config(CONFIGS / "residual_ppo.yaml")
    with pytest.raises(ConfigError, match="central critic runs with trainer jax") as info:
        with_overrides(cfg, algorithm={"critic": "central"})
    assert info.value.field == "algorithm.critic"


def test_staggered_starts_spread_the_copies_over_the_horizon() -> None:
    """jax.stagger_starts: copy b's first episode starts at step floor(b T / B) rounded down
    to a decision and ends T - that later; the next episodes are whole, so the copies stay
    spread over the horizon."""
    cfg = load_config("challenge_current", max_cycles=12)
    b, n, d = 3, cfg.n_vehicles, cfg.n_dof
    env = ResidualJaxEnv(cfg, "smdo_apf", 0.5, True, 4, b, "float64", stagger=True)
    zero = np.zeros((b, n, d), np.float32)
    ends = []
    with backend.x64(env.xp):
        np.testing.assert_array_equal(np.asarray(env.offsets()), [0, 4, 8])
        carry = env.reset(3)
        np.testing.assert_array_equal(np.asarray(carry.state.steps), [0, 4, 8])
        np.testing.assert_allclose(np.asarray(carry.state.t), [0.0, 4 * cfg.dt, 8 * cfg.dt])
        decide = jax.jit(env.decide)
        for _ in range(6):
            carry, out = decide(carry, zero)
            ends.append(np.asarray(out.truncated).tolist())
    assert [k for k, row in enumerate(ends) if row[0]] == [2, 5]  # whole episodes of 3
    assert [k for k, row in enumerate(ends) if row[1]] == [1, 4]
    assert [k for k, row in enumerate(ends) if row[2]] == [0, 3]
    plain = ResidualJaxEnv(cfg, "smdo_apf", 0.5, True, 4, b, "float64")
    with backend.x64(plain.xp):  # without it every copy starts at step 0
        np.testing.assert_array_equal(np.asarray(plain.reset(3).state.steps), 0)
    with pytest.raises(ConfigError, match="staggered starts are the JAX trainer's"):
        with_overrides(load_train_config(CONFIGS / "residual_ppo.yaml"),
                       jax={"stagger_starts": True})
