"""Where a controller's formation error comes from: the error budget of a recorded rollout.

The mean formation error of an evaluation (``mean_formation_error`` = IAE(e_p) / duration,
:mod:`uuv_marl.metrics`) is a sum over vehicle-steps of ‖e_p,i(t_k)‖. :func:`error_budget`
splits that sum by what the vehicle was doing at the step, in this order (each vehicle-step
falls in the first condition that holds):

``transient_saturated``
    t_k < ``after`` (the start, while the error from the random initial state decays) and
    some spatial channel of the applied control is at ±τ_max.
``transient``
    the rest of the start.
``saturated``
    after the transient, some spatial channel of the applied control is at ±τ_max: the
    vehicle had no authority left, so no law (and no residual) could have pushed harder.
``beyond_gain``
    after the transient, not saturated, but some spatial channel of the true disturbance ω
    exceeds the observer's switching gain K: the SMDO's guarantee (K > sup|ω|) does not hold.
``nominal``
    the rest: unsaturated, within the gain, past the transient.

Each part is given as its contribution to the mean formation error (m; the parts add up to
``mean_formation_error``) and as the fraction of vehicle-steps it covers, so a part that is
10 % of the time and 40 % of the error stands out.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from uuv_marl.metrics import formation_error

PARTS = ("transient_saturated", "transient", "saturated", "beyond_gain", "nominal")


def error_budget(series: Mapping[str, np.ndarray], dt: float, tau_max: float | np.ndarray,
                 gain: float | np.ndarray, after: float, n_spatial: int
                 ) -> dict[str, dict[str, float]]:
    """The error budget of a rollout (module docstring).

    Args:
        series: ``e_p``, ``tau``, ``omega`` (T, B, N, D) as
            :func:`uuv_marl.baselines.rollout.rollout` records them (``tau[k]`` applied over [t_k,
            t_k+1)).
        dt: step (s). tau_max: saturation (m/s^2), scalar, (D,) or (N, D) (per vehicle).
            gain: the observer's switching gain K (m/s^2), scalar or (D,). after: end of
            the transient (s).
        n_spatial: S, the spatial channels (the angle channels are not classified).

    Returns:
        ``{part: {"error": m, "time": fraction}}`` for each of :data:`PARTS`, and
        ``"total": {"error": mean formation error, "time": 1.0}``.
    """
    e_p, tau, omega = (np.asarray(series[k], dtype=np.float64) for k in ("e_p", "tau", "omega"))
    s = n_spatial
    err = formation_error(e_p)  # (T, B, N): every sample, as uuv_marl.metrics.iae sums them
    scale = (err.shape[0] - 1) * err.shape[1] * err.shape[2]  # duration / dt, B, N
    t = np.arange(err.shape[0])[:, None, None] * dt
    high = np.broadcast_to(np.asarray(tau_max, dtype=np.float64), e_p.shape[-2:])[..., :s]
    k = np.broadcast_to(np.asarray(gain, dtype=np.float64), (e_p.shape[-1],))[:s]
    start = np.broadcast_to(t < after, err.shape)
    saturated = np.any(np.abs(tau[..., :s]) >= high * (1 - 1e-9), axis=-1)
    masks = {"transient_saturated": start & saturated, "transient": start,
             "saturated": saturated, "beyond_gain": np.any(np.abs(omega[..., :s]) > k, axis=-1)}
    left = np.ones(err.shape, dtype=bool)
    out: dict[str, dict[str, float]] = {}
    for part in PARTS:
        mask = left if part == "nominal" else left & masks[part]
        out[part] = {"error": float(err[mask].sum() / scale), "time": float(mask.mean())}
        left = left & ~mask
    out["total"] = {"error": float(err.sum() / scale), "time": 1.0}
    return out


def format_budget(budgets: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """A text table: one row per policy, per part the error contribution (m) and the time
    share (%)."""
    names = PARTS + ("total",)
    head = f"{'policy':<16}" + "".join(f"{p:>21}" for p in names)
    lines = [head, " " * 16 + "".join(f"{'m  (% of time)':>21}" for _ in names)]
    for name, b in budgets.items():
        lines.append(f"{name:<16}" + "".join(
            f"{b[p]['error']:>11.3f} ({100 * b[p]['time']:5.1f} %)" for p in names))
    return "\n".join(lines)
