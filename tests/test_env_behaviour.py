"""Behaviour of the formation_v0 ParallelEnv: bad actions, episode life cycle, clipping,
seeding, collisions, what each vehicle observes, and the global state."""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import formation_v0
from uuv_marl.fleet import INFO_KEYS

RANDOM_DISTURBANCE_3D = [
    {"kind": "paper"},
    {"kind": "gauss_markov", "sigma": 0.3, "tau_c": 1.0, "per_vehicle": True},
    {"kind": "waves", "amplitude": 0.2, "per_vehicle": True},
    {"kind": "constant", "value": [0.1, 0.0, -0.1, 0.0, 0.05]},
]


def _zeros(env) -> dict[str, np.ndarray]:
    return {a: np.zeros(env.action_space(a).shape, dtype=np.float32) for a in env.agents}


def _env(config: str = "paper_3d", seed: int = 0, **overrides):
    env = formation_v0.parallel_env(config, **overrides)
    env.reset(seed=seed)
    return env


# --------------------------------------------------------------------------------------------
# bad actions
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.zeros(4), np.zeros(6), np.zeros((5, 1)), np.zeros((1, 5)),
                                 0.0, [0.1, 0.2]])
def test_wrong_shape_names_the_agent(bad) -> None:
    env = _env()
    actions = _zeros(env)
    actions["uuv_2"] = bad
    with pytest.raises(ValueError, match="uuv_2"):
        env.step(actions)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("agent", ["uuv_0", "uuv_3"])
def test_non_finite_action_names_the_agent(value: float, agent: str) -> None:
    env = _env()
    actions = _zeros(env)
    actions[agent] = np.array([0.0, 0.1, value, 0.0, 0.0], dtype=np.float32)
    with pytest.raises(ValueError, match=agent):
        env.step(actions)


def test_unknown_and_missing_agents_are_named() -> None:
    env = _env()
    actions = _zeros(env)
    actions["uuv_9"] = np.zeros(5)
    with pytest.raises(ValueError, match="uuv_9"):
        env.step(actions)
    actions = _zeros(env)
    actions["leader"] = np.zeros(5)
    with pytest.raises(ValueError, match="leader"):
        env.step(actions)
    actions = _zeros(env)
    del actions["uuv_1"]
    with pytest.raises(ValueError, match="uuv_1"):
        env.step(actions)


def test_rejected_action_leaves_the_env_unchanged() -> None:
    env, ref = _env(), _env()
    actions = _zeros(env)
    actions["uuv_1"] = np.full(5, np.nan)
    with pytest.raises(ValueError):
        env.step(actions)
    good = {a: np.full(5, 0.1, dtype=np.float32) for a in env.agents}
    out, expected = env.step(good), ref.step(good)
    for a in env.agents:
        np.testing.assert_array_equal(out[0][a], expected[0][a])
        assert out[1][a] == expected[1][a]
    assert env.fleet.steps[0] == 1


# --------------------------------------------------------------------------------------------
# life cycle
# --------------------------------------------------------------------------------------------
def test_step_before_reset_raises() -> None:
    env = formation_v0.parallel_env("paper_3d")
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(5) for a in env.possible_agents})


def test_step_after_truncation_raises() -> None:
    env = _env(max_cycles=3)
    for k in range(3):
        assert env.agents == env.possible_agents
        _, _, term, trunc, _ = env.step(_zeros(env))
        assert not any(term.values())
        assert all(trunc.values()) == (k == 2)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(5) for a in env.possible_agents})
    env.reset()  # and a reset starts a new episode
    env.step(_zeros(env))
    assert env.fleet.steps[0] == 1


# --------------------------------------------------------------------------------------------
# clipping
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("config", ["paper_3d", "paper_2d"])
def test_out_of_range_actions_are_clipped(config: str) -> None:
    env = _env(config, tau_max=7.5)
    d = env.cfg.n_dof
    rng = np.random.default_rng(3)
    actions = {a: rng.uniform(-4.0, 4.0, d).astype(np.float32) for a in env.agents}
    actions["uuv_0"][:2] = [1e6, -1e6]
    actions["uuv_1"][:] = 0.25  # in range: unchanged
    obs, *_ = env.step(actions)
    layout = env.fleet.layout
    for a in env.agents:
        reported = layout.split(obs[a]).last_control
        expected = (7.5 * np.clip(actions[a].astype(np.float64), -1.0, 1.0)).astype(np.float32)
        np.testing.assert_array_equal(reported, expected)
        assert env.observation_space(a).contains(obs[a])
    # the clipped control is also what moved the vehicles (the effort term sees |a| <= 1)
    _, _, _, _, infos = env.step({a: np.full(d, 9.0, dtype=np.float32) for a in env.agents})
    for a in env.agents:
        assert infos[a]["reward_effort"] == pytest.approx(-env.cfg.reward.effort * d)


# --------------------------------------------------------------------------------------------
# seeding
# --------------------------------------------------------------------------------------------
def _rollout(seed: int, steps: int = 200, config: str = "formation_3d", **overrides):
    env = formation_v0.parallel_env(config, disturbance=RANDOM_DISTURBANCE_3D,
                                    initial={"noise": 0.4}, max_cycles=steps, **overrides)
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(99)  # the same actions for every rollout
    out = [(obs, infos, env.state())]
    while env.agents:
        actions = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        out.append(env.step(actions) + (env.state(),))
    assert len(out) == steps + 1
    return out


def _same(x, y) -> bool:
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if isinstance(x, (tuple, list)):
        return len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y, strict=True))
    if isinstance(x, np.ndarray):
        return x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
    return type(x) is type(y) and x == y


def test_same_seed_same_rollout_bit_for_bit() -> None:
    a, b = _rollout(123), _rollout(123)
    assert _same(a, b)
    c = _rollout(124)
    assert not _same(a[0][0], c[0][0])  # different start
    assert not _same(a[-1][0], c[-1][0])  # and different end


def test_reset_with_the_same_seed_replays_and_without_seed_continues() -> None:
    env = formation_v0.parallel_env("formation_3d", disturbance=RANDOM_DISTURBANCE_3D)
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    fresh, _ = env.reset()  # continues the seeded stream: a new episode
    assert _same(first, again)
    assert not _same(first, fresh)
    other = formation_v0.parallel_env("formation_3d", disturbance=RANDOM_DISTURBANCE_3D)
    other.reset(seed=5)
    assert _same(fresh, other.reset()[0])  # ... reproducibly


# --------------------------------------------------------------------------------------------
# collisions
# --------------------------------------------------------------------------------------------
def _collision_env(terminate: bool):
    # vehicles 0 and 1 start 1 m apart and close at 2 m/s: contact (<= 2 r_c = 0.6 m) at 0.2 s
    positions = [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0],
                 [10.0, 0.0, 0.0, 0.0, 0.0], [0.0, 10.0, 0.0, 0.0, 0.0]]
    velocities = [[1.0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0], [0.0] * 5, [0.0] * 5]
    return _env("paper_3d", disturbance=[{"kind": "none"}], terminate_on_collision=terminate,
                initial={"positions": positions, "velocities": velocities}, max_cycles=100)


def test_collisions_are_counted_not_terminal_by_default() -> None:
    env = _collision_env(terminate=False)
    events, contact_steps = 0.0, 0
    for _ in range(100):
        _, rewards, term, trunc, infos = env.step(_zeros(env))
        assert not any(term.values())
        if infos["uuv_0"]["collisions"] > 0:
            contact_steps += 1
            assert infos["uuv_1"]["collisions"] == 1.0
            assert infos["uuv_2"]["collisions"] == 0.0
            assert infos["uuv_0"]["reward_collision"] == -env.cfg.reward.collision
            assert infos["uuv_0"]["min_distance"] <= 0.6
        events += infos["uuv_0"]["collision_events"]
        if any(trunc.values()):
            break
    # they pass through each other: in contact while |d| <= 0.6 m, i.e. for 0.6 s = 60 steps
    assert 55 <= contact_steps <= 65
    assert events == 1.0  # one pair entered contact once
    assert env.fleet.steps[0] == 100


def test_collisions_terminate_when_configured() -> None:
    env = _collision_env(terminate=True)
    for _ in range(100):
        _, _, term, trunc, infos = env.step(_zeros(env))
        if any(term.values()):
            break
    assert all(term.values()) and not any(trunc.values())
    assert 19 <= env.fleet.steps[0] <= 22  # contact after 0.2 s
    assert infos["uuv_0"]["collisions"] == 1.0
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({a: np.zeros(5) for a in env.possible_agents})


# --------------------------------------------------------------------------------------------
# what a vehicle observes
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("config", ["paper_3d", "paper_2d"])
def test_leader_errors_only_for_informed_vehicles(config: str) -> None:
    env = _env(config)
    for _ in range(5):
        obs, *_ = env.step({a: np.full(env.cfg.n_dof, 0.3, np.float32) for a in env.agents})
    fleet, layout = env.fleet, env.fleet.layout
    theta = fleet.formation.leader_access
    np.testing.assert_array_equal(theta, [0, 0, 1, 1])
    for i, a in enumerate(env.agents):
        parts = layout.split(obs[a])
        assert parts.leader_flag[0] == theta[i]
        np.testing.assert_array_equal(parts.own_velocity, fleet.v[0, i].astype(np.float32))
        leader = (parts.leader_pos_error, parts.leader_vel_error, parts.leader_acceleration)
        truth = (fleet.e_p[0, i], fleet.e_v[0, i], fleet.leader_a[0])
        for seen, true in zip(leader, truth, strict=True):
            if theta[i]:
                np.testing.assert_array_equal(seen, true.astype(np.float32))
                assert np.abs(seen).max() > 0.01  # nonzero here: the check is informative
            else:
                np.testing.assert_array_equal(seen, 0.0)


def test_slots_link_and_near_masks() -> None:
    positions = [[0.0, 0.0, 0.0, 0.0, 0.0], [0.7, 0.0, 0.0, 0.0, 0.0],
                 [3.0, 0.0, 0.0, 0.0, 0.0], [3.0, 0.5, 0.3, 0.0, 0.0]]
    env = formation_v0.parallel_env("paper_3d", initial={"positions": positions})
    obs, _ = env.reset(seed=0)
    fleet, layout = env.fleet, env.fleet.layout
    adj = fleet.formation.adjacency
    assert layout.n_slots == 3
    near_expected = {(0, 1), (1, 0), (2, 3), (3, 2)}
    for i, a in enumerate(env.agents):
        parts = layout.split(obs[a])
        others = [j for j in range(4) if j != i]  # K = N - 1: index order
        for k, j in enumerate(others):
            assert parts.link[k] == adj[i, j]
            if adj[i, j]:
                e_p, e_v = fleet.e_p[0], fleet.e_v[0]
                np.testing.assert_allclose(parts.rel_pos_error[k], e_p[i] - e_p[j], rtol=1e-6)
                np.testing.assert_allclose(parts.rel_vel_error[k], e_v[i] - e_v[j], rtol=1e-6)
            else:
                np.testing.assert_array_equal(parts.rel_pos_error[k], 0.0)
                np.testing.assert_array_equal(parts.rel_vel_error[k], 0.0)
            near = (i, j) in near_expected
            assert parts.near[k] == near
            assert (fleet.dist[0, i, j] <= env.cfg.safety_radius) == near
            expected_d = np.asarray(positions[i][:3]) - np.asarray(positions[j][:3])
            if near:
                np.testing.assert_allclose(parts.rel_position[k], expected_d, rtol=1e-6)
            else:
                np.testing.assert_array_equal(parts.rel_position[k], 0.0)


def test_capped_slots_hold_linked_vehicles_first() -> None:
    n, k = 8, 3
    env = formation_v0.parallel_env("formation_3d", n_vehicles=n,
                                    observation={"max_neighbors": k})
    obs, _ = env.reset(seed=2)
    for _ in range(3):
        obs, *_ = env.step({a: np.full(5, 0.5, np.float32) for a in env.agents})
    fleet, layout = env.fleet, env.fleet.layout
    assert layout.n_slots == k
    assert env.observation_space("uuv_0").shape == (layout.head_size + k * layout.slot_size,)
    adj, dist = fleet.formation.adjacency, fleet.dist[0]
    slots = fleet.slot_indices()[0]
    assert slots.shape == (n, k)
    for i, a in enumerate(env.agents):
        linked = [j for j in range(n) if adj[i, j]]  # ring: 2 neighbours
        unlinked = sorted((j for j in range(n) if j != i and not adj[i, j]),
                          key=lambda j: dist[i, j])
        assert sorted(slots[i, :2]) == linked
        assert slots[i, 2] == unlinked[0]  # then the nearest other vehicle
        parts = layout.split(obs[a])
        np.testing.assert_array_equal(parts.link, [1.0, 1.0, 0.0])
        for s, j in enumerate(slots[i, :2]):
            np.testing.assert_allclose(parts.rel_pos_error[s], fleet.e_p[0, i] - fleet.e_p[0, j],
                                       rtol=1e-6, atol=1e-6)
    # a cap below the number of links keeps the nearest linked vehicle
    env1 = formation_v0.parallel_env("formation_3d", n_vehicles=n,
                                     observation={"max_neighbors": 1})
    env1.reset(seed=2)
    f1 = env1.fleet
    for i in range(n):
        linked = [j for j in range(n) if f1.formation.adjacency[i, j]]
        assert f1.slot_indices()[0, i, 0] == min(linked, key=lambda j: f1.dist[0, i, j])


# --------------------------------------------------------------------------------------------
# state and infos
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("config", ["paper_3d", "paper_2d", "formation_2d"])
def test_state_within_state_space(config: str) -> None:
    env = _env(config, max_cycles=40)
    rng = np.random.default_rng(0)
    n, d = env.cfg.n_vehicles, env.cfg.n_dof
    assert env.state_space.shape == (3 * n * d + 2 * d,)
    assert env.state_space.contains(env.state())
    while env.agents:
        env.step({a: rng.uniform(-1, 1, d).astype(np.float32) for a in env.agents})
        state = env.state()
        assert state.dtype == np.float32 and env.state_space.contains(state)
        np.testing.assert_array_equal(state[: n * d], env.fleet.p[0].ravel().astype(np.float32))


def test_reward_is_the_sum_of_its_reported_terms() -> None:
    env = _env("paper_3d")
    rng = np.random.default_rng(1)
    for _ in range(10):
        _, rewards, _, _, infos = env.step(
            {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents})
        for a in env.agents:
            info = infos[a]
            assert set(info) == set(INFO_KEYS)
            total = (info["reward_formation"] + info["reward_velocity"] + info["reward_effort"]
                     + info["reward_collision"] + info["reward_proximity"])
            assert rewards[a] == pytest.approx(total, rel=1e-12)
            assert info["reward_formation"] == pytest.approx(
                -env.cfg.reward.formation * info["formation_error"])


def test_render_without_a_mode_warns_and_returns_none():
    env = formation_v0.parallel_env("paper_3d")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    with pytest.raises(ValueError, match="render mode"):
        env.render("human")


def test_proximity_hinge_grows_from_safety_radius_to_contact():
    env = formation_v0.parallel_env("formation_2d", n_vehicles=2, reward={"proximity": 2.0},
                                    initial={"positions": [[0, 0, 0], [5, 0, 0]]})
    env.reset(seed=0)
    f = env.fleet
    r_s, r_c = env.cfg.safety_radius, env.cfg.collision_radius
    for d, hinge in ((r_s + 0.01, 0.0), ((r_s + 2 * r_c) / 2, 0.5), (2 * r_c, 1.0), (0.1, 1.0)):
        f.p[0, 1, 0] = f.p[0, 0, 0] + d
        f._refresh()
        terms = f.reward_terms()
        np.testing.assert_allclose(terms["reward_proximity"][0], [-2.0 * hinge] * 2, atol=1e-12)


def test_termination_term_holds_the_error_for_the_cycles_left():
    """reward.termination: on the step an episode ends early every vehicle is charged its
    formation and velocity terms for each cycle left to max_cycles (as the scores hold the
    error); 0 on every other step, and 0 everywhere with the default weight."""
    horizon = 300
    for weight in (0.0, 1.0):
        env = formation_v0.parallel_env("nonlinear_3d", max_cycles=horizon,
                                        plant={"max_pitch": 0.3}, reward={"termination": weight})
        env.reset(seed=0)
        rng, k = np.random.default_rng(0), 0
        while env.agents:
            k += 1
            _, rewards, term, _, infos = env.step(
                {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents})
            for a in rewards:
                info = infos[a]
                held = info["reward_formation"] + info["reward_velocity"]
                ended = term[a]
                want = weight * (horizon - k) * held if ended else 0.0
                assert info["reward_termination"] == pytest.approx(want, rel=1e-12, abs=1e-12)
                total = sum(v for key, v in info.items() if key.startswith("reward_"))
                assert rewards[a] == pytest.approx(total, rel=1e-12)
        assert k < horizon and ended  # this scenario leaves its 0.3 rad envelope early
        if weight:
            assert info["reward_termination"] < 0
