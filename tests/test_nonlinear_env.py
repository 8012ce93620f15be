"""The nonlinear 5-DOF plant as an env option (plant.kind: nonlinear_5dof)."""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import formation_v0, load_config
from uuv_marl.baselines.controllers import FormationController
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet

EXACT = {"model_error": 0.0, "current": [0.0, 0.0, 0.0], "thruster_limits": False,
         "substeps": 4}


def closed_loop(cfg, steps: int, variant: str) -> np.ndarray:
    fleet = Fleet(cfg, 1)
    fleet.reset(seed=0)
    policy = FormationController(cfg, variant)
    policy.reset(1)
    traj = [fleet.p.copy()]
    for _ in range(steps):
        fleet.step(policy.act(fleet.observe(np.float64)))
        traj.append(fleet.p.copy())
    return np.stack(traj)


@pytest.mark.parametrize("variant", ["ndo_apf", "none"])
def test_exact_linearization_matches_double_integrator_over_10s(variant):
    """Exact nominal model, no disturbance or current: η̈ = τ, so the fleets coincide.

    The SMDO variants are left out on purpose: K·sgn(e_o) turns the 1e-15 rounding
    difference between the two plants' arithmetic into a full ±K switch (measured: 0.06 m
    apart after 10 s), which says nothing about the linearization.
    """
    base = dict(disturbance=[{"kind": "none"}], max_cycles=1000)
    nl = load_config("nonlinear_3d", plant=EXACT, **base)
    di = load_config("nonlinear_3d", plant={"kind": "double_integrator"}, **base)
    a, b = closed_loop(nl, 1000, variant), closed_loop(di, 1000, variant)
    assert np.abs(a).max() > 5.0  # the fleet actually moved along the helix
    assert np.abs(a - b).max() < 1e-8


def test_model_error_is_compensated_by_the_observer():
    cfg = load_config("nonlinear_3d", max_cycles=1500)
    final = {}
    for variant in ("smdo_apf", "apf"):
        fleet = Fleet(cfg, 1)
        fleet.reset(seed=0)
        policy = FormationController(cfg, variant)
        policy.reset(1)
        for _ in range(1500):
            fleet.step(policy.act(fleet.observe(np.float64)))
            if fleet.terminated[0]:
                break
        final[variant] = (np.linalg.norm(fleet.e_p[0], axis=-1).mean(), fleet.terminated[0])
    assert final["smdo_apf"][0] < 0.2 and not final["smdo_apf"][1]
    # without an observer the lumped disturbance pitches the vehicles out of the envelope
    assert final["apf"][1] or final["apf"][0] > 5 * final["smdo_apf"][0]


def test_pitch_envelope_terminates_with_a_reason_never_nan():
    env = formation_v0.parallel_env("nonlinear_3d", plant={"max_pitch": 0.05})
    env.reset(seed=0)
    push = {a: np.array([0, 0, 0, 1, 0], np.float32) for a in env.agents}
    for _ in range(200):
        obs, rew, term, trunc, infos = env.step(push)
        assert all(np.isfinite(o).all() for o in obs.values())
        if any(term.values()):
            break
    assert all(term.values())
    assert max(i["out_of_envelope"] for i in infos.values()) == 1.0
    assert env.agents == []


@pytest.mark.parametrize("override, field", [
    ({"kind": "rigid"}, "plant.kind"),
    ({"model_error": 1.5}, "plant.model_error"),
    ({"max_pitch": 1.6}, "plant.max_pitch"),
    ({"substeps": 0}, "plant.substeps"),
    ({"current": [0.1, 0.0]}, "plant.current"),
    ({"vehicle": {"mass": -1.0}}, "plant.vehicle.mass"),
    ({"vehicle": {"hull": 1.0}}, "plant.vehicle.hull"),
])
def test_plant_validation_names_the_field(override, field):
    with pytest.raises(ConfigError) as err:
        load_config("nonlinear_3d", plant=override)
    assert err.value.field.startswith(field)


def test_nonlinear_needs_3d():
    with pytest.raises(ConfigError, match="plant.kind"):
        load_config("paper_2d", plant={"kind": "nonlinear_5dof"})
