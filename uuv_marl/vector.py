"""The batched view: B copies of the fleet stepped at once, with same-step autoreset.

``FormationVectorEnv`` is a :class:`gymnasium.vector.VectorEnv` over the simulator core
(:class:`uuv_marl.core.Sim`), multi-agent: arrays are batch first, observations (B, N,
obs_dim), actions (B, N, D) in [-1, 1], rewards (B, N), terminated/truncated (B,) bool.
``metadata["autoreset_mode"]`` is ``AutoresetMode.SAME_STEP``: a copy whose episode ends is
reset in the same call (Stable-Baselines3 VecEnv semantics), the returned observation is the
first of the new episode, and ``infos["final_obs"]`` holds the last observation of the old one
(valid where ``infos["_final_obs"]``, Gymnasium's convention; ``final_observation`` and ``done``
are the same arrays under the names this project used before). On every backend ``final_obs``
is present only on a step where some copy ended, as Gymnasium 1.x's ``SyncVectorEnv`` adds it
in ``SAME_STEP`` mode; the masks ``_final_obs`` / ``done`` are present at every step. Reset
copies continue their own random streams, so a run is reproducible from the seed given to the
first ``reset``.

``autoreset_mode=AutoresetMode.NEXT_STEP`` (numpy backend) gives Gymnasium's other
convention instead: a copy that ends returns its last observation, and on the next step it
returns the first observation of its next episode with reward 0, neither terminated nor
truncated, its action ignored; the infos then hold the reward terms only (no ``final_obs``,
``_final_obs`` or ``done``). The episodes are those of ``SAME_STEP``, step for step.

:class:`JointVectorEnv` is the view of Gymnasium's vector contract exactly (one copy = one
env: joint observation and action spaces, a team reward (B,)), on which Gymnasium's own
vector wrappers work.

Backends (``backend=``):

- ``"numpy"`` (default): float32 observations, float64 rewards, numpy arrays.
  ``threads > 1`` splits the copies into that many contiguous shards (one Fleet each) stepped
  in a thread pool (numpy releases the GIL inside its kernels); results are bit for bit the
  same for any ``threads``. ``fleet`` (the single simulator) exists only with ``threads == 1``.
- ``"jax"`` / ``"torch"``: the same core on that backend, the whole step (physics,
  observation, reward, autoreset) compiled into one program by ``jax.jit`` (or, with
  ``compile=True``, ``torch.compile``); arrays of that backend on ``device``, in ``dtype``
  (``"float32"`` default, ``"float64"`` for the reference precision). ``layout="batch_last"``
  returns the core's own layout — observations (N, obs_dim, B), rewards and infos (N, B),
  actions taken as (N, D, B) — which skips the transposes (the fast path for an on-device
  learner, whose first layer is one matmul in either layout). ``shard=True`` (JAX) spreads
  the copies over the local JAX devices, e.g. one per CPU core.

Infos (``infos=``): ``True`` (default) every per-vehicle info key (:attr:`FormationVectorEnv.
info_keys`) at every step; ``False`` the lean step: none of them is computed (observations,
rewards, terminated / truncated and the autoreset keys ``done``, ``_final_obs``, ``final_obs``
are the same bits), only what the reward sums; or a list of keys, only those. The infos are an
:class:`Infos` dict: reading a key that was not computed raises KeyError naming ``infos``.

Spaces: ``single_observation_space`` / ``single_action_space`` are one vehicle's (the same as
the PettingZoo env's); ``observation_space`` / ``action_space`` cover the whole batch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from uuv_marl.config import Config, check_memory, load_config
from uuv_marl.core import backend as bk
from uuv_marl.core.sim import Sim, State, initial_keys
from uuv_marl.errors import abbreviate, check_open
from uuv_marl.fleet import (
    Fleet,
    SeedLike,
    batch_first,
    check_action,
    check_finite_action,
    seed_sequences,
)

StepResult = tuple[Any, Any, Any, Any, dict[str, Any]]
LAYOUTS = ("batch_first", "batch_last")


def _step_fleet(fleet: Fleet, actions: np.ndarray, obs: np.ndarray,
                keys: tuple[str, ...] | None = None) -> StepResult:
    """Step one fleet and autoreset its ended copies (:meth:`Fleet.env_step`), writing
    observations into ``obs``.

    The vector env's step for one shard; ``final_obs`` is in the infos only when a copy
    ended (:func:`with_final`); ``keys``: the info keys computed (None: all).
    """
    out = fleet.env_step(actions, out=obs, infos=keys)
    infos: dict[str, Any] = {k: batch_first(v) for k, v in out.infos.items()}
    return (obs, batch_first(out.reward), out.terminated, out.truncated,
            with_final(infos, out.done, out.final_obs if out.done.any() else None))


def _step_fleet_next(fleet: Fleet, actions: np.ndarray, pending: np.ndarray,
                     obs: np.ndarray, keys: tuple[str, ...] | None = None) -> StepResult:
    """Step one fleet in ``NEXT_STEP`` mode, writing observations into ``obs``.

    Every copy takes a plain step (:meth:`Fleet.transition`); then the copies whose episode
    ended on the step before (``pending`` (B,)) start their next episode instead (their step
    is discarded, their actions ignored): they report its first observation and reset
    terms, reward 0, neither terminated nor truncated. The infos are the reward terms
    (``keys``: those computed; None: all).
    """
    tr = fleet.transition(actions, infos=keys)
    reward, terminated, truncated = batch_first(tr.reward), tr.terminated, tr.truncated
    infos = {k: batch_first(v) for k, v in tr.terms.items()}
    obs[...] = tr.obs
    if pending.any():
        fleet.reset(mask=pending)  # reset depends only on the copy's key and episode
        first, terms = fleet.observe(), fleet.reward_terms()
        obs[pending] = first[pending]
        held = pending[:, None]
        reward = np.where(held, 0.0, reward)
        terminated, truncated = terminated & ~pending, truncated & ~pending
        infos = {k: np.where(held, terms[k], v) for k, v in infos.items()}
    return obs, reward, terminated, truncated, infos


def with_final(infos: dict[str, Any], done: Any, final: Any) -> dict[str, Any]:
    """``infos`` with the autoreset keys of every backend, Gymnasium 1.x's ``SAME_STEP``
    convention: the masks ``done`` and ``_final_obs`` (B,) at every step; ``final_obs`` (and
    its older name ``final_observation``) only on a step where some copy ended (``final``
    None: none did), as ``gymnasium.vector.SyncVectorEnv`` adds it."""
    infos["done"] = infos["_final_obs"] = done
    if final is not None:
        infos["final_observation"] = infos["final_obs"] = final
    return infos


class Infos(dict):  # type: ignore[type-arg]
    """The infos of a vector env step or reset: a dict that names ``infos`` when asked for a
    per-vehicle info key the env was built not to compute (``FormationVectorEnv(...,
    infos=False)`` or a list without it), instead of a bare KeyError.

    Args:
        values: the computed entries.
        skipped: the info keys not computed.
        asked: the ``infos`` argument the env was built with (for the message).
    """

    def __init__(self, values: Mapping[str, Any], skipped: tuple[str, ...] = (),
                 asked: Any = True) -> None:
        super().__init__(values)
        self.skipped, self.asked = skipped, asked

    def __missing__(self, key: str) -> Any:
        if key in self.skipped:
            raise KeyError(f"infos[{key!r}]: not computed: this vector env was built with "
                           f"infos={abbreviate(self.asked, 60)}; build it with infos=True "
                           f"(every info key) or a list that includes {key!r}")
        raise KeyError(key)

    def __reduce__(self) -> Any:  # pickles (and copies) with its skipped keys
        return (Infos, (dict(self), self.skipped, self.asked))


def autoreset_mode_of(value: Any) -> AutoresetMode:
    """``value`` (an :class:`gymnasium.vector.AutoresetMode` or its value, ``"SameStep"`` /
    ``"NextStep"``) as a mode the vector envs implement; ValueError naming
    ``autoreset_mode`` otherwise."""
    try:
        mode = AutoresetMode(value)
    except (ValueError, TypeError):
        mode = AutoresetMode.DISABLED
    if mode is AutoresetMode.DISABLED:
        raise ValueError(f"autoreset_mode: got {abbreviate(value, 80)}; allowed: "
                         "AutoresetMode.SAME_STEP or AutoresetMode.NEXT_STEP ('SameStep' or "
                         "'NextStep')")
    return mode


class _Compiled:
    """The core on a jax/torch backend with one compiled step (see the module docstring)."""

    def __init__(self, cfg: Config, num_envs: int, backend: str, device: Any, dtype: str,
                 layout: str, compile: bool, shard: bool, infos: Any = True) -> None:
        self.xp = xp = bk.namespace(backend)
        self.backend, self.layout, self.num_envs = backend, layout, num_envs
        self._place: Callable[[Any], Any] = lambda tree: bk.commit(xp, tree, device)
        if shard:
            bk.shard_copies((), num_envs)  # refuse a batch the devices do not divide, now
            self._place = lambda tree: bk.shard_copies(tree, num_envs)
        if dtype not in ("float32", "float64"):
            raise ValueError(f"dtype: got {dtype!r}; allowed: 'float32' or 'float64'")
        with bk.x64(xp):
            # torch.compile: a namespace Dynamo traces without graph breaks (same values)
            sim_xp = bk.torch_compile_namespace() if compile and backend == "torch" else xp
            self.sim = Sim(cfg, sim_xp, getattr(xp, dtype), device)
        #: the info keys computed (None: all ``sim.info_keys``)
        self.keys = self.sim.info_selection(infos)
        self.state: State | None = None
        self._step = self._make_step(compile)

    def _out(self, x: Any) -> Any:
        """A core array (..., B) in the env's layout: copies first for ``batch_first``."""
        if self.layout == "batch_last":
            return x
        return self.xp.permute_dims(x, (x.ndim - 1, *range(x.ndim - 1)))

    def _make_step(self, compile: bool) -> Callable[[State, Any], Any]:
        sim, xp, out_, keys = self.sim, self.xp, self._out, self.keys

        def step(state: State, action: Any) -> Any:
            if self.layout == "batch_first":
                action = xp.permute_dims(action, (1, 2, 0))
            out = sim.env_step(state, action, final_obs=False, infos=keys)
            infos = {k: out_(v) for k, v in out.infos.items()}
            # whether any copy ended, read by the host (no reduction dispatched after)
            return (out.state, out_(out.obs), out_(out.reward), out.terminated, out.truncated,
                    out.done, infos, out.last_state, xp.any(out.done))

        def all_finite(action: Any) -> Any:
            return xp.all(xp.isfinite(action))

        def observe(state: State) -> Any:
            return out_(sim.observe_state(state))

        self._observe = observe
        #: whether every entry of an action is finite (one program on JAX: one dispatch)
        self.all_finite: Callable[[Any], Any] = all_finite
        if self.backend == "jax":
            import jax
            self._observe = jax.jit(observe)
            self.all_finite = jax.jit(all_finite)
            return jax.jit(step, donate_argnums=(0,))  # the env owns its state: reuse buffers
        if compile:
            import torch
            return torch.compile(step, dynamic=False)
        return step

    def reset(self, seeds: list[np.random.SeedSequence]) -> tuple[Any, dict[str, Any]]:
        with bk.x64(self.xp):
            self.state = self._place(self.sim.init(initial_keys(seeds)))
            first = self.sim.outputs(self.state, infos=self.keys)
            return self._out(first.obs), {k: self._out(v) for k, v in first.terms.items()}

    def step(self, action: Any) -> StepResult:
        if self.state is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        with bk.x64(self.xp):
            # cast before the compiled step: one program whatever dtype the caller sends
            if action.dtype != self.sim.dtype:
                action = self.xp.astype(action, self.sim.dtype)
            st, obs, rew, term, trunc, done, infos, last, ended = self._step(self.state,
                                                                            action)
            # the observation before autoreset, computed only when a copy ended
            final = self._observe(last) if bool(ended) else None
        self.state = st
        return obs, rew, term, trunc, with_final(dict(infos), done, final)


class FormationVectorEnv(gymnasium.vector.VectorEnv):
    """B copies of the formation scenario (see the module docstring).

    Args:
        config: a bundled config name, a YAML path, a mapping or a Config.
        num_envs: B >= 1.
        threads: numpy backend: shards stepped in parallel (1: one Fleet, no threads).
        backend: ``"numpy"``, ``"jax"`` or ``"torch"``.
        device: jax/torch device (default: the backend's default device).
        dtype: jax/torch float dtype, ``"float32"`` (default) or ``"float64"``.
        layout: jax/torch: ``"batch_first"`` (B, N, ·) or ``"batch_last"`` (N, ·, B).
        compile: torch: compile the step with ``torch.compile`` (jax always jits).
        shard: jax: spread the copies over all local JAX devices
            (:func:`uuv_marl.core.backend.shard_copies`).
        autoreset_mode: ``AutoresetMode.SAME_STEP`` (default, every backend) or
            ``AutoresetMode.NEXT_STEP`` (numpy backend; see the module docstring), also as
            ``metadata["autoreset_mode"]``.
        infos: the per-vehicle info keys computed and returned: ``True`` (default) all of
            them, ``False`` none (the lean step: observations, rewards and flags are the same
            bits), or a list of keys (:attr:`info_keys` lists the ones computed). Reading
            one that was not computed raises KeyError naming ``infos`` (:class:`Infos`).
        **overrides: as for :func:`uuv_marl.load_config`.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, config: str | Mapping[str, Any] | Config = "paper_3d",
                 num_envs: int = 1, threads: int = 1, backend: str = "numpy",
                 device: Any = None, dtype: str = "float32", layout: str = "batch_first",
                 compile: bool = False, shard: bool = False,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 infos: bool | Sequence[str] = True, **overrides: Any) -> None:
        self.cfg = load_config(config, **overrides)
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) \
                or num_envs < 1:
            raise ValueError(f"num_envs: got {num_envs!r}; allowed: an integer >= 1")
        if not isinstance(threads, (int, np.integer)) or not 1 <= threads <= num_envs:
            raise ValueError(f"threads: got {threads!r}; allowed: an integer in [1, num_envs]")
        if backend not in bk.BACKENDS:
            raise ValueError(f"backend: got {backend!r}; allowed: one of {bk.BACKENDS}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout: got {layout!r}; allowed: one of {LAYOUTS}")
        if backend == "numpy" and (layout != "batch_first" or device is not None or compile
                                   or dtype != "float32" or shard):
            raise ValueError("layout, device, dtype, compile and shard apply to the jax and "
                             "torch backends; the numpy backend is batch first, float32 "
                             "observations")
        if shard and backend != "jax":
            raise ValueError(f"shard: got True with backend {backend!r}; allowed: jax only")
        if backend != "numpy" and threads != 1:
            raise ValueError(f"threads: got {threads}; allowed: 1 with backend {backend!r} "
                             "(its compiled step uses the backend's own threads)")
        mode = autoreset_mode_of(autoreset_mode)
        if mode is AutoresetMode.NEXT_STEP and backend != "numpy":
            raise ValueError(f"autoreset_mode: got NEXT_STEP with backend {backend!r}; "
                             "allowed: SAME_STEP on the jax and torch backends (NEXT_STEP: "
                             "numpy)")
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        check_memory(self.cfg, int(num_envs))
        self.backend, self.layout = backend, layout
        self.num_envs, self.n_agents = int(num_envs), self.cfg.n_vehicles
        self.agents = [f"uuv_{i}" for i in range(self.n_agents)]
        self._compiled: _Compiled | None = None
        self._shards: list[Fleet] = []
        self._pool: ThreadPoolExecutor | None = None
        if backend == "numpy":
            sizes = [len(a) for a in np.array_split(np.arange(num_envs), threads)]
            self._shards = [Fleet(self.cfg, size) for size in sizes]
            self._cuts = np.cumsum([0] + sizes)
            self._pool = ThreadPoolExecutor(threads) if threads > 1 else None
            low, high = self._shards[0].obs_low, self._shards[0].obs_high
        else:
            self._compiled = _Compiled(self.cfg, self.num_envs, backend, device, dtype, layout,
                                       compile, shard, infos)
            low, high = self._compiled.sim.obs_low, self._compiled.sim.obs_high
        sim = self._shards[0].sim if self._shards else self._compiled.sim  # type: ignore
        #: the info keys computed (None: all), and those not (:class:`Infos`)
        self._keys = sim.info_selection(infos)
        self._skipped = tuple(k for k in sim.info_keys
                              if self._keys is not None and k not in self._keys)
        self._asked = infos
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_dim = int(low.shape[0])
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.cfg.n_dof,), dtype=np.float32)
        b, n, size, d = self.num_envs, self.n_agents, low.shape[0], self.cfg.n_dof
        obs_shape, act_shape = ((b, n, size), (b, n, d)) if layout == "batch_first" else \
            ((n, size, b), (n, d, b))
        first = layout == "batch_first"
        self.observation_space = spaces.Box(
            np.broadcast_to(low if first else low[:, None], obs_shape),
            np.broadcast_to(high if first else high[:, None], obs_shape), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, act_shape, dtype=np.float32)
        #: NEXT_STEP: the copies whose episode ended on the last step (None: SAME_STEP)
        self._pending = np.zeros(self.num_envs, dtype=bool) \
            if mode is AutoresetMode.NEXT_STEP else None
        self._started = False
        self.closed = False

    @property
    def fleet(self) -> Fleet:
        """The underlying numpy simulator (backend numpy, threads == 1 only)."""
        if len(self._shards) != 1:
            raise AttributeError("fleet: only a numpy vector env with threads=1 has one Fleet; "
                                 "create it with threads=1 (and backend='numpy')")
        return self._shards[0]

    @property
    def sim(self) -> Sim:
        """The core simulator of a jax/torch vector env."""
        if self._compiled is None:
            raise AttributeError("sim: numpy vector envs hold Fleets (see .fleet)")
        return self._compiled.sim

    @property
    def state(self) -> State:
        """The core state of a jax/torch vector env (batch-last arrays of its backend)."""
        if self._compiled is None or self._compiled.state is None:
            raise AttributeError("state: a jax/torch vector env after reset() has one")
        return self._compiled.state

    def _map(self, fn: Any, *per_shard: list[Any]) -> list[Any]:
        args = list(zip(self._shards, *per_shard, strict=True))
        if self._pool is None:
            return [fn(*a) for a in args]
        return list(self._pool.map(lambda a: fn(*a), args))

    def _split(self, x: np.ndarray) -> list[np.ndarray]:
        return [x[a:b] for a, b in zip(self._cuts[:-1], self._cuts[1:], strict=True)]

    @staticmethod
    def _join(parts: list[Any]) -> Any:
        if len(parts) == 1:
            return parts[0]
        if isinstance(parts[0], dict):
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        return np.concatenate(parts)

    def _check_open(self, call: str) -> None:
        check_open(self.closed, call, "FormationVectorEnv")

    def reset(self, *, seed: SeedLike = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset every copy; an int seed s gives copy i the child i of SeedSequence(s)."""
        self._check_open("reset")
        if options:
            raise ValueError(f"options: got {options!r}; allowed: None (no reset options)")
        seqs = seed_sequences(seed, self.num_envs)
        self._started = True
        if self._pending is not None:
            self._pending[:] = False
        if self._compiled is not None:
            obs, infos = self._compiled.reset(seqs)
            return obs, self._infos(infos)
        keys = self.info_keys

        def reset_shard(fleet: Fleet, s: np.ndarray) -> tuple[np.ndarray, dict]:
            fleet.reset(seed=list(s))
            terms = fleet.reward_terms()
            return fleet.observe(), {k: terms[k] for k in keys}

        parts = self._map(reset_shard, self._split(np.array(seqs, dtype=object)))
        return (self._join([p[0] for p in parts]),
                self._infos(self._join([p[1] for p in parts])))

    def _infos(self, infos: Mapping[str, Any]) -> Infos:
        """``infos`` as the :class:`Infos` of this env (naming the keys it skips)."""
        return Infos(infos, self._skipped, self._asked)

    def step(self, actions: Any) -> StepResult:
        """Step all copies under normalized actions; autoreset the ones that end."""
        self._check_open("step")
        if not self._started:
            raise RuntimeError("step() called before reset(); call reset() first")
        if self._compiled is not None:
            *res, infos = self._compiled.step(self._check_backend_action(actions))
            return (*res, self._infos(infos))  # type: ignore[return-value]
        actions = check_action(actions, (self.num_envs, self.n_agents, self.cfg.n_dof),
                               self.agents)
        obs = np.empty((self.num_envs, self.n_agents, self._obs_dim),
                       dtype=np.float32)
        if self._pending is not None:
            n_shards = len(self._shards)
            parts = self._map(_step_fleet_next, self._split(actions),
                              self._split(self._pending), self._split(obs),
                              [self._keys] * n_shards)
            rewards, terminated, truncated = (
                self._join([p[i] for p in parts]) for i in (1, 2, 3))
            infos = self._join([p[4] for p in parts])
            self._pending = np.logical_or(terminated, truncated)
            return obs, rewards, terminated, truncated, self._infos(infos)
        parts = self._map(_step_fleet, self._split(actions), self._split(obs),
                          [self._keys] * len(self._shards))
        rewards, terminated, truncated = (self._join([p[i] for p in parts]) for i in (1, 2, 3))
        keys = ("done", *self.info_keys)
        infos = self._join([{k: p[4][k] for k in keys} for p in parts])
        # shards without an ended copy give their current observation
        final = self._join([p[4].get("final_obs", p[0]) for p in parts]) \
            if infos["done"].any() else None
        return (obs, rewards, terminated, truncated,
                self._infos(with_final(infos, infos["done"], final)))

    def _current_terms(self) -> dict[str, np.ndarray]:
        """The info terms (B, N) of every copy's current state (numpy backend): after a
        same-step autoreset, those of the new episodes' first states."""
        parts = self._map(lambda fleet: fleet.reward_terms())
        return {k: np.concatenate([p[k] for p in parts]) for k in self.info_keys}

    @property
    def info_keys(self) -> tuple[str, ...]:
        """The per-vehicle reward terms and metrics of the infos (:data:`uuv_marl.fleet.
        INFO_KEYS` and the world features' keys): all of them, or the ones ``infos`` asked
        for (none with ``infos=False``)."""
        sim = self._shards[0].sim if self._shards else self.sim
        return tuple(sim.info_keys) if self._keys is None else self._keys

    def _check_backend_action(self, actions: Any) -> Any:
        """Shape and finiteness of a jax/torch action (one device reduction, no host copy of
        the whole array unless it is bad)."""
        xp = self._compiled.xp  # type: ignore[union-attr]
        shape = tuple(self.action_space.shape or ())
        bk.check_real_action(actions)
        try:
            actions = xp.asarray(actions)
        except (TypeError, ValueError, RuntimeError) as err:  # None, strings, objects, ragged
            raise ValueError(f"action: got {abbreviate(actions, 80)}; allowed: numbers, shape "
                             f"{shape} ({self.layout}) in [-1, 1]") from err
        bk.check_real_action(actions)
        if tuple(actions.shape) != shape:
            raise ValueError(f"action: got shape {tuple(actions.shape)}; allowed: {shape} "
                             f"({self.layout}) in [-1, 1]")
        if not bool(self._compiled.all_finite(actions)):  # type: ignore[union-attr]
            check_finite_action(xp, actions, self.agents, self.layout == "batch_last")
        return actions

    def close(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self.closed = True

    def __enter__(self) -> FormationVectorEnv:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class JointVectorEnv(gymnasium.vector.VectorEnv):
    """B copies of the fleet under Gymnasium's vector contract: one copy is one env, the
    whole fleet its agent (numpy backend).

    Where :class:`FormationVectorEnv` is multi-agent (single spaces of one vehicle, rewards
    (B, N)), this view is what :class:`gymnasium.vector.SyncVectorEnv` over the joint
    single-agent view (:class:`uuv_marl.wrappers.CentralizedFormationEnv`) returns, with the
    vehicle axis kept, so Gymnasium's own vector wrappers (``RecordEpisodeStatistics``,
    ``NormalizeReward``, ``NormalizeObservation``, ``ClipAction``, ...) apply unchanged:

    - ``single_observation_space`` is one copy's joint observation, Box (N, obs_dim);
      ``single_action_space`` its joint action, Box (N, D) in [-1, 1]; ``observation_space``
      / ``action_space`` are their ``batch_space`` (B, N, ·);
    - the reward is the **team reward**, (B,) float64: the mean over the vehicles of their
      rewards (as ``CentralizedFormationEnv``'s); the per-vehicle rewards are
      ``infos["vehicle_reward"]`` (B, N); terminated / truncated are (B,) bool;
    - ``metadata["autoreset_mode"]`` is the ``autoreset_mode`` given: ``SAME_STEP``
      (default) — an ended copy is reset in the same step, its last observation in
      ``infos["final_obs"]`` (an object array (B,), None where ``_final_obs`` is False) and
      its last infos in ``infos["final_info"]`` (``_final_info``); or ``NEXT_STEP`` — the
      step after an end returns the first observation of the next episode with reward 0,
      neither terminated nor truncated, that copy's action ignored (the mode
      ``NormalizeObservation`` needs). Episodes are the same in both modes;
    - infos: the per-vehicle reward terms and metrics of each copy's returned observation
      (:attr:`FormationVectorEnv.info_keys`, (B, N) float64) and ``vehicle_reward``, each
      with its mask ``_<key>`` (B,) as Gymnasium's vector envs give.

    Seeds as :meth:`FormationVectorEnv.reset` (an int ``s``: copy ``i`` gets child ``i`` of
    ``SeedSequence(s)``; a list: copy ``i`` is the episode ``CentralizedFormationEnv``'s
    ``reset(seed=seeds[i])`` gives).

    Args:
        config: a bundled config name, a YAML path, a mapping or a Config.
        num_envs: B >= 1.
        autoreset_mode: ``AutoresetMode.SAME_STEP`` or ``AutoresetMode.NEXT_STEP``.
        threads: shards stepped in parallel (as :class:`FormationVectorEnv`).
        **overrides: as for :func:`uuv_marl.load_config`.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, config: str | Mapping[str, Any] | Config = "paper_3d",
                 num_envs: int = 1,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 threads: int = 1, **overrides: Any) -> None:
        #: the multi-agent vector env this view steps
        self.vector = FormationVectorEnv(config, num_envs, threads=threads,
                                         autoreset_mode=autoreset_mode, **overrides)
        v = self.vector
        self.cfg, self.num_envs, self.n_agents = v.cfg, v.num_envs, v.n_agents
        self.agents = v.agents
        self.metadata = dict(v.metadata)
        self._same_step = self.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
        one = v.single_observation_space
        assert isinstance(one, spaces.Box)  # one vehicle's observation
        shape = (self.n_agents, *(one.shape or ()))
        self.single_observation_space = spaces.Box(np.broadcast_to(one.low, shape),
                                                   np.broadcast_to(one.high, shape),
                                                   dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.n_agents, self.cfg.n_dof),
                                              dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.closed = False

    def _masked(self, infos: dict[str, Any]) -> dict[str, Any]:
        """``infos`` with a mask ``_<key>`` (every copy has it) for each key."""
        for key in list(infos):
            infos[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        return infos

    def reset(self, *, seed: SeedLike = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every copy (seeds as :meth:`FormationVectorEnv.reset`); returns the joint
        observations (B, N, obs_dim) and the infos of the first states."""
        check_open(self.closed, "reset", "JointVectorEnv")
        obs, infos = self.vector.reset(seed=seed, options=options)
        return obs, self._masked(dict(infos))

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """Step every copy under joint actions (B, N, D) in [-1, 1]; returns observations
        (B, N, obs_dim), team rewards (B,), terminated (B,), truncated (B,) and the infos
        (see the class docstring)."""
        check_open(self.closed, "step", "JointVectorEnv")
        obs, rewards, terminated, truncated, step_infos = self.vector.step(actions)
        terms = {k: step_infos[k] for k in self.vector.info_keys}
        infos: dict[str, Any] = self._masked({**terms, "vehicle_reward": rewards})
        done = np.logical_or(terminated, truncated)
        if self._same_step and done.any():
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final[i] = step_infos["final_obs"][i]
            # the infos of the returned (first) observation of a reset copy; the last
            # step's under final_info, as SyncVectorEnv gives them
            first = self.vector._current_terms()
            infos.update({k: np.where(done[:, None], first[k], v) for k, v in terms.items()})
            last = {k: np.where(done[:, None], v, 0.0) for k, v in terms.items()}
            infos.update(final_obs=final, _final_obs=done, _final_info=done,
                         final_info={**last, **{f"_{k}": done for k in terms}})
        return obs, rewards.mean(axis=1), terminated, truncated, infos

    def close(self, **kwargs: Any) -> None:
        self.vector.close()
        self.closed = True
