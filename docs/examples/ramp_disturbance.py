"""A new disturbance kind in one file: a fleet-wide ramp ω(t) = rate · t on every channel.

Import this module once (it registers the kind), then use it in any config with one line:

    disturbance:
      - {kind: ramp, rate: 0.05}

It runs on every backend (numpy, JAX, torch) because ``value`` uses only the namespace ``xp``
it is given. The three Gauss-Legendre nodes integrate a polynomial of degree 1 exactly, so
with τ = 0 from rest the velocity is v(t) = rate t² / 2 (tested in tests/test_plugins.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from uuv_marl.core.disturbances import Term
from uuv_marl.plugins import register_disturbance


@dataclass(frozen=True)
class RampDisturbance:
    """ω(t) = rate · t, the same for every vehicle and channel."""

    kind: str = "ramp"
    rate: float = 0.01  # m/s^3


class Ramp(Term):
    """The core side: ω at times t (B,) -> (1, D, B), batch-last."""

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return self.cfg.rate * xp.broadcast_to(t[None, None], (1, self.d, t.shape[0]))


register_disturbance(RampDisturbance, Ramp, ranges={"rate": (-100.0, 100.0, "m/s^3", False)})
