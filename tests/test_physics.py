"""Physics against closed forms: the exact double-integrator step, the disturbance terms and
their integration over a step, and batch/single equivalence of the simulator (uuv_marl.fleet).
"""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.core import disturbances
from uuv_marl.fleet import Fleet

# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def _fleet(config: str, batch: int = 1, seed: int | list[int] = 0, **overrides) -> Fleet:
    fleet = Fleet(load_config(config, **overrides), batch)
    fleet.reset(seed=seed)
    return fleet


def paper_omega_reference(t: np.ndarray) -> np.ndarray:
    """Section 4.1 written out again, independently of uuv_marl: (T,) s -> (T, 5) m/s^2."""
    t = np.asarray(t, dtype=np.float64)
    return np.stack([
        np.sin(0.2 * t) ** 2 * np.cos(1 + 0.2 * t),
        np.sin(0.2 * t) ** 2 * np.cos(2 + 0.2 * t),
        np.sin(0.2 * t) ** 2 * np.cos(1 + 0.2 * t),
        np.sin(1 + 0.2 * t) ** 2 * np.cos(0.2 * t),
        np.sin(2 + 0.2 * t) ** 2 * np.cos(0.2 * t),
    ], axis=-1)


# The paper's channels as sums of cosines c * cos(k t + phi) (product-to-sum identities):
#   sin^2(a) cos(a + c) = 1/2 cos(a + c) - 1/4 cos(3a + c) - 1/4 cos(a - c)
#   sin^2(a + c) cos(a) = 1/2 cos(a) - 1/4 cos(3a + 2c) - 1/4 cos(a + 2c),   a = 0.2 t
def _first_kind(c: float) -> list[tuple[float, float, float]]:
    return [(0.5, 0.2, c), (-0.25, 0.6, c), (-0.25, 0.2, -c)]


def _second_kind(c: float) -> list[tuple[float, float, float]]:
    return [(0.5, 0.2, 0.0), (-0.25, 0.6, 2 * c), (-0.25, 0.2, 2 * c)]


PAPER_COSINES = [_first_kind(1.0), _first_kind(2.0), _first_kind(1.0), _second_kind(1.0),
                 _second_kind(2.0)]


def paper_integrals(T: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed forms of ∫_0^T ω ds and ∫_0^T (T - s) ω(s) ds for the paper's ω, (5,) each."""
    iv, ip = np.zeros(5), np.zeros(5)
    for ch, terms in enumerate(PAPER_COSINES):
        for c, k, phi in terms:
            iv[ch] += c * (np.sin(k * T + phi) - np.sin(phi)) / k
            ip[ch] += c * (-T * np.sin(phi) / k + (np.cos(phi) - np.cos(k * T + phi)) / k**2)
    return iv, ip


# --------------------------------------------------------------------------------------------
# the exact step
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("config", ["formation_3d", "formation_2d"])
def test_constant_control_matches_closed_form(config: str) -> None:
    fleet = _fleet(config, batch=3, seed=4, disturbance=[{"kind": "none"}], dt=0.01)
    rng = np.random.default_rng(1)
    shape = fleet.p.shape
    # metres-scale state (|p| <= ~12 m over the run) so 1e-12 m is ~500 ulp, not roundoff luck
    fleet.p = rng.uniform(-2.0, 2.0, shape)
    fleet.v = rng.uniform(-1.0, 1.0, shape)  # a nonzero initial velocity
    p0, v0 = fleet.p.copy(), fleet.v.copy()
    action = rng.uniform(-0.01, 0.01, shape)  # tau within ±0.5 m/s^2
    tau = action * fleet.tau_max
    steps = 500
    for _ in range(steps):
        fleet.step(action)
    t = steps * fleet.dt
    np.testing.assert_array_equal(fleet.t, t)
    np.testing.assert_allclose(fleet.v, v0 + tau * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fleet.p, p0 + v0 * t + 0.5 * tau * t * t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fleet.tau, tau)


def test_step_is_exact_for_any_dt() -> None:
    """One big step equals many small ones under a held control (no integration error)."""
    coarse = _fleet("paper_3d", disturbance=[{"kind": "none"}], dt=0.5)
    fine = _fleet("paper_3d", disturbance=[{"kind": "none"}], dt=0.001)
    action = np.full(coarse.p.shape, 0.01)
    for _ in range(4):
        coarse.step(action)
    for _ in range(2000):
        fine.step(action)
    np.testing.assert_allclose(coarse.p, fine.p, rtol=0, atol=1e-10)
    np.testing.assert_allclose(coarse.v, fine.v, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# the paper disturbance
# --------------------------------------------------------------------------------------------
def test_paper_formula_equals_section_4_1() -> None:
    t = np.linspace(0.0, 200.0, 4001)
    ref = paper_omega_reference(t)
    np.testing.assert_allclose(disturbances.paper_formula(np, t, 3).T, ref, rtol=0, atol=1e-15)
    # 2-D takes channels x, y, psi = paper channels 1, 2 and 5
    np.testing.assert_allclose(disturbances.paper_formula(np, t, 2).T, ref[:, [0, 1, 4]], rtol=0,
                               atol=1e-15)
    # the cosine expansion used for the closed-form integrals below is the same function
    expansion = np.stack([sum(c * np.cos(k * t + phi) for c, k, phi in terms)
                          for terms in PAPER_COSINES], axis=-1)
    np.testing.assert_allclose(expansion, ref, rtol=0, atol=1e-14)


@pytest.mark.parametrize("config,channels", [("paper_3d", [0, 1, 2, 3, 4]),
                                             ("paper_2d", [0, 1, 4])])
def test_fleet_omega_is_the_paper_formula(config: str, channels: list[int]) -> None:
    fleet = _fleet(config, batch=2, dt=0.05)
    for _ in range(37):
        fleet.apply(np.zeros_like(fleet.p))
    omega = fleet.omega()
    assert omega.shape == fleet.p.shape
    ref = paper_omega_reference(fleet.t)[:, channels]
    # the same for every vehicle (Section 4.1)
    np.testing.assert_allclose(omega, np.broadcast_to(ref[:, None, :], omega.shape), atol=1e-15)
    scaled = _fleet(config, batch=2, dt=0.05, disturbance=[{"kind": "paper", "scale": -2.5}])
    for _ in range(37):
        scaled.apply(np.zeros_like(scaled.p))
    np.testing.assert_allclose(scaled.omega(), -2.5 * omega, atol=1e-15)


@pytest.mark.parametrize("dt,steps", [(0.01, 1000), (0.1, 100), (0.25, 40)])
def test_paper_disturbance_integration_matches_closed_form(dt: float, steps: int) -> None:
    """Zero control: v(T) = v0 + ∫ω, p(T) = p0 + v0 T + ∫(T - s)ω(s) ds, to 1e-10."""
    fleet = _fleet("paper_3d", dt=dt)
    fleet.v = np.full(fleet.v.shape, 0.3)
    p0, v0 = fleet.p.copy(), fleet.v.copy()
    for _ in range(steps):
        fleet.apply(np.zeros_like(fleet.p))
    T = steps * dt
    iv, ip = paper_integrals(T)
    np.testing.assert_allclose(fleet.v, v0 + iv, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fleet.p, p0 + v0 * T + ip, rtol=0, atol=1e-10)


def test_closed_form_integrals_agree_with_quad() -> None:
    """The closed forms above against adaptive quadrature of the formula (scipy.integrate.quad,
    a test dependency)."""
    from scipy import integrate
    T = 7.3
    iv, ip = paper_integrals(T)
    for ch in range(5):
        qv, _ = integrate.quad(lambda s, c=ch: paper_omega_reference(s)[c], 0.0, T,
                               epsabs=1e-13, epsrel=1e-13)
        qp, _ = integrate.quad(lambda s, c=ch: (T - s) * paper_omega_reference(s)[c], 0.0, T,
                               epsabs=1e-13, epsrel=1e-13)
        assert abs(qv - iv[ch]) < 1e-12
        assert abs(qp - ip[ch]) < 1e-12


# --------------------------------------------------------------------------------------------
# Gauss-Markov currents
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [0.01, 0.5])
def test_gauss_markov_statistics_do_not_depend_on_dt(dt: float) -> None:
    sigma, tau_c, mean, lag = 0.5, 2.0, 0.3, 1.0
    term = {"kind": "gauss_markov", "sigma": sigma, "tau_c": tau_c, "mean": mean,
            "per_vehicle": True}
    fleet = _fleet("formation_3d", batch=250, seed=11, dt=dt, disturbance=[term])
    lag_steps = round(lag / dt)
    w0 = fleet.omega().copy()  # stationary at reset
    zeros = np.zeros_like(fleet.p)
    for _ in range(lag_steps):
        fleet.apply(zeros)
    w1 = fleet.omega().copy()
    for _ in range(lag_steps):
        fleet.apply(zeros)
    w2 = fleet.omega().copy()
    n = w0.size  # 250 copies x 4 vehicles x 5 channels = 5000 independent chains
    assert n == 5000
    for w in (w0, w1, w2):
        assert abs(w.mean() - mean) < 4 * sigma / np.sqrt(n)
        assert abs(w.std() / sigma - 1.0) < 0.05

    def corr(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.mean((a - mean) * (b - mean)) / sigma**2)

    assert abs(corr(w0, w1) - np.exp(-lag / tau_c)) < 0.04
    assert abs(corr(w1, w2) - np.exp(-lag / tau_c)) < 0.04
    assert abs(corr(w0, w2) - np.exp(-2 * lag / tau_c)) < 0.04


def test_gauss_markov_transition_is_exact() -> None:
    """ou_transition is the exact OU transition: mean m + (x - m) e^{-Δ/τ_c} and standard
    deviation σ sqrt(1 - e^{-2Δ/τ_c}) for any Δ."""
    x = np.array([1.7])
    m, s, tc = np.array([0.2]), np.array([0.4]), 3.0
    for delta in (0.01, 0.5, 5.0):
        rho = np.exp(-delta / tc)
        out_mean = disturbances.ou_transition(x, delta, m, s, tc, np.zeros(1))
        out_1 = disturbances.ou_transition(x, delta, m, s, tc, np.ones(1))
        np.testing.assert_allclose(out_mean, m + (x - m) * rho, rtol=1e-15)
        np.testing.assert_allclose(out_1 - out_mean, s * np.sqrt(1 - rho**2), rtol=1e-14)


# --------------------------------------------------------------------------------------------
# waves, constant, composition, shapes
# --------------------------------------------------------------------------------------------
def _record_omega(fleet: Fleet, steps: int) -> tuple[np.ndarray, np.ndarray]:
    ts, ws = [fleet.t.copy()], [fleet.omega().copy()]
    for _ in range(steps):
        fleet.apply(np.zeros_like(fleet.p))
        ts.append(fleet.t.copy())
        ws.append(fleet.omega().copy())
    return np.array(ts)[:, 0], np.array(ws)[:, 0]  # (T,), (T, N, D) of copy 0


@pytest.mark.parametrize("per_vehicle", [False, True])
def test_waves_are_sums_of_sinusoids_with_given_amplitudes(per_vehicle: bool) -> None:
    periods, amps = (6.0, 9.0, 14.0), (0.3, 0.2, 0.1)
    term = {"kind": "waves", "amplitude": list(amps), "periods": list(periods),
            "per_vehicle": per_vehicle}
    fleet = _fleet("formation_3d", seed=5, dt=0.1, disturbance=[term])
    t, w = _record_omega(fleet, 300)
    freq = 2 * np.pi / np.array(periods)
    basis = np.concatenate([np.sin(np.outer(t, freq)), np.cos(np.outer(t, freq))], axis=1)
    flat = w.reshape(len(t), -1)
    coef, *_ = np.linalg.lstsq(basis, flat, rcond=None)
    np.testing.assert_allclose(basis @ coef, flat, rtol=0, atol=1e-12)  # exactly this form
    amplitude = np.hypot(coef[:3], coef[3:])  # (3, N*D): a_k for every channel
    np.testing.assert_allclose(amplitude, np.broadcast_to(np.array(amps)[:, None],
                                                          amplitude.shape), atol=1e-12)
    phases = np.arctan2(coef[3:], coef[:3]).reshape(3, fleet.n, fleet.d)
    # phases differ between channels; between vehicles only when per_vehicle
    assert np.ptp(phases[:, 0, :], axis=1).min() > 1e-6
    if per_vehicle:
        assert np.ptp(phases, axis=1).min() > 1e-6
    else:
        np.testing.assert_array_equal(w, np.broadcast_to(w[:, :1], w.shape))


def test_constant_term_equals_its_value() -> None:
    value = [0.5, -0.25, 1.0, 0.0, 2.0]
    fleet = _fleet("formation_3d", batch=2, dt=0.05,
                   disturbance=[{"kind": "constant", "value": value}])
    for _ in range(10):
        fleet.apply(np.zeros_like(fleet.p))
        np.testing.assert_array_equal(fleet.omega(), np.broadcast_to(value, fleet.p.shape))
    # scalar value: the same on every channel
    scalar = _fleet("formation_2d", dt=0.05, disturbance=[{"kind": "constant", "value": -0.7}])
    np.testing.assert_array_equal(scalar.omega(), np.full(scalar.p.shape, -0.7))
    # integrated exactly: v = v0 + c t, p = p0 + 1/2 c t^2 under zero control
    fleet2 = _fleet("formation_3d", batch=2, dt=0.05,
                    disturbance=[{"kind": "constant", "value": value}])
    p0 = fleet2.p.copy()
    for _ in range(200):
        fleet2.apply(np.zeros_like(fleet2.p))
    c = np.asarray(value)
    np.testing.assert_allclose(fleet2.v, np.broadcast_to(c * 10.0, fleet2.v.shape), atol=1e-12)
    np.testing.assert_allclose(fleet2.p, p0 + 0.5 * c * 100.0, atol=1e-11)


def test_none_is_zero() -> None:
    fleet = _fleet("formation_3d", dt=0.05, disturbance=[{"kind": "none"}])
    fleet.apply(np.zeros_like(fleet.p))
    np.testing.assert_array_equal(fleet.omega(), 0.0)


def _omega_series(disturbance: list[dict], steps: int = 60) -> np.ndarray:
    fleet = _fleet("formation_3d", batch=2, seed=[3, 8], dt=0.05, disturbance=disturbance)
    out = [fleet.omega().copy()]
    for _ in range(steps):
        fleet.apply(np.zeros_like(fleet.p))
        out.append(fleet.omega().copy())
    return np.array(out)


def test_terms_compose_by_summation() -> None:
    paper = {"kind": "paper"}
    const = {"kind": "constant", "value": [0.1, 0.2, 0.3, 0.4, 0.5]}
    waves = {"kind": "waves", "amplitude": 0.4, "per_vehicle": True}
    gm = {"kind": "gauss_markov", "sigma": 0.3, "tau_c": 1.5, "per_vehicle": True}
    total = _omega_series([paper, const, waves])
    parts = _omega_series([paper]) + _omega_series([const]) + _omega_series([waves])
    np.testing.assert_allclose(total, parts, rtol=0, atol=1e-14)
    total = _omega_series([gm, paper, const])
    parts = _omega_series([gm]) + _omega_series([paper]) + _omega_series([const])
    np.testing.assert_allclose(total, parts, rtol=0, atol=1e-14)
    # two terms of one kind add up
    np.testing.assert_allclose(_omega_series([paper, {"kind": "paper", "scale": 2.0}]),
                               3.0 * _omega_series([paper]), rtol=0, atol=1e-14)
    assert np.abs(_omega_series([gm])).max() > 0.1  # the random term is not trivially zero


@pytest.mark.parametrize("kind", ["gauss_markov", "waves"])
def test_per_vehicle_versus_fleet_wide_shapes(kind: str) -> None:
    for per_vehicle, n_terms in ((False, 1), (True, 6)):
        fleet = _fleet("formation_3d", batch=3, n_vehicles=6, dt=0.05,
                       disturbance=[{"kind": kind, "per_vehicle": per_vehicle}])
        nodes = _term_nodes(fleet)
        assert nodes.shape == (3, n_terms, 5, 3)  # Gauss nodes, vehicles or 1, DOF, copies
        omega = fleet.omega()
        assert omega.shape == (3, 6, 5)
        same = np.all(omega == omega[:, :1], axis=(0, 2))
        assert same.all() != per_vehicle
        # copies always differ (each copy has its own draws)
        assert not np.array_equal(omega[0], omega[1])
    # deterministic terms are fleet-wide
    fleet = _fleet("formation_3d", batch=2, dt=0.05, disturbance=[{"kind": "paper"}])
    assert _term_nodes(fleet).shape == (3, 1, 5, 2)


def _term_nodes(fleet: Fleet) -> np.ndarray:
    """ω of the fleet's single disturbance term at the Gauss nodes of its next step."""
    sim, st = fleet.sim, fleet.sim_state
    (term,) = sim.terms
    vals, _ = term.nodes(sim.xp, st.dist[0], st.t, sim.dt, st.ekey, st.steps, 0)
    return np.stack(vals)


# --------------------------------------------------------------------------------------------
# batch == singles
# --------------------------------------------------------------------------------------------
def random_disturbance(n_dof: int) -> list[dict]:
    """Every kind at once: per-channel and scalar parameters, per vehicle and fleet-wide."""
    return [
        {"kind": "paper", "scale": 0.7},
        {"kind": "gauss_markov", "sigma": [0.4, 0.3, 0.2, 0.1, 0.05][:n_dof], "tau_c": 0.8,
         "per_vehicle": True},
        {"kind": "gauss_markov", "sigma": 0.2, "tau_c": 5.0, "mean": 0.1},
        {"kind": "waves", "amplitude": [0.3, 0.1], "periods": [5.0, 11.0], "per_vehicle": True},
        {"kind": "constant", "value": 0.05},
    ]


@pytest.mark.parametrize("config", ["formation_3d", "formation_2d"])
def test_batch_equals_single_runs_bit_for_bit(config: str) -> None:
    seeds = [12, 7, 2024]
    n_dof = load_config(config).n_dof
    kw = dict(disturbance=random_disturbance(n_dof), initial={"noise": 0.3}, max_cycles=60)
    batch = _fleet(config, batch=3, seed=seeds, **kw)
    singles = [_fleet(config, batch=1, seed=[s], **kw) for s in seeds]
    rng = np.random.default_rng(0)

    def compare() -> None:
        for i, single in enumerate(singles):
            for name in ("p", "v", "tau", "t", "steps", "e_p", "e_v", "dist"):
                np.testing.assert_array_equal(getattr(batch, name)[i], getattr(single, name)[0],
                                              err_msg=name)
            np.testing.assert_array_equal(batch.omega()[i], single.omega()[0])
            np.testing.assert_array_equal(batch.observe()[i], single.observe()[0])
            np.testing.assert_array_equal(batch.state()[i], single.state()[0])
            bt, st = batch.reward_terms(), single.reward_terms()
            for key in bt:
                np.testing.assert_array_equal(bt[key][i], st[key][0], err_msg=key)

    compare()
    for step in range(150):
        action = rng.uniform(-1.2, 1.2, batch.p.shape)  # some out of range: clipped
        batch.step(action)
        for i, single in enumerate(singles):
            single.step(action[i:i + 1])
        if step == 80:  # a masked reset of copy 1 only continues its own stream
            batch.reset(mask=np.array([False, True, False]))
            singles[1].reset()
        compare()
    # the copies really are different runs
    assert not np.array_equal(batch.p[0], batch.p[2])
