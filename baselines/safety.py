"""A decentralized safety filter for double-integrator fleets: control barrier functions.

Between any batched policy and the thrusters, each vehicle i replaces its command u_ref by

    u = argmin ‖u − u_ref‖²  s.t.  n_ijᵀ u ≥ b_ij for every vehicle j within r_s,  |u| ≤ τ_max

(the spatial channels; the angle channels are only clipped). The constraint is the
braking-distance barrier of Wang, Ames & Egerstedt, "Safety Barrier Certificates for
Collisions-Free Multirobot Systems" (IEEE T-RO 2017) for double integrators with bounded
acceleration, with their equal split of responsibility between the two vehicles of a pair.
With d = ‖p_i − p_j‖, n = (p_i − p_j)/d, ḋ = nᵀ(v_i − v_j), the pair's braking authority
a = 2 a_v and the safe distance D_s,

    h = sqrt(2 a (d − D_s)) + ḋ

is ≥ 0 exactly when the pair can still stop (closing at −ḋ, decelerating at a) before d
reaches D_s. Asking ḣ ≥ −γ h gives, for the pair's accelerations α_i, α_j,

    nᵀ(α_i − α_j) ≥ c = −γ h − a ḋ / sqrt(2 a (d − D_s)) − (‖v_i − v_j‖² − ḋ²) / d,

and vehicle i takes half: nᵀ α_i ≥ c / 2 (vehicle j, whose n is −n, takes the other half).
The disturbance is unknown: α_i = u_i + ω_i with ω_i = ω̂_i + e_i, ω̂_i the vehicle's own
observer estimate, so vehicle i enforces nᵀ u_i ≥ c/2 − nᵀ ω̂_i + δ with a robustness margin
δ ≥ |nᵀ e_i|. **Guarantee** (continuous time): if the estimation error along every pair's
normal stays within δ, each pair enters the sensing range with h ≥ 0 and every vehicle's
filter problem is feasible, then h ≥ 0 holds for all time, hence d ≥ D_s: no contact when
D_s ≥ 2 r_c. Time is discrete here (zero-order hold over dt), which ``buffer`` (D_s − 2 r_c)
absorbs; ``tests/test_safety.py`` and BENCHMARKS.md measure what happens when the bound is
violated (δ smaller than the estimation error).

Why this form: the double integrator is the plant the paper linearizes to, and the
braking-distance barrier is the one whose zero level set is exactly "can still stop", with
relative degree one in u (a barrier on d alone has relative degree two). The per-vehicle QP
has a few half-space constraints (one per neighbour in range) and a box; it is solved by
Dykstra's alternating projections (Boyle & Dykstra 1986) with a fixed number of iterations:
each projection is closed form, the iterates converge to the exact QP solution when the set
is non-empty, and a fixed count runs batched over (B, N) with no data-dependent branch (so
it jits). When the constraints and the box cannot all hold (the residual violation after the
iterations exceeds ``tolerance``), the vehicle brakes as hard as it can along its most
violated constraint (u = τ_max ⊙ sign(n) on the spatial channels), and the step is counted
as infeasible.

Obstacles (when the observation carries obstacle slots, :mod:`uuv_marl.obs`): one more
half-space per observed obstacle, the same barrier on the signed distance d to its surface
along the outward normal n (ḋ = nᵀv_i, the obstacle is static) with D_s = r_c + buffer and
the whole braking authority and responsibility on the vehicle (a = a_v, no split):
nᵀu ≥ −γ h − a ḋ / sqrt(2 a (d − D_s)) − nᵀω̂ + δ. The surface's curvature, which only
helps a vehicle passing by (d̈ = nᵀα + ‖v_⊥‖²/ρ for a ball of centre distance ρ), is left
out: the constraint is the flat wall's, conservative. Without obstacle slots nothing changes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Union

import array_api_compat
import numpy as np

from uuv_marl.baselines.law import vehicle_limits
from uuv_marl.config import strict_params
from uuv_marl.core.backend import array_namespace, is_jax
from uuv_marl.errors import ConfigError, require
from uuv_marl.obs import ObsParts

Array = Any


@dataclass(frozen=True)
class SafetyParams:
    """The filter's settings (the ``controller.safety`` section of a config).

    Attributes:
        gamma: class-K gain γ of ḣ ≥ −γ h (1/s), > 0.
        buffer: D_s − 2 r_c (m), ≥ 0: the safe distance beyond contact.
        brake_fraction: a_v = brake_fraction · min_c τ_max,c, the braking authority each
            vehicle reserves along any direction (in (0, 1]).
        margin: δ (m/s^2), ≥ 0, the bound assumed on the disturbance-estimation error.
        iterations: Dykstra iterations (≥ 1).
        tolerance: constraint violation (m/s^2) above which a step counts as infeasible.
    """

    gamma: float = 5.0
    buffer: float = 0.05
    brake_fraction: float = 0.5
    margin: float = 0.2
    iterations: int = 30
    tolerance: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("gamma", "buffer", "brake_fraction", "margin", "tolerance"):
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
                math.isfinite(value)
            require(ok, name, value, "a finite number")
        require(self.gamma > 0, "gamma", self.gamma, "> 0 (1/s)")
        require(self.buffer >= 0, "buffer", self.buffer, ">= 0 (m)")
        require(0 < self.brake_fraction <= 1, "brake_fraction", self.brake_fraction,
                "a fraction in (0, 1]")
        require(self.margin >= 0, "margin", self.margin, ">= 0 (m/s^2)")
        require(self.tolerance > 0, "tolerance", self.tolerance, "> 0 (m/s^2)")
        ok = isinstance(self.iterations, int) and not isinstance(self.iterations, bool)
        require(ok and 1 <= self.iterations <= 1000, "iterations", self.iterations,
                "an integer in [1, 1000]")


def safety_params(section: Mapping[str, Any] | None) -> SafetyParams:
    """Strict parse of ``controller.safety`` (ConfigError names ``controller.safety.<key>``)."""
    return strict_params(SafetyParams, dict(section or {}), "controller.safety")


class Filtered(NamedTuple):
    """The filter's output: ``tau`` (B, N, D) within ±τ_max; ``changed`` (B, N) bool, the
    vehicles whose (saturated) command it changed; ``delta`` (B, N) ‖u − clip(u_ref)‖
    (m/s^2), the change beyond the saturation the plant applies anyway; ``infeasible``
    (B, N) bool, the vehicles that fell back to maximum braking; ``unstoppable`` (B, N)
    bool, the vehicles with a neighbour in range whose pair barrier is negative, h < 0: the
    pair can no longer stop before D_s at the assumed braking, outside the guarantee (it
    entered the range too fast, or an earlier step broke an assumption)."""

    tau: Array
    changed: Array
    delta: Array
    infeasible: Array
    unstoppable: Array


Limits = Union[tuple[float, ...], tuple[tuple[float, ...], ...]]


def constraints(params: SafetyParams, parts: ObsParts, estimate: Array, r_c: float,
                tau_max: Limits, n_spatial: int) -> tuple[Array, Array]:
    """The half-spaces nᵀu ≥ b of every slot: normals (B, N, K, S) (zero for the slots
    outside r_s) and bounds b (B, N, K) (−inf there).

    ``tau_max`` (D,) or (N, D) per vehicle (a heterogeneous fleet); the braking both ends of
    a pair are assumed to have is ``brake_fraction`` times the smallest spatial limit of the
    fleet (a vehicle does not observe its neighbour's limits; the fleet's weakest is a
    design constant each one knows)."""
    xp = array_namespace(parts.rel_position)
    near, safe_d, n, ddot, a, d_s = _pairs(params, parts, r_c, tau_max, n_spatial)
    dv = parts.rel_velocity
    c = _braking(xp, params, safe_d, ddot, a, d_s) \
        - (xp.sum(dv * dv, axis=-1) - ddot * ddot) / safe_d
    w_hat = xp.sum(n * estimate[..., None, :n_spatial], axis=-1)
    b = 0.5 * c - w_hat + params.margin
    return xp.where(near[..., None], n, 0.0), xp.where(near, b, -math.inf)


def _pairs(params: SafetyParams, parts: ObsParts, r_c: float, tau_max: Limits, n_spatial: int
           ) -> tuple[Array, Array, Array, Array, float, float]:
    """The slots' pair geometry: in range (B, N, K) bool, distance d (1 outside the range),
    unit normal n (B, N, K, S), ḋ, the pair's braking authority a = 2 a_v and D_s."""
    xp = array_namespace(parts.rel_position)
    dp, dv = parts.rel_position, parts.rel_velocity  # (B, N, K, S), zero outside r_s
    near = parts.near > 0.5
    d = xp.sqrt(xp.sum(dp * dp, axis=-1))
    safe_d = xp.where(near, d, 1.0)  # no division by 0 in the unused slots
    n = dp / safe_d[..., None]
    a, d_s = pair_braking(params, tau_max, n_spatial, r_c)
    return near, safe_d, n, xp.sum(n * dv, axis=-1), a, d_s


def pair_braking(params: SafetyParams, tau_max: Any, n_spatial: int, r_c: float
                 ) -> tuple[float, float]:
    """(a, D_s): a pair's braking authority a = 2 a_v (m/s², a_v = ``brake_fraction`` times
    the fleet's smallest spatial τ_max) and the safe distance D_s = 2 r_c + buffer (m)."""
    a_v = params.brake_fraction * float(np.min(np.asarray(tau_max)[..., :n_spatial]))
    return 2.0 * a_v, 2.0 * r_c + params.buffer


def unstoppable(params: SafetyParams, parts: ObsParts, r_c: float, tau_max: Limits,
                n_spatial: int) -> Array:
    """(B, N) bool: the vehicles with a neighbour in range whose pair barrier h = sqrt(2 a
    (d − D_s)) + ḋ is negative (d ≤ D_s included): outside the guarantee."""
    xp = array_namespace(parts.rel_position)
    near, d, _, ddot, a, d_s = _pairs(params, parts, r_c, tau_max, n_spatial)
    h = xp.sqrt(2.0 * a * xp.maximum(d - d_s, 0.0)) + ddot
    return xp.any(near & (h < 0.0), axis=-1)


def _braking(xp: Any, params: SafetyParams, d: Array, ddot: Array, a: float | Array,
             d_s: float) -> Array:
    """−γ h − a ḋ / sqrt(2 a (d − D_s)) of the braking-distance barrier h = sqrt(2 a (d −
    D_s)) + ḋ (inside D_s the barrier's steepest side)."""
    room = xp.maximum(d - d_s, 1e-6)
    root = xp.sqrt(2.0 * a * room)
    h = root + ddot
    return -params.gamma * h - a * ddot / root


def obstacle_constraints(params: SafetyParams, parts: ObsParts, estimate: Array, r_c: float,
                         tau_max: Limits, n_spatial: int) -> tuple[Array, Array]:
    """The half-spaces nᵀu ≥ b of every observed obstacle (module docstring): normals
    (B, N, M, S) (zero for the slots not observed) and bounds b (B, N, M) (−inf there).

    The vehicle brakes alone, at ``brake_fraction`` times its own smallest spatial limit
    (``tau_max`` (D,), or its row of (N, D) in a heterogeneous fleet)."""
    xp = array_namespace(parts.obstacle_distance)
    seen = parts.obstacle_flag > 0.5
    n = parts.obstacle_normal  # (B, N, M, S), zero where not seen
    own = params.brake_fraction * np.min(np.asarray(tau_max, dtype=np.float64)[..., :n_spatial],
                                         axis=-1)
    like = parts.obstacle_distance
    a: float | Array = float(own) if own.ndim == 0 else xp.asarray(
        own[:, None], dtype=like.dtype, device=array_api_compat.device(like))  # (N, 1)
    ddot = xp.sum(n * parts.own_velocity[..., None, :n_spatial], axis=-1)
    c = _braking(xp, params, parts.obstacle_distance, ddot, a, r_c + params.buffer)
    b = c - xp.sum(n * estimate[..., None, :n_spatial], axis=-1) + params.margin
    return n, xp.where(seen, b, -math.inf)


def project(u_ref: Array, normals: Array, bounds: Array, high: Array, iterations: int
            ) -> Array:
    """Dykstra's projection of u_ref (B, N, S) onto {nᵀu ≥ b for each of K} ∩ [−high, high]."""
    xp = array_namespace(u_ref)
    k = normals.shape[-2]
    u = u_ref
    inc = [xp.zeros_like(u) for _ in range(k + 1)]
    for _ in range(iterations):
        for s in range(k):
            y = u + inc[s]
            n, b = normals[..., s, :], bounds[..., s]
            step = xp.maximum(b - xp.sum(n * y, axis=-1), 0.0)
            new = y + step[..., None] * n  # ‖n‖ = 1 where the slot is active, 0 elsewhere
            inc[s] = y - new
            u = new
        y = u + inc[k]
        new = xp.clip(y, -high, high)
        inc[k] = y - new
        u = new
    return u


def apply(params: SafetyParams, parts: ObsParts, tau: Array, estimate: Array, r_c: float,
          tau_max: Limits, n_spatial: int) -> Filtered:
    """Filter commanded controls ``tau`` (B, N, D) m/s^2 (see the module docstring) within
    ±``tau_max``, (D,) or each vehicle's own (N, D)."""
    xp = array_namespace(tau)
    s = n_spatial
    high = xp.asarray(np.asarray(tau_max, dtype=np.float64), dtype=tau.dtype)
    u_ref = xp.clip(tau, -high, high)
    normals, bounds = constraints(params, parts, estimate, r_c, tau_max, s)
    if parts.obstacle_flag.shape[-1]:  # one more half-space per observed obstacle
        on, ob = obstacle_constraints(params, parts, estimate, r_c, tau_max, s)
        normals, bounds = xp.concat([normals, on], axis=-2), xp.concat([bounds, ob], axis=-1)
    outside = unstoppable(params, parts, r_c, tau_max, s)
    slack = bounds - xp.sum(normals * u_ref[..., None, :s], axis=-1)
    # the QP's target is the policy's command itself; when every clipped command is safe
    # that is the answer (the box's projection, inside the constraints), else project τ
    # onto both: a Python branch eagerly, lax.cond under JAX (the same arithmetic)
    if is_jax(xp):  # possibly under jit: no data-dependent Python branch
        import jax
        u_s = jax.lax.cond(xp.any(slack > 0),
                           lambda: project(tau[..., :s], normals, bounds, high[..., :s],
                                           params.iterations),
                           lambda: u_ref[..., :s])
    elif not bool(xp.any(slack > 0)):
        zero = xp.zeros(u_ref.shape[:-1], dtype=tau.dtype)
        return Filtered(u_ref, zero > 0, zero, zero > 0, outside)
    else:
        u_s = project(tau[..., :s], normals, bounds, high[..., :s], params.iterations)
    if normals.shape[-2]:
        residual = bounds - xp.sum(normals * u_s[..., None, :], axis=-1)  # (B, N, K)
        infeasible = xp.max(residual, axis=-1) > params.tolerance
        worst = xp.argmax(residual, axis=-1)
        n_worst = xp.take_along_axis(normals, worst[..., None, None], axis=-2)[..., 0, :]
        u_s = xp.where(infeasible[..., None], xp.sign(n_worst) * high[..., :s], u_s)
    else:
        infeasible = xp.zeros(u_s.shape[:-1], dtype=xp.bool)
    u = xp.concat([u_s, u_ref[..., s:]], axis=-1)
    delta = xp.sqrt(xp.sum((u - u_ref) ** 2, axis=-1))
    return Filtered(u, delta > 1e-9, delta, infeasible, outside)


def count(stats: dict[str, np.ndarray] | None, out: Filtered) -> dict[str, np.ndarray]:
    """Add one call's per-copy counts of ``out`` to ``stats`` (a fresh one when None or of
    another batch) and return it: the vehicles changed, summed ‖Δu‖, infeasible vehicles and
    the number of calls, each (B,) numpy."""
    b = out.tau.shape[0]
    if stats is None or stats["calls"].shape[0] != b:
        stats = {k: np.zeros(b) for k in ("changed", "delta", "infeasible", "unstoppable",
                                          "calls")}
    stats["changed"] += np.asarray(out.changed).sum(axis=-1)
    stats["delta"] += np.asarray(out.delta).sum(axis=-1)
    stats["infeasible"] += np.asarray(out.infeasible).sum(axis=-1)
    stats["unstoppable"] += np.asarray(out.unstoppable).sum(axis=-1)
    stats["calls"] += 1
    return stats


def figures(stats: dict[str, np.ndarray], n_vehicles: int) -> dict[str, np.ndarray]:
    """Per-copy scores from :func:`count`'s totals: ``filter_rate`` the fraction of
    vehicle-steps changed (beyond saturation), ``filter_delta`` the mean ‖Δu‖ per
    vehicle-step (m/s^2), ``infeasible_steps`` the vehicle-steps of maximum braking,
    ``unstoppable_steps`` the vehicle-steps outside the guarantee (:func:`unstoppable`)."""
    steps = np.maximum(stats["calls"], 1) * n_vehicles
    return {"filter_rate": stats["changed"] / steps, "filter_delta": stats["delta"] / steps,
            "infeasible_steps": stats["infeasible"].copy(),
            "unstoppable_steps": stats["unstoppable"].copy()}


class SafetyFilter:
    """The filter behind a policy's normalized actions, numpy, batched (B, N, ·):
    ``filter(obs, action, estimate) -> action``, with ``obs`` in the layout of ``cfg``
    (which must observe relative velocities) and ``estimate`` the vehicles' disturbance
    estimates (zeros without an observer). ``filter_stats``: what it did per copy
    (:func:`count`; None until the first call or after :meth:`reset`); ``last``: the last
    call's :class:`Filtered`."""

    def __init__(self, cfg: Any, params: SafetyParams | None = None) -> None:
        from uuv_marl.obs import ObsLayout

        self.layout = ObsLayout.of(cfg)
        if not self.layout.rel_velocity:
            raise ConfigError("observation.relative_velocity", False,
                              "true: the safety filter needs the relative velocities of the "
                              "vehicles within r_s")
        self.params = params or safety_params(cfg.controller.get("safety"))
        self.r_c, self.n_spatial = float(cfg.collision_radius), cfg.n_spatial
        self.tau_max = vehicle_limits(cfg)
        self.filter_stats: dict[str, np.ndarray] | None = None
        #: the last call's :class:`Filtered` (None before the first)
        self.last: Filtered | None = None

    def reset(self) -> None:
        """Forget the counts (a new rollout)."""
        self.filter_stats = None

    def __call__(self, obs: Any, action: Any, estimate: Any) -> Any:
        high = np.asarray(self.tau_max)
        out = apply(self.params, self.layout.split(np.asarray(obs, dtype=np.float64)),
                    np.asarray(action, dtype=np.float64) * high, np.asarray(estimate),
                    self.r_c, self.tau_max, self.n_spatial)
        self.filter_stats = count(self.filter_stats, out)
        self.last = out
        return out.tau / high
