"""Virtual leader trajectories (paper Eq. 5): analytic p_l, v_l, g_l, one function per kind.

A leader kind is a function ``(leader_config, t, xp) -> (p, v, a)``, each a list of the five
earth-frame channels (x, y, z, θ, ψ) as arrays of t's shape (B,) or Python floats (constant
channels), registered in ``LEADERS`` under the config's ``kind``. :func:`leader_state` stacks
them batch-last, ``(D, B)``: metres, m/s, m/s^2; the angle channels are zero, and in 2-D
(D = 3: x, y, ψ) z is dropped.

A new kind: a frozen config dataclass (``uuv_marl.config``) and a function here, decorated
with ``@register("name")``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

Channels = list[Any]
LeaderFn = Callable[[Any, Any, Any], tuple[Channels, Channels, Channels]]
LEADERS: dict[str, LeaderFn] = {}


def register(kind: str) -> Callable[[LeaderFn], LeaderFn]:
    """Register a leader function under ``kind`` (the config's ``kind`` value)."""
    def deco(fn: LeaderFn) -> LeaderFn:
        LEADERS[kind] = fn
        return fn
    return deco


def _circle(leader: Any, t: Any, xp: Any, climb: float) -> tuple[Channels, Channels, Channels]:
    r, w = leader.radius, leader.rate
    c, s = xp.cos(w * t), xp.sin(w * t)
    cx, cy, cz = leader.center
    p = [cx + r * c, cy + r * s, cz + climb * t, 0.0, 0.0]
    v = [-r * w * s, r * w * c, climb, 0.0, 0.0]
    a = [-r * w * w * c, -r * w * w * s, 0.0, 0.0, 0.0]
    return p, v, a


@register("helix")
def helix(leader: Any, t: Any, xp: Any) -> tuple[Channels, Channels, Channels]:
    """p_l = [c_x + R cos wt, c_y + R sin wt, c_z + climb t] (the paper's leader)."""
    return _circle(leader, t, xp, leader.climb)


@register("circle")
def circle(leader: Any, t: Any, xp: Any) -> tuple[Channels, Channels, Channels]:
    """p_l = [c_x + R cos wt, c_y + R sin wt, c_z]."""
    return _circle(leader, t, xp, 0.0)


@register("line")
def line(leader: Any, t: Any, xp: Any) -> tuple[Channels, Channels, Channels]:
    """p_l = start + velocity t."""
    p = [s0 + vel * t for s0, vel in zip(leader.start, leader.velocity, strict=True)]
    return p + [0.0, 0.0], [*leader.velocity, 0.0, 0.0], [0.0] * 5


@register("lawnmower")
def lawnmower(leader: Any, t: Any, xp: Any) -> tuple[Channels, Channels, Channels]:
    """p_l = [x0 + speed t, y0 + A sin(2π t / T), z0]."""
    x0, y0, z0 = leader.start
    k = 2 * math.pi / leader.period
    amp = leader.amplitude
    s, c = xp.sin(k * t), xp.cos(k * t)
    p = [x0 + leader.speed * t, y0 + amp * s, z0, 0.0, 0.0]
    v = [leader.speed, amp * k * c, 0.0, 0.0, 0.0]
    a = [0.0, -amp * k * k * s, 0.0, 0.0, 0.0]
    return p, v, a


_PLANAR = (0, 1, 4)  # 2-D keeps x, y, ψ


def leader_state(leader: Any, t: Any, dim: int, xp: Any) -> tuple[Any, Any, Any]:
    """Leader p_l (m), v_l (m/s), g_l (m/s^2) at times t (B,) s, each batch-last (D, B)."""
    p, v, a = LEADERS[leader.kind](leader, t, xp)
    zero = t * 0.0  # constant channels broadcast by one addition each (cheaper than full)
    keep = range(5) if dim == 3 else _PLANAR
    out = xp.stack([c if hasattr(c, "shape") else zero + c
                    for q in (p, v, a) for c in (q[i] for i in keep)])
    d = len(keep)
    return out[:d], out[d:2 * d], out[2 * d:]
