"""The per-vehicle observation layout, defined once as a table, shared by env and controllers.

Vehicle i observes only what it may know (D degrees of freedom, S spatial dims, K slots):

    =====================  ==========  =================================================
    slice                  size        quantity (frame: earth-fixed; units SI)
    =====================  ==========  =================================================
    own_velocity           D           v_i (m/s, rad/s)
    last_control           D           τ_i applied over the previous step (m/s^2)
    leader_flag            1           θ_i (1 if i receives the leader's state)
    leader_pos_error       D           e_pi = p_i - p_l - ε_i if θ_i = 1 else 0 (m)
    leader_vel_error       D           e_vi = v_i - v_l if θ_i = 1 else 0 (m/s)
    leader_acceleration    D           g_l (Eq. 5) if θ_i = 1 else 0 (m/s^2)
    leader_age             1 or 0      age of the leader message i acts on if θ_i = 1
                                       else 0 (s); only with communication enabled
                                       (size 0 otherwise, so the default layout is
                                       unchanged)
    obstacle_flag          M or 0      per obstacle slot m: 1 if the obstacle's surface is
                                       within the obstacle sensing range (signed distance
                                       <= obstacles.sensing_radius, default r_sense) else 0
    obstacle_distance      M or 0      signed distance from p_i to that surface (m, < 0
                                       inside), clipped to ± the range, if flagged else 0
    obstacle_normal        M·S or 0    outward unit normal n at the nearest surface point
                                       q (p_i = q + distance · n: n points from the
                                       obstacle to the vehicle) if flagged else 0; the
                                       three obstacle fields only with obstacles (size 0
                                       otherwise, so the default layout is unchanged)
    K slots, each          2 + 2D + S  for the k-th other vehicle j:
      link                 1             a_ij
      rel_pos_error        D             (e_pi - e_pj) if a_ij = 1 else 0 (m)
      rel_vel_error        D             (e_vi - e_vj) if a_ij = 1 else 0 (m/s)
      near                 1             1 if ‖d_ij‖ <= r_sense else 0 (r_sense:
                                         observation.sensing_radius, default r_s)
      rel_position         S             d_ij = p_i - p_j (spatial) if near else 0 (m)
      rel_velocity         S or 0        v_i - v_j (spatial) if near else 0 (m/s); only with
                                         observation.relative_velocity: true (size 0
                                         otherwise, so the default layout is unchanged)
      age                  1 or 0        age of the message from j that i acts on if j is
                                         a neighbour in the configured graph, else 0 (s);
                                         only with communication enabled (size 0 otherwise)
    =====================  ==========  =================================================

Slots: with K = N - 1 slot k of vehicle i holds the k-th other vehicle in index order. With a
cap K < N - 1 the slots hold the linked vehicles first, then the nearest others, by distance.
Obstacle slots: M = ``obstacles.nearest`` (null: every obstacle, in index order); with M < O
they hold the nearest M obstacles by signed distance.

``HEAD`` and ``SLOT`` below are that table; the offsets (``ObsLayout.offsets``), the reader
(``split``), the Box bounds (``bounds``) and the writer (``assemble``, used by the simulator)
are all derived from it, so a new field is one row.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np


class Field(NamedTuple):
    """One observation field: its name, size (``"D"``, ``"S"``, ``"1"``, ``"V"``: S when
    the layout observes relative velocities, else 0, ``"A"``: 1 when the layout carries
    message ages, else 0, ``"M"``: M obstacle slots or ``"MS"``: M·S) and the name of its
    bound (a key of the
    mapping :meth:`ObsLayout.bounds` builds; flags are in [0, 1])."""

    name: str
    size: str
    bound: str


HEAD = (
    Field("own_velocity", "D", "velocity"),
    Field("last_control", "D", "tau_max"),
    Field("leader_flag", "1", "flag"),
    Field("leader_pos_error", "D", "position"),
    Field("leader_vel_error", "D", "velocity"),
    Field("leader_acceleration", "D", "acceleration"),
    Field("leader_age", "A", "age"),
    Field("obstacle_flag", "M", "flag"),
    Field("obstacle_distance", "M", "obstacle_range"),
    Field("obstacle_normal", "MS", "unit"),
)
SLOT = (
    Field("link", "1", "flag"),
    Field("rel_pos_error", "D", "rel_position"),
    Field("rel_vel_error", "D", "rel_velocity"),
    Field("near", "1", "flag"),
    Field("rel_position", "S", "sensing_radius"),
    Field("rel_velocity", "V", "rel_velocity"),
    Field("age", "A", "age"),
)


class ObsParts(NamedTuple):
    """Views into a batch of observations (..., obs_dim); slot fields are (..., K, ·), slot
    flags (..., K); the head flag keeps its axis (..., 1); the slots' ``age`` is (..., K, 1)
    with message ages, (..., K, 0) without. Arrays of any namespace."""

    own_velocity: Any
    last_control: Any
    leader_flag: Any
    leader_pos_error: Any
    leader_vel_error: Any
    leader_acceleration: Any
    leader_age: Any
    obstacle_flag: Any
    obstacle_distance: Any
    obstacle_normal: Any
    link: Any
    rel_pos_error: Any
    rel_vel_error: Any
    near: Any
    rel_position: Any
    rel_velocity: Any
    age: Any


assert ObsParts._fields == tuple(f.name for f in HEAD + SLOT)  # one table, one order


@dataclass(frozen=True)
class ObsLayout:
    """Sizes and offsets of the observation vector (see the module docstring).
    ``rel_velocity``: the slots carry the relative velocity of the vehicles within r_s.
    ``message_age``: the head and the slots carry the age of the messages (communication).
    ``obstacles``: M, the obstacle slots of the head (0: no obstacles)."""

    n_dof: int
    n_spatial: int
    n_slots: int
    rel_velocity: bool = False
    message_age: bool = False
    obstacles: int = 0

    @classmethod
    def of(cls, cfg: Any) -> ObsLayout:
        """The layout of a scenario config (its ``observation`` section)."""
        k = cfg.observation.max_neighbors
        return cls(cfg.n_dof, cfg.n_spatial, max(cfg.n_vehicles - 1, 0) if k is None else k,
                   bool(cfg.observation.relative_velocity), cfg.communication.enabled,
                   cfg.obstacles.observed)

    def size_of(self, field: Field) -> int:
        v = self.n_spatial if self.rel_velocity else 0
        return {"D": self.n_dof, "S": self.n_spatial, "1": 1, "V": v,
                "A": int(self.message_age), "M": self.obstacles,
                "MS": self.obstacles * self.n_spatial}[field.size]

    def offsets(self, fields: tuple[Field, ...]) -> list[tuple[Field, int, int]]:
        """(field, start, stop) of each field within its part (head or one slot)."""
        return self._offsets[fields is SLOT]

    @functools.cached_property
    def _offsets(self) -> tuple[list[tuple[Field, int, int]], list[tuple[Field, int, int]]]:
        # computed once per layout: split() runs at every control step
        def walk(fields: tuple[Field, ...]) -> list[tuple[Field, int, int]]:
            out, start = [], 0
            for f in fields:
                out.append((f, start, start + self.size_of(f)))
                start += self.size_of(f)
            return out
        return walk(HEAD), walk(SLOT)

    @functools.cached_property
    def head_size(self) -> int:
        return sum(self.size_of(f) for f in HEAD)

    @functools.cached_property
    def slot_size(self) -> int:
        return sum(self.size_of(f) for f in SLOT)

    @functools.cached_property
    def size(self) -> int:
        return self.head_size + self.n_slots * self.slot_size

    def split(self, obs: Any) -> ObsParts:
        """Split observations (..., size) into named views (no copy for numpy)."""
        d, s, k = self.n_dof, self.n_spatial, self.n_slots
        if obs.shape[-1] != self.size:
            raise ValueError(f"obs: last axis has {obs.shape[-1]} entries; this layout "
                             f"expects {self.size} (D={d}, S={s}, K={k}, relative velocity "
                             f"{'on' if self.rel_velocity else 'off'}, message ages "
                             f"{'on' if self.message_age else 'off'}, {self.obstacles} "
                             "obstacle slots)")
        slots = obs[..., self.head_size:].reshape(tuple(obs.shape[:-1]) + (k, self.slot_size))
        head = [obs[..., a:b] for _, a, b in self.offsets(HEAD)]
        head[-1] = head[-1].reshape(tuple(obs.shape[:-1]) + (self.obstacles, self.n_spatial))
        slot = [slots[..., a] if f.size == "1" else slots[..., a:b]
                for f, a, b in self.offsets(SLOT)]
        return ObsParts(*head, *slot)

    def as_default(self, obs: Any, radius: float | None = None) -> Any:
        """Observations (..., size) of this layout as the default layout shows them: without
        the optional fields (relative velocities, message ages, obstacle slots) and, with
        ``radius`` (r_s when this layout senses farther), with ``near`` and ``rel_position``
        limited to it.
        What a model trained on the default observation reads (numpy; bit for bit,
        tests/test_safety.py, tests/test_comm.py)."""
        return self.as_layout(obs, ObsLayout(self.n_dof, self.n_spatial, self.n_slots), radius)

    def as_layout(self, obs: Any, target: ObsLayout, radius: float | None = None) -> Any:
        """Observations (..., size) of this layout as ``target`` shows them: ``target`` has a
        subset of this layout's fields (each at this size or absent, e.g. this layout with
        the relative velocities a safety filter adds, and ``target`` without them); with
        ``radius``, ``near`` and ``rel_position`` limited to it. ValueError when ``target``
        is not such a sub-layout."""
        out = np.array(obs, dtype=np.asarray(obs).dtype)
        if radius is not None:
            parts = self.split(out)  # views into out
            rp = parts.rel_position
            inside = np.sqrt(np.sum(rp * rp, axis=-1)) <= radius
            flag = np.where(inside, parts.near, 0.0)
            parts.near[...] = flag
            rp *= flag[..., None]
        if target == self:
            return out
        return out[..., self._columns_of(target)]

    @functools.lru_cache(maxsize=8)  # noqa: B019  (layouts are few, small and immutable)
    def _columns_of(self, target: ObsLayout) -> np.ndarray:
        """Indices of this layout's entries that the sub-layout ``target`` has."""
        bad = [f.name for f in HEAD + SLOT if target.size_of(f) not in (0, self.size_of(f))]
        if bad or (target.n_dof, target.n_spatial, target.n_slots) != (
                self.n_dof, self.n_spatial, self.n_slots):
            raise ValueError(f"target layout: got one with fields {bad or 'D, S, K'} of other "
                             "sizes; allowed: a layout with a subset of this layout's fields")

        def kept(fields: tuple[Field, ...]) -> list[int]:
            return [i for f, a, b in self.offsets(fields) if target.size_of(f)
                    for i in range(a, b)]

        slot = np.asarray(kept(SLOT), dtype=np.int64)
        cols = [np.asarray(kept(HEAD), dtype=np.int64)]
        cols += [self.head_size + k * self.slot_size + slot for k in range(self.n_slots)]
        return np.concatenate(cols)

    def bounds(self, velocity_bound: float, position_bound: float, tau_max: np.ndarray,
               sensing_radius: float, acceleration_bound: float,
               age_bound: float = 0.0, obstacle_range: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
        """Finite (low, high) float32 vectors of the Box.

        Positions and position errors are clipped to ±position_bound, velocities, velocity
        errors and the leader acceleration to ±velocity_bound / ±acceleration_bound (the
        sensor range); relative errors, differences of two clipped errors, to twice that.
        Flags are in [0, 1], message ages in [0, age_bound] s (the episode's length: a
        message is never older than the episode), obstacle distances in ±obstacle_range
        (m) and their normals in [-1, 1].
        """
        high_of: dict[str, Any] = {"velocity": velocity_bound, "position": position_bound,
                   "acceleration": acceleration_bound, "sensing_radius": sensing_radius,
                   "rel_position": 2 * position_bound, "rel_velocity": 2 * velocity_bound,
                   "tau_max": np.asarray(tau_max, dtype=np.float64), "flag": 1.0,
                   "age": age_bound, "obstacle_range": obstacle_range, "unit": 1.0}

        def part(fields: tuple[Field, ...]) -> tuple[np.ndarray, np.ndarray]:
            highs = [np.broadcast_to(high_of[f.bound], (self.size_of(f),)) for f in fields]
            lows = [np.zeros(self.size_of(f)) if f.bound in ("flag", "age") else -h
                    for f, h in zip(fields, highs, strict=True)]
            return np.concatenate(lows), np.concatenate(highs)

        (hl, hh), (sl, sh) = part(HEAD), part(SLOT)
        low = np.concatenate([hl, np.tile(sl, self.n_slots)]).astype(np.float32)
        high = np.concatenate([hh, np.tile(sh, self.n_slots)]).astype(np.float32)
        return low, high

    def assemble(self, xp: Any, head: dict[str, Any], slots: dict[str, Any], n: int,
                 batch: int, out: Any = None) -> Any:
        """Write the fields into one observation array.

        ``head[name]``: (N, size, B) arrays (or broadcastable), ``slots[name]``: (N, K, size,
        B), batch-last as the simulator computes them, for ``n`` vehicles and ``batch``
        copies. Without ``out``: the batch-last observation (N, obs_dim, B) by concatenation
        (any backend). With ``out``, an array
        (B, N, obs_dim) of a backend that supports item assignment (numpy, torch): each field
        is written straight into its slice in the public layout and dtype (one strided pass
        instead of concatenating, transposing and casting).
        """
        n_slots = self.n_slots
        if out is None:
            parts = [xp.broadcast_to(head[f.name], (n, self.size_of(f), batch)) for f in HEAD]
            if n_slots:
                cols = [xp.broadcast_to(slots[f.name], (n, n_slots, self.size_of(f), batch))
                        for f in SLOT]
                parts.append(xp.reshape(xp.concat(cols, axis=2),
                                        (n, n_slots * self.slot_size, batch)))
            return xp.concat(parts, axis=1)
        for f, a, c in self.offsets(HEAD):
            out[:, :, a:c] = _batch_first(head[f.name])
        if n_slots:
            view = out[:, :, self.head_size:].reshape(out.shape[:2] + (n_slots, self.slot_size))
            for f, a, c in self.offsets(SLOT):
                view[:, :, :, a:c] = _batch_first(slots[f.name])
        return out


def _batch_first(x: Any) -> Any:
    """(..., B) -> (B, ...) (a view)."""
    axes = (x.ndim - 1, *range(x.ndim - 1))
    return x.permute(*axes) if hasattr(x, "permute") else x.transpose(axes)
