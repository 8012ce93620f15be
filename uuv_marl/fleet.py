"""The batched fleet on numpy: B copies of N vehicles, the (B, N, ·) view of the core.

``Fleet`` holds one explicit :class:`uuv_marl.core.State` (``sim_state``) and calls the pure
functions of :class:`uuv_marl.core.Sim` on the numpy backend; it computes no physics itself and
composes no RL step: :meth:`Fleet.transition` is ``Sim.transition`` (the PettingZoo env's
step, ``Fleet(cfg, 1)``), :meth:`Fleet.env_step` is ``Sim.env_step`` (the numpy vector env's
shards, B in the thousands), :meth:`Fleet.step` the physics alone (the batched evaluations);
other backends use ``Sim`` directly.

Public arrays are batch first and float64: p, v, tau (B, N, D); t (B,) s; steps (B,) int64;
e_p, e_v (B, N, D); leader_p/v/a (B, D); rel (B, N, N, S); dist (B, N, N); contact (B, N, N)
bool (with the cell list, ``observation.cell_capacity``: dist None, contact (B, N, M) over each
vehicle's M candidates). They are views of the core's batch-last state (read them; assign
whole arrays, then ``_refresh()``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from uuv_marl.config import Config, check_memory
from uuv_marl.core.backend import check_real_action, to_numpy
from uuv_marl.core.neighbors import pair_differences
from uuv_marl.core.sim import INFO_KEYS, Derived, Sim, State, StepOut, Transition, initial_keys

SeedLike = int | Sequence[int] | None

__all__ = ["INFO_KEYS", "Fleet", "SeedLike", "batch_first", "check_action",
           "check_finite_action", "real_action", "seed_sequences"]


def seed_sequences(seed: SeedLike, batch: int) -> list[np.random.SeedSequence]:
    """Per-copy seed sequences: int s -> SeedSequence(s).spawn(B); a list -> one each.

    List items are integers >= 0 (copy i gets SeedSequence(seeds[i])) or SeedSequence objects
    (used as they are: how a sharded vector env hands each shard its copies' children).
    """
    if seed is None:
        return np.random.SeedSequence().spawn(batch)
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        if seed < 0:
            raise ValueError(f"seed: got {seed}; allowed: an integer >= 0, a list of B such "
                             "integers, or None")
        return np.random.SeedSequence(int(seed)).spawn(batch)
    try:
        seeds = list(seed)  # type: ignore[arg-type]
    except TypeError:
        seeds = None
    ok = seeds is not None and len(seeds) == batch and all(
        isinstance(s, np.random.SeedSequence)
        or (isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0)
        for s in seeds)
    if not ok:
        raise ValueError(f"seed: got {seed!r}; allowed: an integer >= 0, None, or a list of "
                         f"{batch} integers >= 0 (one per copy)")
    return [s if isinstance(s, np.random.SeedSequence) else np.random.SeedSequence(int(s))
            for s in seeds]  # type: ignore[union-attr]


def check_action(action: np.ndarray, expected: tuple[int, int, int],
                 names: Sequence[str] | None = None) -> np.ndarray:
    """Normalized actions (B, N, D) as float64, or ValueError: boolean or complex, wrong
    shape, NaN or inf.

    The error names the agent (``names[i]``, default ``uuv_i``) and the copy.
    """
    action = real_action(action, f"shape {expected} (copies, vehicles, DOF)")
    if action.shape != expected:
        raise ValueError(f"action: got shape {action.shape}; allowed: {expected} "
                         "(copies, vehicles, DOF) in [-1, 1]")
    _refuse_nonfinite(action, names)
    return action


def real_action(action: Any, shape: str) -> np.ndarray:
    """``action`` as float64, or ValueError: boolean or complex (:func:`check_real_action`),
    or not numbers (strings, objects, ragged lists); ``shape`` describes the allowed one."""
    check_real_action(action)
    try:
        return np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"action: got {str(action)[:80]!r}; allowed: numbers, {shape} in "
                         "[-1, 1]") from err


def _refuse_nonfinite(action: np.ndarray, names: Sequence[str] | None) -> None:
    """ValueError naming the first agent and copy of a (B, N, D) action with NaN or inf."""
    bad = ~np.isfinite(action).all(axis=-1)
    if bad.any():
        b, i = np.argwhere(bad)[0]
        who = names[i] if names is not None else f"uuv_{i}"
        raise ValueError(f"action for agent {who} (copy {b}): got {action[b, i].tolist()}; "
                         "allowed: finite numbers in [-1, 1]")


def check_finite_action(xp: Any, action: Any, names: Sequence[str] | None = None,
                        batch_last: bool = False) -> None:
    """The eager views' finiteness check of a JAX or torch action (B, N, D) (``batch_last``:
    (N, D, B)): one device reduction, and a host copy only of an action that fails, refused
    with :func:`check_action`'s error."""
    if not bool(xp.all(xp.isfinite(action))):
        host = np.asarray(to_numpy(action), dtype=np.float64)
        _refuse_nonfinite(np.moveaxis(host, -1, 0) if batch_last else host, names)


_FIRST = {k: (k - 1, *range(k - 1)) for k in range(1, 6)}


def batch_first(x: np.ndarray) -> np.ndarray:
    """Batch-last (..., B) -> batch-first (B, ...) view (transpose: cheaper than moveaxis)."""
    return x.transpose(_FIRST[x.ndim])


_first = batch_first


def _last(x: np.ndarray) -> np.ndarray:
    """Batch-first (B, ...) -> batch-last (..., B) contiguous array."""
    x = np.asarray(x, dtype=np.float64)
    return np.ascontiguousarray(x.transpose((*range(1, x.ndim), 0)))


class Fleet:
    """B copies of the configured fleet on numpy.

    Args:
        cfg: a validated Config.
        batch: number of copies B >= 1.
    """

    def __init__(self, cfg: Config, batch: int = 1) -> None:
        if not isinstance(batch, (int, np.integer)) or isinstance(batch, bool) or batch < 1:
            raise ValueError(f"batch: got {batch!r}; allowed: an integer >= 1")
        check_memory(cfg, int(batch))  # refuse, naming the estimate, what cannot fit
        self.cfg = cfg
        self.batch, self.n, self.d, self.s = int(batch), cfg.n_vehicles, cfg.n_dof, cfg.n_spatial
        self.dt = cfg.dt
        self.sim = Sim(cfg)
        self.formation, self.layout = self.sim.formation, self.sim.layout
        self.tau_max = self.sim.vehicle_tau_max_np  # (N, D): each vehicle's own saturation
        self.obs_low, self.obs_high = self.sim.obs_low, self.sim.obs_high
        self.sim_state: State = self.sim.init(np.zeros(self.batch, dtype=np.int64))
        self._seeded = False
        self._refresh()

    # ---------------------------------------------------------------- state views
    @property
    def p(self) -> np.ndarray:
        return _first(self.sim_state.p)

    @p.setter
    def p(self, value: np.ndarray) -> None:
        self.sim_state = self.sim_state._replace(p=_last(value))

    @property
    def v(self) -> np.ndarray:
        return _first(self.sim_state.v)

    @v.setter
    def v(self, value: np.ndarray) -> None:
        self.sim_state = self.sim_state._replace(v=_last(value))

    @property
    def tau(self) -> np.ndarray:
        return _first(self.sim_state.tau)

    @tau.setter
    def tau(self, value: np.ndarray) -> None:
        self.sim_state = self.sim_state._replace(tau=_last(value))

    @property
    def t(self) -> np.ndarray:
        return self.sim_state.t

    @t.setter
    def t(self, value: np.ndarray) -> None:
        self.sim_state = self.sim_state._replace(t=np.asarray(value, dtype=np.float64))

    @property
    def steps(self) -> np.ndarray:
        return self.sim_state.steps

    @property
    def rel(self) -> np.ndarray:
        """(B, N, N, S) spatial d_ij = p_i - p_j (m) of the current state, computed on
        demand (the core's neighbour search does not form the all-pairs differences)."""
        rel = self.der.rel
        if rel is None:
            rel = pair_differences(np, self.sim_state.p, self.sim.s)
        return _first(rel)

    @property
    def out_of_envelope(self) -> np.ndarray:
        return _first(self.sim_state.out_of_envelope)

    @property
    def new_events(self) -> np.ndarray:
        return self.sim_state.new_events

    # ---------------------------------------------------------------- reset
    def reset(self, seed: SeedLike = None, mask: np.ndarray | None = None) -> None:
        """Reset all copies (``mask`` None) or those where ``mask`` (B,) is True.

        ``seed`` re-seeds the reset copies (an int or a list over the reset copies); without
        it they start their next episode of their own stream (fresh entropy if never seeded).
        """
        mask = np.ones(self.batch, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(mask)
        state = self.sim_state
        if seed is not None or not self._seeded:
            seqs = seed_sequences(seed, idx.size if self._seeded else self.batch)
            if not self._seeded:
                idx, mask = np.arange(self.batch), np.ones(self.batch, dtype=bool)
            key, episode = state.key.copy(), state.episode.copy()
            key[idx] = initial_keys(seqs)
            episode[idx] = -1
            state = state._replace(key=key, episode=episode)
            self._seeded = True
        self.sim_state = self.sim.reset(state, mask)
        self._refresh()

    # ---------------------------------------------------------------- step
    def check_action(self, action: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """Validate normalized actions (B, N, D): see :func:`check_action`."""
        return check_action(action, (self.batch, self.n, self.d), names)

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """τ (B, N, D) in m/s² of normalized actions (B, N, D), unchecked: the one scaling,
        :meth:`uuv_marl.core.Sim.scale_action`, in the batch-first layout."""
        return np.ascontiguousarray(np.moveaxis(self.sim.scale_action(_last(action)), -1, 0))

    def step(self, action: np.ndarray, names: Sequence[str] | None = None) -> None:
        """Advance every copy by dt under normalized actions (B, N, D).

        Finite actions outside [-1, 1] are clipped to the Box; τ = τ_max ⊙ clip(a)
        (:meth:`uuv_marl.core.Sim.scale_action`). Bad actions raise ValueError naming the
        agent (``names[i]``, default ``uuv_i``).
        """
        a = self.check_action(action, names)
        self.sim_state, der = self.sim.step_derive(self.sim_state,
                                                   self.sim.scale_action(_last(a)))
        self._refresh(der)

    def _obs_out(self, dtype: type) -> np.ndarray:
        return np.empty((self.batch, self.n, self.layout.size), dtype=dtype)

    def transition(self, action: np.ndarray, names: Sequence[str] | None = None,
                   dtype: type = np.float32, infos: tuple[str, ...] | None = None
                   ) -> Transition:
        """One non-resetting RL step under normalized actions (B, N, D)
        (:meth:`uuv_marl.core.Sim.transition`); the fleet holds the new state. The
        Transition is the core's, batch-last, except ``obs``: (B, N, obs_dim) of ``dtype``.
        ``infos``: the info keys of its terms (:meth:`uuv_marl.core.Sim.info_selection`;
        None: all). Bad actions raise ValueError as in :meth:`step`."""
        a = self.check_action(action, names)
        tr = self.sim.transition(self.sim_state, _last(a), out=self._obs_out(dtype),
                                 infos=infos)
        self.sim_state = tr.state
        self._refresh(tr.derived)
        return tr

    def env_step(self, action: np.ndarray, names: Sequence[str] | None = None,
                 out: np.ndarray | None = None, infos: tuple[str, ...] | None = None
                 ) -> StepOut:
        """:meth:`transition` plus the same-step autoreset of the ended copies
        (:meth:`uuv_marl.core.Sim.env_step`); the fleet holds the state after it. ``obs`` is
        written into ``out`` (B, N, obs_dim) (a new float32 array when None); ``final_obs`` is
        ``obs`` itself where no copy ended, else a copy of the observation before the reset;
        the other fields are the core's, batch-last; ``infos``: the info keys of its infos
        (:meth:`uuv_marl.core.Sim.info_selection`; None: all)."""
        a = self.check_action(action, names)
        res = self.sim.env_step(self.sim_state, _last(a), final_obs=True,
                                out=self._obs_out(np.float32) if out is None else out,
                                infos=infos)
        self.sim_state = res.state
        self._refresh(res.derived)
        return res

    def apply(self, tau: np.ndarray) -> None:
        """Advance by dt under physical controls τ (B, N, D) m/s^2, already within ±τ_max."""
        self.sim_state, der = self.sim.step_derive(self.sim_state, _last(tau))
        self._refresh(der)

    # ---------------------------------------------------------------- derived quantities
    def _refresh(self, der: Derived | None = None) -> None:
        """Recompute leader, errors, distances and contacts for the current state (``der``:
        already computed by the step)."""
        if der is None:
            der = self.sim.derive(self.sim_state)
            contact = self.sim.contact_state(der)
            if not np.array_equal(contact, self.sim_state.contact):
                self.sim_state = self.sim_state._replace(contact=contact)
        self.der = der
        self.leader_p, self.leader_v = _first(der.leader_p), _first(der.leader_v)
        self.leader_a = _first(der.leader_a)
        self.e_p, self.e_v = _first(der.e_p), _first(der.e_v)
        self.dist = None if der.dist is None else _first(der.dist)  # None: the cell list
        self.contact = _first(der.contact)
        #: (B, N, O) signed distance from each vehicle to each obstacle's surface (m), None
        #: without obstacles
        self.obstacle_distance = (None if der.obst_distance is None
                                  else _first(der.obst_distance))

    @property
    def obstacles(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The obstacles of every copy now: centres (B, O, S) m and radii (B, O) m (None
        without obstacles); contacts (B, N, O) are ``obstacle_distance <= r_c``."""
        if self.sim_state.obst is None:
            return None
        return _first(self.sim_state.obst[0]), _first(self.sim_state.obst[1])

    def omega(self) -> np.ndarray:
        """The true disturbance ω(t) now, (B, N, D) m/s^2 (for metrics; never observed)."""
        return _first(self.sim.omega(self.sim_state))

    def lumped_disturbance(self) -> np.ndarray:
        """The disturbance the observers face over the last step, (B, N, D) m/s^2
        (:meth:`uuv_marl.core.Sim.lumped_disturbance`)."""
        return _first(self.sim.lumped_disturbance(self.sim_state))

    def scored_disturbance(self) -> np.ndarray:
        """What an observer's estimate is scored against now, (B, N, D) m/s^2
        (:meth:`uuv_marl.core.Sim.scored_disturbance`)."""
        return _first(self.sim.scored_disturbance(self.sim_state))

    @property
    def truncated(self) -> np.ndarray:
        """(B,) bool: the episode reached max_cycles."""
        return self.sim.truncated(self.sim_state)

    @property
    def terminated(self) -> np.ndarray:
        """(B,) bool: a collision (only if terminate_on_collision) or, with the nonlinear
        plant, a vehicle outside the pitch envelope ended the episode."""
        return self.sim.terminated(self.sim_state)

    # ---------------------------------------------------------------- observation
    def slot_indices(self) -> np.ndarray:
        """Index j of the vehicle in each slot (see :mod:`uuv_marl.obs`).

        (N, K), the same for every copy, without a cap; (B, N, K) with one.
        """
        if not self.sim.capped:
            return self.sim.others_np
        return _first(self.sim.slot_indices(self.der))

    def observe(self, dtype: type = np.float32, out: np.ndarray | None = None) -> np.ndarray:
        """Per-vehicle observations (B, N, obs_dim), within the Box bounds.

        float32 for the env spaces; batched evaluation passes float64 so the analytical
        controllers see the state at full precision. ``out``: an array (B, N, obs_dim) of
        ``dtype`` to write into (returned).
        """
        if out is None:
            out = self._obs_out(dtype)
        return self.sim.observe(self.sim_state, self.der, out=out)

    def state(self) -> np.ndarray:
        """Global state (B, 3·N·D + 2·D) float32: p, v, τ of all vehicles, leader p and v."""
        lim = self.cfg.observation.position_bound
        vlim = self.cfg.observation.velocity_bound
        parts = [
            np.clip(self.p, -lim, lim).reshape(self.batch, -1),
            np.clip(self.v, -vlim, vlim).reshape(self.batch, -1),
            self.tau.reshape(self.batch, -1),
            np.clip(self.leader_p, -lim, lim), np.clip(self.leader_v, -vlim, vlim),
        ]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) float32 of :meth:`state`."""
        lim, vlim = self.cfg.observation.position_bound, self.cfg.observation.velocity_bound
        nd = self.n * self.d
        high = np.concatenate([np.full(nd, lim), np.full(nd, vlim),
                               self.tau_max.reshape(-1), np.full(self.d, lim),
                               np.full(self.d, vlim)]).astype(np.float32)
        return -high, high

    # ---------------------------------------------------------------- reward and infos
    def reward_terms(self, batch_last: bool = False) -> dict[str, np.ndarray]:
        """Per-vehicle metrics and weighted reward terms, each (B, N) float64 (INFO_KEYS);
        (N, B) as the core computes them with ``batch_last``."""
        terms = self.sim.reward_terms(self.sim_state, self.der)
        return terms if batch_last else {k: _first(v) for k, v in terms.items()}

    @staticmethod
    def total_reward(terms: dict[str, np.ndarray]) -> np.ndarray:
        """r = the sum of the weighted terms, (B, N)."""
        return Sim.total_reward(terms)

