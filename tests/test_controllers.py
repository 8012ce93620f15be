"""Tests for uuv_marl.baselines.controllers and uuv_marl.baselines.law: the decentralized law, its
locality, the observer's input, parameter validation, the PettingZoo adapter and zero-disturbance
behaviour.

Runtime: a few full 30 s episodes of the paper scenario (about 1 s each) and short runs.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from recorder import Recorder

from uuv_marl.baselines.controllers import (
    VARIANTS,
    DictPolicy,
    FormationController,
    controller_config,
)
from uuv_marl.baselines.law import Gains, avoidance, centralized_consensus, consensus
from uuv_marl.baselines.observers import smdo_step
from uuv_marl.baselines.rollout import rollout
from uuv_marl.config import load_config
from uuv_marl.envs import formation_v0
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet
from uuv_marl.metrics import fleet_formation_error
from uuv_marl.potential import pairwise_differences, repulsion

# Non-default gains, so that a swapped or dropped gain cannot go unnoticed.
ODD_GAINS = Gains(c1=0.7, c2=1.9, mu1=1.3, mu2=2.6)


def random_geometric_config(**overrides):
    """N = 6 on a random geometric graph (degrees 1, 4, 2, 3, 1, 3), two informed vehicles."""
    return load_config("formation_3d", n_vehicles=6,
                       graph={"adjacency": "random_geometric", "radius": 0.5, "seed": 0,
                              "leader_access": [1, 0, 0, 0, 1, 0]}, **overrides)


def randomize(fleet: Fleet, rng: np.random.Generator, box: float = 20.0) -> None:
    """Random positions, velocities and times (so the leader terms are non-trivial)."""
    shape = fleet.p.shape
    fleet.p = rng.uniform(-box, box, size=shape)
    fleet.v = rng.uniform(-3.0, 3.0, size=shape)
    fleet.tau = rng.uniform(-5.0, 5.0, size=shape)
    fleet.t = rng.uniform(0.0, 30.0, size=fleet.batch)
    fleet._refresh()


# ----------------------------------------------------------------------------- law = matrix form


@pytest.mark.parametrize("make_cfg", [
    lambda: load_config("paper_3d"),
    lambda: load_config("paper_2d"),
    random_geometric_config,
    # capped slots: K = max degree 4 < N - 1, linked neighbours are kept first
    lambda: random_geometric_config(observation={"max_neighbors": 4}),
], ids=["paper_3d", "paper_2d", "random_geometric_6", "random_geometric_6_K4"])
@pytest.mark.parametrize("gains", [Gains(), ODD_GAINS], ids=["table1", "odd"])
def test_decentralized_law_equals_centralized_matrix_form(make_cfg, gains) -> None:
    cfg = make_cfg()
    fleet = Fleet(cfg, batch=7)
    rng = np.random.default_rng(11)
    randomize(fleet, rng)
    obs = fleet.observe(np.float64)
    layout = FormationController(cfg, "none").layout
    decentral = consensus(layout.split(obs), gains)
    f = fleet.formation
    central = centralized_consensus(fleet.e_p, fleet.e_v, f.laplacian, f.leader_access, gains)
    assert np.max(np.abs(central)) > 1.0  # non-trivial
    np.testing.assert_allclose(decentral, central, rtol=0, atol=1e-12)


def test_controller_action_is_law_without_observer() -> None:
    """Variant 'none' commands exactly the consensus law, scaled by tau_max (no clipping)."""
    cfg = random_geometric_config(tau_max=1e4)
    fleet = Fleet(cfg, batch=3)
    randomize(fleet, np.random.default_rng(2))
    ctrl = FormationController(cfg, "none")
    ctrl.reset(3)
    gains = controller_config(cfg).gains
    action = ctrl.act(fleet.observe(np.float64))
    f = fleet.formation
    central = centralized_consensus(fleet.e_p, fleet.e_v, f.laplacian, f.leader_access, gains)
    np.testing.assert_allclose(action * 1e4, central, rtol=0, atol=1e-9)


@pytest.mark.parametrize("cfg_name", ["paper_3d", "paper_2d"])
def test_avoidance_from_observations_equals_repulsion_on_true_positions(cfg_name) -> None:
    """The APF the controller computes from its observations is Eq. (10) on the true geometry
    (whose force = -grad delta is tested in test_potential.py)."""
    cfg = load_config(cfg_name)
    fleet = Fleet(cfg, batch=6)
    randomize(fleet, np.random.default_rng(5), box=0.7)  # most pairs within r_s
    parts = FormationController(cfg, "apf").layout.split(fleet.observe(np.float64))
    cc = controller_config(cfg)
    got = avoidance(parts, cc.apf, cfg.collision_radius, cfg.safety_radius, cfg.n_dof)
    d_vec, mask = pairwise_differences(fleet.p[..., : cfg.n_spatial])
    want = repulsion(d_vec, mask, cc.apf.beta, cc.apf.beta_bar, cfg.collision_radius,
                     cfg.safety_radius, cc.apf.kind)
    assert np.max(np.abs(want)) > 1.0
    np.testing.assert_allclose(got[..., : cfg.n_spatial], want, rtol=0, atol=1e-12)
    assert np.all(got[..., cfg.n_spatial:] == 0.0)  # angles get no repulsion


# ----------------------------------------------------------------------------- locality


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_each_action_depends_only_on_own_observation(variant) -> None:
    cfg = load_config("paper_3d")
    fleet = Fleet(cfg, batch=2)
    fleet.reset(seed=0)
    randomize(fleet, np.random.default_rng(3), box=0.7)  # close: the APF is active
    a, b = FormationController(cfg, variant), FormationController(cfg, variant)
    a.reset(2)
    b.reset(2)
    for _ in range(5):  # a shared history, so the observers hold non-trivial state
        obs = fleet.observe(np.float64)
        act = a.act(obs)
        np.testing.assert_array_equal(act, b.act(obs))
        fleet.step(act)
    obs = fleet.observe(np.float64)
    rng = np.random.default_rng(4)
    for b_copy, j in [(0, 0), (1, 2), (1, 3)]:
        pa, pb = copy.deepcopy(a), copy.deepcopy(a)  # same observer state as a and b
        bumped = obs.copy()
        bumped[b_copy, j] += rng.normal(0.0, 0.5, size=obs.shape[-1])
        ref, got = pa.act(obs), pb.act(bumped)
        changed = np.zeros(ref.shape[:2], dtype=bool)
        changed[b_copy, j] = True
        np.testing.assert_array_equal(got[~changed], ref[~changed])
        assert np.any(got[b_copy, j] != ref[b_copy, j])
        # the perturbation stays local through the observer state at the next step too
        np.testing.assert_array_equal(pb.act(obs)[~changed], pa.act(obs)[~changed])


# ----------------------------------------------------------------------------- observer input


@pytest.mark.parametrize("tau_max", [2.0, 5.0])
def test_smdo_reads_applied_control_under_saturation(tau_max) -> None:
    """With tau_max far below the law's peak (~30 m/s^2) the env clips the action; the SMDO
    reads the applied control from the observation and stays in its quasi-sliding band
    dt (K + sup|omega|) ~ 0.0204 m/s. Fed the commanded control instead, it would lose it."""
    cfg = load_config("paper_3d", tau_max=tau_max, max_cycles=1000)
    rec = Recorder(FormationController(cfg, "smdo_apf"))
    rollout(cfg, rec, 1, seed=0, record=False)
    cmd = np.stack(rec.cmd)  # the law's command before saturation
    applied = np.stack(rec.u)[1:]  # last_control at step k is the control of step k - 1
    assert np.sum(np.abs(cmd[:-1]) > tau_max) > 100  # saturation really happened
    np.testing.assert_allclose(applied, np.clip(cmd[:-1], -tau_max, tau_max), atol=1e-12)
    e_o = np.abs(np.stack(rec.e_o))
    assert e_o.max() < 0.021
    # Counterfactual: the same SMDO fed the commanded control leaves the band by far.
    p = rec.inner.observer
    state = p.init(rec.v[0])
    worst = 0.0
    for k in range(1, len(rec.v)):
        state, _, _ = smdo_step(state, rec.v[k], cmd[k - 1], cfg.dt, p)
        worst = max(worst, float(np.abs(state.e_o).max()))
    assert worst > 1.0


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("controller, field", [
    ({"smdo": {"m": 4}}, "controller.smdo.m"),
    ({"smdo": {"n": 4}}, "controller.smdo.n"),
    ({"smdo": {"m": 5, "n": 3}}, "controller.smdo.m"),
    ({"smdo": {"m": 5, "n": 5}}, "controller.smdo.m"),
    ({"smdo": {"m": 3.0}}, "controller.smdo.m"),
    ({"smdo": {"K": -1}}, "controller.smdo.K"),
    ({"smdo": {"K": 0}}, "controller.smdo.K"),
    ({"smdo": {"lambda1": -1}}, "controller.smdo.lambda1"),
    ({"smdo": {"q": 1}}, "controller.smdo.q"),
    ({"ndo": {"lam": 0}}, "controller.ndo.lam"),
    ({"ndo": {"lam": -2.0}}, "controller.ndo.lam"),
    ({"sto": {"k2": -1}}, "controller.sto.k2"),
    ({"gains": {"c1": -1}}, "controller.gains.c1"),
    ({"gains": {"mu2": -0.5}}, "controller.gains.mu2"),
    ({"gains": {"c3": 1.0}}, "controller.gains.c3"),
    ({"apf": {"beta": -5.0}}, "controller.apf.beta"),
    ({"apf": {"kind": "spline"}}, "controller.apf.kind"),
    ({"foo": 1}, "controller.foo"),
], ids=lambda x: x if isinstance(x, str) else None)
def test_bad_controller_parameters_name_the_field(controller, field) -> None:
    cfg = load_config("paper_3d", controller=controller)  # the env ignores the section
    # every observer section is checked, whichever variant is built
    for variant in ("smdo_apf", "apf"):
        with pytest.raises(ConfigError) as err:
            FormationController(cfg, variant)
        assert err.value.field == field
        assert str(err.value).startswith(f"{field}: got ")


def test_unknown_variant_is_an_error() -> None:
    with pytest.raises(ConfigError) as err:
        FormationController(load_config("paper_3d"), "smdo_pid")
    assert err.value.field == "variant"
    assert "smdo_apf" in err.value.allowed


def test_paper_parameters_are_accepted() -> None:
    cc = controller_config(load_config("paper_3d"))
    assert cc.gains == Gains(c1=1.0, c2=2.0, mu1=1.0, mu2=2.0)
    smdo = cc.observer("smdo")
    assert (smdo.m, smdo.n) == (3, 5) and float(smdo.K) == 1.1


# ----------------------------------------------------------------------------- PettingZoo adapter


def dict_episode(cfg, variant: str, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One episode of the PettingZoo env driven by DictPolicy: positions and e_p (T, N, D)."""
    env = formation_v0.parallel_env(cfg)
    policy = DictPolicy(FormationController(env.cfg, variant), env.possible_agents)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    positions, errors, steps = [env.fleet.p[0].copy()], [env.fleet.e_p[0].copy()], 0
    while env.agents:
        actions = policy.act(obs)
        for agent, a in actions.items():
            assert env.action_space(agent).contains(a)
        obs, rewards, _, truncations, _ = env.step(actions)
        assert all(np.isfinite(r) for r in rewards.values())
        positions.append(env.fleet.p[0].copy())
        errors.append(env.fleet.e_p[0].copy())
        steps += 1
    assert steps == cfg.max_cycles and all(truncations.values())
    return np.stack(positions), np.stack(errors)


def test_dict_policy_equals_batched_loop_with_float32_observations() -> None:
    """The adapter adds nothing: the env episode is bit-identical to the batched Fleet loop
    fed the same float32 observations (and float32 actions)."""
    cfg = load_config("paper_3d")
    got, _ = dict_episode(cfg, "smdo_apf")
    fleet = Fleet(cfg, 1)
    fleet.reset(seed=[0])
    ctrl = FormationController(cfg, "smdo_apf")
    ctrl.reset(1)
    want = [fleet.p[0].copy()]
    for _ in range(cfg.max_cycles):
        fleet.step(ctrl.act(fleet.observe(np.float32)).astype(np.float32))
        want.append(fleet.p[0].copy())
    np.testing.assert_array_equal(got, np.stack(want))


def test_dict_policy_matches_float64_rollout() -> None:
    """Against the float64 batched rollout, the env sees float32 observations.

    Tolerance. Rounding to float32 perturbs each observation by a relative 2^-24 ~ 6e-8, i.e.
    <= ~2e-6 m on errors of <= ~30 m, and the action cast adds <= 6e-8 * tau_max ~ 4e-6 m/s^2.
    For a law without switching (variant ``none``, linear and exponentially stable) these
    perturbations are not amplified: positions agree to 1e-5 m (measured ~4e-8 m). The
    paper's law has two discontinuities, sgn(e_o) in the SMDO and the APF's jump at r_s, and a
    rounding error can resolve one of them a step differently. Such a flip changes one step's
    control by <= 2K = 2.2 m/s^2 (or ~16 m/s^2 for the APF jump), which the loop then absorbs:
    with the paper config there is no flip (measured ~5e-8 m), but the tolerance has to allow
    them — 0.1 m over the episode (1/6 of 2 r_c; measured <= 0.055 m with a formation
    tight enough to keep the APF chattering at r_s) and 0.01 m on the final formation error.
    """
    cfg = load_config("paper_3d")
    got, _ = dict_episode(cfg, "none")
    want = rollout(cfg, FormationController(cfg, "none"), 1, seed=[0])["p"][:, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)

    got, got_e_p = dict_episode(cfg, "smdo_apf")
    series = rollout(cfg, FormationController(cfg, "smdo_apf"), 1, seed=[0])
    np.testing.assert_allclose(got, series["p"][:, 0], rtol=0, atol=0.1)
    window = cfg.max_cycles // 10  # the final_formation_error window of metrics.summarize
    final_env = fleet_formation_error(got_e_p)[-window:].mean()
    final_batched = fleet_formation_error(series["e_p"][:, 0])[-window:].mean()
    assert abs(final_env - final_batched) < 0.01


# ----------------------------------------------------------------------------- zero disturbance


@pytest.mark.parametrize("variant", ["smdo_apf", "ndo_apf", "sto_apf"])
def test_zero_disturbance_estimates_stay_near_zero(variant) -> None:
    """With omega = 0 the estimates stay below 1e-9 m/s^2 for the whole episode.

    SMDO and super-twisting: z (resp. v_hat) and v evolve by the same float operations from
    z_0 = v_0, so e_o = 0 and v_s = 0 exactly; NDO: the measured disturbance
    (v_k - v_{k-1})/dt - tau_{k-1} is zero up to rounding (~1e-14). Both the reported
    estimate and the one the law subtracts are checked.
    """
    cfg = load_config("paper_3d", disturbance=[{"kind": "none"}])
    rec = Recorder(FormationController(cfg, variant))
    series = rollout(cfg, rec, 1, seed=0)
    assert np.all(series["omega"] == 0.0)
    assert np.max(np.abs(series["tau"])) > 10.0  # the loop is really driven
    assert np.max(np.abs(series["omega_hat"])) < 1e-9
    assert np.max(np.abs(np.stack(rec.used))) < 1e-9


def test_reset_restarts_the_observer() -> None:
    """reset() restarts the observer: a second episode equals the first."""
    cfg = load_config("paper_3d", max_cycles=200)
    ctrl = FormationController(cfg, "smdo_apf")
    first = rollout(cfg, ctrl, 1, seed=0)
    second = rollout(cfg, ctrl, 1, seed=0)
    for key in ("p", "tau", "omega_hat"):
        np.testing.assert_array_equal(first[key], second[key])
