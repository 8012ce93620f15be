"""Sensing: what each vehicle measures of itself and of the vehicles nearby, any backend.

Three sensors (``config.SensingConfig``), on the S spatial axes (attitude and its rates are
measured exactly):

- own position fix (USBL-like): at steps 0, I, 2I, ... (I = ``interval``) the fix is the true
  position plus white noise (std ``noise``) plus the vehicle's bias (std ``bias``, drawn at
  reset, constant over the episode); between fixes the last fix is held. Kept in the
  simulator's ``State.sense`` (a 1-tuple: the fix (N, S, B)), since it depends on a past
  position.
- own velocity (DVL-like): the truth plus white noise plus the vehicle's bias, every step.
- relative position d_ij and velocity v_i - v_j (sonar-like): the truth plus white noise per
  ordered pair, every step.

Every draw is a pure function of (episode key, step, index) (:mod:`uuv_marl.core.rng`) with the
key ``splitmix(ekey ^ SENSE_STREAM)`` (a stream of its own), counters ``step *
DRAWS_PER_STEP + {0: fix, 1: velocity, 2: relative position, 3: relative velocity}`` and
``-1`` / ``-2`` for the position / velocity biases: the measurements of a state are the same
however often it is observed, and the other random numbers are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import array_api_compat

from uuv_marl import ranges
from uuv_marl.core import rng

if TYPE_CHECKING:
    from uuv_marl.config import Config


# --------------------------------------------------------------------------------------------
# The schema of the ``sensing`` section (off by default): noise and bias on what each vehicle
# measures; scores and rewards always use the truth
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PositionFixConfig:
    """The vehicle's own position fix (USBL-like), on the S spatial axes: a fix every
    ``interval`` steps (at steps 0, interval, 2 interval, ...), held in between; each fix is
    the true position plus white noise of std ``noise`` (m) plus the vehicle's bias, drawn at
    every reset with std ``bias`` (m) per axis and constant over the episode."""

    noise: float = 0.0  # m
    bias: float = 0.0  # m
    interval: int = 1  # steps


@dataclass(frozen=True)
class VelocitySensorConfig:
    """The vehicle's own velocity (DVL-like), on the S spatial axes, every step: the truth
    plus white noise of std ``noise`` (m/s) plus a per-vehicle bias drawn at every reset with
    std ``bias`` (m/s)."""

    noise: float = 0.0  # m/s
    bias: float = 0.0  # m/s


@dataclass(frozen=True)
class RelativeSensorConfig:
    """The relative position d_ij and velocity v_i - v_j of the vehicles nearby (sonar-like),
    every step: the truth plus white noise of std ``position_noise`` (m) and
    ``velocity_noise`` (m/s) per axis, independent per ordered pair; the slots' ``near`` flag
    is decided on the measured distance."""

    position_noise: float = 0.0  # m
    velocity_noise: float = 0.0  # m/s


@dataclass(frozen=True)
class SensingConfig:
    """What each vehicle measures of itself and of its neighbours. The observation (so every
    controller and observer) sees the measurements, the neighbour messages carry the sender's
    measured position and velocity; the scores and rewards use the truth."""

    position: PositionFixConfig = field(default_factory=PositionFixConfig)
    velocity: VelocitySensorConfig = field(default_factory=VelocitySensorConfig)
    relative: RelativeSensorConfig = field(default_factory=RelativeSensorConfig)

    @property
    def enabled(self) -> bool:
        p, v, r = self.position, self.velocity, self.relative
        return bool(p.noise or p.bias or p.interval != 1 or v.noise or v.bias
                    or r.position_noise or r.velocity_noise)


MAX_FIX_INTERVAL = 10**6  # steps
ranges.declare("sensing", {
    "position.noise": (0.0, 1e4, "m", False),
    "position.bias": (0.0, 1e4, "m", False),
    "velocity.noise": (0.0, 1e3, "m/s", False),
    "velocity.bias": (0.0, 1e3, "m/s", False),
    "relative.position_noise": (0.0, 1e4, "m", False),
    "relative.velocity_noise": (0.0, 1e3, "m/s", False),
})
# --------------------------------------------------------------------------------------------

SENSE_STREAM = 0x73656E73  # "sens"
DRAWS_PER_STEP = 4


class Sensing:
    """The pure functions of a scenario's sensors (see the module docstring); the namespace
    ``xp`` is an argument of every method, so a Sensing pickles with its Sim."""

    def __init__(self, cfg: Config, dtype: Any) -> None:
        self.cfg, self.dtype = cfg.sensing, dtype
        self.n, self.s = cfg.n_vehicles, cfg.n_spatial

    @staticmethod
    def key(xp: Any, ekey: Any) -> Any:
        """The sensing draws' key of episode keys ``ekey`` (B,)."""
        return rng.splitmix64(xp, ekey ^ SENSE_STREAM)

    def _add(self, xp: Any, x: Any, key: Any, terms: tuple[tuple[Any, float], ...]) -> Any:
        """x (*shape, B) plus std * standard normals of each (counter, std) with std > 0 (no
        draw, and x itself, where std = 0)."""
        shape = tuple(x.shape[:-1])
        for counter, std in terms:
            if std:
                x = x + std * rng.normal(xp, key, counter, shape, self.dtype)
        return x

    def _fix(self, xp: Any, key: Any, steps: Any, p: Any) -> Any:
        """A fix (N, S, B) of the true positions p (N, D, B) taken at step ``steps``."""
        pos = self.cfg.position
        return self._add(xp, p[:, :self.s], key,
                         ((-1, pos.bias), (steps * DRAWS_PER_STEP, pos.noise)))

    def start(self, xp: Any, ekey: Any, p: Any) -> tuple[Any]:
        """The sensors' state at step 0 of new episodes: the first fix."""
        steps = xp.zeros(ekey.shape, dtype=xp.int64, device=array_api_compat.device(ekey))
        return (self._fix(xp, self.key(xp, ekey), steps, p),)

    def step(self, xp: Any, sense: tuple[Any, ...], ekey: Any, steps: Any,
             p: Any) -> tuple[Any]:
        """The sensors' state at step ``steps`` (B,) (positions p (N, D, B)): a new fix where
        ``steps`` is a multiple of ``interval``, else the held one."""
        fresh = self._fix(xp, self.key(xp, ekey), steps, p)
        interval = self.cfg.position.interval
        if interval == 1:
            return (fresh,)
        return (xp.where(steps % interval == 0, fresh, sense[0]),)

    def own(self, xp: Any, sense: tuple[Any, ...], ekey: Any, steps: Any, p: Any,
            v: Any) -> tuple[Any, Any]:
        """Measured own position and velocity (N, D, B) at step ``steps`` (true p, v)."""
        key, vel, s = self.key(xp, ekey), self.cfg.velocity, self.s
        v_s = self._add(xp, v[:, :s], key, ((-2, vel.bias),
                                            (steps * DRAWS_PER_STEP + 1, vel.noise)))
        return (xp.concat([sense[0], p[:, s:]], axis=1),
                xp.concat([v_s, v[:, s:]], axis=1))

    def relative(self, xp: Any, ekey: Any, steps: Any, rel: Any,
                 rel_v: Any = None) -> tuple[Any, Any]:
        """Measured relative positions and velocities (N, N, S, B) from the true ones
        (``rel_v`` None: not measured, None returned)."""
        key, r = self.key(xp, ekey), self.cfg.relative
        base = steps * DRAWS_PER_STEP
        rel = self._add(xp, rel, key, ((base + 2, r.position_noise),))
        if rel_v is None:
            return rel, None
        return rel, self._add(xp, rel_v, key, ((base + 3, r.velocity_noise),))


__all__ = ["DRAWS_PER_STEP", "SENSE_STREAM", "Sensing"]
