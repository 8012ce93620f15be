"""Tests for uuv_marl.potential: Eq 8-10 closed forms, gradients, saturation, validation."""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl.errors import ConfigError
from uuv_marl.potential import (
    pairwise_differences,
    potential,
    repulsion,
    validate_apf,
    zeta,
)

# The paper's Table 1 values.
BETA, BETA_BAR, R_C, R_S = 5.0, 2.0, 0.3, 0.8
KINDS = ("paper", "barrier")


def _random_config(rng: np.random.Generator, b: int, n: int, s: int) -> np.ndarray:
    """Positions (b, n, s) whose pairwise distances avoid 2r_c and the kink at r_s.

    Vehicles are spread over a box ~r_s wide so most pairs fall inside (2r_c, r_s); configs
    with any pair within 0.02 m of 2r_c (or closer) or of r_s are rejected, because central
    differences across the paper kind's jump at r_s would not measure a gradient.
    """
    out = []
    while len(out) < b:
        p = rng.uniform(-0.6, 0.6, size=(n, s))
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)[~np.eye(n, dtype=bool)]
        if np.all(d > 2 * R_C + 0.02) and np.all(np.abs(d - R_S) > 0.02):
            out.append(p)
    return np.stack(out)


def _energy(p: np.ndarray, kind: str) -> np.ndarray:
    """Total pair potential per copy, sum over ordered pairs i != j of delta(||p_i - p_j||) / 2."""
    d_vec, mask = pairwise_differences(p)
    dist = np.linalg.norm(d_vec, axis=-1)
    return 0.5 * np.sum(
        np.where(mask, potential(dist, BETA_BAR, R_C, R_S, kind), 0.0), axis=(-1, -2)
    )


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("s", [2, 3])
def test_force_is_negative_gradient_of_potential(kind: str, s: int) -> None:
    rng = np.random.default_rng(7 + s)
    b, n = 6, 4
    p = _random_config(rng, b, n, s)
    d_vec, mask = pairwise_differences(p)
    force = repulsion(d_vec, mask, BETA, BETA_BAR, R_C, R_S, kind)
    assert force.shape == (b, n, s)
    # At least some pairs interact, otherwise the comparison is vacuous.
    dist = np.linalg.norm(d_vec, axis=-1)
    assert np.any(mask & (dist < R_S))
    assert np.max(np.abs(force)) > 1.0

    h = 1e-6
    grad = np.zeros_like(p)
    for i in range(n):
        for k in range(s):
            dp = np.zeros_like(p)
            dp[:, i, k] = h
            grad[:, i, k] = (_energy(p + dp, kind) - _energy(p - dp, kind)) / (2 * h)
    np.testing.assert_allclose(force, -BETA * grad, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_potential_is_integral_of_zeta(kind: str) -> None:
    # delta(d) = int_{r_s}^{d} zeta: compare the closed form with a fine midpoint rule (the
    # midpoints never touch r_s, where the paper kind's zeta jumps).
    for d in (0.62, 0.7, 0.79):
        edges = np.linspace(R_S, d, 200001)
        mid = 0.5 * (edges[1:] + edges[:-1])
        num = np.sum(zeta(mid, BETA_BAR, R_C, R_S, kind) * np.diff(edges))
        assert potential(d, BETA_BAR, R_C, R_S, kind) == pytest.approx(num, rel=1e-8)
    if kind == "paper":
        d = np.array([0.65, 0.7])
        np.testing.assert_allclose(potential(d, BETA_BAR, R_C, R_S), BETA_BAR * (1 / d - 1 / R_S))


@pytest.mark.parametrize("kind", KINDS)
def test_zero_at_and_beyond_safety_radius(kind: str) -> None:
    d = np.array([R_S, R_S + 1e-12, 1.0, 5.0, 1e6])
    assert np.all(zeta(d, BETA_BAR, R_C, R_S, kind) == 0.0)
    assert np.all(potential(d, BETA_BAR, R_C, R_S, kind) == 0.0)
    # Two vehicles r_s or more apart exert no force; one just inside does.
    d_vec = np.array([[[R_S, 0.0, 0.0], [0.0, 2.0, 0.0]]])
    f = repulsion(d_vec, np.ones((1, 2), bool), BETA, BETA_BAR, R_C, R_S, kind)
    assert np.all(f == 0.0)
    f_in = repulsion(
        np.array([[R_S - 0.05, 0.0, 0.0]]), np.ones(1, bool), BETA, BETA_BAR, R_C, R_S, kind
    )
    assert f_in[0] > 0.0 and f_in[1] == 0.0 and f_in[2] == 0.0


def test_paper_potential_bounded_and_saturated_at_collision() -> None:
    bound = BETA_BAR * (1 / (2 * R_C) - 1 / R_S)
    assert potential(2 * R_C, BETA_BAR, R_C, R_S) == pytest.approx(bound, rel=1e-14)
    assert potential(2 * R_C + 1e-9, BETA_BAR, R_C, R_S) == pytest.approx(bound, rel=1e-7)
    # Inside the collision sphere zeta saturates at its value at 2r_c, delta continues linearly.
    z_edge = -BETA_BAR / (2 * R_C) ** 2
    inside = np.array([0.0, 0.1, 0.3, 2 * R_C])
    np.testing.assert_allclose(zeta(inside, BETA_BAR, R_C, R_S), z_edge)
    np.testing.assert_allclose(
        potential(inside, BETA_BAR, R_C, R_S), bound + z_edge * (inside - 2 * R_C)
    )
    # The paper's zeta jumps at r_s (docs/PAPER.md §3): just inside it is -beta_bar / r_s^2.
    assert zeta(R_S - 1e-12, BETA_BAR, R_C, R_S) == pytest.approx(-BETA_BAR / R_S**2)


def test_barrier_potential_diverges_at_collision() -> None:
    gap = R_S - 2 * R_C
    h = 10.0 ** -np.arange(1, 8)
    vals = potential(2 * R_C + h, BETA_BAR, R_C, R_S, "barrier", barrier_eps=1e-9)
    assert np.all(np.diff(vals) > 0)
    # delta(2r_c + h) = beta_bar (1/h - 1/gap + (2r_c + h - r_s)/gap^2) exactly.
    np.testing.assert_allclose(
        vals, BETA_BAR * (1 / h - 1 / gap + (2 * R_C + h - R_S) / gap**2), rtol=1e-8
    )
    assert vals[-1] > 1e7
    # Continuous (zero) at r_s, unlike the paper kind.
    assert abs(zeta(R_S - 1e-9, BETA_BAR, R_C, R_S, "barrier")) < 1e-6


def test_barrier_clamp_is_finite_and_flat_below_edge() -> None:
    eps = 1e-3
    edge = 2 * R_C + eps
    inside = np.array([0.0, 0.2, 2 * R_C, edge])
    z = zeta(inside, BETA_BAR, R_C, R_S, "barrier", barrier_eps=eps)
    assert np.all(np.isfinite(z))
    np.testing.assert_allclose(z, zeta(edge, BETA_BAR, R_C, R_S, "barrier", barrier_eps=eps))
    assert abs(z[0]) <= BETA_BAR / eps**2
    pot = potential(inside, BETA_BAR, R_C, R_S, "barrier", barrier_eps=eps)
    assert np.all(np.isfinite(pot)) and np.all(np.diff(pot) < 0)


@pytest.mark.parametrize("kind", KINDS)
def test_no_nan_for_coincident_vehicles(kind: str) -> None:
    p = np.zeros((2, 3, 3))  # all vehicles on top of each other
    p[1, 2] = [0.5, 0.0, 0.0]
    d_vec, mask = pairwise_differences(p)
    f = repulsion(d_vec, mask, BETA, BETA_BAR, R_C, R_S, kind)
    assert np.all(np.isfinite(f))
    assert np.all(f[0] == 0.0)  # d = 0 has no direction: zero force by definition
    # Copy 1: vehicle 2 at distance 0.5 of two coincident vehicles is pushed along +x.
    assert f[1, 2, 0] > 0.0 and np.all(f[1, 2, 1:] == 0.0)
    assert np.isfinite(zeta(0.0, BETA_BAR, R_C, R_S, kind))
    assert np.isfinite(potential(0.0, BETA_BAR, R_C, R_S, kind))


def test_repulsion_sum_mask_and_direction() -> None:
    d_vec = np.array([[0.7, 0.0], [0.0, 0.65], [-0.6, 0.0]])
    mask = np.array([True, True, False])
    f = repulsion(d_vec, mask, BETA, BETA_BAR, R_C, R_S)
    expected = BETA * BETA_BAR * np.array([1 / 0.7**2, 1 / 0.65**2])
    np.testing.assert_allclose(f, expected, rtol=1e-14)
    # beta = 0 disables avoidance.
    assert np.all(repulsion(d_vec, mask, 0.0, BETA_BAR, R_C, R_S) == 0.0)


def test_repulsion_shape_mismatch_names_mask() -> None:
    with pytest.raises(ConfigError) as err:
        repulsion(np.zeros((2, 3, 3)), np.ones((2, 4), bool), BETA, BETA_BAR, R_C, R_S)
    assert err.value.field == "mask"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"beta": -1.0}, "beta"),
        ({"beta": float("nan")}, "beta"),
        ({"beta_bar": 0.0}, "beta_bar"),
        ({"beta_bar": -2.0}, "beta_bar"),
        ({"r_c": 0.0}, "r_c"),
        ({"r_s": 0.6}, "r_s"),  # r_s must exceed 2 r_c = 0.6
        ({"r_s": 0.5}, "r_s"),
        ({"kind": "exponential"}, "kind"),
        ({"barrier_eps": 0.0}, "barrier_eps"),
        ({"barrier_eps": 0.5}, "barrier_eps"),
    ],
)
def test_validation_names_field(kwargs: dict, field: str) -> None:
    args = {"beta": BETA, "beta_bar": BETA_BAR, "r_c": R_C, "r_s": R_S, "kind": "paper"}
    args.update(kwargs)
    with pytest.raises(ConfigError) as err:
        validate_apf(**args)
    assert err.value.field == field
    assert field in str(err.value)
    # The array functions validate as well.
    if field in ("beta_bar", "r_s", "kind"):
        with pytest.raises(ConfigError):
            zeta(0.7, args["beta_bar"], args["r_c"], args["r_s"], args["kind"])


def test_validate_accepts_paper_values() -> None:
    validate_apf(BETA, BETA_BAR, R_C, R_S, "paper")
    validate_apf(0.0, BETA_BAR, R_C, R_S, "barrier", barrier_eps=1e-4)
