"""The paper's formation law (23) and collision avoidance (10) as pure functions of observations.

Each vehicle's control uses only its own observation (:mod:`uuv_marl.obs`):

    τ_i^f  = -μ1 Σ_j a_ij (e_pi - e_pj) - μ2 Σ_j a_ij (e_vi - e_vj) - θ_i (c1 e_pi + c2 e_vi) - v̂_i
    τ_i^ca = -β Σ_{j: ‖d_ij‖ < r_s} ζ(‖d_ij‖) d_ij / ‖d_ij‖            (spatial components only)
    τ_i^ob = -β Σ_{m: r_c < d_im < r_o} ζ_o(d_im) n_im   (with obstacles, beyond the paper)
    τ_i    = τ_i^f + τ_i^ca (+ τ_i^ob) (+ θ_i g_l with the leader-acceleration feedforward)

with v̂_i the observer's estimate (the SMDO's switching term v_s in the paper, Eq. 22).
The obstacle term has Eq. (10)'s shape on the signed distance d_im from vehicle i to the
surface of observed obstacle m (outward normal n_im, :mod:`uuv_marl.obs`): ζ_o is the
paper's ζ with the contact distance 2 r_c of a pair replaced by r_c (a vehicle touches a
surface at d = r_c) and the safety radius r_s by the obstacle influence radius r_o
(``controller.apf.obstacle_radius``, default r_s - r_c: the same band width r_s - 2 r_c as a
pair's), i.e. ``potential.zeta(d, β̄, r_c / 2, r_o)``; inside r_c (and inside the obstacle) it
saturates at its value at r_c, as the pair field does at 2 r_c.

The law's pieces (:func:`consensus`, :func:`avoidance`, :func:`feedforward`, :func:`normalize`)
are written once against the Python array API standard (``array_api_compat``): the observation
parts may be numpy, JAX or torch arrays, and the results have their namespace, dtype and device.
Gains, radii and ``tau_max`` are host values (static under ``jax.jit``). Sums over the K slots
run in slot order, which reproduces numpy's einsum for these contractions bit for bit.
:func:`centralized_consensus` is a numpy reference for tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import array_api_compat
import numpy as np

from uuv_marl.core.backend import array_namespace
from uuv_marl.errors import require
from uuv_marl.obs import ObsParts
from uuv_marl.potential import repulsion, validate_apf, zeta

Array = Any  # an array of any array-API namespace (numpy, jax.numpy, torch)


@dataclass(frozen=True)
class Gains:
    """Consensus gains of Eq. (23) (Table 1: c1 = 1, c2 = 2, μ1 = 1, μ2 = 2)."""

    c1: float = 1.0  # 1/s^2, leader position error
    c2: float = 2.0  # 1/s, leader velocity error
    mu1: float = 1.0  # 1/s^2, neighbour position error
    mu2: float = 2.0  # 1/s, neighbour velocity error

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "mu1", "mu2"):
            value = getattr(self, name)
            require(isinstance(value, (int, float)) and np.isfinite(value) and value >= 0,
                    f"controller.gains.{name}", value, "a finite gain >= 0")


@dataclass(frozen=True)
class APF:
    """Collision-avoidance field of Eqs. (8)-(10) (Table 1: β = 5, β̄ = 2)."""

    beta: float = 5.0
    beta_bar: float = 2.0
    kind: str = "paper"  # "paper" (bounded, as published) or "barrier" (diverges at 2 r_c)
    #: r_o (m): the obstacle term acts on surface distances below it; null: r_s - r_c
    obstacle_radius: float | None = None

    def obstacle_influence(self, r_c: float, r_s: float) -> float:
        """r_o (m): ``obstacle_radius``, or r_s - r_c."""
        return r_s - r_c if self.obstacle_radius is None else float(self.obstacle_radius)


def _slot_sum(xp: Any, weight: Array, values: Array) -> Array:
    """Σ_k weight[..., k] values[..., k, :]: (..., K) and (..., K, D) -> (..., D).

    On numpy one fused ``einsum`` (4x faster than the product and sum, bit-identical to
    them for K up to 31: checked with random weights); the array-API form elsewhere.
    """
    if array_api_compat.is_numpy_namespace(xp):
        return np.einsum("...k,...kd->...d", weight, values)
    return xp.sum(weight[..., None] * values, axis=-2)


def consensus(parts: ObsParts, gains: Gains) -> Array:
    """The consensus part of Eq. (23) without the observer term, (..., D) m/s^2.

    ``parts`` from ``ObsLayout.split`` of observations (..., obs_dim) of any namespace.
    """
    xp = array_namespace(parts.link, parts.rel_pos_error)
    # Σ_j a_ij (·) over the slots
    neighbours = (gains.mu1 * _slot_sum(xp, parts.link, parts.rel_pos_error)
                  + gains.mu2 * _slot_sum(xp, parts.link, parts.rel_vel_error))
    leader = parts.leader_flag * (gains.c1 * parts.leader_pos_error
                                  + gains.c2 * parts.leader_vel_error)
    return -(neighbours + leader)


def pad_channels(force: Array, n_dof: int) -> Array:
    """(..., S) spatial force -> (..., D) with zeros on the D - S angle channels."""
    s = force.shape[-1]
    if s == n_dof:
        return force
    xp = array_namespace(force)
    zeros = xp.zeros(tuple(force.shape[:-1]) + (n_dof - s,), dtype=force.dtype,
                     device=array_api_compat.device(force))
    return xp.concat([force, zeros], axis=-1)


def avoidance(parts: ObsParts, apf: APF, r_c: float, r_s: float, n_dof: int) -> Array:
    """Eq. (10) from the observed neighbours within r_s, padded to (..., D) m/s^2.

    ``r_c``, ``r_s`` in metres; the angle channels (beyond the S spatial ones) are zero.
    """
    force = repulsion(parts.rel_position, parts.near > 0.5, apf.beta, apf.beta_bar, r_c, r_s,
                      apf.kind)
    return pad_channels(force, n_dof)


def obstacle_avoidance(parts: ObsParts, apf: APF, r_c: float, r_o: float, n_dof: int
                       ) -> Array:
    """The obstacle term -β Σ_m ζ_o(d_im) n_im over the observed obstacles within r_o, padded
    to (..., D) m/s^2 (module docstring); zero for obstacles beyond r_o or not observed."""
    d = parts.obstacle_distance  # (..., M)
    xp = array_namespace(d)
    active = xp.logical_and(parts.obstacle_flag > 0.5, d < r_o)
    z = zeta(d, apf.beta_bar, 0.5 * r_c, r_o, apf.kind)
    weight = xp.where(active, z, xp.zeros_like(z))
    force = -apf.beta * xp.sum(weight[..., None] * parts.obstacle_normal, axis=-2)
    return pad_channels(force, n_dof)


def feedforward(parts: ObsParts) -> Array:
    """The leader-acceleration feedforward θ_i g_l, (..., D) m/s^2 (an option beyond the paper,
    docs/PAPER.md §4)."""
    return parts.leader_flag * parts.leader_acceleration


def normalize(tau: Array, tau_max: Sequence[Any] | np.ndarray) -> Array:
    """Normalized action clip(τ / τ_max, -1, 1), (..., D), from τ (..., D) m/s^2.

    ``tau_max`` scalar, (D,) or, for a heterogeneous fleet, (N, D) with τ (..., N, D): each
    vehicle divided by its own limits; m/s^2 (host values), cast to ``tau``'s dtype and
    device.
    """
    xp = array_namespace(tau)
    scale = xp.asarray(np.asarray(tau_max, dtype=np.float64), dtype=tau.dtype,
                       device=array_api_compat.device(tau))
    return xp.clip(tau / scale, min=-1.0, max=1.0)


def vehicle_limits(cfg: Any) -> tuple[float, ...] | tuple[tuple[float, ...], ...]:
    """The controllers' τ_max (m/s^2) of a Config: the (D,) tuple of the channels when every
    vehicle has the same limits (so a homogeneous fleet keeps the params and the numbers it
    always had), else the (N, D) rows of ``cfg.vehicle_tau_max``, vehicle i's in row i."""
    rows = cfg.vehicle_tau_max
    if bool(np.all(rows == rows[0])):
        return tuple(float(x) for x in rows[0])
    return tuple(tuple(float(x) for x in row) for row in rows)


def centralized_consensus(e_p: np.ndarray, e_v: np.ndarray, laplacian: np.ndarray,
                          theta: np.ndarray, gains: Gains) -> np.ndarray:
    """The matrix form -(μ1 L ⊗ I) E_p - (μ2 L ⊗ I) E_v - (ϑ ⊗ I)(c1 E_p + c2 E_v).

    e_p, e_v (B, N, D); laplacian (N, N); theta (N,). A reference for tests of
    :func:`consensus`, not used by the controllers.
    """
    b, n, d = e_p.shape
    kron = np.kron(laplacian, np.eye(d))
    big_theta = np.kron(np.diag(theta), np.eye(d))
    ep, ev = e_p.reshape(b, n * d), e_v.reshape(b, n * d)
    out = -(gains.mu1 * ep @ kron.T + gains.mu2 * ev @ kron.T
            + (gains.c1 * ep + gains.c2 * ev) @ big_theta.T)
    return out.reshape(b, n, d)


def check_apf(apf: APF, r_c: float, r_s: float) -> None:
    """Validate the APF parameters against the scenario radii (ConfigError naming the field)."""
    validate_apf(apf.beta, apf.beta_bar, r_c, r_s, apf.kind)
    if apf.obstacle_radius is not None:
        r_o = apf.obstacle_radius
        require(isinstance(r_o, (int, float)) and np.isfinite(r_o) and r_c < r_o <= 1e4,
                "obstacle_radius", r_o, f"null or a radius in (r_c = {r_c}, 10000] m")
