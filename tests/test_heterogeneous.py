"""Heterogeneous fleets: each vehicle's own τ_max (``tau_max`` as N rows of D numbers) and,
for the nonlinear plant, its own vehicle parameters (``plant.vehicles``).

Closed forms (a saturated vehicle accelerates at exactly its own limit), bit-for-bit
equality of a homogeneous fleet written per vehicle with the scalar config, the law and the
safety filter using each vehicle's own limit, the nonlinear plant advancing each kind of
vehicle with its own parameters, and errors naming the field, the value and what is allowed.
JAX and torch against numpy: the ``heterogeneous`` scenario of tests/test_backends.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.baselines.controllers import FormationController, controller_params
from uuv_marl.baselines.diagnostics import error_budget
from uuv_marl.baselines.law import normalize, vehicle_limits
from uuv_marl.baselines.rollout import rollout
from uuv_marl.baselines.safety import SafetyParams, apply
from uuv_marl.core import Sim, initial_keys
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet
from uuv_marl.obs import ObsLayout
from uuv_marl.tasks import get_task

ROWS = [[60.0] * 5, [24.0] * 5, [60.0, 30.0, 10.0, 5.0, 2.0], [3.0] * 5]  # paper_3d: N=4, D=5


def _calm(**overrides):
    """paper_3d without disturbance, from rest: τ is the only acceleration."""
    return load_config("paper_3d", disturbance=[{"kind": "none"}], **overrides)


def test_saturated_vehicle_accelerates_at_its_own_limit() -> None:
    """Actions beyond ±1 on every channel: vehicle i's v̇ is exactly ±τ_max,i, and from rest
    p(t) = p0 ± τ_max,i t²/2 (the double integrator solved exactly), per vehicle."""
    cfg = _calm(tau_max=ROWS)
    fleet = Fleet(cfg, batch=2)
    fleet.reset(seed=0)
    p0, rows = fleet.p.copy(), np.asarray(ROWS)
    sign = np.array([1.0, -1.0])[:, None, None]  # copy 0 pushes forward, copy 1 back
    steps = 50
    for _ in range(steps):
        fleet.step(np.broadcast_to(3.0 * sign, (2, 4, 5)))
        np.testing.assert_array_equal(fleet.tau, sign * rows[None])
    t = steps * cfg.dt
    np.testing.assert_allclose(fleet.v, sign * rows[None] * t, rtol=1e-12)
    np.testing.assert_allclose(fleet.p, p0 + sign * rows[None] * 0.5 * t * t,
                               rtol=1e-12, atol=1e-12)
    assert fleet.tau_max.shape == (4, 5)
    # the Box of last_control holds the fleet's largest limit per channel
    high = fleet.layout.split(fleet.obs_high).last_control
    np.testing.assert_array_equal(high, rows.max(axis=0).astype(np.float32))


def test_homogeneous_rows_equal_the_scalar_config_bit_for_bit() -> None:
    """tau_max 60 written as 4 equal rows: the same controller params, observations,
    rewards and trajectories as the scalar (the paper's smdo_apf over 300 steps)."""
    runs = []
    for tau in (60.0, [[60.0] * 5] * 4):
        cfg = load_config("paper_3d", tau_max=tau, max_cycles=300)
        assert controller_params(cfg).tau_max == (60.0,) * 5
        runs.append(rollout(cfg, FormationController(cfg, "smdo_apf"), seed=3))
    for key in runs[0]:
        np.testing.assert_array_equal(runs[0][key], runs[1][key], err_msg=key)


def test_law_normalizes_by_each_vehicles_own_limit() -> None:
    """The controller knows each vehicle's limits: its action is clip(τ_i / τ_max,i, ±1), so
    the environment applies clip(τ_i, ±τ_max,i), the command saturated at the vehicle's own
    limit, which the observer then reads back as last_control."""
    cfg = load_config("paper_3d", tau_max=ROWS, max_cycles=200)
    params = controller_params(cfg)
    assert params.tau_max == tuple(tuple(r) for r in ROWS) == vehicle_limits(cfg)
    fleet, policy = Fleet(cfg, batch=3), FormationController(cfg, "smdo_apf")
    fleet.reset(seed=1)
    policy.reset(3)
    rows = np.asarray(ROWS)
    saturated = 0
    for _ in range(40):
        action = policy.act(fleet.observe(np.float64))
        assert policy.tau is not None
        np.testing.assert_array_equal(action, np.clip(policy.tau / rows, -1.0, 1.0))
        fleet.step(action)
        applied = policy.layout.split(fleet.observe(np.float64)).last_control
        np.testing.assert_allclose(applied, np.clip(policy.tau, -rows, rows), rtol=1e-15)
        saturated += int(np.sum(np.abs(policy.tau) > rows))
    assert saturated > 100  # the weak vehicles really were held at their limits
    tau = np.broadcast_to(rows * 2.0, (3, 4, 5))
    np.testing.assert_array_equal(normalize(tau, params.tau_max), np.ones((3, 4, 5)))


def test_safety_filter_keeps_each_vehicle_in_its_own_box() -> None:
    """The filter clips to ±τ_max,i per vehicle (a (N, D) limit) where no pair is near."""
    cfg = load_config("paper_3d", tau_max=ROWS, observation={"relative_velocity": True})
    layout = ObsLayout.of(cfg)
    rng = np.random.default_rng(0)
    obs = np.zeros((2, 4, layout.size))  # no neighbour within r_s: only the box acts
    tau = rng.normal(0.0, 50.0, (2, 4, 5))
    out = apply(SafetyParams(), layout.split(obs), tau, np.zeros_like(tau), 0.3,
                vehicle_limits(cfg), 3)
    rows = np.asarray(ROWS)
    np.testing.assert_array_equal(out.tau, np.clip(tau, -rows, rows))


def test_error_budget_classifies_saturation_per_vehicle() -> None:
    """|τ| = 1.6 m/s² is saturation for a vehicle limited to 1.6, not for one at 4."""
    e_p, tau = np.ones((3, 1, 2, 3)), np.zeros((3, 1, 2, 3))
    tau[1, 0, :, 0] = 1.6  # step 1: both vehicles at 1.6 on x
    out = error_budget({"e_p": e_p, "tau": tau, "omega": np.zeros_like(tau)}, dt=1.0,
                       tau_max=[[4.0] * 3, [1.6] * 3], gain=1.1, after=0.0, n_spatial=2)
    assert round(out["saturated"]["time"] * 6) == 1  # vehicle 1 only


# ------------------------------------------------------------------ nonlinear plant
HEAVY = {"mass": 20.0, "volume": 0.0134 * 20.0 / 13.5, "quadratic_damping":
         [180.0, 280.0, 250.0, 0.6, 2.0], "tau_max": [60.0, 60.0, 90.0, 10.0, 15.0]}


def _nonlinear(vehicles, **overrides):
    return load_config("nonlinear_3d", max_cycles=60, plant={"vehicles": vehicles},
                       **overrides)


def _nonlinear_run(cfg, actions):
    sim = Sim(cfg)
    state = sim.init(initial_keys(np.random.SeedSequence(2).spawn(2)))
    out = []
    for a in actions:
        state = sim.step(state, sim.scale_action(a))
        out.append((state.p.copy(), state.v.copy()))
    return out


def test_nonlinear_vehicles_of_one_kind_equal_the_homogeneous_plant() -> None:
    """plant.vehicles of empty overrides is the homogeneous plant bit for bit."""
    actions = np.random.default_rng(1).uniform(-1, 1, (40, 4, 5, 2))
    base = _nonlinear_run(load_config("nonlinear_3d", max_cycles=60), actions)
    same = _nonlinear_run(_nonlinear([{}] * 4), actions)
    for (p0, v0), (p1, v1) in zip(base, same, strict=True):
        np.testing.assert_array_equal(p0, p1)
        np.testing.assert_array_equal(v0, v1)


def test_nonlinear_each_vehicle_moves_with_its_own_parameters() -> None:
    """A fleet of two kinds: every vehicle follows the trajectory its kind has in a fleet of
    that kind alone (the plant advances each kind with its own true and nominal model, same
    model-error factors), and the kinds really differ."""
    actions = np.random.default_rng(2).uniform(-1, 1, (40, 4, 5, 2))
    light = _nonlinear_run(_nonlinear([{}] * 4), actions)
    heavy = _nonlinear_run(_nonlinear([HEAVY] * 4), actions)
    mixed = _nonlinear_run(_nonlinear([{}, HEAVY, {}, HEAVY]), actions)
    for (pl, _), (ph, _), (pm, _) in zip(light, heavy, mixed, strict=True):
        np.testing.assert_allclose(pm[[0, 2]], pl[[0, 2]], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(pm[[1, 3]], ph[[1, 3]], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(light[-1][0] - heavy[-1][0])) > 1e-3


# ------------------------------------------------------------------ the task
def test_heterogeneous_fleet_task() -> None:
    """The registered task: half the fleet at 40 % of the others' τ_max, held-out seeds."""
    task = get_task("HeterogeneousFleet-v0")
    rows = task.scenario().vehicle_tau_max
    np.testing.assert_array_equal(rows[:, 0], [4.0, 1.6, 4.0, 1.6])
    assert min(task.seeds()) >= 2**16 and task.episodes == 64


def test_twins_example_registers_the_homogeneous_fleets() -> None:
    """docs/examples/fleet_twins.py: HeterogeneousFleet's scenario and episodes with every
    vehicle at the strong (resp. weak) kind's limits, nothing else changed."""
    from uuv_marl.config import to_dict
    from uuv_marl.plugins import load_plugin

    load_plugin(str(Path(__file__).parents[1] / "docs" / "examples" / "fleet_twins.py"))
    mixed = get_task("HeterogeneousFleet-v0")
    for name, limit in (("StrongFleet-v0", 4.0), ("WeakFleet-v0", 1.6)):
        twin = get_task(name)
        assert twin.seeds() == mixed.seeds() and twin.horizon == mixed.horizon
        np.testing.assert_array_equal(twin.scenario().vehicle_tau_max, np.full((4, 5), limit))
        same = to_dict(twin.scenario())
        same["tau_max"] = to_dict(mixed.scenario())["tau_max"]
        assert same == to_dict(mixed.scenario())


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(("overrides", "field", "allowed"), [
    ({"tau_max": [[60.0] * 5] * 3}, "tau_max", "a list of 4 rows (one per vehicle) of 5"),
    ({"tau_max": [[60.0] * 5] * 3 + [[60.0] * 3]}, "tau_max", "rows have lengths [3, 5]"),
    ({"tau_max": [[60.0] * 5] * 3 + [[60.0, 0.0, 1.0, 1.0, 1.0]]}, "tau_max",
     "positive numbers"),
    ({"tau_max": [[60.0] * 5] * 3 + [[-1.0] * 5]}, "tau_max", "positive numbers"),
    ({"tau_max": [[60.0] * 5] * 3 + [[2e4] * 5]}, "tau_max", "(0, 10000] m/s^2 (entry [3][0]"),
    ({"tau_max": [[60.0] * 5] * 3 + ["x"]}, "tau_max", "a number"),
    ({"plant": {"vehicles": [{}] * 4}}, "plant.vehicles", "a known key: one of ['kind']"),
])
def test_bad_tau_max_rows(overrides, field, allowed) -> None:
    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", **overrides)
    assert err.value.field == field and allowed in err.value.allowed
    assert str(err.value).startswith(f"{field}: got ")


@pytest.mark.parametrize(("vehicles", "field", "allowed"), [
    ([{}] * 3, "plant.vehicles", "null or a list of 4 mappings (one per vehicle); got 3"),
    ([{}] * 3 + [{"mas": 20.0}], "plant.vehicles[3].mas", "a known key: one of ['mass'"),
    ([{}] * 3 + [{"mass": -1.0}], "plant.vehicles[3].mass", "> 0"),
    ([{}] * 3 + [{"tau_max": [1.0, 2.0]}], "plant.vehicles[3].tau_max", "5 numbers"),
    ([{}] * 3 + [{"tau_max": [1.0, 1.0, 1.0, 1.0, 0.0]}], "plant.vehicles[3].tau_max",
     "all > 0"),
    ([{}] * 3 + [{"mass": 1e7}], "plant.vehicles[3].mass", "[-1e+06, 1e+06]"),
    ([{}] * 3 + [{"mass": "heavy"}], "plant.vehicles[3].mass", "a number"),
    ([{}] * 3 + [7], "plant.vehicles", "null or a mapping"),
])
def test_bad_plant_vehicles(vehicles, field, allowed) -> None:
    with pytest.raises(ConfigError) as err:
        _nonlinear(vehicles)
    assert err.value.field == field and allowed in err.value.allowed
    assert str(err.value).startswith(f"{field}: got ")
