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
from uuv_marl.core import neighbors, rng
from uuv_marl.core.features import Feature, RelativeView, Slots, clip

if TYPE_CHECKING:
    from uuv_marl.config import Config
    from uuv_marl.core.sim import Derived, Sim, State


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


class Sensing(Feature):
    """The pure functions of a scenario's sensors (see the module docstring), the sensing
    world feature (:mod:`uuv_marl.core.features`); the namespace ``xp`` (or the Sim) is an
    argument of every method, so a Sensing pickles with its Sim."""

    name = "sensing"
    field = "sense"

    def __init__(self, cfg: Config, dtype: Any) -> None:
        self.cfg, self.dtype = cfg.sensing, dtype
        self.n, self.s = cfg.n_vehicles, cfg.n_spatial

    @classmethod
    def build(cls, sim: Sim) -> Sensing | None:
        """The sensors of ``sim``'s scenario, None when sensing is off."""
        return cls(sim.cfg, sim.dtype) if sim.cfg.sensing.enabled else None

    @staticmethod
    def key(xp: Any, ekey: Any) -> Any:
        """The sensing draws' key of episode keys ``ekey`` (B,)."""
        return rng.splitmix64(xp, ekey ^ SENSE_STREAM)

    def _add(self, xp: Any, x: Any, key: Any, terms: tuple[tuple[Any, float], ...],
             index: Any = None) -> Any:
        """x (*shape, B) plus std * standard normals of each (counter, std) with std > 0 (no
        draw, and x itself, where std = 0); with ``index`` (x's shape) the normals at these
        elements of the draw (:func:`uuv_marl.core.rng.normal_at`)."""
        shape = tuple(x.shape[:-1])
        for counter, std in terms:
            if std:
                z = rng.normal(xp, key, counter, shape, self.dtype) if index is None else \
                    rng.normal_at(xp, key, counter, index, self.dtype)
                x = x + std * z
        return x

    def _fix(self, xp: Any, key: Any, steps: Any, p: Any) -> Any:
        """A fix (N, S, B) of the true positions p (N, D, B) taken at step ``steps``."""
        pos = self.cfg.position
        return self._add(xp, p[:, :self.s], key,
                         ((-1, pos.bias), (steps * DRAWS_PER_STEP, pos.noise)))

    def start(self, sim: Sim, state: State, der: Derived) -> State:
        """The sensors' state at step 0 of new episodes: the first fix, in a 1-tuple."""
        xp, ekey = sim.xp, state.ekey
        steps = xp.zeros(ekey.shape, dtype=xp.int64, device=array_api_compat.device(ekey))
        return self.put(state, (self._fix(xp, self.key(xp, ekey), steps, state.p),))

    def step(self, sim: Sim, old: State, new: State, der: Derived) -> State:
        """The sensors' state at step ``new.steps``: a new fix where it is a multiple of
        ``interval``, else the held one."""
        xp, steps = sim.xp, new.steps
        fresh = self._fix(xp, self.key(xp, new.ekey), steps, new.p)
        interval = self.cfg.position.interval
        if interval == 1:
            return self.put(new, (fresh,))
        return self.put(new, (xp.where(steps % interval == 0, fresh, old.sense[0]),))

    def own(self, sim: Sim, state: State) -> tuple[Any, Any]:
        """Measured own position and velocity (N, D, B) at step ``state.steps``: the held
        fix on the spatial axes, the noisy, biased velocity."""
        xp, p, v = sim.xp, state.p, state.v
        key, vel, s = self.key(xp, state.ekey), self.cfg.velocity, self.s
        v_s = self._add(xp, v[:, :s], key, ((-2, vel.bias),
                                            (state.steps * DRAWS_PER_STEP + 1, vel.noise)))
        return (xp.concat([state.sense[0], p[:, s:]], axis=1),
                xp.concat([v_s, v[:, s:]], axis=1))

    def relative_view(self, sim: Sim, state: State, der: Derived, slots: Slots) -> RelativeView:
        """The slots through the relative sensor: noisy d_ij and v_i - v_j per ordered pair
        (the latter clipped to twice the velocity bound), the distance of the measured d_ij.
        The noise of pair (i, j) and axis a is element (i N + j) S + a of an (N, N, S) draw:
        drawn whole (all pairs, also with the neighbour search) or, on the cell list, at
        the slots' pairs only (:func:`uuv_marl.core.rng.normal_at`: the same numbers; a
        slot the cell list leaves empty stays out of range, where the search would fill it
        with a vehicle beyond the radius: the two agree wherever every slot holds a vehicle
        within it)."""
        xp, s = sim.xp, self.s
        cells = der.slots is not None
        if cells:  # the cell list: O(N K) draws at the slots' pairs
            true = der.slots.rel
            true_v = (state.v[:, None, :s] - slots.gather(state.v[:, :s])
                      if sim.layout.rel_velocity else None)
            index = self._slot_elements(xp, slots.index, sim.n)
            rel, rel_v = self.relative(xp, state.ekey, state.steps, true, true_v, index)
        else:
            true_v = (state.v[:, None, :s] - state.v[None, :, :s]
                      if sim.layout.rel_velocity else None)
            true = der.rel if der.rel is not None else \
                neighbors.pair_differences(xp, state.p, s)
            rel, rel_v = self.relative(xp, state.ekey, state.steps, true, true_v)
            rel = slots.pairs(rel)
            rel_v = slots.pairs(rel_v) if rel_v is not None else None
        if rel_v is not None:
            rel_v = clip(xp, rel_v, 2 * sim.cfg.observation.velocity_bound)
        dist = xp.sqrt(xp.sum(rel * rel, axis=2))[:, :, None]
        if cells:  # an empty slot stays out of range: its noise alone would measure a vehicle
            dist = xp.where(xp.isfinite(der.slots.dist)[:, :, None], dist, xp.inf)
        return RelativeView(dist, rel, rel_v)

    def _slot_elements(self, xp: Any, j: Any, n: int) -> Any:
        """(N, K, S, B) int64: the element (i N + j) S + a of each slot's pair and axis in an
        (N, N, S) draw."""
        dev = array_api_compat.device(j)
        i = xp.arange(n, dtype=xp.int64, device=dev)[:, None, None]
        axes = xp.arange(self.s, dtype=xp.int64, device=dev)[None, None, :, None]
        return (i * n + j)[:, :, None, :] * self.s + axes

    def relative(self, xp: Any, ekey: Any, steps: Any, rel: Any, rel_v: Any = None,
                 index: Any = None) -> tuple[Any, Any]:
        """Measured relative positions and velocities (N, N, S, B) from the true ones
        (``rel_v`` None: not measured, None returned); with ``index`` (the shape of ``rel``)
        the true ones are those of these elements of the (N, N, S) draw (sparse draws)."""
        key, r = self.key(xp, ekey), self.cfg.relative
        base = steps * DRAWS_PER_STEP
        rel = self._add(xp, rel, key, ((base + 2, r.position_noise),), index)
        if rel_v is None:
            return rel, None
        return rel, self._add(xp, rel_v, key, ((base + 3, r.velocity_noise),), index)


__all__ = ["DRAWS_PER_STEP", "SENSE_STREAM", "Sensing"]
