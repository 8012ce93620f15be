"""The pure controller (uuv_marl.baselines.controllers.init_state / act) on torch and JAX equals
numpy.

Method: one numpy closed loop (``smdo_apf`` driving a Fleet, B = 4, 300 steps, with partial
resets of some copies at steps 60, 150 and 151) records the observation sequence and the
``fresh`` masks; every variant's controller then runs open loop over that same sequence on
each backend, and its actions and reported estimates are compared with the numpy float64
reference (the stateful FormationController, which the first test pins to the pure API bit
for bit). Same inputs, so any difference is the backend's arithmetic, not a diverging loop.
JAX runs the whole sequence as one ``jax.jit``-compiled ``lax.scan``.

Error measure: ``max |x - ref| / max |ref|`` over the whole (T, B, N, D) series.

* float64, every variant: <= 1e-12 (measured <= 2e-15 for actions, <= 1.2e-14 for the SMDO's
  filtered estimate). The SMDO's and super-twisting's ``sign(e)`` could in principle resolve a
  1-ulp difference the other way; that needs ``|e| < ~1e-16`` while on these disturbed
  scenarios ``|e|`` stays ``~dt^2`` to ``~dt`` away from zero, and it did not happen.
* float32, the smooth variants only (``ndo_apf``, ``apf``, ``none``): actions <= 1e-5 and
  estimates <= 1e-4. Rounding the observation to float32 (2^-24 ~ 6e-8 relative) and ~10
  float32 operations in the law give ~1e-6 on the actions (measured <= 5e-7); the NDO
  differences velocities, ``(v_k - v_{k-1})/dt`` with ``|v| <= ~5 m/s`` and dt = 0.01 s, an
  absolute error up to ``2 * 6e-8 * 5 / 0.01 ~ 6e-5`` m/s^2 on estimates of order 1
  (measured <= 4e-6). The SMDO and super-twisting variants are excluded in float32: there
  ``|e|`` is comparable to the float32 rounding of ``v``, so ``sign(e)`` does flip and one flip
  moves ``v_s`` by 2K (measured differences up to 0.6 of the action range).

Tests skip cleanly when torch or JAX is not installed; the CUDA case runs only with a GPU.
"""

from __future__ import annotations

import contextlib
from functools import cache

import numpy as np
import pytest

from uuv_marl.baselines.controllers import (
    VARIANTS,
    FormationController,
    NoObserverState,
    act,
    controller_params,
    init_state,
)
from uuv_marl.config import load_config
from uuv_marl.fleet import Fleet
from uuv_marl.potential import pairwise_differences, potential, repulsion, zeta

BATCH, STEPS = 4, 300
RESETS = {60: [0], 150: [0, 2], 151: [3]}  # step -> copies reset just before that step
CONFIGS = ("paper_3d", "challenge_current")
SMOOTH = ("ndo_apf", "apf", "none")
F64_TOL = 1e-12
F32_ACTION_TOL, F32_ESTIMATE_TOL = 1e-5, 1e-4


@cache
def recorded(cfg_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Observations (T, B, N, obs_dim) float64 and fresh masks (T, B) of a numpy closed loop."""
    cfg = load_config(cfg_name)
    fleet = Fleet(cfg, BATCH)
    fleet.reset(seed=1)
    ctrl = FormationController(cfg, "smdo_apf")
    ctrl.reset(BATCH)
    obs_seq, fresh_seq = [], []
    for k in range(STEPS):
        fresh = np.full(BATCH, k == 0)
        if k in RESETS:
            fresh[RESETS[k]] = True
            ctrl.reset(BATCH, mask=fresh)
        obs = fleet.observe(np.float64)
        obs_seq.append(obs.copy())
        fresh_seq.append(fresh)
        fleet.step(ctrl.act(obs))
    return np.stack(obs_seq), np.stack(fresh_seq)


@cache
def reference(cfg_name: str, variant: str) -> tuple[np.ndarray, np.ndarray]:
    """The stateful FormationController over the recorded sequence: actions, estimates."""
    cfg = load_config(cfg_name)
    obs, fresh = recorded(cfg_name)
    ctrl = FormationController(cfg, variant)
    ctrl.reset(BATCH)
    actions, estimates = [], []
    for k in range(STEPS):
        if k in RESETS:
            ctrl.reset(BATCH, mask=fresh[k])
        actions.append(ctrl.act(obs[k]))
        est = ctrl.estimate
        estimates.append(np.zeros_like(actions[-1]) if est is None else est.copy())
    return np.stack(actions), np.stack(estimates)


def relative_error(got: np.ndarray, want: np.ndarray) -> float:
    """max |got - want| / max |want| (the absolute error when want is all zeros)."""
    scale = float(np.max(np.abs(want)))
    err = float(np.max(np.abs(np.asarray(got, dtype=np.float64) - want)))
    return err / scale if scale > 0.0 else err


def check(got_actions, got_estimates, cfg_name, variant, action_tol, estimate_tol) -> None:
    want_a, want_e = reference(cfg_name, variant)
    assert np.max(np.abs(want_a)) > 0.1  # a non-trivial sequence
    if VARIANTS[variant][0] is not None:
        assert np.max(np.abs(want_e)) > 0.1  # the observer really estimates something
    assert got_actions.shape == want_a.shape and got_estimates.shape == want_e.shape
    assert relative_error(got_actions, want_a) <= action_tol
    assert relative_error(got_estimates, want_e) <= estimate_tol


# ----------------------------------------------------------------------------- numpy


@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_pure_numpy_equals_the_controller_class_bit_for_bit(cfg_name, variant) -> None:
    params = controller_params(load_config(cfg_name), variant)
    obs, fresh = recorded(cfg_name)
    state = init_state(params, obs[0])
    actions, estimates = [], []
    for k in range(STEPS):
        state, action, estimate = act(params, state, obs[k], fresh[k])
        actions.append(action)
        estimates.append(estimate)
    want_a, want_e = reference(cfg_name, variant)
    np.testing.assert_array_equal(np.stack(actions), want_a)
    np.testing.assert_array_equal(np.stack(estimates), want_e)


def test_params_are_value_hashable_static_arguments() -> None:
    """Two builds of the same variant are equal with equal hashes (no jit recompilation);
    another variant or other gains are not equal."""
    cfg = load_config("paper_3d")
    a, b = controller_params(cfg, "smdo_apf"), controller_params(cfg, "smdo_apf")
    assert a is not b and a == b and hash(a) == hash(b)
    assert a != controller_params(cfg, "ndo_apf")
    other = load_config("paper_3d", controller={"smdo": {"K": [1.1, 1.1, 1.1, 1.1, 1.2]}})
    assert controller_params(other, "smdo_apf") != a
    assert isinstance(init_state(controller_params(cfg, "apf"), recorded("paper_3d")[0][0]),
                      NoObserverState)


# ----------------------------------------------------------------------------- torch


def run_torch(cfg_name: str, variant: str, dtype, device: str) -> tuple[np.ndarray, np.ndarray]:
    import torch

    params = controller_params(load_config(cfg_name), variant)
    obs_np, fresh_np = recorded(cfg_name)
    obs = torch.asarray(obs_np, dtype=dtype, device=device)
    fresh = torch.asarray(fresh_np, device=device)
    state = init_state(params, obs[0])
    actions, estimates = [], []
    for k in range(STEPS):
        state, action, estimate = act(params, state, obs[k], fresh[k])
        assert action.dtype == dtype and action.device.type == device
        actions.append(action)
        estimates.append(estimate)
    return (torch.stack(actions).double().cpu().numpy(),
            torch.stack(estimates).double().cpu().numpy())


@pytest.mark.parametrize("device", ["cpu", "cuda"])
@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_torch_float64_equals_numpy(cfg_name, variant, device) -> None:
    torch = pytest.importorskip("torch")
    if device == "cuda" and not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    got_a, got_e = run_torch(cfg_name, variant, torch.float64, device)
    check(got_a, got_e, cfg_name, variant, F64_TOL, F64_TOL)


@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("variant", SMOOTH)
def test_torch_float32_within_tolerance(cfg_name, variant) -> None:
    torch = pytest.importorskip("torch")
    got_a, got_e = run_torch(cfg_name, variant, torch.float32, "cpu")
    check(got_a, got_e, cfg_name, variant, F32_ACTION_TOL, F32_ESTIMATE_TOL)


# ----------------------------------------------------------------------------- JAX


def run_jax(cfg_name: str, variant: str, dtype) -> tuple[np.ndarray, np.ndarray]:
    """The whole sequence as one jitted lax.scan over (obs, fresh)."""
    import jax
    import jax.numpy as jnp

    params = controller_params(load_config(cfg_name), variant)
    obs_np, fresh_np = recorded(cfg_name)
    obs, fresh = jnp.asarray(obs_np, dtype=dtype), jnp.asarray(fresh_np)
    state0 = init_state(params, obs[0])

    def body(state, x):
        state, action, estimate = act(params, state, x[0], x[1])
        return state, (action, estimate)

    @jax.jit
    def run(state, obs, fresh):
        return jax.lax.scan(body, state, (obs, fresh))

    _, (actions, estimates) = run(state0, obs, fresh)
    assert actions.dtype == dtype
    return np.asarray(actions, dtype=np.float64), np.asarray(estimates, dtype=np.float64)


@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_jax_jit_float64_equals_numpy(cfg_name, variant) -> None:
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    with jax.enable_x64(True):
        got_a, got_e = run_jax(cfg_name, variant, jnp.float64)
    check(got_a, got_e, cfg_name, variant, F64_TOL, F64_TOL)


@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("variant", SMOOTH)
def test_jax_jit_float32_within_tolerance(cfg_name, variant) -> None:
    pytest.importorskip("jax")
    import jax.numpy as jnp

    got_a, got_e = run_jax(cfg_name, variant, jnp.float32)
    check(got_a, got_e, cfg_name, variant, F32_ACTION_TOL, F32_ESTIMATE_TOL)


def test_jax_jit_with_static_params_and_no_fresh_mask() -> None:
    """The documented form ``jax.jit(act, static_argnums=0)``: a rebuilt, equal params object
    reuses the compiled step; ``fresh=None`` equals an all-False mask; the state is a pytree."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    with jax.enable_x64(True):
        cfg = load_config("paper_3d")
        obs_np, fresh_np = recorded("paper_3d")
        obs = jnp.asarray(obs_np)
        traces = []

        def counted_act(params, state, obs, fresh):
            traces.append(fresh is None)  # runs once per trace, not per call
            return act(params, state, obs, fresh)

        step = jax.jit(counted_act, static_argnums=0)
        state = init_state(controller_params(cfg, "smdo_apf"), obs[0])
        assert len(jax.tree_util.tree_leaves(state)) == 4  # z, e_o, v_s, estimate
        state, _, _ = step(controller_params(cfg, "smdo_apf"), state, obs[0], jnp.asarray(
            fresh_np[0]))
        actions = []
        for k in range(1, 40):
            fresh = None if k % 2 else jnp.zeros(BATCH, dtype=bool)
            state, action, _ = step(controller_params(cfg, "smdo_apf"), state, obs[k], fresh)
            actions.append(np.asarray(action))
        # one trace with a mask, one without: rebuilding equal params did not retrace
        assert sorted(traces) == [False, True]
    want, _ = reference("paper_3d", "smdo_apf")
    assert relative_error(np.stack(actions), want[1:40]) <= F64_TOL


# ----------------------------------------------------------------------------- potential


@pytest.mark.parametrize("backend", ["torch", "jax"])
@pytest.mark.parametrize("kind", ["paper", "barrier"])
def test_potential_functions_equal_numpy(backend, kind) -> None:
    """zeta, potential and repulsion (both kinds, distances inside the collision sphere, on the
    band and beyond r_s, one coincident pair) in float64 on torch / JAX against numpy."""
    rng = np.random.default_rng(7)
    p = rng.uniform(-0.8, 0.8, size=(5, 4, 3))
    p[0, 1] = p[0, 0]  # coincident vehicles: zero force, no NaN
    d_vec, mask = pairwise_differences(p)
    dist = np.linspace(0.0, 1.5, 301)
    args = (0.2, 0.1, 1.0)  # beta_bar, r_c, r_s
    want = (zeta(dist, *args, kind), potential(dist, *args, kind),
            repulsion(d_vec, mask, 5.0, *args, kind))
    assert np.all(np.isfinite(want[2])) and np.max(np.abs(want[2])) > 1.0

    if backend == "torch":
        conv, ctx = pytest.importorskip("torch").asarray, contextlib.nullcontext()
    else:
        jax = pytest.importorskip("jax")
        import jax.numpy as jnp

        conv, ctx = jnp.asarray, jax.enable_x64(True)
    with ctx:
        dv, mk = pairwise_differences(conv(p))
        got = (zeta(conv(dist), *args, kind), potential(conv(dist), *args, kind),
               repulsion(dv, mk, 5.0, *args, kind))
        got = tuple(np.asarray(g) for g in got)
        np.testing.assert_array_equal(np.asarray(mk), mask)
    assert all(g.dtype == np.float64 for g in got)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-13, atol=1e-13 * float(np.max(np.abs(w))))
