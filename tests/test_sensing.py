"""Sensing: noise statistics of the position fix, the velocity sensor and the relative sensor,
biases constant per episode, the fix held between fixes, the observation (hence every
controller) built from the measurements, scores from the truth, off => unchanged, bundled
config, determinism and bad input. (Backends against numpy: tests/test_backends.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.config import ConfigError, to_dict
from uuv_marl.core import Sim, initial_keys
from uuv_marl.core.neighbors import pair_differences


def _sim(b=1, **sensing):
    cfg = load_config("paper_3d", max_cycles=400, sensing=sensing)
    sim = Sim(cfg)
    return sim, sim.init(initial_keys(np.random.SeedSequence(21).spawn(b)))


def _drive(sim, st, steps, seed=0):
    """Yield (state, derived) under random actions (the vehicles move)."""
    rng = np.random.default_rng(seed)
    b = st.t.shape[0]
    for _ in range(steps):
        st, der = sim.step_derive(st, rng.uniform(-10, 10, (4, 5, b)))
        yield st, der


def _check_normal(x, std):
    """x: samples of independent N(0, std²): mean and std within 5 standard errors."""
    x = np.asarray(x).reshape(-1)
    n = x.size
    assert abs(x.mean()) < 5 * std / math.sqrt(n)
    assert abs(x.std() - std) < 5 * std / math.sqrt(2 * n)


def test_position_fix_noise_is_white_with_its_std():
    sigma = 0.3
    sim, st0 = _sim(b=100, position={"noise": sigma})
    errs = []
    for st, _ in _drive(sim, st0, 40):
        errs.append(sim.own(st)[0][:, :3] - st.p[:, :3])
    errs = np.stack(errs)  # (T, N, S, B)
    _check_normal(errs, sigma)
    lag = np.mean(errs[1:] * errs[:-1]) / sigma**2  # new noise at every fix
    assert abs(lag) < 5 / math.sqrt(errs[1:].size)
    np.testing.assert_array_equal(sim.own(st)[0][:, 3:], st.p[:, 3:])  # attitude exact


def test_biases_constant_per_episode_and_redrawn_at_reset():
    sb, vb = 0.2, 0.05
    sim, st0 = _sim(b=200, position={"bias": sb}, velocity={"bias": vb})
    first = None
    for st, _ in _drive(sim, st0, 20):
        p_m, v_m = sim.own(st)
        bias = (p_m - st.p)[:, :3], (v_m - st.v)[:, :3]
        if first is None:
            first = bias
        for a, c in zip(bias, first, strict=True):
            np.testing.assert_allclose(a, c, atol=1e-9)  # constant over the episode
    _check_normal(first[0], sb)
    _check_normal(first[1], vb)
    again = sim.reset(st, np.ones(200, dtype=bool))
    redrawn = (sim.own(again)[0] - again.p)[:, :3]
    assert np.corrcoef(redrawn.reshape(-1), first[0].reshape(-1))[0, 1] < 0.2


def test_fix_is_held_between_fixes():
    k = 7
    sim, st0 = _sim(b=3, position={"interval": k})
    truth = {0: st0.p.copy()}
    for st, _ in _drive(sim, st0, 40):
        step = int(st.steps[0])
        truth[step] = st.p.copy()
        np.testing.assert_array_equal(sim.own(st)[0][:, :3], truth[step - step % k][:, :3])
    assert not np.array_equal(truth[7], truth[0])  # it did move: the hold is visible


def test_velocity_and_relative_sensor_statistics():
    sv, sp, srv = 0.05, 0.1, 0.03
    cfg = load_config("paper_3d", max_cycles=400,
                      observation={"relative_velocity": True, "sensing_radius": 1e3},
                      sensing={"velocity": {"noise": sv},
                               "relative": {"position_noise": sp, "velocity_noise": srv}})
    sim = Sim(cfg)
    st0 = sim.init(initial_keys(np.random.SeedSequence(5).spawn(50)))
    dv, dp, drv = [], [], []
    for st, der in _drive(sim, st0, 30):
        parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))
        v = np.moveaxis(st.v, -1, 0)  # (B, N, D)
        dv.append(parts.own_velocity[..., :3] - v[..., :3])
        np.testing.assert_array_equal(parts.own_velocity[..., 3:], v[..., 3:])
        others = sim.others_np
        rel = pair_differences(np, st.p, 3)
        rel = np.stack([rel[i, others[i]] for i in range(4)])  # (N, K, S, B)
        rv = np.stack([st.v[i, None, :3] - st.v[others[i], :3] for i in range(4)])
        dp.append(parts.rel_position - np.moveaxis(rel, -1, 0))
        drv.append(parts.rel_velocity - np.moveaxis(rv, -1, 0))
        # near is decided on the measured distance
        near = np.linalg.norm(parts.rel_position, axis=-1) <= 1e3
        np.testing.assert_array_equal(parts.near, near.astype(float))
    _check_normal(dv, sv)
    _check_normal(dp, sp)
    _check_normal(drv, srv)


def test_observation_uses_measurements_and_messages_carry_them():
    """Head and slots from the measured own state; with (perfect) communication the
    neighbour slots use the neighbour's measured position, as it would send it."""
    cfg = load_config("paper_3d", max_cycles=400,
                      sensing={"position": {"noise": 0.2, "bias": 0.1, "interval": 3},
                               "velocity": {"noise": 0.02}},
                      communication={"neighbours": {"range": 1e6}})
    sim = Sim(cfg)
    st0 = sim.init(initial_keys(np.random.SeedSequence(6).spawn(2)))
    off = sim.formation.offsets[:, :, None]
    theta = sim.formation.leader_access[:, None, None]
    for st, der in _drive(sim, st0, 20):
        parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))
        p_m, v_m = sim.own(st)
        e_pm = p_m - der.leader_p[None] - off
        np.testing.assert_allclose(parts.leader_pos_error, np.moveaxis(theta * e_pm, -1, 0),
                                   atol=1e-9)
        np.testing.assert_allclose(parts.own_velocity, np.moveaxis(v_m, -1, 0), atol=1e-12)
        for i in range(4):
            for kk, j in enumerate(sim.others_np[i]):
                want = (e_pm[i] - e_pm[j]) * sim.formation.adjacency[i, j]
                np.testing.assert_allclose(parts.rel_pos_error[:, i, kk], want.T, atol=1e-9)


def test_scores_and_rewards_use_the_truth():
    noisy = Sim(load_config("noisy_nav", max_cycles=400))
    clean = Sim(load_config("paper_3d", max_cycles=400))
    keys = initial_keys(np.random.SeedSequence(7).spawn(3))
    a, c = noisy.init(keys), clean.init(keys)
    rng = np.random.default_rng(3)
    differ = 0
    for _ in range(120):
        act = rng.uniform(-1, 1, (4, 5, 3))
        x, y = noisy.env_step(a, act), clean.env_step(c, act)
        a, c = x.state, y.state
        np.testing.assert_array_equal(x.reward, y.reward)
        for key in clean.info_keys:
            np.testing.assert_array_equal(x.infos[key], y.infos[key])
        np.testing.assert_array_equal(a.p, c.p)
        differ += int(not np.array_equal(x.obs, y.obs))
    assert differ == 120


def test_off_is_unchanged_and_sensors_are_separate():
    for name in ("paper_3d", "paper_2d", "formation_3d"):
        cfg = load_config(name)
        assert not cfg.sensing.enabled
        sim = Sim(cfg)
        assert sim.sense is None and sim.init(np.zeros(1, dtype=np.int64)).sense is None
    # only the relative sensor on: the own fields are bit for bit those without sensing;
    # only the own sensors on: the proximity fields are
    keys = initial_keys(np.random.SeedSequence(8).spawn(2))
    rel = Sim(load_config("paper_3d", sensing={"relative": {"position_noise": 0.1}}))
    own = Sim(load_config("paper_3d", sensing={"velocity": {"noise": 0.1}}))
    plain = Sim(load_config("paper_3d"))
    states = [s.init(keys) for s in (rel, own, plain)]
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1, 1, (4, 5, 2))
        states = [s.env_step(x, act).state for s, x in zip((rel, own, plain), states,
                                                           strict=True)]
        parts = [s.layout.split(np.moveaxis(s.observe_state(x), -1, 0))
                 for s, x in zip((rel, own, plain), states, strict=True)]
        for f in ("own_velocity", "leader_pos_error", "rel_pos_error", "rel_vel_error"):
            np.testing.assert_array_equal(getattr(parts[0], f), getattr(parts[2], f))
        for f in ("near", "rel_position"):
            np.testing.assert_array_equal(getattr(parts[1], f), getattr(parts[2], f))


def test_determinism_and_batch_equals_singles():
    sim = Sim(load_config("noisy_nav", max_cycles=40))

    def run(seeds):
        st = sim.init(initial_keys([np.random.SeedSequence(s) for s in seeds]))
        out = []
        for _ in range(60):
            step = sim.env_step(st, np.full((4, 5, len(seeds)), 0.1))
            st = step.state
            out.append(step.obs)
        return np.stack(out)

    batch = run([1, 2])
    np.testing.assert_array_equal(batch, run([1, 2]))
    np.testing.assert_array_equal(batch[..., :1], run([1]))


def test_bundled_config_is_paper_3d_plus_sensing():
    cfg = load_config("noisy_nav")
    assert cfg.sensing.enabled
    base, mine = to_dict(load_config("paper_3d")), to_dict(cfg)
    for key in ("name", "sensing"):
        base.pop(key), mine.pop(key)
    assert mine == base


@pytest.mark.parametrize("sensing,field", [
    ({"position": {"noise": -0.1}}, "sensing.position.noise"),
    ({"position": {"bias": float("inf")}}, "sensing.position.bias"),
    ({"position": {"interval": 0}}, "sensing.position.interval"),
    ({"position": {"interval": 2.5}}, "sensing.position.interval"),
    ({"velocity": {"noise": 1e9}}, "sensing.velocity.noise"),
    ({"relative": {"position_noise": -1.0}}, "sensing.relative.position_noise"),
    ({"relative": {"sigma": 1.0}}, "sensing.relative.sigma"),
    ({"compass": {}}, "sensing.compass"),
])
def test_bad_input_names_the_field(sensing, field):
    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", sensing=sensing)
    assert err.value.field == field
    assert field in str(err.value)
