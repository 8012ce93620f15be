"""The 5-DOF nonlinear UUV plant behind the paper's feedback linearization (Eqs (1)-(2)).

The paper simulates only the double integrator (4) and cites the linearization ([28]); this
module supplies the plant it stands for, so the formation law can be run through a real
vehicle with model mismatch, currents and thrust limits.

State, frames and units (roll ignored, as in the paper)
-------------------------------------------------------
- ``eta = [x, y, z, theta, psi]``: earth-fixed (NED: z positive down) position (m), pitch and
  yaw (rad). Shape ``(..., 5)``.
- ``nu = [u, v, w, q, r]``: body-fixed surge, sway, heave (m/s), pitch and yaw rates (rad/s).
- ``tau_bar`` and ``omega_bar``: body-frame generalized forces [X, Y, Z, M, N] (N, N m).
- ``a``: the desired earth-frame generalized acceleration ``eta_ddot`` (m/s^2, rad/s^2): the
  paper's unit-mass control ``tau`` of Eq (4).
- Currents: an earth-frame water velocity ``(..., 3)`` (m/s), irrotational.

Every function is batched over any leading shape (typically ``(N, B)``), with no Python loop
over vehicles or copies. The vehicle parameters are one :class:`VehicleParams` shared by the
batch (the plant) and another one for the controller's nominal model.

Backends: the plant's step path (:func:`rk4_step_linearized`, :func:`rk4_step`,
:func:`derivatives`, :func:`feedback_linearize`, :func:`body_to_earth`,
:func:`earth_to_body`, :func:`current_body`, :func:`saturate`, :func:`pitch_ok` and the
forces they use) is written against the array API: it takes the namespace from its array
arguments (numpy, JAX or torch; numpy for lists, tuples and scalars), keeps their dtype
(float32 stays float32 off numpy; numpy computes in float64 as before) and uses no in-place
assignment and no branch on values, so it traces under ``jax.jit``. The parameters' arrays
(M, M^-1, the damping coefficients) are numpy constants cached per :class:`VehicleParams`,
converted to the state's namespace, dtype and device where used (:func:`as_constant`). On
numpy the operations and their order are those of the former pure-numpy module, bit for bit
(checked on 4 scenarios x 300 steps when ported: the einsum R^T x became three products
summed in einsum's order). The matrix helpers outside the step path
(:func:`kinematics_matrix`, :func:`kinematics_matrix_dot`, :func:`coriolis_matrix`, the
energies) stay numpy.

Model (Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021,
Ch. 3, 6 and 8, reduced to 5 DOF)::

    eta_dot = J(eta) nu
    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau_bar + omega_bar,  nu_r = nu - nu_c

with ``M = M_RB + M_A`` and ``C = C_RB + C_A`` both evaluated at the relative velocity. For an
irrotational current that is constant in the earth frame this is exact in 6 DOF (Fossen 2021,
Property 8.1: ``M_RB nu_dot + C_RB(nu) nu == M_RB nu_r_dot + C_RB(nu_r) nu_r``). The state
exchanged with callers is the absolute velocity ``nu``, so :func:`derivatives` returns
``nu_dot = nu_c_dot + M^-1 (...)`` where ``nu_c = [R^T V_c, 0, 0]`` is the earth current seen
from the rotating body and ``nu_c_dot = [R_dot^T V_c, 0, 0]``. (The shorter form
``M nu_dot = ...`` drops ``M nu_c_dot``, which is not small when the vehicle turns in a
current, so it is kept here.) The RK4 steppers integrate the equivalent pair (eta, nu_r) and
convert back, which keeps ``nu_c_dot`` (stiff near the pitch singularity) out of the
integration.

Reduction to 5 DOF: roll is removed by setting ``phi = p = 0`` in the 6-DOF model and dropping
the roll equation (its moment is the reaction that keeps roll at zero), exactly as the paper's
J in Eq (2) is the 6-DOF J at ``phi = 0`` without the ``p`` column. This is the paper's
approximation: with ``phi = 0`` held, the attitude kinematics imply a body roll rate
``-r tan(theta)`` that the 5-DOF model ignores; it is exact for ``theta = 0`` or ``r = 0``.

Pitch envelope: ``J`` has ``1/cos(theta)`` (the Euler singularity at ``theta = +-90 deg``,
docs/PAPER.md §9). In J's ``1/cos(theta)`` entry and its time derivative (only there: in
:func:`kinematics_matrix`, :func:`kinematics_matrix_dot` and the closed forms of the same
entries in :func:`body_to_earth` and :func:`feedback_linearize`) ``cos(theta)`` is clipped
away from zero by :data:`COS_EPS`, so no function here divides by exactly zero and, with
bounded forces, the integrator returns finite numbers even at ``theta = 90 deg``; but the
state is physically meaningless there. The caller must check :func:`pitch_ok` after each step
and terminate the episode with a clear reason when it fails.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import array_api_compat
import numpy as np

from uuv_marl.errors import ConfigError, require

#: |cos(theta)| is clipped to at least this inside J and J_dot, so ``psi_dot = r / cos(theta)``
#: stays finite (at most 1e6 |r|) at the singularity. Only :func:`pitch_ok` makes such states
#: an error; the clip merely guarantees no inf/NaN reaches the caller before it checks.
COS_EPS = 1e-6

#: Indices of the 5 kept DOF inside the 6-DOF vector [u, v, w, p, q, r] (roll rate p dropped).
_KEEP6 = np.array([0, 1, 2, 4, 5])

_HOST = (np.ndarray, np.generic, list, tuple, int, float)


def _namespace(*arrays: Any) -> Any:
    """The array namespace of ``arrays``: numpy itself when all are numpy arrays, lists,
    tuples, scalars or None, else ``array_api_compat.array_namespace`` of the others."""
    others = [x for x in arrays if x is not None and not isinstance(x, _HOST)]
    return array_api_compat.array_namespace(*others) if others else np


def _float(xp: Any, x: Any) -> Any:
    """``x`` as a float64 numpy array on numpy (lists and scalars accepted); on the other
    backends ``x`` itself (its dtype and device kept)."""
    return np.asarray(x, dtype=float) if xp is np else x


def as_constant(xp: Any, value: Any, like: Any) -> Any:
    """A constant (a numpy array, tuple or array of ``xp``) in ``xp`` with the dtype and
    device of the array ``like``; on numpy ``np.asarray(value, dtype=float)``. A copy on the
    other backends: torch would otherwise share the memory of the read-only cached arrays."""
    if xp is np:
        return np.asarray(value, dtype=float)
    return xp.asarray(value, dtype=like.dtype, device=array_api_compat.device(like), copy=True)


def _rotate_back(r: Any, x: Any) -> Any:
    """R^T x over the last axes: r (..., 3, 3), x (..., 3) -> (..., 3); the sum over j of
    r[..., j, :] x_j in the order j = 0, 1, 2 (equal to numpy's einsum bit for bit)."""
    return r[..., 0, :] * x[..., 0:1] + r[..., 1, :] * x[..., 1:2] + r[..., 2, :] * x[..., 2:3]


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body, hydrodynamic, hydrostatic and actuator parameters of one fully actuated UUV.

    Defaults: the BlueROV2 Heavy as modelled in C. von Benzon, F. F. Sørensen, E. Uth,
    J. Jouffroy, J. Liniger, S. Pedersen, "An Open-Source Benchmark Simulator: Control of a
    BlueROV2 Underwater Robot", J. Mar. Sci. Eng. 2022, 10(12), 1898,
    doi:10.3390/jmse10121898 (parameter table of the model section; the hydrodynamic
    coefficients there come from C.-J. Wu, "6-DoF Modelling and Control of a Remotely Operated
    Vehicle", MSc thesis, Flinders University, 2018). The values below were cross-checked
    against public re-implementations of that benchmark; the table number in the paper was not
    re-verified here.

    - mass m = 13.5 kg; I_yy = 0.23, I_zz = 0.37 kg m^2 (I_xx = 0.26 is unused: no roll);
    - added mass (magnitudes, i.e. -X_udot ...): X 6.3567, Y 7.1206, Z 18.6863 kg;
      M 0.1348, N 0.2215 kg m^2 (K 0.1858 unused);
    - linear damping X_u 13.7, Y_v 0, Z_w 33.0 N s/m; M_q 0.8, N_r 0 N m s;
    - quadratic damping X_u|u| 141.0, Y_v|v| 217.0, Z_w|w| 190.0 N s^2/m^2;
      M_q|q| 0.47, N_r|r| 1.5 N m s^2 (K_p|p| 1.192 unused);
    - CG at the body origin, CB 0.01 m above it (r_b = [0, 0, -0.01] m, NED);
      g = 9.82 m/s^2, rho = 1000 kg/m^3, displaced volume 0.0134 m^3, so W = 132.57 N and
      B = 131.59 N: the vehicle is 0.98 N heavy, with a metacentric pitch moment of
      B * 0.01 m * sin(theta) = 1.32 sin(theta) N m.

    ``tau_max`` is NOT from von Benzon et al.; it is an estimate, to be treated as uncertain
    (+-20 %): 8 Blue Robotics T200 thrusters with a symmetric 40 N limit each (the T200's
    reverse thrust at 16 V, about 4.1 kgf), 4 horizontal at 45 deg (surge/sway 4*40*cos45 = 113
    N, yaw arm about 0.19 m: 30 N m) and 4 vertical (heave 160 N, pitch arm about 0.12 m:
    19 N m). The limits are per DOF and not simultaneously achievable by the real allocation.

    Fields beyond the benchmark (all zero for the BlueROV2, whose M is diagonal) give the
    coupling structure of the paper's Eq (2): ``x_g`` (CG ahead of the origin: rigid-body
    entries M[v,r] = m x_g, M[w,q] = -m x_g and a restoring pitch moment), ``added_mass_vr``
    and ``added_mass_wq`` (the symmetric added-mass entries M_A[v,r] = -Y_rdot = -N_vdot and
    M_A[w,q] = -Z_qdot = -M_wdot). A vertical CG offset z_g is not a field: m z_g would sit in
    M[u,q], outside Eq (2)'s structure, so the body origin is placed at the CG height and the
    metacentric height enters through ``z_b`` alone. Roll cross terms of the added mass
    (K_vdot, K_rdot) are assumed zero, which the 5-DOF reduction of C relies on.

    All fields are floats or tuples of 5 floats ordered [surge, sway, heave, pitch, yaw], so
    ``uuv_marl.config.from_mapping(VehicleParams, mapping)`` builds one from YAML.
    """

    mass: float = 13.5  # kg
    i_yy: float = 0.23  # kg m^2, about the body origin
    i_zz: float = 0.37  # kg m^2
    added_mass: tuple[float, ...] = (6.3567, 7.1206, 18.6863, 0.1348, 0.2215)  # kg, kg m^2
    added_mass_vr: float = 0.0  # kg m
    added_mass_wq: float = 0.0  # kg m
    linear_damping: tuple[float, ...] = (13.7, 0.0, 33.0, 0.8, 0.0)  # N s/m, N m s
    quadratic_damping: tuple[float, ...] = (141.0, 217.0, 190.0, 0.47, 1.5)  # N s^2/m^2, N m s^2
    x_g: float = 0.0  # m, CG ahead of the body origin
    x_b: float = 0.0  # m, CB ahead of the body origin
    z_b: float = -0.01  # m, CB below the CG height (negative: above, i.e. stable in pitch)
    gravity: float = 9.82  # m/s^2
    water_density: float = 1000.0  # kg/m^3
    volume: float = 0.0134  # m^3 displaced
    tau_max: tuple[float, ...] = (113.0, 113.0, 160.0, 19.0, 30.0)  # N, N m (estimate)

    @property
    def weight(self) -> float:
        """W = m g (N)."""
        return self.mass * self.gravity

    @property
    def buoyancy(self) -> float:
        """B = rho g V (N)."""
        return self.water_density * self.gravity * self.volume

    def validate(self, prefix: str = "") -> None:
        """Raise :class:`ConfigError` naming the first invalid field (``prefix + name``).

        Checks: finite numbers; 5-tuples; positive mass, inertia, gravity, density, thrust
        limits; nonnegative volume, added mass and damping; positive-definite M (the sway-yaw
        and heave-pitch 2x2 blocks, the only off-diagonal ones).
        """
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            name = prefix + f.name
            if isinstance(value, tuple):
                require(len(value) == 5, name, value, "5 numbers [surge, sway, heave, pitch, yaw]")
                ok = all(isinstance(x, (int, float)) and math.isfinite(x) for x in value)
                require(ok, name, value, "finite numbers")
            else:
                ok = isinstance(value, (int, float)) and math.isfinite(value)
                require(ok, name, value, "a finite number")
        for name in ("mass", "i_yy", "i_zz", "gravity", "water_density"):
            require(getattr(self, name) > 0, prefix + name, getattr(self, name), "> 0")
        require(self.volume >= 0, prefix + "volume", self.volume, ">= 0")
        for name in ("added_mass", "linear_damping", "quadratic_damping"):
            value = getattr(self, name)
            require(min(value) >= 0, prefix + name, value, "all >= 0")
        require(min(self.tau_max) > 0, prefix + "tau_max", self.tau_max, "all > 0")
        m = _mass_matrix_unchecked(self)
        # Diagonal entries are positive by the checks above, so M is positive definite iff
        # the two coupled 2x2 blocks have positive determinant.
        require(m[1, 1] * m[4, 4] > m[1, 4] ** 2, prefix + "added_mass_vr", self.added_mass_vr,
                f"|m x_g + added_mass_vr| < sqrt(M_vv M_rr) = {math.sqrt(m[1, 1] * m[4, 4]):.6g}"
                " (M positive definite)")
        require(m[2, 2] * m[3, 3] > m[2, 3] ** 2, prefix + "added_mass_wq", self.added_mass_wq,
                f"|-m x_g + added_mass_wq| < sqrt(M_ww M_qq) = {math.sqrt(m[2, 2] * m[3, 3]):.6g}"
                " (M positive definite)")


@functools.lru_cache(maxsize=64)
def _mass_matrix_unchecked(p: VehicleParams) -> np.ndarray:
    """M = M_RB + M_A (5, 5) without validation (see :func:`mass_matrix`).

    Cached per (frozen, hashable) parameter set because the plant calls it at every RK4
    stage; the array is read-only so the cache cannot be corrupted by a caller.
    """
    ma = np.asarray(p.added_mass, dtype=float)
    m = np.diag([p.mass, p.mass, p.mass, p.i_yy, p.i_zz]) + np.diag(ma)
    # Rigid-body coupling from the CG offset r_g = [x_g, 0, 0]: the 6-DOF block m S(r_g)^T
    # restricted to rows (u, v, w), columns (q, r) gives M[v,r] = m x_g and M[w,q] = -m x_g.
    m[1, 4] = m[4, 1] = p.mass * p.x_g + p.added_mass_vr
    m[2, 3] = m[3, 2] = -p.mass * p.x_g + p.added_mass_wq
    m.setflags(write=False)
    return m


@functools.lru_cache(maxsize=64)
def _mass_matrix_inv(p: VehicleParams) -> np.ndarray:
    """M^-1 (5, 5), read-only and cached (M is constant for a parameter set)."""
    m_inv = np.linalg.inv(_mass_matrix_unchecked(p))
    m_inv.setflags(write=False)
    return m_inv


@functools.lru_cache(maxsize=64)
def _damping(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """The linear and quadratic damping coefficients (5,) each, read-only and cached."""
    dl = np.asarray(p.linear_damping, dtype=float)
    dq = np.asarray(p.quadratic_damping, dtype=float)
    dl.setflags(write=False)
    dq.setflags(write=False)
    return dl, dq


def mass_matrix(params: VehicleParams) -> np.ndarray:
    """The symmetric positive-definite inertia matrix M = M_RB + M_A, shape (5, 5).

    Order [u, v, w, q, r]. Its only off-diagonal entries are (v, r) and (w, q), so M^-1 has
    the sparsity of the paper's Eq (2). Units kg, kg m, kg m^2.
    """
    params.validate()
    return _mass_matrix_unchecked(params).copy()


def model_error(params: VehicleParams, rel: float, rng: np.random.Generator) -> VehicleParams:
    """A nominal model: every coefficient times its own factor drawn from U[1 - rel, 1 + rel].

    Perturbed: mass, inertias, each added mass, both coupling terms, each damping coefficient,
    x_g, x_b, z_b (multiplicative, so a zero stays zero). Not perturbed: ``gravity`` and
    ``water_density`` (constants), ``tau_max`` (the controller knows its actuator limits).
    ``volume`` takes the factor of ``mass``: trim (W - B) is measured by ballasting far more
    accurately than hydrodynamic coefficients, and independent 20 % errors on W and B would
    invent a 26 N net buoyancy for a vehicle that is within 1 N of neutral.

    The factors come from ``rng`` in a fixed order, so the same seed gives the same model. M is
    kept positive definite by redrawing (up to 100 times) a draw whose coupled blocks are not;
    with the BlueROV2 defaults (diagonal M) every draw is accepted.

    Args:
        params: the true vehicle.
        rel: relative half-width, 0 <= rel < 1.
        rng: the caller's seeded generator (no global RNG).
    """
    require(isinstance(rel, (int, float)) and 0 <= rel < 1, "rel", rel, "0 <= rel < 1")
    params.validate()
    scalars = ("mass", "i_yy", "i_zz", "added_mass_vr", "added_mass_wq", "x_g", "x_b", "z_b")
    vectors = ("added_mass", "linear_damping", "quadratic_damping")
    n = len(scalars) + 5 * len(vectors)
    for _ in range(100):
        f = rng.uniform(1.0 - rel, 1.0 + rel, size=n)
        changes: dict[str, float | tuple[float, ...]] = {
            name: float(getattr(params, name) * f[i]) for i, name in enumerate(scalars)
        }
        k = len(scalars)
        for name in vectors:
            changes[name] = tuple(float(x) for x in np.asarray(getattr(params, name)) * f[k:k + 5])
            k += 5
        changes["volume"] = params.volume * f[0]  # same factor as mass: trim preserved
        nominal = dataclasses.replace(params, **changes)  # type: ignore[arg-type]  # per field
        try:
            nominal.validate()
        except ConfigError:
            continue
        return nominal
    raise ConfigError("rel", rel, "small enough that the perturbed M stays positive definite")


# --------------------------------------------------------------------------------------------
# Kinematics: J(eta) of Eq (2)
# --------------------------------------------------------------------------------------------
def _safe_cos(theta: Any) -> Any:
    """cos(theta) with |.| clipped to >= COS_EPS, keeping its sign (0 counts as +)."""
    xp = _namespace(theta)
    c = xp.cos(theta)
    return xp.where(c >= 0, xp.maximum(c, COS_EPS), xp.minimum(c, -COS_EPS))


def _rotation(theta: Any, psi: Any) -> Any:
    """R = Rz(psi) Ry(theta), body to earth, shape (..., 3, 3): the upper block of Eq (2)."""
    xp = _namespace(theta, psi)
    ct, st, cp, sp = xp.cos(theta), xp.sin(theta), xp.cos(psi), xp.sin(psi)
    z = xp.zeros_like(theta)
    return xp.stack([
        xp.stack([cp * ct, -sp, cp * st], axis=-1),
        xp.stack([sp * ct, cp, sp * st], axis=-1),
        xp.stack([-st, z, ct], axis=-1),
    ], axis=-2)


def _rotation_dot(theta: np.ndarray, psi: np.ndarray, theta_dot: np.ndarray,
                  psi_dot: np.ndarray) -> np.ndarray:
    """dR/dt = dR/dtheta * theta_dot + dR/dpsi * psi_dot, shape (..., 3, 3)."""
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    td, pd = theta_dot, psi_dot
    z = np.zeros_like(theta)
    return np.stack([
        np.stack([-cp * st * td - sp * ct * pd, -cp * pd, cp * ct * td - sp * st * pd], axis=-1),
        np.stack([-sp * st * td + cp * ct * pd, -sp * pd, sp * ct * td + cp * st * pd], axis=-1),
        np.stack([-ct * td, z, -st * td], axis=-1),
    ], axis=-2)


def kinematics_matrix(eta: np.ndarray) -> np.ndarray:
    """J(eta) of the paper's Eq (2), shape (..., 5, 5), for eta of shape (..., 5).

    Rows: [c_psi c_th, -s_psi, c_psi s_th, 0, 0], [s_psi c_th, c_psi, s_psi s_th, 0, 0],
    [-s_th, 0, c_th, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1/c_th]. The 1/c_th entry uses
    cos(theta) clipped to |.| >= COS_EPS (the only place besides J_dot).
    """
    eta = np.asarray(eta, dtype=float)
    theta, psi = eta[..., 3], eta[..., 4]
    j = np.zeros(eta.shape[:-1] + (5, 5))
    j[..., :3, :3] = _rotation(theta, psi)
    j[..., 3, 3] = 1.0
    j[..., 4, 4] = 1.0 / _safe_cos(theta)
    return j


def kinematics_matrix_dot(eta: np.ndarray, eta_dot: np.ndarray) -> np.ndarray:
    """dJ/dt along eta_dot, shape (..., 5, 5): needed for eta_ddot = J_dot nu + J nu_dot.

    Only theta_dot = eta_dot[..., 3] and psi_dot = eta_dot[..., 4] matter.
    d(1/c_th)/dt = s_th theta_dot / c_th^2, with the same clipped cosine as J.
    """
    eta = np.asarray(eta, dtype=float)
    eta_dot = np.asarray(eta_dot, dtype=float)
    theta, psi = eta[..., 3], eta[..., 4]
    theta_dot = np.broadcast_to(eta_dot[..., 3], theta.shape)
    psi_dot = np.broadcast_to(eta_dot[..., 4], theta.shape)
    jd = np.zeros(np.broadcast_shapes(eta.shape, eta_dot.shape)[:-1] + (5, 5))
    jd[..., :3, :3] = _rotation_dot(theta, psi, theta_dot, psi_dot)
    c = _safe_cos(theta)
    jd[..., 4, 4] = np.sin(theta) * theta_dot / (c * c)
    return jd


def body_to_earth(eta: Any, nu: Any) -> Any:
    """eta_dot = J(eta) nu, shape (..., 5); J's rows written out (no 5x5 matrix is built)."""
    xp = _namespace(eta, nu)
    eta, nu = _float(xp, eta), _float(xp, nu)
    theta, psi = eta[..., 3], eta[..., 4]
    ct, st, cp, sp = xp.cos(theta), xp.sin(theta), xp.cos(psi), xp.sin(psi)
    u, v, w, q, r = (nu[..., i] for i in range(5))
    return xp.stack([
        cp * ct * u - sp * v + cp * st * w,
        sp * ct * u + cp * v + sp * st * w,
        -st * u + ct * w,
        q + 0.0 * theta,  # broadcast q against eta's shape
        r / _safe_cos(theta),
    ], axis=-1)


def earth_to_body(eta: Any, eta_dot: Any) -> Any:
    """nu = J(eta)^-1 eta_dot in closed form, shape (..., 5).

    J^-1 = blockdiag(R^T, 1, cos(theta)): R is orthogonal and the yaw entry inverts exactly
    (a product, no division), so this is exact even where J's 1/cos is clipped.
    """
    xp = _namespace(eta, eta_dot)
    eta, eta_dot = _float(xp, eta), _float(xp, eta_dot)
    shape = np.broadcast_shapes(tuple(eta.shape), tuple(eta_dot.shape))
    eta, eta_dot = xp.broadcast_to(eta, shape), xp.broadcast_to(eta_dot, shape)
    theta, psi = eta[..., 3], eta[..., 4]
    lin = _rotate_back(_rotation(theta, psi), eta_dot[..., :3])
    return xp.concat(
        [lin, eta_dot[..., 3:4], (eta_dot[..., 4] * xp.cos(theta))[..., None]], axis=-1)


def _pad_rates(lin: Any) -> Any:
    """[lin, 0, 0]: a body-frame linear velocity (..., 3) as a 5-DOF vector (..., 5)."""
    xp = _namespace(lin)
    return xp.concat([lin, xp.zeros_like(lin[..., :2])], axis=-1)


def current_body(eta: Any, nu_c_earth: Any | None) -> Any:
    """nu_c = [R^T V_c, 0, 0]: the earth-frame current (..., 3) in body axes, shape (..., 5).

    ``None`` means no current (zeros).
    """
    xp = _namespace(eta)
    eta = _float(xp, eta)
    if nu_c_earth is None:
        return xp.zeros_like(eta)
    r = _rotation(eta[..., 3], eta[..., 4])
    vc = as_constant(xp, nu_c_earth, eta)
    return _pad_rates(_rotate_back(r, vc))


def _cross(a: Any, b: Any) -> Any:
    """a x b over the last axis (3); written out, np.cross is slow on small batches."""
    return _namespace(a, b).stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _attitude_rate(eta: Any, eta_dot: Any) -> Any:
    """w with R_dot = R S(w): w = [-psi_dot s_th, theta_dot, psi_dot c_th], shape (..., 3).

    From R = Rz(psi) Ry(theta): R_dot = R S(Ry^T e_z psi_dot + e_y theta_dot). Its first
    component is the roll rate -r tan(theta) that the 5-DOF model neglects dynamically.
    """
    xp = _namespace(eta, eta_dot)
    theta = eta[..., 3]
    theta_dot, psi_dot = eta_dot[..., 3], eta_dot[..., 4]
    return xp.stack([-psi_dot * xp.sin(theta), theta_dot + 0.0 * theta,
                     psi_dot * xp.cos(theta)], axis=-1)


def _current_body_dot(eta: Any, eta_dot: Any, nu_c_earth: Any | None) -> Any:
    """d/dt nu_c = [R_dot^T V_c, 0, 0] = [-w x (R^T V_c), 0, 0] for a current constant in the
    earth frame, shape (..., 5)."""
    xp = _namespace(eta, eta_dot)
    eta = _float(xp, eta)
    if nu_c_earth is None:
        return xp.zeros_like(eta)
    v_c = current_body(eta, nu_c_earth)[..., :3]
    return _pad_rates(-_cross(_attitude_rate(eta, eta_dot), v_c))


# --------------------------------------------------------------------------------------------
# Kinetics
# --------------------------------------------------------------------------------------------
def _matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", a, x)


def _skew(h: np.ndarray) -> np.ndarray:
    """S(h) with S(h) x = h x x, shape (..., 3, 3) for h of shape (..., 3)."""
    z = np.zeros(h.shape[:-1])
    return np.stack([
        np.stack([z, -h[..., 2], h[..., 1]], axis=-1),
        np.stack([h[..., 2], z, -h[..., 0]], axis=-1),
        np.stack([-h[..., 1], h[..., 0], z], axis=-1),
    ], axis=-2)


def coriolis_matrix(nu: np.ndarray, params: VehicleParams) -> np.ndarray:
    """C(nu) = C_RB(nu) + C_A(nu), skew-symmetric, shape (..., 5, 5).

    Derivation. In 6 DOF, for any symmetric positive-definite inertia M6 (rigid body, added
    mass, or their sum) the kinetic energy T = 1/2 nu6^T M6 nu6 yields, via Kirchhoff's
    equations, the skew-symmetric parametrization (Sagatun & Fossen 1991; Fossen 2021,
    Thm 3.2)::

        h = [h_v; h_w] = M6 nu6,   C6(nu6) = [[0, -S(h_v)], [-S(h_v), -S(h_w)]],
        C6(nu6) nu6 = [w x h_v; v x h_v + w x h_w]   (v = [u, v, w], w = [p, q, r]).

    The 5-DOF reduction sets p = 0 and deletes the roll row and column. With r_g = [x_g, 0, 0],
    I_o principal and no roll added-mass cross terms, the roll row of M6 is zero off the
    diagonal, so the roll component of h vanishes when p = 0 and h = M nu (M the 5x5 of
    :func:`mass_matrix`) fills the remaining components. C is the (u, v, w, q, r) submatrix of
    C6: a principal submatrix of a skew-symmetric matrix, hence skew-symmetric, so
    nu^T C(nu) nu = 0 (the Coriolis forces do no work).

    In the plant C is evaluated at the relative velocity nu_r (see the module docstring).
    """
    nu = np.asarray(nu, dtype=float)
    m = _mass_matrix_unchecked(params)
    h5 = nu @ m.T
    zero = np.zeros(nu.shape[:-1] + (1,))
    h_v = h5[..., :3]
    h_w = np.concatenate([zero, h5[..., 3:]], axis=-1)
    c6 = np.zeros(nu.shape[:-1] + (6, 6))
    s_v = -_skew(h_v)
    c6[..., :3, 3:] = s_v
    c6[..., 3:, :3] = s_v
    c6[..., 3:, 3:] = -_skew(h_w)
    return c6[..., _KEEP6, :][..., :, _KEEP6]


def coriolis_force(nu: Any, params: VehicleParams) -> Any:
    """C(nu) nu, the product of :func:`coriolis_matrix` with nu in closed form, (..., 5).

    With h = M nu, w = [0, q, r] and h_w = [0, h_q, h_r]: the translational part w x h_v is
    [q h_w - r h_v, r h_u, -q h_u]; of v x h_v + w x h_w only the (q, r) components are kept,
    and w x h_w has none there, leaving the Munk moments [w h_u - u h_w, u h_v - v h_u].
    Written out because np.cross on small batches costs more than the whole formula.
    """
    xp = _namespace(nu)
    nu = _float(xp, nu)
    h = nu @ as_constant(xp, _mass_matrix_unchecked(params).T, nu)
    u, v, w, q, r = (nu[..., i] for i in range(5))
    hu, hv, hw = h[..., 0], h[..., 1], h[..., 2]
    return xp.stack([q * hw - r * hv, r * hu, -q * hu, w * hu - u * hw, u * hv - v * hu],
                    axis=-1)


def damping_force(nu_r: Any, params: VehicleParams) -> Any:
    """D(nu_r) nu_r = (D_l + D_q |nu_r|) nu_r, diagonal linear + quadratic drag, (..., 5)."""
    xp = _namespace(nu_r)
    nu_r = _float(xp, nu_r)
    dl, dq = (as_constant(xp, c, nu_r) for c in _damping(params))
    return (dl + dq * xp.abs(nu_r)) * nu_r


def restoring_force(eta: Any, params: VehicleParams) -> Any:
    """g(eta): gravity and buoyancy in body axes (left-hand side of the dynamics), (..., 5).

    Fossen's 6-DOF g(eta) at phi = 0, y_g = y_b = 0, z_g = 0, roll row removed::

        g = [(W-B) s_th, 0, -(W-B) c_th, -z_b B s_th + (x_g W - x_b B) c_th, 0]

    With z_b < 0 (CB above CG) the pitch term is a metacentric restoring moment.
    """
    xp = _namespace(eta)
    eta = _float(xp, eta)
    theta = eta[..., 3]
    st, ct = xp.sin(theta), xp.cos(theta)
    # Python floats: a numpy scalar (model_error's volume) would promote float32 on JAX
    w, b = float(params.weight), float(params.buoyancy)
    z = xp.zeros_like(theta)
    pitch = -params.z_b * b * st + (params.x_g * w - params.x_b * b) * ct
    return xp.stack([(w - b) * st, z, -(w - b) * ct, pitch, z], axis=-1)


def kinetic_energy(nu: np.ndarray, params: VehicleParams) -> np.ndarray:
    """1/2 nu^T M nu (J), shape (...,)."""
    nu = np.asarray(nu, dtype=float)
    return 0.5 * np.einsum("...i,ij,...j->...", nu, _mass_matrix_unchecked(params), nu)


def potential_energy(eta: np.ndarray, params: VehicleParams) -> np.ndarray:
    """V(eta) with dV/dt = nu^T g(eta) (J), shape (...,): zero at z = 0, theta = 0.

    V = -(W-B) z - z_b B (1 - c_th) + (x_g W - x_b B) s_th (z positive down).
    """
    eta = np.asarray(eta, dtype=float)
    theta = eta[..., 3]
    w, b = params.weight, params.buoyancy
    return (-(w - b) * eta[..., 2] - params.z_b * b * (1.0 - np.cos(theta))
            + (params.x_g * w - params.x_b * b) * np.sin(theta))


def _hydro_forces(eta: Any, nu_r: Any, params: VehicleParams) -> Any:
    """C(nu_r) nu_r + D(nu_r) nu_r + g(eta), (..., 5)."""
    return (coriolis_force(nu_r, params) + damping_force(nu_r, params)
            + restoring_force(eta, params))


def derivatives(eta: Any, nu: Any, tau_bar: Any, omega_bar: Any | None,
                nu_c_earth: Any | None, params: VehicleParams) -> tuple[Any, Any]:
    """(eta_dot, nu_dot) of the 5-DOF plant, each (..., 5).

    eta_dot = J(eta) nu;
    nu_dot = nu_c_dot + M^-1 (tau_bar + omega_bar - C(nu_r) nu_r - D(nu_r) nu_r - g(eta)).

    Args:
        eta, nu: state (..., 5).
        tau_bar: body control forces (..., 5), N and N m (saturate before if needed).
        omega_bar: body disturbance forces (..., 5) or None.
        nu_c_earth: earth-frame irrotational current (..., 3), m/s, constant over the step;
            or None.
        params: the true vehicle.
    """
    xp = _namespace(eta, nu)
    eta, nu = _float(xp, eta), _float(xp, nu)
    eta_dot = body_to_earth(eta, nu)
    nu_r = nu - current_body(eta, nu_c_earth)
    nu_r_dot = _relative_acceleration(eta, nu_r, tau_bar, omega_bar, params)
    return eta_dot, nu_r_dot + _current_body_dot(eta, eta_dot, nu_c_earth)


def _relative_acceleration(eta: Any, nu_r: Any, tau_bar: Any, omega_bar: Any | None,
                           params: VehicleParams) -> Any:
    """nu_r_dot = M^-1 (tau_bar + omega_bar - C(nu_r) nu_r - D(nu_r) nu_r - g(eta)), (..., 5)."""
    xp = _namespace(eta, nu_r, tau_bar, omega_bar)
    force = _float(xp, tau_bar)
    if omega_bar is not None:
        force = force + _float(xp, omega_bar)
    return ((force - _hydro_forces(eta, nu_r, params))
            @ as_constant(xp, _mass_matrix_inv(params).T, nu_r))


def saturate(tau_bar: Any, tau_max: Any) -> Any:
    """Clip each body force/moment to [-tau_max, tau_max] per DOF (box limits), (..., 5)."""
    xp = _namespace(tau_bar, tau_max)
    tau_bar = _float(xp, tau_bar)
    lim = as_constant(xp, tau_max, tau_bar)
    return xp.clip(tau_bar, -lim, lim)


def _check_step(dt: float, substeps: int) -> None:
    require(isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0, "dt", dt, "> 0")
    ok = isinstance(substeps, (int, np.integer)) and not isinstance(substeps, bool)
    require(ok and substeps >= 1, "substeps", substeps, "an integer >= 1")


def rk4_step(eta: Any, nu: Any, tau_bar: Any, omega_bar: Any | None, nu_c_earth: Any | None,
             params: VehicleParams, dt: float, substeps: int = 1) -> tuple[Any, Any]:
    """Advance the plant by ``dt`` with ``substeps`` classical RK4 steps of ``dt/substeps``.

    ``tau_bar``, ``omega_bar`` and the current are held constant over the whole step
    (zero-order hold, as a digital controller applies them). Fixed step on purpose: the
    controllers upstream contain sgn() terms (docs/PAPER.md §8). Batched over any leading shape.

    The integrated coordinates are (eta, nu_r) with nu = nu_r + nu_c(eta), the same ODE as
    :func:`derivatives` but without the term nu_c_dot, whose roll-rate part -r tan(theta)
    makes the absolute-velocity form stiff near the pitch singularity (the current rotation
    is then carried exactly by nu_c(eta)). With bounded forces the result stays finite even at
    theta = +-90 deg; it is not physical there: check :func:`pitch_ok` on the result.
    """
    _check_step(dt, substeps)

    def force(e: Any, n: Any) -> Any:
        return tau_bar

    return _rk4_relative(force, eta, nu, omega_bar, nu_c_earth, params, dt, substeps)


def _rk4_relative(force: Callable[[Any, Any], Any], eta: Any, nu: Any, omega_bar: Any | None,
                  nu_c_earth: Any | None, params: VehicleParams, dt: float, substeps: int
                  ) -> tuple[Any, Any]:
    """RK4 in (eta, nu_r); ``force(eta, nu)`` gives tau_bar from the absolute state."""
    xp = _namespace(eta, nu)
    eta = _float(xp, eta)
    nu_r = _float(xp, nu) - current_body(eta, nu_c_earth)

    def f(e: Any, n_r: Any) -> tuple[Any, Any]:
        n = n_r + current_body(e, nu_c_earth)
        return body_to_earth(e, n), _relative_acceleration(e, n_r, force(e, n), omega_bar,
                                                           params)

    eta, nu_r = _rk4(f, eta, nu_r, dt, substeps)
    return eta, nu_r + current_body(eta, nu_c_earth)


def _rk4(f: Callable[[Any, Any], tuple[Any, Any]], eta: Any, nu: Any, dt: float,
         substeps: int) -> tuple[Any, Any]:
    """``substeps`` classical RK4 steps of ``dt/substeps`` for (eta, nu)' = f(eta, nu)."""
    h = dt / substeps
    for _ in range(substeps):  # loop over time substeps only, never over vehicles
        k1e, k1n = f(eta, nu)
        k2e, k2n = f(eta + 0.5 * h * k1e, nu + 0.5 * h * k1n)
        k3e, k3n = f(eta + 0.5 * h * k2e, nu + 0.5 * h * k2n)
        k4e, k4n = f(eta + h * k3e, nu + h * k3n)
        eta = eta + (h / 6.0) * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
        nu = nu + (h / 6.0) * (k1n + 2.0 * k2n + 2.0 * k3n + k4n)
    return eta, nu


# --------------------------------------------------------------------------------------------
# Feedback linearization
# --------------------------------------------------------------------------------------------
def feedback_linearize(eta: Any, nu: Any, a: Any, nominal: VehicleParams,
                       nu_c_hat: Any | None = None) -> Any:
    """Body forces tau_bar (..., 5) that make eta_ddot = a under the nominal model.

    eta_ddot = J_dot nu + J nu_dot, so the required nu_dot = J^-1 (a - J_dot nu) and::

        tau_bar = M^ (nu_dot_des - nu_c_dot^) + C^(nu_r^) nu_r^ + D^(nu_r^) nu_r^ + g^(eta)

    with nu_r^ = nu - nu_c^ from the estimated earth-frame current ``nu_c_hat`` (..., 3)
    (m/s; None: assume still water). With the exact model, the exact current and no
    disturbance, the plant's eta_ddot equals ``a`` exactly (inside the pitch envelope);
    a body disturbance omega_bar then appears as eta_ddot = a + J M^-1 omega_bar.

    Args:
        eta, nu: current state (..., 5).
        a: desired earth-frame acceleration (..., 5), m/s^2 and rad/s^2 (the paper's tau).
        nominal: the controller's model (e.g. from :func:`model_error`).
        nu_c_hat: estimated earth-frame current (..., 3) or None.
    """
    xp = _namespace(eta, nu, a)
    eta, nu, a = _float(xp, eta), _float(xp, nu), _float(xp, a)
    eta_dot = body_to_earth(eta, nu)
    # J^-1 (a - J_dot nu) in closed form: with R_dot = R S(w) the translational part is
    # R^T a_xyz - w x [u, v, w]; the yaw part is c_th (a_psi - s_th theta_dot r / c_th^2).
    # Equal to earth_to_body(eta, a - kinematics_matrix_dot(eta, eta_dot) @ nu) (tested).
    theta = eta[..., 3]
    c_s = _safe_cos(theta)
    lin = (earth_to_body(eta, a)[..., :3]
           - _cross(_attitude_rate(eta, eta_dot), nu[..., :3]))
    yaw = xp.cos(theta) * (a[..., 4] - xp.sin(theta) * eta_dot[..., 3] * nu[..., 4] / (c_s * c_s))
    nu_dot_des = xp.concat([lin, a[..., 3:4] + 0.0 * yaw[..., None], yaw[..., None]], axis=-1)
    nu_r = nu - current_body(eta, nu_c_hat)
    nu_r_dot = nu_dot_des - _current_body_dot(eta, eta_dot, nu_c_hat)
    return (nu_r_dot @ as_constant(xp, _mass_matrix_unchecked(nominal).T, nu)
            + _hydro_forces(eta, nu_r, nominal))


def rk4_step_linearized(eta: Any, nu: Any, a: Any, nominal: VehicleParams,
                        params: VehicleParams, dt: float, substeps: int = 1,
                        omega_bar: Any | None = None, nu_c_earth: Any | None = None,
                        nu_c_hat: Any | None = None, tau_max: Any | None = None
                        ) -> tuple[Any, Any]:
    """RK4 step of the plant under a continuous-time linearizing controller with held ``a``.

    tau_bar = feedback_linearize(eta, nu, a, nominal, nu_c_hat) is re-evaluated at every RK4
    stage (then saturated to ``tau_max`` if given), i.e. the inner loop runs at the integrator
    rate while the outer law's virtual acceleration ``a`` is held over ``dt``. With the exact
    model, exact current, no disturbance and no saturation, the closed loop is eta_ddot = a,
    so eta matches the exactly integrated double integrator up to the RK4 error of the
    (eta, nu_r) coordinates (tested to 1e-8 over 10 s). Near the pitch singularity the
    linearization demands unbounded forces: pass ``tau_max`` to keep the result finite.
    Use :func:`rk4_step` with a force computed once per step instead to model a
    zero-order-hold digital inner loop; its error against the double integrator is O(dt).
    """
    _check_step(dt, substeps)

    def force(e: Any, n: Any) -> Any:
        tau = feedback_linearize(e, n, a, nominal, nu_c_hat)
        return tau if tau_max is None else saturate(tau, tau_max)

    return _rk4_relative(force, eta, nu, omega_bar, nu_c_earth, params, dt, substeps)


# --------------------------------------------------------------------------------------------
# Pitch envelope
# --------------------------------------------------------------------------------------------
def pitch_ok(eta: Any, max_pitch: float) -> Any:
    """True where the state is finite and |theta| <= max_pitch, shape (...,).

    ``max_pitch`` in rad, 0 < max_pitch < pi/2 (J is singular at +-pi/2). The env must
    terminate a copy whose vehicle leaves the envelope, naming the reason; the plant itself
    keeps integrating finite numbers there but they are not physical.
    """
    ok = isinstance(max_pitch, (int, float)) and 0 < max_pitch < math.pi / 2
    require(ok, "max_pitch", max_pitch, "0 < max_pitch < pi/2 rad")
    xp = _namespace(eta)
    eta = _float(xp, eta)
    return xp.all(xp.isfinite(eta), axis=-1) & (xp.abs(eta[..., 3]) <= max_pitch)
