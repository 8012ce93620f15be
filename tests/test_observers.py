"""Tests for uuv_marl.baselines.observers on the sampled plant v_{k+1} = v_k + dt tau_k + int omega.

Numbers established here (paper gains m=3, n=5, Lambda1 = Lambda2 = I, K = 1.1, paper
disturbance, sup|omega| = 0.94, sup|omega_dot| = 0.23):

* SMDO, sign(): from |e_o(0)| = 0.5 the error enters the quasi-sliding band within 0.6 s and
  then stays in |e_o| <= dt (K + sup|omega|) = 0.0204 m/s at dt = 0.01 s (0.00204 at dt = 1e-3).
  The brief's |e_o| < 1e-2 at dt = 0.01 is therefore not reachable with sgn(); it holds at dt=1e-3.
* SMDO filtered estimate (T_f = 0.1 s), after 2 s: max |error| < 0.15 m/s^2 at dt = 0.01 (the
  filtered +-K switching ripple dominates) and < 0.04 at dt = 0.001. The running mean of v_s
  equals the mean disturbance up to the band: exact identity checked.
* SMDO sat variant (phi = 0.05): max |error| < 0.035 at dt = 0.01.
* NDO (lam = 5): exact exponential for constant omega; max lag error < 0.05 for the paper omega.
* Super-twisting (defaults k1 = 1.5, k2 = 1.1): max |error| < 0.02 after 2 s at dt = 0.01.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from uuv_marl.baselines.observers import (
    NDOParams,
    SMDOParams,
    SuperTwistingParams,
    ndo_init,
    ndo_step,
    restart,
    sig,
    smdo_init,
    smdo_step,
    sto_init,
    sto_step,
)
from uuv_marl.errors import ConfigError

SHAPE = (3, 4, 5)
# The paper disturbance: channel c is sin^2(x + s_c) cos(x + s_c + c_c) with x = 0.2 t, i.e.
# [sin^2 x cos(1+x), sin^2 x cos(2+x), sin^2 x cos(1+x), sin^2(1+x) cos x, sin^2(2+x) cos x].
_SHIFT = np.array([0.0, 0.0, 0.0, 1.0, 2.0])
_PHASE = np.array([1.0, 2.0, 1.0, -1.0, -2.0])
OMEGA_SUP = 0.9399  # max |omega| over all channels (numerically, 0.93984)


def paper_omega(t: float) -> np.ndarray:
    y = 0.2 * t + _SHIFT
    return np.sin(y) ** 2 * np.cos(y + _PHASE)


def paper_omega_integral(t0: float, t1: float) -> np.ndarray:
    """Exact int_{t0}^{t1} omega dt, from the primitive (y = 0.2 t + shift, c = phase)

    int sin^2(y) cos(y + c) dy = sin(y + c)/2 - sin(3y + c)/12 - sin(y - c)/4.
    """

    def prim(t: float) -> np.ndarray:
        y = 0.2 * t + _SHIFT
        c = _PHASE
        return (np.sin(y + c) / 2 - np.sin(3 * y + c) / 12 - np.sin(y - c) / 4) / 0.2

    return prim(t1) - prim(t0)


def const_omega(value: np.ndarray) -> tuple[Callable, Callable]:
    return (lambda t: value), (lambda t0, t1: value * (t1 - t0))


def zero_omega() -> tuple[Callable, Callable]:
    return const_omega(np.zeros(5))


def known_tau(k: int, dt: float, shape: tuple[int, ...]) -> np.ndarray:
    """An arbitrary, known, non-trivial control sequence, different per element."""
    phase = np.arange(int(np.prod(shape)), dtype=float).reshape(shape)
    return 0.8 * np.sin(0.7 * k * dt + phase) + 0.3 * np.cos(2.3 * k * dt - 0.5 * phase)


def simulate(
    params,
    omega_fns: tuple[Callable, Callable],
    dt: float,
    t_end: float,
    shape: tuple[int, ...] = SHAPE,
    v0: np.ndarray | None = None,
    perturb: Callable | None = None,
) -> dict[str, np.ndarray]:
    """Run the sampled plant open loop with ``known_tau`` and record the observer outputs.

    Returns arrays over steps k = 1..n (time t_k = k dt): the state error field, the law
    estimate, the reported estimate, the true omega(t_k) and the mean omega over step k-1.
    """
    omega, omega_int = omega_fns
    v = np.random.default_rng(3).normal(size=shape) if v0 is None else v0.copy()
    state = params.init(v)
    if perturb is not None:
        state = perturb(state)
    n = int(round(t_end / dt))
    rec: dict[str, list] = {"err": [], "used": [], "rep": [], "omega": [], "mean": []}
    for k in range(n):
        tau = known_tau(k, dt, shape)
        w_int = np.broadcast_to(omega_int(k * dt, (k + 1) * dt), shape)
        v = v + dt * tau + w_int
        state, used, rep = params.step(state, v, tau, dt)
        err = state.e_o if hasattr(state, "e_o") else getattr(state, "e", np.zeros(shape))
        rec["err"].append(err)
        rec["used"].append(used)
        rec["rep"].append(rep)
        rec["omega"].append(np.broadcast_to(omega((k + 1) * dt), shape))
        rec["mean"].append(w_int / dt)
    out = {key: np.array(val) for key, val in rec.items()}
    out["t"] = dt * np.arange(1, n + 1)
    return out


def shift_z(offset: float) -> Callable:
    def f(state):
        return dataclasses.replace(state, z=state.z + offset)

    return f


def test_paper_omega_integral_is_exact() -> None:
    # Check the closed form against 20-point Gauss-Legendre, exact to rounding for this band.
    x, w = np.polynomial.legendre.leggauss(20)
    for t0, t1 in [(0.0, 0.01), (3.3, 3.31), (10.0, 17.0)]:
        h, m = (t1 - t0) / 2, (t1 + t0) / 2
        quad = h * sum(wi * paper_omega(m + h * xi) for xi, wi in zip(x, w, strict=True))
        np.testing.assert_allclose(paper_omega_integral(t0, t1), quad, rtol=1e-11, atol=1e-15)
    assert np.max(np.abs(paper_omega(np.linspace(0, 40, 40001)[:, None]))) < OMEGA_SUP


def test_sig_is_odd_signed_power() -> None:
    e = np.array([-8.0, -1.0, 0.0, 1.0, 32.0])
    np.testing.assert_allclose(sig(e, 0.6), [-(8**0.6), -1.0, 0.0, 1.0, 8.0])
    assert np.all(np.isfinite(sig(-np.abs(e), 3 / 5)))


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_smdo_reaches_quasi_sliding_band(dt: float) -> None:
    p = SMDOParams()  # paper gains
    res = simulate(p, (paper_omega, paper_omega_integral), dt, 8.0, perturb=shift_z(0.5))
    band = dt * (1.1 + OMEGA_SUP)
    abs_err = np.max(np.abs(res["err"]), axis=(1, 2, 3))
    assert abs_err[0] > 0.4  # it did start off the surface
    inside = abs_err <= band * 1.0001
    first = int(np.argmax(inside))
    assert inside[first] and res["t"][first] < 0.6
    assert np.all(inside[first:]), "left the quasi-sliding band after reaching it"
    after_2s = abs_err[res["t"] >= 2.0]
    if dt <= 0.001:
        assert np.max(after_2s) < 1e-2
    else:
        # With sgn() at dt = 0.01 the band is ~0.02: |e_o| < 1e-2 is not achievable.
        assert 1e-2 < np.max(after_2s) <= band * 1.0001


@pytest.mark.parametrize(("dt", "tol"), [(0.01, 0.15), (0.001, 0.04)])
def test_smdo_filtered_estimate_tracks_paper_disturbance(dt: float, tol: float) -> None:
    p = SMDOParams()
    res = simulate(p, (paper_omega, paper_omega_integral), dt, 12.0)
    late = res["t"] >= 2.0
    err = np.abs(res["rep"] - res["omega"])[late]
    assert np.max(err) < tol
    # The raw switching term is not a usable estimate at dt = 0.01: it chatters by ~K.
    raw = np.abs(res["used"] - res["omega"])[late]
    if dt == 0.01:
        assert np.max(raw) > 0.5
    # Equivalent control: sum_k dt v_s,k = sum_k int omega + e_o,start - e_o,end exactly, so the
    # mean of v_s over any window equals the mean disturbance to within 2 band / window length.
    m = int(round(1.0 / dt))
    k0 = int(round(2.0 / dt))
    mean_vs = res["used"][k0 + 1 : k0 + 1 + m].mean(axis=0)
    mean_w = res["mean"][k0 + 1 : k0 + 1 + m].mean(axis=0)
    band = dt * (1.1 + OMEGA_SUP)
    assert np.max(np.abs(mean_vs - mean_w)) <= 2 * band / (m * dt) + 1e-12


def test_smdo_sat_variant_is_smooth_and_accurate() -> None:
    p = SMDOParams(sign="sat", boundary_layer=0.05)
    res = simulate(p, (paper_omega, paper_omega_integral), 0.01, 12.0, perturb=shift_z(-0.5))
    late = res["t"] >= 2.0
    assert np.max(np.abs(res["rep"] - res["omega"])[late]) < 0.035
    # The law's estimate itself is smooth: step-to-step change far below the 2K of sign().
    assert np.max(np.abs(np.diff(res["used"][late], axis=0))) < 0.05
    # Inside the layer, e_o ~ -phi omega / K.
    assert np.max(np.abs(res["err"][late])) < 0.05


def test_smdo_sat_rejects_too_thin_layer_for_dt() -> None:
    p = SMDOParams(sign="sat", boundary_layer=0.001)
    state = p.init(np.zeros(SHAPE))
    with pytest.raises(ConfigError) as err:
        p.step(state, np.zeros(SHAPE), np.zeros(SHAPE), 0.01)
    assert err.value.field == "boundary_layer"


def test_zero_disturbance_keeps_estimates_near_zero() -> None:
    dt = 0.01
    # SMDO from an initial error of 0.3 m/s: v_s settles in the band of width dt K.
    res = simulate(SMDOParams(), zero_omega(), dt, 6.0, perturb=shift_z(0.3))
    late = res["t"] >= 2.0
    assert np.max(np.abs(res["err"][late])) <= dt * 1.1 * 1.0001
    assert np.max(np.abs(res["rep"][late])) < 0.08
    # Unperturbed start with omega = 0: z and v evolve by identical float operations, e_o = 0.
    res0 = simulate(SMDOParams(), zero_omega(), dt, 2.0)
    assert np.all(res0["err"] == 0.0) and np.all(res0["rep"] == 0.0)
    # NDO: the measured mean disturbance is zero up to rounding of (v_k - v_{k-1})/dt - tau.
    res = simulate(NDOParams(), zero_omega(), dt, 6.0)
    assert np.max(np.abs(res["rep"])) < 1e-11
    # Super-twisting from an initial velocity-estimate error: w returns to a dt k2 band.
    p = SuperTwistingParams()
    res = simulate(
        p, zero_omega(), dt, 10.0, perturb=lambda s: dataclasses.replace(s, v_hat=s.v_hat + 0.3)
    )
    assert np.max(np.abs(res["rep"][res["t"] >= 5.0])) < 3 * dt * 1.1
    assert np.max(np.abs(res["err"][res["t"] >= 5.0])) < 1e-3


@pytest.mark.parametrize("lam", [5.0, [1.0, 2.0, 4.0, 8.0, 30.0]])
def test_ndo_constant_disturbance_matches_closed_form(lam) -> None:
    dt = 0.01
    c = np.array([0.5, -0.3, 0.9, -1.0, 0.2])
    p = NDOParams(lam=lam)
    res = simulate(p, const_omega(c), dt, 3.0)
    lam_arr = np.broadcast_to(np.asarray(lam, float), (5,))
    expected = c * (1.0 - np.exp(-lam_arr * res["t"][:, None]))
    np.testing.assert_allclose(
        res["rep"],
        np.broadcast_to(expected[:, None, None, :], res["rep"].shape),
        rtol=1e-9,
        atol=1e-12,
    )
    np.testing.assert_array_equal(res["used"], res["rep"])


def test_ndo_tracks_paper_disturbance_with_lag() -> None:
    p = NDOParams(lam=5.0)
    res = simulate(p, (paper_omega, paper_omega_integral), 0.01, 12.0)
    err = np.abs(res["rep"] - res["omega"])[res["t"] >= 2.0]
    # Lag error ~ sup|omega_dot| / lam = 0.23 / 5.
    assert np.max(err) < 0.05
    assert np.max(err) > 0.02  # and it is a lag, not exact


def test_super_twisting_converges() -> None:
    p = SuperTwistingParams()
    res = simulate(
        p,
        (paper_omega, paper_omega_integral),
        0.01,
        12.0,
        perturb=lambda s: dataclasses.replace(s, v_hat=s.v_hat - 0.2),
    )
    err = np.max(np.abs(res["rep"] - res["omega"]), axis=(1, 2, 3))
    assert err[0] > 0.5  # w starts at 0 while omega_5(0) = 0.83
    assert np.max(err[res["t"] >= 2.0]) < 0.02
    assert np.max(np.abs(res["err"][res["t"] >= 2.0])) < 1e-3


def test_super_twisting_from_bound_rule() -> None:
    p = SuperTwistingParams.from_bound(0.6)
    assert float(p.k1) == pytest.approx(1.5 * np.sqrt(0.6))
    assert float(p.k2) == pytest.approx(1.1 * 0.6)
    res = simulate(p, (paper_omega, paper_omega_integral), 0.01, 12.0)
    assert np.max(np.abs(res["rep"] - res["omega"])[res["t"] >= 6.0]) < 0.02
    with pytest.raises(ConfigError) as err:
        SuperTwistingParams.from_bound(-1.0)
    assert err.value.field == "lipschitz"


@pytest.mark.parametrize(
    "params",
    [SMDOParams(), SMDOParams(sign="sat"), NDOParams(), SuperTwistingParams()],
    ids=["smdo", "smdo_sat", "ndo", "sto"],
)
def test_closed_loop_cancels_disturbance(params) -> None:
    # tau_k = -2 v_k - used_k (Eq 23's "- v_s"): with a correct sign the velocity is regulated to
    # near zero; without compensation it settles at ~omega / 2 (up to 0.47 m/s).
    dt, shape = 0.01, (2, 1, 5)
    results = {}
    for compensate in (True, False):
        v = np.ones(shape)
        state, used = params.init(v), np.zeros(shape)
        vmax = 0.0
        for k in range(1200):
            tau = -2.0 * v - (used if compensate else 0.0)
            v = v + dt * tau + paper_omega_integral(k * dt, (k + 1) * dt)
            state, used, _ = params.step(state, v, tau, dt)
            if (k + 1) * dt >= 6.0:
                vmax = max(vmax, float(np.max(np.abs(v))))
        results[compensate] = vmax
    assert results[False] > 0.3
    assert results[True] < 0.05


@pytest.mark.parametrize(
    ("init", "step", "params"),
    [
        (smdo_init, smdo_step, SMDOParams(K=[1.1, 1.2, 1.3, 1.4, 1.5])),
        (ndo_init, ndo_step, NDOParams()),
        (sto_init, sto_step, SuperTwistingParams()),
    ],
    ids=["smdo", "ndo", "sto"],
)
def test_batch_equals_per_element(init, step, params) -> None:
    dt, n = 0.01, 150
    rng = np.random.default_rng(11)
    v0 = rng.normal(size=SHAPE)
    taus = rng.normal(size=(n, *SHAPE))

    def run(v: np.ndarray, tau_seq: np.ndarray) -> np.ndarray:
        state = init(v, params)
        outs = []
        for k in range(n):
            v = v + dt * tau_seq[k] + paper_omega_integral(k * dt, (k + 1) * dt)
            state, used, rep = step(state, v, tau_seq[k], dt, params)
            outs.append(np.stack([used, rep]))
        return np.array(outs)

    batched = run(v0, taus)
    for b in range(SHAPE[0]):
        for i in range(SHAPE[1]):
            single = run(v0[b : b + 1, i : i + 1], taus[:, b : b + 1, i : i + 1])
            np.testing.assert_allclose(batched[:, :, b, i], single[:, :, 0, 0], rtol=0, atol=1e-13)


def test_init_state_and_uniform_interface() -> None:
    v = np.arange(60, dtype=float).reshape(SHAPE)
    for p in (SMDOParams(), NDOParams(), SuperTwistingParams()):
        s = p.init(v)
        assert s.used.shape == SHAPE and np.all(s.used == 0) and np.all(s.reported == 0)
    s = smdo_init(v)
    np.testing.assert_array_equal(s.z, v)
    assert s.z is not v  # the state owns its arrays


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"m": 2}, "m"),
        ({"n": 4}, "n"),
        ({"m": 5, "n": 5}, "m"),
        ({"m": 7, "n": 5}, "m"),
        ({"m": 3.0}, "m"),
        ({"m": 0.6}, "m"),
        ({"m": -3}, "m"),
        ({"n": True}, "n"),
        ({"lambda1": -1.0}, "lambda1"),
        ({"lambda2": [1.0, -1.0, 1.0, 1.0, 1.0]}, "lambda2"),
        ({"K": 0.0}, "K"),
        ({"K": -1.1}, "K"),
        ({"K": [[1.0]]}, "K"),
        ({"K": "big"}, "K"),
        ({"filter_tau": 0.0}, "filter_tau"),
        ({"sign": "tanh"}, "sign"),
        ({"boundary_layer": -0.1}, "boundary_layer"),
    ],
)
def test_smdo_bad_params_name_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        SMDOParams(**kwargs)
    assert err.value.field == field
    assert str(err.value).startswith(f"{field}:")


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: NDOParams(lam=0.0), "lam"),
        (lambda: NDOParams(lam=[1.0, -2.0]), "lam"),
        (lambda: SuperTwistingParams(k1=-1.0), "k1"),
        (lambda: SuperTwistingParams(k2=0.0), "k2"),
        (lambda: SuperTwistingParams(k2=float("inf")), "k2"),
    ],
)
def test_other_bad_params_name_field(factory, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        factory()
    assert err.value.field == field


def test_bad_step_inputs_name_field() -> None:
    v = np.zeros(SHAPE)
    with pytest.raises(ConfigError) as err:
        SMDOParams(K=[1.0, 1.0, 1.0]).init(v)  # 3 gains for D = 5
    assert err.value.field == "K"
    for p in (SMDOParams(), NDOParams(), SuperTwistingParams()):
        with pytest.raises(ConfigError) as err:
            p.step(p.init(v), v, v, 0.0)
        assert err.value.field == "dt"


# ----------------------------------------------------------------------------- array-API form


def test_params_compare_and_hash_by_value() -> None:
    """Equal gains (list or array, int or float) give equal params with equal hashes, so a
    params object can be a static jax.jit argument; any changed field makes them differ."""
    a = SMDOParams(K=[1.1, 1.2, 1.3, 1.4, 1.5], m=3, n=5)
    b = SMDOParams(K=np.array([1.1, 1.2, 1.3, 1.4, 1.5]), m=3, n=5)
    assert a == b and hash(a) == hash(b)
    assert a != SMDOParams(K=[1.1, 1.2, 1.3, 1.4, 1.6])
    assert a != SMDOParams(K=[1.1, 1.2, 1.3, 1.4, 1.5], sign="sat")
    assert NDOParams(lam=5) == NDOParams(lam=5.0) and hash(NDOParams(lam=5)) == hash(NDOParams())
    assert NDOParams(lam=5.0) != NDOParams(lam=[5.0])  # a scalar and a length-1 vector differ
    assert SuperTwistingParams() != NDOParams()


@pytest.mark.parametrize("params", [SMDOParams(), NDOParams(), SuperTwistingParams()],
                         ids=["smdo", "ndo", "sto"])
def test_float32_inputs_compute_in_float32(params) -> None:
    """float32 in, float32 state and outputs (the gains are cast), within float32 rounding of
    the float64 run over 100 steps of the paper disturbance."""
    dt, n = 0.01, 100
    rng = np.random.default_rng(3)
    v64 = rng.normal(size=SHAPE)
    taus = rng.normal(size=(n, *SHAPE))
    runs = {}
    for dtype in (np.float64, np.float32):
        v = v64.astype(dtype)
        state = params.init(v)
        outs = []
        for k in range(n):
            v = (v + dt * taus[k] + paper_omega_integral(k * dt, (k + 1) * dt)).astype(dtype)
            state, used, rep = params.step(state, v, taus[k].astype(dtype), dt)
            assert used.dtype == dtype and rep.dtype == dtype
            assert all(getattr(state, f.name).dtype == dtype
                       for f in dataclasses.fields(state))
            outs.append(rep)
        runs[dtype] = np.array(outs, dtype=np.float64)
    assert np.max(np.abs(runs[np.float64])) > 0.1
    if isinstance(params, NDOParams):
        # differencing float32 velocities (|v| <= ~3 m/s) over dt = 0.01 s: up to
        # 2 * 2^-24 * 3 / 0.01 ~ 4e-5 m/s^2 per step (measured 2.5e-6)
        np.testing.assert_allclose(runs[np.float32], runs[np.float64], rtol=0, atol=5e-5)
    else:
        # sign(e) switching: a float32 rounding can flip one step's sign (measured max 0.13 for
        # the SMDO, one dt*k2 = 0.011 step for super-twisting); the mean agrees (measured 3e-5)
        np.testing.assert_allclose(runs[np.float32].mean(), runs[np.float64].mean(), atol=1e-3)


def test_restart_replaces_only_fresh_copies() -> None:
    p = SMDOParams()
    v = np.arange(60, dtype=float).reshape(SHAPE)
    state, _, _ = p.step(p.init(v), v + 0.5, np.ones(SHAPE), 0.01)
    init = p.init(-v)
    fresh = np.array([False, True, False])
    got = restart(state, init, fresh)
    for f in dataclasses.fields(state):
        np.testing.assert_array_equal(getattr(got, f.name)[1], getattr(init, f.name)[1])
        np.testing.assert_array_equal(getattr(got, f.name)[[0, 2]], getattr(state, f.name)[[0, 2]])
    assert np.any(state.e_o[1] != init.e_o[1])  # the replacement is visible
