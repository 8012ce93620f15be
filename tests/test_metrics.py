"""Closed-form checks of uuv_marl.metrics."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from uuv_marl import metrics as m
from uuv_marl.errors import ConfigError

DT = 0.01


# --------------------------------------------------------------------------- tracking errors


def test_formation_error_norms_and_fleet_mean() -> None:
    e_p = np.zeros((2, 3, 5))
    e_p[0, 0] = [3.0, 4.0, 0.0, 0.0, 0.0]  # 5
    e_p[0, 1] = [0.0, 0.0, 0.0, 6.0, 8.0]  # 10 in full, 0 spatial
    e_p[1, 2] = [1.0, 2.0, 2.0, 0.0, 0.0]  # 3
    full = m.formation_error(e_p)
    np.testing.assert_allclose(full, [[5.0, 10.0, 0.0], [0.0, 0.0, 3.0]])
    spatial = m.formation_error(e_p, spatial_only=True)
    np.testing.assert_allclose(spatial, [[5.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    np.testing.assert_allclose(m.fleet_formation_error(e_p), [5.0, 1.0])
    np.testing.assert_allclose(m.fleet_formation_error(e_p, spatial_only=True), [5.0 / 3, 1.0])
    # 2-D: D = 3 -> S = 2
    e2 = np.array([[[3.0, 4.0, 12.0]]])
    np.testing.assert_allclose(m.formation_error(e2), [[13.0]])
    np.testing.assert_allclose(m.formation_error(e2, spatial_only=True), [[5.0]])
    np.testing.assert_allclose(m.formation_error(e2, spatial_only=True, n_spatial=1), [[3.0]])
    np.testing.assert_allclose(m.velocity_error(e_p), full)
    np.testing.assert_allclose(m.fleet_velocity_error(e_p), [5.0, 1.0])


def test_fleet_error_is_mean_so_comparable_across_n() -> None:
    one = np.ones((1, 5))
    many = np.ones((7, 5))
    assert m.fleet_formation_error(one) == pytest.approx(m.fleet_formation_error(many))


# --------------------------------------------------------------------------- distances, collisions


def test_pairwise_distances_hand_made() -> None:
    # right triangle 3-4-5 plus a point 1 m above the origin
    p = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    d = m.pairwise_distances(p)
    expected = np.array(
        [
            [0.0, 3.0, 4.0, 1.0],
            [3.0, 0.0, 5.0, math.sqrt(10.0)],
            [4.0, 5.0, 0.0, math.sqrt(17.0)],
            [1.0, math.sqrt(10.0), math.sqrt(17.0), 0.0],
        ]
    )
    np.testing.assert_allclose(d, expected)
    assert np.all(np.diag(d) == 0.0)
    assert m.min_pairwise_distance(p) == pytest.approx(1.0)
    # batched
    pb = np.stack([p, 2.0 * p])
    np.testing.assert_allclose(m.min_pairwise_distance(pb), [1.0, 2.0])
    assert m.pairwise_distances(pb).shape == (2, 4, 4)


def test_min_distance_single_vehicle_is_inf() -> None:
    assert m.min_pairwise_distance(np.zeros((1, 3))) == np.inf
    out = m.min_pairwise_distance(np.zeros((4, 1, 3)))
    assert out.shape == (4,) and np.all(np.isinf(out))


def test_in_collision_and_per_vehicle() -> None:
    r_c = 0.3
    # vehicles 0 and 1 exactly at 2 r_c (contact, <=), 2 far away
    p = np.array([[0.0, 0.0], [0.6, 0.0], [5.0, 0.0]])
    d = m.pairwise_distances(p)
    c = m.in_collision(d, r_c)
    assert c.dtype == bool
    expected = np.zeros((3, 3), dtype=bool)
    expected[0, 1] = expected[1, 0] = True
    np.testing.assert_array_equal(c, expected)
    np.testing.assert_array_equal(m.collisions_per_vehicle(d, r_c), [1, 1, 0])
    assert m.colliding_pairs(c) == 1
    # all at the same point: diagonal never counts
    d0 = m.pairwise_distances(np.zeros((4, 3)))
    np.testing.assert_array_equal(m.collisions_per_vehicle(d0, r_c), [3, 3, 3, 3])
    assert m.colliding_pairs(m.in_collision(d0, r_c)) == 6


def _contact_series(pair_flags: list[int], n: int = 3) -> np.ndarray:
    """(T, N, N) contact matrices with pair (0, 1) in contact when the flag is 1."""
    c = np.zeros((len(pair_flags), n, n), dtype=bool)
    c[:, 0, 1] = c[:, 1, 0] = np.array(pair_flags, dtype=bool)
    return c


def test_collision_events_count_rising_edges_only() -> None:
    def total(flags: list[int]) -> int:
        c = _contact_series(flags)
        prev = np.concatenate([np.zeros_like(c[:1]), c[:-1]])
        return int(m.collision_events(prev, c).sum())

    assert total([0, 0, 0, 0]) == 0
    assert total([0, 1, 1, 1, 1, 0]) == 1  # stays in contact: once
    assert total([0, 1, 1, 0, 0, 1, 1, 0]) == 2  # separate and re-contact: twice
    assert total([1, 1, 0, 1]) == 2  # contact at the first sample is an edge from "no contact"
    # a single step that leaves contact is not an event
    c_prev, c_now = _contact_series([1, 0])
    assert m.collision_events(c_prev, c_now) == 0
    # two pairs entering at once
    now = np.zeros((3, 3), dtype=bool)
    now[0, 1] = now[1, 0] = now[1, 2] = now[2, 1] = True
    assert m.collision_events(np.zeros_like(now), now) == 2


# --------------------------------------------------------------------------- time-series scores


def test_iae_constant_exact() -> None:
    t_n = 500
    e = np.full(t_n, -2.0)
    assert m.iae(e, DT) == pytest.approx(2.0 * t_n * DT)


def test_iae_exp_within_rectangle_error() -> None:
    t_end = 10.0
    t_n = round(t_end / DT)
    t = DT * np.arange(t_n)
    exact = 1.0 - math.exp(-t_end)
    got = float(m.iae(np.exp(-t), DT))
    # left rectangle overestimates a decreasing signal by about dt/2 * (e(0) - e(T))
    assert got > exact
    assert abs(got - exact) <= DT
    assert got - exact == pytest.approx(DT / 2 * (1.0 - math.exp(-t_end)), rel=0.02)


def test_settling_time_exp() -> None:
    t = DT * np.arange(1000)
    ts = float(m.settling_time(np.exp(-t), DT, 0.05))
    assert abs(ts - math.log(20.0)) <= DT
    assert ts >= math.log(20.0) - 1e-12
    # t0 shifts the answer
    assert float(m.settling_time(np.exp(-t), DT, 0.05, t0=3.0)) == pytest.approx(ts + 3.0)


def test_settling_time_late_reentry_and_never() -> None:
    t = DT * np.arange(1000)
    e = np.exp(-t)
    e[700] = 0.2  # leaves the band at t = 7 s, back inside at the next sample
    assert float(m.settling_time(e, DT, 0.05)) == pytest.approx(701 * DT)
    # outside at the last sample: never settles
    never = np.full(100, 1.0)
    assert m.settling_time(never, DT, 0.05) == np.inf
    late = np.zeros(100)
    late[-1] = 1.0
    assert m.settling_time(late, DT, 0.05) == np.inf
    # always inside: settles at t0
    assert m.settling_time(np.zeros(10), DT, 0.05, t0=1.5) == pytest.approx(1.5)
    # NaN is outside
    nan_end = np.zeros(10)
    nan_end[-1] = np.nan
    assert m.settling_time(nan_end, DT, 0.05) == np.inf
    # negative values compared by magnitude
    assert m.settling_time(np.array([-1.0, -0.01, 0.0]), DT, 0.05) == pytest.approx(DT)


def test_final_value() -> None:
    e = np.arange(10.0)
    assert m.final_value(e, 1) == 9.0
    assert m.final_value(e, 4) == pytest.approx(7.5)
    assert m.final_value(e, 10) == pytest.approx(4.5)


def test_control_effort_constant() -> None:
    t_n, n = 200, 4
    tau = np.zeros((t_n, n, 5))
    tau[..., 0] = 3.0
    tau[..., 1] = 4.0  # ||tau|| = 5 for every vehicle
    assert m.control_effort(tau, DT) == pytest.approx(25.0 * t_n * DT)
    # mean over vehicles: zero control on half the fleet halves the score
    tau[:, 2:] = 0.0
    assert m.control_effort(tau, DT) == pytest.approx(12.5 * t_n * DT)


def test_total_variation_square_wave() -> None:
    t_n, n, a = 100, 2, 1.5
    sign = np.where(np.arange(t_n) % 2 == 0, 1.0, -1.0)  # switches every step
    tau = np.zeros((t_n, n, 5))
    tau[..., 0] = a * sign[:, None]
    tau[..., 4] = -a * sign[:, None]  # second component: L1 adds it
    expected = (t_n - 1) * (2 * a) * 2 / (t_n * DT)
    assert m.total_variation_rate(tau, DT) == pytest.approx(expected)
    # constant control has no variation; a single sample has none either
    assert m.total_variation_rate(np.ones((50, n, 5)), DT) == 0.0
    assert m.total_variation_rate(np.ones((1, n, 5)), DT) == 0.0
    # slower square wave (period 20 steps): fewer switches
    slow = np.where((np.arange(t_n) // 10) % 2 == 0, a, -a)
    tau_s = np.zeros((t_n, 1, 3))
    tau_s[:, 0, 0] = slow
    assert m.total_variation_rate(tau_s, DT) == pytest.approx(9 * 2 * a / (t_n * DT))


def test_estimation_error_after() -> None:
    t_n, n = 100, 3
    w = np.zeros((t_n, n, 5))
    w_hat = w.copy()
    w_hat[:50] = 100.0  # transient, excluded by after
    w_hat[50:, :, 0] = 3.0
    w_hat[50:, :, 1] = 4.0  # ||error|| = 5 after t = 0.5 s
    assert m.estimation_error(w_hat, w, DT, after=50 * DT) == pytest.approx(5.0)
    # RMS over time: half the samples at 5, half at 0
    w_hat[75:] = 0.0
    assert m.estimation_error(w_hat, w, DT, after=50 * DT) == pytest.approx(5.0 / math.sqrt(2))


# --------------------------------------------------------------------------- batched == looped


def test_batched_equals_looped() -> None:
    rng = np.random.default_rng(0)
    t_n, b, n, d = 60, 5, 4, 5
    e_p = rng.normal(size=(t_n, b, n, d)) * np.exp(-0.05 * np.arange(t_n))[:, None, None, None]
    tau = rng.normal(size=(t_n, b, n, d))
    w = rng.normal(size=(t_n, b, n, d))
    w_hat = w + 0.1 * rng.normal(size=(t_n, b, n, d))
    p = rng.normal(size=(t_n, b, n, d)) * 2.0
    fe = m.fleet_formation_error(e_p)
    batched = {
        "iae": m.iae(fe, DT),
        "settle": m.settling_time(fe, DT, 0.5),
        "final": m.final_value(fe, 7),
        "effort": m.control_effort(tau, DT),
        "tv": m.total_variation_rate(tau, DT),
        "est": m.estimation_error(w_hat, w, DT, after=0.2),
        "mind": m.min_pairwise_distance(p[..., :3]),
    }
    for i in range(b):
        fe_i = m.fleet_formation_error(e_p[:, i])
        assert batched["iae"][i] == pytest.approx(float(m.iae(fe_i, DT)))
        assert batched["settle"][i] == pytest.approx(float(m.settling_time(fe_i, DT, 0.5)))
        assert batched["final"][i] == pytest.approx(float(m.final_value(fe_i, 7)))
        assert batched["effort"][i] == pytest.approx(float(m.control_effort(tau[:, i], DT)))
        assert batched["tv"][i] == pytest.approx(float(m.total_variation_rate(tau[:, i], DT)))
        assert batched["est"][i] == pytest.approx(
            float(m.estimation_error(w_hat[:, i], w[:, i], DT, after=0.2))
        )
        for k in range(t_n):
            assert batched["mind"][k, i] == pytest.approx(
                float(m.min_pairwise_distance(p[k, i, :, :3]))
            )

    summary = m.summarize(
        {"e_p": e_p, "e_v": e_p, "tau": tau, "p": p, "omega_hat": w_hat, "omega": w},
        DT,
        band=0.5,
        r_c=0.3,
        window_steps=7,
        after=0.2,
    )
    assert set(summary) == set(m.SUMMARY_KEYS)
    for key, value in summary.items():
        assert value.shape == (b,), key
    for i in range(b):
        one = m.summarize(
            {"e_p": e_p[:, i : i + 1], "tau": tau[:, i : i + 1], "p": p[:, i : i + 1]},
            DT,
            band=0.5,
            r_c=0.3,
            window_steps=7,
        )
        for key, value in one.items():
            assert summary[key][i] == pytest.approx(value[0]), key
    np.testing.assert_allclose(summary["iae_formation"], batched["iae"])
    np.testing.assert_allclose(summary["settling_time"], batched["settle"])
    np.testing.assert_allclose(summary["control_effort"], batched["effort"])
    np.testing.assert_allclose(summary["estimation_rms"], batched["est"])
    np.testing.assert_allclose(summary["min_distance"], batched["mind"].min(axis=0))


def test_summarize_collision_events_and_optional_scores() -> None:
    # two vehicles on a line: touch (d = 0.5 <= 0.6), separate, touch again -> 2 events
    gaps = np.array([2.0, 0.5, 0.5, 2.0, 0.4, 0.4, 2.0])
    t_n = gaps.size
    p = np.zeros((t_n, 1, 2, 5))
    p[:, 0, 1, 0] = gaps
    out = m.summarize({"p": p}, DT, r_c=0.3)
    assert out["collision_events"].tolist() == [2]
    assert out["min_distance"] == pytest.approx([0.4])
    assert set(out) == {"collision_events", "min_distance"}
    # without r_c: no collision count; without band: no settling time
    assert set(m.summarize({"p": p}, DT)) == {"min_distance"}
    e_p = np.ones((10, 2, 2, 5))
    out = m.summarize({"e_p": e_p}, DT)
    assert set(out) == {"iae_formation", "final_formation_error"}
    np.testing.assert_allclose(out["final_formation_error"], math.sqrt(5.0))


# --------------------------------------------------------------------------- input validation


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: m.iae(np.ones(5), 0.0), "dt"),
        (lambda: m.iae(np.ones(5), -1.0), "dt"),
        (lambda: m.iae(np.ones(5), float("nan")), "dt"),
        (lambda: m.settling_time(np.ones(5), DT, 0.0), "band"),
        (lambda: m.settling_time(np.ones(5), DT, -0.1), "band"),
        (lambda: m.control_effort(np.ones((5, 2, 3)), -DT), "dt"),
        (lambda: m.total_variation_rate(np.ones((5, 2, 3)), 0.0), "dt"),
        (lambda: m.final_value(np.ones(5), 0), "window_steps"),
        (lambda: m.final_value(np.ones(5), 6), "window_steps"),
        (lambda: m.formation_error(np.ones(5)), "e_p"),
        (lambda: m.velocity_error(np.ones(5)), "e_v"),
        (lambda: m.formation_error(np.ones((2, 4)), spatial_only=True), "n_spatial"),
        (lambda: m.pairwise_distances(np.ones(3)), "p_spatial"),
        (lambda: m.in_collision(np.ones((3, 2)), 0.3), "dist"),
        (lambda: m.in_collision(np.ones((3, 3)), 0.0), "r_c"),
        (lambda: m.collisions_per_vehicle(np.ones((3, 3)), -1.0), "r_c"),
        (
            lambda: m.collision_events(np.zeros((3, 3), bool), np.zeros((4, 4), bool)),
            "prev_in_collision / now_in_collision",
        ),
        (lambda: m.control_effort(np.ones((5, 3)), DT), "tau_series"),
        (
            lambda: m.estimation_error(np.ones((5, 2, 3)), np.ones((5, 2, 4)), DT),
            "omega_hat_series / omega_series",
        ),
        (lambda: m.estimation_error(np.ones((5, 2, 3)), np.ones((5, 2, 3)), DT, 1.0), "after"),
        (lambda: m.summarize({"e_q": np.ones((2, 1, 1, 5))}, DT), "series keys"),
        (lambda: m.summarize({"e_p": np.ones((2, 1, 5))}, DT), "series['e_p']"),
        (
            lambda: m.summarize({"e_p": np.ones((2, 1, 1, 5)), "tau": np.ones((3, 1, 1, 5))}, DT),
            "series['tau']",
        ),
        (lambda: m.summarize({"omega": np.ones((2, 1, 1, 5))}, DT), "series keys"),
        (lambda: m.summarize({"e_p": np.ones((2, 1, 1, 5))}, 0.0), "dt"),
    ],
)
def test_bad_inputs_raise_value_error_naming_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=r"^" + re.escape(name)):
        call()


def test_shape_error_names_shapes() -> None:
    with pytest.raises(ValueError) as info:
        m.collision_events(np.zeros((3, 3), bool), np.zeros((4, 4), bool))
    assert "(3, 3)" in str(info.value) and "(4, 4)" in str(info.value)


def test_safety_summary_closed_forms() -> None:
    from uuv_marl.metrics import safety_summary

    events = np.array([0, 0, 2, 0, 1, 0, 0, 0, 0, 0])
    dmin = np.linspace(0.1, 1.0, 10)
    got = safety_summary(events, dmin)
    assert got["safety_rate"] == 0.8  # 8 of 10 episodes without an event
    assert got["events_per_1000"] == 300.0  # 3 events in 10 episodes
    np.testing.assert_allclose(got["min_distance_p50"], 0.55)  # the median of 0.1 .. 1.0
    np.testing.assert_allclose(got["min_distance_p5"], 0.1 + 0.05 * 9 * 0.1)  # interpolated
    assert got["min_distance_p1"] <= got["min_distance_p5"] <= got["min_distance_p50"]
    with pytest.raises(ConfigError, match="collision_events"):
        safety_summary(events, dmin[:3])


def test_evaluation_tables_carry_the_safety_figures() -> None:
    from uuv_marl.baselines.evaluation import EvalSettings, aggregate, evaluate, format_table
    from uuv_marl.config import load_config

    cfg = load_config("paper_3d", max_cycles=1500)  # without the APF the fleet collides
    scores, _ = evaluate(cfg, ["smdo_apf", "smdo"], EvalSettings(episodes=4, seed=0, after=1.0))
    summary = aggregate(scores)
    for v, s in summary.items():
        events = scores[v]["collision_events"]
        assert s["safety_rate"]["value"] == float((events == 0).mean())
        assert s["events_per_1000"]["value"] == 1000 * float(events.mean())
    assert summary["smdo"]["safety_rate"]["value"] < summary["smdo_apf"]["safety_rate"]["value"]
    assert "events/1k" in format_table(summary, wide=True)  # the default table is narrower
    narrow = format_table(summary)
    assert "collisions" in narrow and "events/1k" not in narrow
    # no filter in either variant: its columns are empty in every row and left out
    assert "filtered" not in format_table(summary, wide=True)
    assert max(map(len, narrow.splitlines())) <= 100
