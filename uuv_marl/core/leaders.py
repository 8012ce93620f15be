"""Virtual leader trajectories (paper Eq. 5): analytic p_l, v_l, g_l, one function per kind.

Every leader here is a constant plus a few scalar functions of time times fixed vectors:

    [p_l; v_l; g_l](t) = c_0 + Σ_m c_m f_m(t)        (15 channels: x, y, z, θ, ψ of each)

so a kind is a function ``(leader_config) -> LeaderModel`` that returns the constant and the
(coefficient vector, basis function) pairs, registered in ``LEADERS`` under the config's
``kind``. :func:`build` binds a model to an array namespace once (constants on the device);
evaluating it costs one basis evaluation and one multiply-add per term, whatever the batch.
The angle channels are zero; in 2-D (D = 3: x, y, ψ) z is dropped. Shapes batch-last: t (B,)
s, each of p (m), v (m/s), g (m/s^2) is (D, B).

A kind is one place: its frozen config dataclass (the YAML schema of the ``leader`` section,
with ``kind``), its model function and one line ``register_leader(Schema, model, ranges=...)``
(the documented range of every number field), here for the built-ins, in a plug-in file for
the others (:func:`uuv_marl.plugins.register_leader` is this function).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Union

import numpy as np

from uuv_marl import schema
from uuv_marl.ranges import LEADER_SPEED, POSITION, TIME, Range


# --------------------------------------------------------------------------------------------
# The schemas of the ``leader`` section (tagged union on ``kind``)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HelixLeader:
    """The paper's helix: p_l = [c_x + R cos(wt), c_y + R sin(wt), c_z + climb t], zero angles."""

    kind: str = "helix"
    radius: float = 20.0  # m
    rate: float = 0.1  # rad/s
    climb: float = 0.1  # m/s (ignored in 2-D, where the helix is its circle)
    center: tuple[float, ...] = (0.0, 0.0, 0.0)  # m


@dataclass(frozen=True)
class CircleLeader:
    """A horizontal circle: p_l = [c_x + R cos(wt), c_y + R sin(wt), c_z]."""

    kind: str = "circle"
    radius: float = 20.0
    rate: float = 0.1
    center: tuple[float, ...] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LineLeader:
    """Constant velocity: p_l = start + velocity * t."""

    kind: str = "line"
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    velocity: tuple[float, ...] = (1.0, 0.0, 0.0)  # m/s


@dataclass(frozen=True)
class LawnmowerLeader:
    """A smooth survey pattern: x advances at ``speed``, y sweeps ±``amplitude`` sinusoidally.

    p_l = [x0 + speed*t, y0 + amplitude*sin(2π t/period), z0]; analytic and C^∞, so the leader
    acceleration g_l is bounded (|g_l| = amplitude (2π/period)^2), as the paper's (5) requires.
    """

    kind: str = "lawnmower"
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    speed: float = 0.5  # m/s along x
    amplitude: float = 10.0  # m
    period: float = 60.0  # s


LeaderConfig = Union[HelixLeader, CircleLeader, LineLeader, LawnmowerLeader]  # the built-ins
#: leader kind -> its schema (built-ins and registered plug-ins)
LEADER_KINDS: dict[str, type] = schema.tagged_union(LeaderConfig)
# the ranges the kinds share (a field of two kinds has one range)
RADIUS: Range = (0.0, 1e5, "m", True)
RATE: Range = (-LEADER_SPEED, LEADER_SPEED, "rad/s", False)
PLACE: Range = (-POSITION, POSITION, "m", False)  # centre, start

Basis = Callable[[Any, Any], Any]  # (xp, t (B,)) -> (B,)


class LeaderModel(NamedTuple):
    """``const`` (15,) and ``terms``: (coefficients (15,), basis function) pairs; the 15
    channels are p, v, g, each (x, y, z, θ, ψ)."""

    const: np.ndarray
    terms: tuple[tuple[np.ndarray, Any], ...]  # (coefficients, Basis)


#: leader kind -> its model function
LEADERS: dict[str, Callable[[Any], LeaderModel]] = {}
_PLANAR = (0, 1, 4)  # 2-D keeps x, y, ψ


def register_leader(config_cls: type, model: Callable[[Any], LeaderModel],
                    ranges: Mapping[str, Range] | None = None) -> str:
    """Register a leader kind: its config dataclass and its model function
    ``(config) -> LeaderModel``, with the range of every number field. Returns the kind."""
    return schema.register_kind("leader", config_cls, LEADER_KINDS, LEADERS, model, ranges)


def _vec(p: tuple[float, ...] = (), v: tuple[float, ...] = (),
         a: tuple[float, ...] = ()) -> np.ndarray:
    """A 15-channel vector from (x, y, z) entries of p, v and g (missing entries zero)."""
    out = np.zeros(15)
    for block, vals in enumerate((p, v, a)):
        out[5 * block:5 * block + len(vals)] = vals
    return out


def _time(xp: Any, t: Any) -> Any:
    return t


class Trig(NamedTuple):
    """``xp.<fn>(rate t)``: a picklable basis function."""

    fn: str
    rate: float

    def __call__(self, xp: Any, t: Any) -> Any:
        return getattr(xp, self.fn)(self.rate * t)


def _circle(leader: Any, climb: float) -> LeaderModel:
    r, w = leader.radius, leader.rate
    cx, cy, cz = leader.center
    return LeaderModel(
        _vec(p=(cx, cy, cz), v=(0.0, 0.0, climb)),
        ((_vec(p=(r, 0.0), v=(0.0, r * w), a=(-r * w * w, 0.0)), Trig("cos", w)),
         (_vec(p=(0.0, r), v=(-r * w, 0.0), a=(0.0, -r * w * w)), Trig("sin", w)),
         (_vec(p=(0.0, 0.0, climb)), _time)))


def helix(leader: Any) -> LeaderModel:
    """p_l = [c_x + R cos wt, c_y + R sin wt, c_z + climb t] (the paper's leader)."""
    return _circle(leader, leader.climb)


register_leader(HelixLeader, helix, ranges={
    "radius": RADIUS, "rate": RATE, "climb": (-LEADER_SPEED, LEADER_SPEED, "m/s", False),
    "center": PLACE})


def circle(leader: Any) -> LeaderModel:
    """p_l = [c_x + R cos wt, c_y + R sin wt, c_z]."""
    return _circle(leader, 0.0)


register_leader(CircleLeader, circle, ranges={"radius": RADIUS, "rate": RATE,
                                              "center": PLACE})


def line(leader: Any) -> LeaderModel:
    """p_l = start + velocity t."""
    return LeaderModel(_vec(p=tuple(leader.start), v=tuple(leader.velocity)),
                       ((_vec(p=tuple(leader.velocity)), _time),))


register_leader(LineLeader, line, ranges={
    "start": PLACE, "velocity": (-LEADER_SPEED, LEADER_SPEED, "m/s", False)})


def lawnmower(leader: Any) -> LeaderModel:
    """p_l = [x0 + speed t, y0 + A sin(2π t / T), z0]."""
    k = 2 * math.pi / leader.period
    amp = leader.amplitude
    return LeaderModel(
        _vec(p=tuple(leader.start), v=(leader.speed,)),
        ((_vec(p=(leader.speed,)), _time),
         (_vec(p=(0.0, amp), a=(0.0, -amp * k * k)), Trig("sin", k)),
         (_vec(v=(0.0, amp * k)), Trig("cos", k))))


register_leader(LawnmowerLeader, lawnmower, ranges={
    "start": PLACE, "speed": (-LEADER_SPEED, LEADER_SPEED, "m/s", False),
    "amplitude": (-1e5, 1e5, "m", False), "period": (0.0, TIME, "s", True)})


class Leader:
    """A leader model with its constants in a namespace, dtype and device:
    ``leader(xp, t) -> (p, v, g)``."""

    def __init__(self, cfg_leader: Any, dim: int, xp: Any, dtype: Any, device: Any) -> None:
        model = LEADERS[cfg_leader.kind](cfg_leader)
        keep = [5 * q + i for q in range(3) for i in (range(5) if dim == 3 else _PLANAR)]
        self.d = len(keep) // 3

        def col(v: np.ndarray) -> Any:
            x = np.ascontiguousarray(v[keep][:, None])
            return xp.asarray(x, dtype=dtype) if device is None else \
                xp.asarray(x, dtype=dtype, device=device)

        self.const = col(model.const)
        # terms whose coefficients vanish on the kept channels are dropped (e.g. z in 2-D)
        self.terms = [(col(c), f) for c, f in model.terms if np.any(c[keep])]

    def __call__(self, xp: Any, t: Any) -> tuple[Any, Any, Any]:
        out = self.const
        for coef, basis in self.terms:
            out = out + coef * basis(xp, t)[None]
        if out.shape[-1] != t.shape[0]:  # no time-dependent term: a constant leader
            out = out + 0.0 * t[None]
        d = self.d
        return out[:d], out[d:2 * d], out[2 * d:]


def leader_state(leader: Any, t: Any, dim: int, xp: Any) -> tuple[Any, Any, Any]:
    """Leader p_l (m), v_l (m/s), g_l (m/s^2) at times t (B,) s, each batch-last (D, B).

    Builds the bound model on every call; the simulator builds it once (:class:`Leader`).
    """
    return Leader(leader, dim, xp, t.dtype, None)(xp, t)
