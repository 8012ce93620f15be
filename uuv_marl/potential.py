"""Artificial potential fields for collision avoidance (paper Eqs 8-10), pure batched functions.

Every function is written once against the Python array API standard (``array_api_compat``):
arrays of numpy, JAX or torch (CPU/CUDA) go in, arrays of the same namespace, dtype and device
come out (a float32 input computes in float32; lists and Python numbers become float64 numpy).
Nothing branches on data, so the functions trace under ``jax.jit`` and ``torch.compile``; the
parameters (gains, radii, kind) are Python scalars and strings, static for a compiler.

Geometry: ``d_ij = p_i - p_j`` over the ``S`` spatial components only, ``d = ||d_ij||`` in metres.
A collision is ``d <= 2 r_c``; ``j`` is an avoidance neighbour of ``i`` when ``d < r_s``.

Two kinds of action function ``zeta`` (units m^2/s^2 per metre of ``beta_bar``; the force
``-beta * zeta * d_ij/d`` is an acceleration, m/s^2, since the plant has unit mass):

``"paper"`` (Eq 9)
    ``zeta(d) = -beta_bar / d^2`` on ``(2r_c, r_s)`` and ``0`` on ``[r_s, inf)``. Its potential
    ``delta(d) = beta_bar (1/d - 1/r_s)`` is *bounded* at ``2r_c`` (contrary to the paper's text,
    docs/PAPER.md §3) and ``zeta`` jumps by ``beta_bar/r_s^2`` at ``r_s``. Inside the collision
    sphere (``d <= 2r_c``), which the paper leaves undefined, ``zeta`` saturates at its value at
    ``2r_c`` and ``delta`` continues linearly with that slope, so ``delta' = zeta`` everywhere.

``"barrier"`` (an option beyond the paper)
    ``zeta(d) = -beta_bar (1/(d - 2r_c)^2 - 1/(r_s - 2r_c)^2)`` on ``(2r_c, r_s)``, ``0`` beyond.
    It is continuous (zero) at ``r_s`` and its potential
    ``delta(d) = beta_bar (1/(d - 2r_c) - 1/(r_s - 2r_c) + (d - r_s)/(r_s - 2r_c)^2)``
    diverges as ``d -> 2r_c``. For ``d <= 2r_c + eps`` (``eps = barrier_eps``) the distance is
    clamped to ``2r_c + eps`` for ``zeta`` and ``delta`` continues linearly from there, so every
    output is finite (``|zeta| <= beta_bar/eps^2``) even after a collision in discrete time.

Both kinds satisfy ``delta(d) = integral_{r_s}^{d} zeta(s) ds`` exactly (closed forms below), so
the force of :func:`repulsion` is the negative gradient ``-beta * grad_{p_i} sum_j delta``.

Call :func:`validate_apf` once when building a config; the functions here also call it because
the check is a handful of scalar comparisons, negligible next to the array work.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import array_api_compat
import numpy as np
from numpy.typing import NDArray

from uuv_marl.core.backend import array_namespace
from uuv_marl.errors import ConfigError, require

APF_KINDS: tuple[str, ...] = ("paper", "barrier")

# Default barrier clamp as a fraction of the gap r_s - 2r_c: small enough that the barrier
# visibly diverges over three decades, large enough that |zeta| <= beta_bar/eps^2 stays finite.
BARRIER_EPS_FRACTION: float = 1e-3

FloatArray = NDArray[np.float64]
# An array of any array-API namespace (numpy, jax.numpy, torch), or for inputs anything
# np.asarray accepts.
Array = Any


def _is_array(x: object) -> bool:
    return array_api_compat.is_array_api_obj(x) and not isinstance(x, np.generic)


def _float_array(x: Array) -> tuple[Any, Array]:
    """``(xp, x)``: ``x`` in its own namespace if it is a floating array, else float64 numpy."""
    if isinstance(x, np.ndarray) and x.dtype.kind == "f":  # the common case, checked cheaply
        return np, x
    if _is_array(x):
        xp = array_namespace(x)
        if xp.isdtype(x.dtype, "real floating"):
            return xp, x
        return xp, xp.astype(x, xp.float64)
    x = np.asarray(x, dtype=np.float64)
    return array_namespace(x), x


def _finite_real(x: object) -> bool:
    """True when ``x`` is a real finite scalar (bools are rejected: they are not gains)."""
    if isinstance(x, bool | np.bool_):
        return False
    try:
        return math.isfinite(float(x))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


@functools.lru_cache(maxsize=64)  # the same parameters are checked at every control step
def validate_apf(
    beta: float,
    beta_bar: float,
    r_c: float,
    r_s: float,
    kind: str = "paper",
    barrier_eps: float | None = None,
) -> None:
    """Raise :class:`ConfigError` naming the first invalid APF parameter.

    Requires ``beta >= 0`` (0 disables avoidance), ``beta_bar > 0``, ``r_c > 0``,
    ``r_s > 2 r_c`` (metres), ``kind in {"paper", "barrier"}`` and, when given,
    ``0 < barrier_eps < r_s - 2 r_c`` (metres).
    """
    require(_finite_real(beta) and float(beta) >= 0.0, "beta", beta, "a finite number >= 0")
    require(
        _finite_real(beta_bar) and float(beta_bar) > 0.0,
        "beta_bar",
        beta_bar,
        "a finite number > 0",
    )
    require(_finite_real(r_c) and float(r_c) > 0.0, "r_c", r_c, "a finite number > 0 (metres)")
    require(
        _finite_real(r_s) and float(r_s) > 2.0 * float(r_c),
        "r_s",
        r_s,
        f"a finite number > 2*r_c = {2.0 * float(r_c)!r} (metres)",
    )
    require(isinstance(kind, str) and kind in APF_KINDS, "kind", kind, f"one of {APF_KINDS}")
    if barrier_eps is not None:
        gap = float(r_s) - 2.0 * float(r_c)
        require(
            _finite_real(barrier_eps) and 0.0 < float(barrier_eps) < gap,
            "barrier_eps",
            barrier_eps,
            f"a number in (0, r_s - 2*r_c = {gap!r}) (metres)",
        )


def _eps(r_c: float, r_s: float, barrier_eps: float | None) -> float:
    """The barrier clamp distance above ``2 r_c`` (metres)."""
    if barrier_eps is None:
        return BARRIER_EPS_FRACTION * (r_s - 2.0 * r_c)
    return float(barrier_eps)


def _lower_edge(r_c: float, r_s: float, kind: str, barrier_eps: float | None) -> float:
    """Distance below which ``zeta`` is held constant (saturation / clamp point)."""
    if kind == "paper":
        return 2.0 * r_c
    return 2.0 * r_c + _eps(r_c, r_s, barrier_eps)


def _zeta_inside(d: FloatArray, beta_bar: float, r_c: float, r_s: float, kind: str) -> Array:
    """The analytic ``zeta`` on the open band ``(edge, r_s)``; callers clamp ``d`` first."""
    if kind == "paper":
        return -beta_bar / d**2
    gap = r_s - 2.0 * r_c
    return -beta_bar * (1.0 / (d - 2.0 * r_c) ** 2 - 1.0 / gap**2)


def _delta_inside(d: FloatArray, beta_bar: float, r_c: float, r_s: float, kind: str) -> Array:
    """Closed-form ``integral_{r_s}^{d} zeta`` on the band; callers clamp ``d`` first."""
    if kind == "paper":
        return beta_bar * (1.0 / d - 1.0 / r_s)
    gap = r_s - 2.0 * r_c
    return beta_bar * (1.0 / (d - 2.0 * r_c) - 1.0 / gap + (d - r_s) / gap**2)


def zeta(
    d: Array,
    beta_bar: float,
    r_c: float,
    r_s: float,
    kind: str = "paper",
    *,
    barrier_eps: float | None = None,
) -> Array:
    """Action function ``zeta(d)`` (Eq 9 for ``kind="paper"``), elementwise on any shape.

    Args:
        d: distances ``||d_ij|| >= 0`` in metres, any shape.
        beta_bar: APF gain ``beta_bar > 0``.
        r_c: collision radius (m); a collision is ``d <= 2 r_c``.
        r_s: safety radius (m), ``r_s > 2 r_c``; ``zeta = 0`` for ``d >= r_s``.
        kind: ``"paper"`` (saturated at ``2 r_c``) or ``"barrier"`` (clamped at ``2 r_c + eps``).
        barrier_eps: barrier clamp (m); default ``1e-3 (r_s - 2 r_c)``. Ignored for ``"paper"``.

    Returns:
        array of ``d``'s shape (its namespace and floating dtype; float64 for non-float input),
        ``<= 0`` (negative = repulsive after Eq 10's sign).
    """
    validate_apf(0.0, beta_bar, r_c, r_s, kind, barrier_eps)
    xp, d = _float_array(d)
    edge = _lower_edge(r_c, r_s, kind, barrier_eps)
    # Clamp to the saturation point so nothing inside the collision sphere produces inf/NaN.
    dc = xp.clip(d, min=edge)
    inside = _zeta_inside(dc, beta_bar, r_c, r_s, kind)
    return xp.where(d < r_s, inside, xp.zeros_like(inside))


def potential(
    d: Array,
    beta_bar: float,
    r_c: float,
    r_s: float,
    kind: str = "paper",
    *,
    barrier_eps: float | None = None,
) -> Array:
    """Potential ``delta(d) = integral_{r_s}^{d} zeta(s) ds`` in closed form (Eq 8).

    Paper kind: ``beta_bar (1/d - 1/r_s)`` on ``(2r_c, r_s)``; ``0`` for ``d >= r_s``. Below the
    saturation / clamp point it continues linearly with slope ``zeta(edge)`` (the integral of the
    saturated ``zeta``), so it stays finite and ``d delta/d d = zeta`` holds everywhere.

    Args and shapes as :func:`zeta`. Returns an array ``>= 0`` of ``d``'s shape, namespace and
    floating dtype (float64 for non-float input).
    """
    validate_apf(0.0, beta_bar, r_c, r_s, kind, barrier_eps)
    xp, d = _float_array(d)
    edge = _lower_edge(r_c, r_s, kind, barrier_eps)
    dc = xp.clip(d, min=edge)
    # Linear extension below the edge: delta(edge) + zeta(edge) * (d - edge), with zeta < 0
    # (zeta(edge) is a host float64 scalar).
    zeta_edge = float(_zeta_inside(np.asarray(edge, dtype=np.float64), beta_bar, r_c, r_s,
                                   kind))
    below = zeta_edge * xp.clip(d - edge, max=0.0)
    inside = _delta_inside(dc, beta_bar, r_c, r_s, kind) + below
    return xp.where(d < r_s, inside, xp.zeros_like(inside))


def repulsion(
    d_vec: Array,
    mask: Array,
    beta: float,
    beta_bar: float,
    r_c: float,
    r_s: float,
    kind: str = "paper",
    *,
    barrier_eps: float | None = None,
) -> Array:
    """Collision-avoidance force ``tau_ca_i = -beta sum_j zeta(||d_ij||) d_ij/||d_ij||`` (Eq 10).

    Args:
        d_vec: ``(..., K, S)`` relative positions ``d_ij = p_i - p_j`` (m) to ``K`` other
            vehicles, e.g. ``(B, N, N, S)`` from :func:`pairwise_differences`.
        mask: ``(..., K)`` bool, which slots are real neighbours (e.g. excludes ``j = i`` and
            padding). ``d < r_s`` is applied here as well, so the mask need not encode range.
        beta: force gain ``>= 0``; ``beta_bar, r_c, r_s, kind, barrier_eps``: see :func:`zeta`.

    Returns:
        ``(..., S)`` acceleration (m/s^2) in ``d_vec``'s namespace and floating dtype, pointing
        away from the neighbours. A slot with ``||d_ij|| = 0`` (coincident vehicles, no defined
        direction) contributes zero force; no NaN or inf is produced for any finite input.

    Sums run in index order (``||d||^2 = (d_0^2 + d_1^2) + d_2^2`` written out over the S
    spatial components, the slot sum with ``xp.sum``), not through ``np.einsum``: einsum's dot
    over the last axis adds in an order that depends on the CPU's SIMD width (on AVX-512
    ``(d_0^2 + d_2^2) + d_1^2`` for S = 3), so ``||d_ij||`` may differ from the einsum of
    earlier versions in the last bit.
    """
    validate_apf(beta, beta_bar, r_c, r_s, kind, barrier_eps)
    xp, d_vec = _float_array(d_vec)
    if _is_array(mask):
        mask = xp.astype(mask, xp.bool) if mask.dtype != xp.bool else mask
    else:
        mask = xp.asarray(np.asarray(mask, dtype=bool), device=array_api_compat.device(d_vec))
    if d_vec.ndim < 2 or tuple(mask.shape) != tuple(d_vec.shape[:-1]):
        raise ConfigError(
            "mask",
            f"shape {tuple(mask.shape)} with d_vec shape {tuple(d_vec.shape)}",
            "d_vec of shape (..., K, S) and mask of shape (..., K)",
        )
    # S <= 3 static spatial components: written out, 3x faster than xp.sum on numpy
    square = d_vec[..., 0] * d_vec[..., 0]
    for s in range(1, d_vec.shape[-1]):
        square = square + d_vec[..., s] * d_vec[..., s]
    dist = xp.sqrt(square)
    active = mask & (dist < r_s) & (dist > 0.0)
    # Divide by a safe norm; inactive slots (including d = 0) get weight 0 below.
    safe = xp.where(dist > 0.0, dist, xp.ones_like(dist))
    z = zeta(dist, beta_bar, r_c, r_s, kind, barrier_eps=barrier_eps)
    weight = xp.where(active, z, xp.zeros_like(z))
    return -beta * xp.sum((weight / safe)[..., None] * d_vec, axis=-2)


def pairwise_differences(p: Array) -> tuple[Array, Array]:
    """All-pairs ``d_ij = p_i - p_j`` and the off-diagonal mask, for :func:`repulsion`.

    Args:
        p: ``(..., N, S)`` spatial positions (m) — pass ``pos[..., :S]`` of a ``(B, N, D)`` state.

    Returns:
        ``(d_vec, mask)`` in ``p``'s namespace: ``d_vec`` ``(..., N, N, S)``
        (``d_vec[..., i, j, :] = p_i - p_j``) and ``mask`` ``(..., N, N)`` bool, ``False`` on the
        diagonal ``j = i``.
    """
    xp, p = _float_array(p)
    d_vec = p[..., :, None, :] - p[..., None, :, :]
    n = p.shape[-2]
    idx = xp.arange(n, device=array_api_compat.device(p))
    off_diagonal = idx[:, None] != idx[None, :]
    mask = xp.broadcast_to(off_diagonal, tuple(d_vec.shape[:-1]))
    return d_vec, mask
