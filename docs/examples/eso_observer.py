"""A new disturbance observer in one file: the linear extended state observer (ESO) of ADRC.

Import this module once (it registers the observer and its variants ``eso_apf`` and ``eso``),
then tune it in any scenario config with one line:

    controller:
      eso: {bandwidth: 20.0}

and run it like the paper's observers::

    python scripts/eval_baseline.py --plugin docs/examples/eso_observer.py \
        --variants eso_apf smdo_apf

The observer (Gao 2003, "Scaling and bandwidth-parameterization based controller tuning")
treats the disturbance as an extra state, x = (v, ω) with v' = τ + ω, ω' = 0, and runs the
discrete current estimator of that model: predict with the control actually applied, correct
with the measured velocity,

    v⁻ = v̂ + dt (τ_prev + ω̂),   e = v_k − v⁻,   v̂ = v⁻ + l1 e,   ω̂ = ω̂ + l2 e,

with both error poles at z = p = exp(−ω_o dt): l1 = 1 − p², l2 = (1 − p)² / dt (for small
ω_o dt these are the continuous β1 = 2 ω_o, β2 = ω_o²). For a double integrator under a
constant ω the estimation error then follows e_k = M^k e_0 exactly, M = (I − L C) A with the
double eigenvalue p (tested in tests/test_plugins.py). It is linear: no chattering, but it
lags a fast-varying ω where the SMDO's switching term does not.

It runs on every backend because it uses only the namespace of its inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from uuv_marl.baselines.controllers import register_observer
from uuv_marl.errors import require


@dataclass(frozen=True)
class ESOState:
    """v_hat (m/s) and w_hat (m/s^2), (B, N, D), the namespace and dtype of v."""

    v_hat: Any
    w_hat: Any

    @property
    def used(self) -> Any:  # what the law subtracts
        return self.w_hat

    @property
    def reported(self) -> Any:  # the estimate to log
        return self.w_hat


@dataclass(frozen=True)
class ESOParams:
    """bandwidth: ω_o (rad/s) > 0, the observer's double error pole at exp(−ω_o dt)."""

    bandwidth: float = 20.0

    def __post_init__(self) -> None:
        ok = isinstance(self.bandwidth, (int, float)) and math.isfinite(self.bandwidth)
        require(ok and self.bandwidth > 0, "bandwidth", self.bandwidth, "a number > 0 (rad/s)")

    def gains(self, dt: float) -> tuple[float, float]:
        """(l1, l2) for step dt (s): both error poles at exp(−ω_o dt)."""
        p = math.exp(-self.bandwidth * dt)
        return 1.0 - p * p, (1.0 - p) ** 2 / dt

    def check_dt(self, dt: float) -> None:
        require(dt > 0, "dt", dt, "> 0 (s)")

    def init(self, v: Any) -> ESOState:
        return ESOState(v_hat=v + 0.0, w_hat=v * 0.0)

    def step(self, state: ESOState, v: Any, tau_prev: Any, dt: float
             ) -> tuple[ESOState, Any, Any]:
        l1, l2 = self.gains(dt)
        v_pred = state.v_hat + dt * (tau_prev + state.w_hat)
        e = v - v_pred
        new = ESOState(v_hat=v_pred + l1 * e, w_hat=state.w_hat + l2 * e)
        return new, new.w_hat, new.w_hat


register_observer("eso", ESOParams, ESOState)
