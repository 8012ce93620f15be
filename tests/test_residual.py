"""Residual actions (uuv_marl.residual) and the SB3 adapter (uuv_marl.agents.sb3_adapter).

- a ≡ 0 reproduces the pure baseline (uuv_marl.baselines.rollout) bit for bit, through the
PettingZoo
  wrapper and the vector wrapper (with autoreset), and the applied τ is what the observer reads;
- PettingZoo's parallel_api_test on ResidualParallelEnv (augment on/off, action repeat 1/3);
- the adapter's sub-environments see the vector env's observations and rewards, in order;
- truncation is reported as truncation (TimeLimit.truncated, terminal_observation), not as
  termination; per-copy seeds reach the copies;
- the SuperSuit route runs.
"""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from uuv_marl.agents.sb3_adapter import BatchedVecEnv
from uuv_marl.baselines.controllers import FormationController
from uuv_marl.baselines.rollout import rollout
from uuv_marl.envs.formation_v0 import FormationParallelEnv
from uuv_marl.residual import ResidualParallelEnv, ResidualVectorEnv, residual_action
from uuv_marl.vector import FormationVectorEnv

CONFIG = "challenge_current"
STEPS = 40


def _vector(b: int, augment: bool = True, repeat: int = 1, **kw) -> ResidualVectorEnv:
    vec = FormationVectorEnv(CONFIG, b, max_cycles=STEPS, **kw)
    return ResidualVectorEnv(vec, FormationController(vec.cfg), alpha=0.5, augment=augment,
                             action_repeat=repeat)


def test_residual_action_saturates() -> None:
    base = np.array([0.5, -0.9, 0.0])
    out = residual_action(base, np.array([1.0, -1.0, 3.0]), 0.5)
    np.testing.assert_array_equal(out, [1.0, -1.0, 0.5])  # residual clipped to [-1, 1] too
    np.testing.assert_array_equal(residual_action(base, np.zeros(3), 0.7), base)


@pytest.mark.parametrize("config", [CONFIG, "paper_3d"])
def test_zero_residual_vector_is_baseline_bit_for_bit(config: str) -> None:
    b = 3
    vec = FormationVectorEnv(config, b, max_cycles=STEPS)
    env = ResidualVectorEnv(vec, FormationController(vec.cfg), alpha=0.5, augment=True)
    env.reset(seed=7)
    zero = np.zeros((b, vec.n_agents, vec.cfg.n_dof))
    p, tau = [vec.fleet.p.copy()], []
    for k in range(STEPS):
        _, _, _, trunc, infos = env.step(zero)
        tau.append(vec.fleet.tau.copy())
        if k < STEPS - 1:
            p.append(vec.fleet.p.copy())
    assert trunc.all() and "final_observation" in infos
    ref = rollout(vec.cfg, FormationController(vec.cfg), b, seed=7, steps=STEPS - 1)
    np.testing.assert_array_equal(np.stack(p), ref["p"])
    np.testing.assert_array_equal(np.stack(tau[:-1]), ref["tau"][:-1])  # last: after reset
    # after the autoreset the controller copies restart too: a second episode equals a fresh run
    p2 = [vec.fleet.p.copy()]
    for _ in range(5):
        env.step(zero)
        p2.append(vec.fleet.p.copy())
    fresh = FormationVectorEnv(config, b, max_cycles=STEPS)
    fresh.fleet.reset(seed=7)
    for _ in range(STEPS):  # advance the copies' random streams past episode 1
        fresh.fleet.step(zero)
    fresh.fleet.reset(mask=np.ones(b, bool))
    ctrl = FormationController(vec.cfg)
    ctrl.reset(b)
    q = [fresh.fleet.p.copy()]
    for _ in range(5):
        fresh.fleet.step(ctrl.act(fresh.fleet.observe(np.float64)))
        q.append(fresh.fleet.p.copy())
    np.testing.assert_array_equal(np.stack(p2), np.stack(q))


def test_zero_residual_parallel_is_baseline_bit_for_bit() -> None:
    env = ResidualParallelEnv(FormationParallelEnv(CONFIG, max_cycles=STEPS),
                              FormationController(FormationParallelEnv(CONFIG).cfg), alpha=0.3,
                              augment=True)
    obs, _ = env.reset(seed=11)
    zero = {a: np.zeros(3, np.float32) for a in env.possible_agents}
    p = [env.env.fleet.p.copy()]
    for _ in range(STEPS - 1):
        env.step(zero)
        p.append(env.env.fleet.p.copy())
    ref = rollout(env.env.cfg, FormationController(env.env.cfg), 1, seed=[11], steps=STEPS - 1)
    np.testing.assert_array_equal(np.stack(p), ref["p"])


def test_applied_tau_is_what_the_observer_reads() -> None:
    env = _vector(2)
    env.reset(seed=0)
    residual = np.full((2, 4, 3), 0.8)
    expected = env.core.applied(residual) * env.fleet.tau_max
    obs, *_ = env.step(residual)
    parts = env.fleet.layout.split(env.fleet.observe(np.float64))
    np.testing.assert_array_equal(parts.last_control, expected)  # sat(τ_base + α τ_max a)
    np.testing.assert_array_equal(obs[..., 3:6], expected.astype(np.float32))
    assert not np.array_equal(expected, env.core.base * env.fleet.tau_max)


@pytest.mark.parametrize("augment", [False, True])
@pytest.mark.parametrize("repeat", [1, 3])
def test_parallel_api(augment: bool, repeat: int) -> None:
    base = FormationParallelEnv(CONFIG, max_cycles=20)
    env = ResidualParallelEnv(base, FormationController(base.cfg), alpha=0.5, augment=augment,
                              action_repeat=repeat)
    assert env.observation_space("uuv_0") is env.observation_space("uuv_0")
    extra = 6 if augment else 0
    assert env.observation_space("uuv_0").shape == (base.observation_space("uuv_0").shape[0]
                                                    + extra,)
    parallel_api_test(env, num_cycles=30)


def test_action_repeat_sums_rewards_and_steps_k_times() -> None:
    one, three = _vector(2, repeat=1), _vector(2, repeat=3)
    one.reset(seed=4)
    three.reset(seed=4)
    a = np.random.default_rng(0).uniform(-1, 1, (2, 4, 3))
    total = sum(one.step(a)[1] for _ in range(3))
    _, rew, *_ = three.step(a)
    np.testing.assert_allclose(rew, total, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(one.fleet.p, three.fleet.p)
    assert three.fleet.steps[0] == 3


def test_adapter_matches_vector_env_and_reports_truncation() -> None:
    b, n = 3, 4
    direct, wrapped = _vector(b, repeat=2), _vector(b, repeat=2)
    sb = BatchedVecEnv(wrapped)
    assert sb.num_envs == b * n and sb.observation_space == direct.single_observation_space
    sb.seed(5)
    obs = sb.reset()
    ref, _ = direct.reset(seed=[5 + i * n for i in range(b)])  # copy b seeded by sub-env b·N
    np.testing.assert_array_equal(obs, ref.reshape(b * n, -1))
    rng = np.random.default_rng(1)
    for k in range(STEPS // 2):
        act = rng.uniform(-1, 1, (b, n, 3)).astype(np.float32)
        o2, r2, te, tr, infos = direct.step(act)
        o1, r1, dones, sub = sb.step(act.reshape(b * n, 3))
        np.testing.assert_array_equal(o1, o2.reshape(b * n, -1))
        np.testing.assert_array_equal(r1, r2.reshape(-1).astype(np.float32))
        np.testing.assert_array_equal(dones, np.repeat(te | tr, n))
        if k < STEPS // 2 - 1:
            assert not dones.any() and all(d == {} for d in sub)
    assert dones.all() and tr.all() and not te.any()
    for i, info in enumerate(sub):
        assert info["TimeLimit.truncated"] is True
        np.testing.assert_array_equal(info["terminal_observation"],
                                      infos["final_observation"].reshape(b * n, -1)[i])
        assert info["episode"]["l"] == STEPS // 2
    # the new episode's first observation is returned, not the terminal one
    assert not np.array_equal(o1, infos["final_observation"].reshape(b * n, -1))


def test_termination_is_not_truncation() -> None:
    vec = FormationVectorEnv(CONFIG, 2, max_cycles=STEPS, terminate_on_collision=True,
                             initial={"spread": 0.0, "min_separation": 0.0},
                             formation={"offsets": "square", "scale": 0.1})
    sb = BatchedVecEnv(ResidualVectorEnv(vec, FormationController(vec.cfg), 0.5))
    sb.reset()
    _, _, dones, infos = sb.step(np.zeros((8, 3), np.float32))
    assert dones.all()
    assert all(i["TimeLimit.truncated"] is False and "terminal_observation" in i for i in infos)


def test_per_copy_seeds_reach_the_copies() -> None:
    sb = BatchedVecEnv(_vector(2))
    sb.seed(3)
    a = sb.reset()
    sb.seed(3)
    b = sb.reset()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:4], a[4:])  # copies differ


def test_supersuit_route_runs() -> None:
    """SuperSuit's route: pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1 → SB3 PPO.

    Not the main path: SuperSuit 3.11 cannot seed under gymnasium 1.x (its vector env's reset
    ignores the seed, so runs are not reproducible) and it reports truncation as termination
    (no ``TimeLimit.truncated``, so value bootstrapping at time limits is lost). The main path
    is :class:`uuv_marl.agents.sb3_adapter.BatchedVecEnv` over the batched simulator. This only
    shows the PettingZoo wrapper works with the ecosystem's standard route.
    """
    ss = pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    base = FormationParallelEnv(CONFIG, max_cycles=20)
    env = ResidualParallelEnv(base, FormationController(base.cfg), alpha=0.5, augment=True,
                              action_repeat=2)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")
    # seed=None: PPO(seed=...) calls vec.seed(), which SuperSuit's ConcatVecEnv lacks
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=32, n_epochs=1, device="cpu")
    model.learn(64)
    assert model.num_timesteps >= 64


# ------------------------------------------------------------- behind the safety filter
SERIES = ("p", "e_p", "e_v", "tau", "omega", "omega_hat")


def _paper_run(safety: bool, b: int = 3) -> tuple[ResidualVectorEnv, list[np.ndarray]]:
    """A whole paper_3d episode of a zero residual on the law without its APF (``smdo``,
    which collides once per episode), with or without the filter; positions per step."""
    from uuv_marl.baselines.safety import SafetyFilter

    vec = FormationVectorEnv("paper_3d", b, observation={"relative_velocity": safety})
    env = ResidualVectorEnv(vec, FormationController(vec.cfg, "smdo"), alpha=0.5,
                            augment=True, action_repeat=20,
                            safety=SafetyFilter(vec.cfg) if safety else None)
    env.reset(seed=[1, 2, 3][:b])
    p = [vec.fleet.p.copy()]
    zero = np.zeros((b, vec.n_agents, vec.cfg.n_dof))
    for _ in range(vec.cfg.max_cycles // 20):
        env.step(zero)
        p.append(vec.fleet.p.copy())
    return env, p


def test_zero_residual_behind_filter_is_the_filtered_law_and_counts_training_events() -> None:
    from uuv_marl.metrics import summarize

    plain, _ = _paper_run(safety=False)
    cfg = plain.cfg
    ref = rollout(cfg, FormationController(cfg, "smdo"), 3, seed=[1, 2, 3])
    scored = summarize({k: ref[k] for k in SERIES}, cfg.dt, r_c=cfg.collision_radius,
                       n_spatial=cfg.n_spatial)
    # the training counts agree with the evaluation's scoring of the same episodes
    assert plain.counts == {"collision_events": int(scored["collision_events"].sum()),
                            "episodes": 3, "physics_steps": 3 * cfg.max_cycles}
    assert plain.counts["collision_events"] == 3  # smdo collides once per episode
    safe, p = _paper_run(safety=True)
    # the learner reads the default observation (a model runs with and without the filter)
    assert safe.single_observation_space == plain.single_observation_space
    # a zero residual behind the filter is the law's +cbf variant, to round-off (the filter
    # reads tau_max * clip(tau / tau_max) here, the law's tau there)
    ref = rollout(safe.cfg, FormationController(safe.cfg, "smdo+cbf"), 3, seed=[1, 2, 3],
                  steps=cfg.max_cycles - 20)
    np.testing.assert_allclose(np.stack(p[:-1]), ref["p"][::20], rtol=0, atol=1e-9)
    assert safe.counts["collision_events"] == 0 and safe.counts["episodes"] == 3
