"""The nonlinear 5-DOF plant on every backend: JAX (jit) and torch equal numpy float64.

Over 300 env steps with autoresets and random actions, on ``nonlinear_3d`` (model error, an
unknown current, thruster limits), on HeterogeneousBlueROV2's scenario (two kinds of vehicle,
each advanced with its own model) and on a narrow pitch envelope that ends episodes often:
the done flags are equal and every number agrees to 1e-12 relative (the plant's state, the
lumped disturbance the observers are scored against, observations and rewards). The module's
step functions with every option (a coupled M, a known current, forces, saturation) agree
the same way; a float32 state stays float32. Then the compiled JAX trainer builds a grid cell
of NonlinearBlueROV2 and runs one PPO iteration.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl import nonlinear as nl
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.tasks import get_task

B, STEPS = 4, 300

SCENARIOS = {
    "nonlinear_3d": lambda: load_config("nonlinear_3d", max_cycles=100),
    "heterogeneous": lambda: get_task("HeterogeneousBlueROV2-v0").scenario(max_cycles=100),
    # the termination reward term too (compared in the reward)
    "pitch_envelope": lambda: load_config("nonlinear_3d", max_cycles=100,
                                          plant={"max_pitch": 0.3},
                                          reward={"termination": 1.0}),
}


def _run(xp, cfg, actions) -> list[list[np.ndarray]]:
    """Per step: the state's p, v, nu, the scored (lumped) disturbance, obs, reward,
    out_of_envelope (float) and the done flags."""
    with backend.x64(xp):
        sim = Sim(cfg, xp)

        def step(state, action):
            res = sim.env_step(state, action)
            return res, sim.scored_disturbance(res.state)

        if backend.is_jax(xp):
            import jax
            step = jax.jit(step)
        state = sim.init(initial_keys(np.random.SeedSequence(5).spawn(B)))
        out = []
        for a in actions:
            res, lumped = step(state, xp.asarray(a, dtype=sim.dtype))
            state = res.state
            out.append([backend.to_numpy(x) for x in
                        (state.p, state.v, state.nu, lumped, res.obs, res.reward,
                         res.infos["out_of_envelope"], res.done)])
        return out


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def scenario(request):
    cfg = SCENARIOS[request.param]()
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, cfg.n_vehicles, cfg.n_dof, B))
    return request.param, cfg, actions, _run(namespace("numpy"), cfg, actions)


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_nonlinear_plant_equals_numpy(scenario, name) -> None:
    pytest.importorskip(name)
    which, cfg, actions, ref = scenario
    got = _run(namespace(name), cfg, actions)
    assert sum(int(r[-1].sum()) for r in ref) >= B  # the run crosses episode ends
    if which == "pitch_envelope":  # some of them by leaving the envelope
        assert sum(int(np.any(r[-2] > 0, axis=0).sum()) for r in ref) >= 1
    for k, (g, r) in enumerate(zip(got, ref, strict=True)):
        np.testing.assert_array_equal(g[-1], r[-1], err_msg=f"done flags at step {k}")
        for x, y in zip(g[:-1], r[:-1], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")


def _linearized_step(eta, nu, a, omega_bar):
    """Every option of the step path: model error, a known current, forces, saturation."""
    true = nl.VehicleParams(x_g=0.01, added_mass_vr=0.05)  # M not diagonal
    nominal = nl.model_error(true, 0.2, np.random.default_rng(3))
    current = np.array([0.3, -0.2, 0.1])
    eta, nu = nl.rk4_step_linearized(eta, nu, a, nominal, true, 0.05, 3, omega_bar=omega_bar,
                                     nu_c_earth=current, nu_c_hat=0.5 * current,
                                     tau_max=true.tau_max)
    return eta, nu, nl.body_to_earth(eta, nu), nl.pitch_ok(eta, 0.6)


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_step_functions_equal_numpy(name) -> None:
    """The module's functions on arrays of the backend (jitted on JAX), shape (N, B, 5)."""
    pytest.importorskip(name)
    rng = np.random.default_rng(4)
    args = [rng.normal(0.0, s, (3, 64, 5)) for s in (0.5, 0.5, 2.0, 5.0)]
    ref = _linearized_step(*args)
    assert 0 < ref[-1].sum() < ref[-1].size  # some states outside the envelope
    xp = namespace(name)
    with backend.x64(xp):
        step = _linearized_step
        if backend.is_jax(xp):
            import jax
            step = jax.jit(step)
        got = step(*(xp.asarray(x) for x in args))
        for g, r in zip(got, ref, strict=True):
            np.testing.assert_allclose(backend.to_numpy(g), r, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_float32_state_stays_float32(name) -> None:
    """No constant promotes a float32 state (the JAX trainer's dtype) to float64."""
    pytest.importorskip(name)
    cfg = get_task("HeterogeneousBlueROV2-v0").scenario()
    xp = namespace(name)
    with backend.x64(xp):
        sim = Sim(cfg, xp, xp.float32)
        state = sim.init(initial_keys(np.random.SeedSequence(1).spawn(2)))
        state = sim.step(state, xp.zeros((cfg.n_vehicles, cfg.n_dof, 2), dtype=xp.float32))
        assert {str(x.dtype) for x in (state.p, state.v, state.nu)} <= {"float32",
                                                                        "torch.float32"}


def test_jax_trainer_builds_a_nonlinear_grid_cell(tmp_path: Path) -> None:
    """make_learner on a NonlinearBlueROV2 cell (the grid extended by that task, tiny PPO
    settings): one compiled iteration with finite losses and parameters."""
    jax = pytest.importorskip("jax")
    from uuv_marl.agents import grid as grid_mod
    from uuv_marl.agents.config import with_overrides
    from uuv_marl.agents.jax_train import make_learner

    base = grid_mod.load_grid()
    grid = dataclasses.replace(
        base, tasks={**base.tasks, "NonlinearBlueROV2-v0": grid_mod.TaskEntry("smdo_apf")})
    cfg = grid_mod.cell_config(grid, grid_mod.Cell("NonlinearBlueROV2-v0", "residual", 0),
                               tmp_path)
    assert cfg.env_scenario().plant.kind == "nonlinear_5dof"
    hp = dict(cfg.algorithm.hyperparameters, n_steps=2, batch_size=32, n_epochs=1)
    ppo = make_learner(with_overrides(cfg, algorithm={"copies": 8, "hyperparameters": hp}))
    with backend.x64(ppo.env.xp):
        state = ppo.init()
        state, metrics = ppo.iteration(state)
        leaves = jax.tree_util.tree_leaves((state.params, metrics))
    assert leaves and all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
