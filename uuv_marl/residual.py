"""Residual actions on top of any controller: τ = sat(τ_base + α·τ_max·a).

A learner adds a residual ``a ∈ [-1, 1]^D`` to a base controller's normalized action. The
base controller is any object with ``reset(batch, seed=None, mask=None)`` and
``act(obs) -> (B, N, D)`` normalized actions
(``uuv_marl.baselines.controllers.FormationController`` or a learned policy); this module
never imports it.

Applied control
    ``a_applied = clip(a_base + α·a, -1, 1)``, i.e. τ = sat(τ_base + α τ_max a) with the
    env's τ = τ_max ⊙ a_applied. The applied (saturated) control is what the next observation
    reports in ``last_control``, and the base controller reads its observer input from there,
    so its disturbance observer stays consistent with what was really applied.

Base controller input
    The base controller sees the fleet's observation at full precision (float64, as in the
    batched evaluations of ``baselines``); the learner sees the env's float32 observation. So
    with ``a ≡ 0`` the trajectories equal the pure baseline's (``uuv_marl.baselines.rollout``) bit
    for bit.

Observation space (learner)
    The env's per-vehicle Box, optionally (``augment=True``) followed by the base action
    (D values in [-1, 1], normalized) and, if the controller has an ``estimate`` attribute,
    its disturbance estimate (D values, m/s^2, clipped to ± ``observation.velocity_bound``,
    the bound the env uses for accelerations).

Action space (learner)
    ``Box(-1, 1, (D,), float32)`` per vehicle: the residual ``a``.

Action repeat ``k``
    Physics and the base controller run at ``dt``; the learner decides every ``k`` steps and
    its residual is held in between. The reward of a decision is the **sum** of the ``k``
    per-step rewards (frame-skip convention: the undiscounted episode return does not depend
    on ``k``); infos are those of the last physics step except ``collision_events``, summed
    over the ``k`` steps. An episode that ends inside a repeat ends the decision there; in the
    vector env the copy is reset at once and runs the rest of that decision under the base
    controller alone (zero residual, rewards not counted). With ``max_cycles`` a multiple of
    ``k`` and no termination on collision every episode ends on a decision boundary.

Final observations
    At an episode end the base controller is not advanced past the end: the augmented part
    of the last observation holds the base action and estimate used on the last step.

Safety filter (vector env and policy)
    With ``safety`` (``uuv_marl.baselines.safety.SafetyFilter``, duck-typed) the applied action is
    ``safety(obs, clip(a_base + α·a, -1, 1), estimate)``: the filter comes last, the env
    applies and reports (``last_control``) the filtered action, and the base controller's
    observer reads it from there. The env then observes relative velocities (the filter
    needs them) and the learner reads the scenario without them (:func:`learner_view` of
    :func:`unfiltered`: message ages and obstacle slots kept), so a model trained behind the
    filter runs without it, and the other way round.

Training counts (vector env)
    ``counts``: collision events (pairs entering contact), episodes ended and physics steps
    since construction, over every copy and every physics step (also the steps a reset copy
    runs under the base controller alone): the safe-exploration figures of a training run.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from uuv_marl.fleet import INFO_KEYS, Fleet
from uuv_marl.vector import FormationVectorEnv

SeedLike = int | list[int] | None


def unfiltered(cfg: Any) -> Any:
    """``cfg`` without what the safety filter adds to the observation (relative velocities,
    a sensing radius beyond r_s): the scenario a learner behind the filter reads."""
    from uuv_marl.config import load_config

    return load_config(cfg, observation={"relative_velocity": False, "sensing_radius": None})


def default_observation(cfg: Any) -> Any:
    """``cfg`` observed through the default layout: no relative velocities, message ages or
    obstacle slots (what the shipped model, trained on ``challenge_current``, reads)."""
    from uuv_marl.config import load_config

    off = {"loss": {"kind": "none"}, "delay": {"kind": "none"}, "range": None}
    return load_config(unfiltered(cfg), communication={"neighbours": off, "leader": off},
                       obstacles={"fixed": [], "random": {"count": 0}, "nearest": None})


def learner_view(cfg: Any, trained: Any = None
                 ) -> tuple[Callable[[np.ndarray], np.ndarray] | None, np.ndarray, np.ndarray]:
    """What a learner reads in scenario ``cfg``: ``(view, low, high)``.

    ``trained``: the scenario whose observation the learner was trained on (its layout and
    bounds); None: the default layout (:func:`default_observation`). ``view(obs)`` converts
    ``cfg``'s observation (..., F) to that layout (:meth:`uuv_marl.obs.ObsLayout.as_layout`:
    the fields the learner never saw dropped, the proximity slots limited to r_s), or is None
    when ``cfg`` observes that layout already; ``low``, ``high``: that layout's per-vehicle
    bounds. A learner trained on a communication or obstacle scenario keeps its message ages
    and obstacle slots; one trained on the default observation reads without them.
    """
    from uuv_marl.obs import ObsLayout

    target = default_observation(cfg) if trained is None else trained
    layout, target_layout = ObsLayout.of(cfg), ObsLayout.of(target)
    bounds = Fleet(target, 1)
    if layout == target_layout and cfg.observation.sensing_radius is None:
        return None, bounds.obs_low, bounds.obs_high
    r_s = float(cfg.safety_radius)

    def view(obs: np.ndarray) -> np.ndarray:
        return layout.as_layout(obs, target_layout, r_s)

    return view, bounds.obs_low, bounds.obs_high


def residual_action(base_action: np.ndarray, residual: np.ndarray, alpha: float) -> np.ndarray:
    """Normalized applied action clip(base + α·residual, -1, 1), float64, same shape."""
    base = np.asarray(base_action, dtype=np.float64)
    res = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return np.clip(base + alpha * res, -1.0, 1.0)


def _check_options(alpha: float, action_repeat: int) -> None:
    if not (isinstance(alpha, (int, float)) and np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"alpha: got {alpha!r}; allowed: a finite number >= 0")
    if not (isinstance(action_repeat, (int, np.integer)) and action_repeat >= 1):
        raise ValueError(f"action_repeat: got {action_repeat!r}; allowed: an integer >= 1")


class ResidualCore:
    """The state shared by the wrappers and the policy: base controller, pending action, obs.

    Args:
        controller: any ``reset(batch, seed, mask)`` / ``act(obs)`` object.
        alpha: residual scale α (fraction of τ_max).
        augment: append the base action (and estimate) to the learner's observation.
        obs_low, obs_high: the env's per-vehicle observation bounds.
        n_dof: D.
        estimate_bound: clip of the augmented estimate (m/s^2).
    """

    def __init__(self, controller: Any, alpha: float, augment: bool, obs_low: np.ndarray,
                 obs_high: np.ndarray, n_dof: int, estimate_bound: float) -> None:
        self.controller, self.alpha, self.augment = controller, alpha, augment
        self.has_estimate = hasattr(controller, "estimate")
        self.estimate_bound = float(estimate_bound)
        d = n_dof
        ext: Any = np.concatenate([np.ones(d), np.full(d if self.has_estimate else 0,
                                                  self.estimate_bound)]) if augment else []
        self.low = np.concatenate([obs_low, -np.asarray(ext)]).astype(np.float32)
        self.high = np.concatenate([obs_high, np.asarray(ext)]).astype(np.float32)
        self.base = np.zeros((0, 0, d))
        self.estimate = self.base

    @classmethod
    def for_fleet(cls, fleet: Fleet, controller: Any, alpha: float, augment: bool
                  ) -> ResidualCore:
        """The core for a fleet's observation bounds."""
        return cls(controller, alpha, augment, fleet.obs_low, fleet.obs_high, fleet.d,
                   fleet.cfg.observation.velocity_bound)

    def space(self) -> spaces.Box:
        """One vehicle's learner observation space."""
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def advance(self, obs: np.ndarray) -> None:
        """Run the base controller on float64 observations (once per physics step)."""
        self.base = np.asarray(self.controller.act(obs), dtype=np.float64)
        est = getattr(self.controller, "estimate", None) if self.has_estimate else None
        self.estimate = np.zeros_like(self.base) if est is None else np.asarray(est)

    def applied(self, residual: np.ndarray) -> np.ndarray:
        """The normalized action to apply now (B, N, D)."""
        return residual_action(self.base, residual, self.alpha)

    def learner_obs(self, obs: np.ndarray, base: np.ndarray | None = None,
                    estimate: np.ndarray | None = None) -> np.ndarray:
        """Learner observations (B, N, obs_dim + extra) float32 from env observations."""
        obs = np.asarray(obs).astype(np.float32, copy=False)
        if not self.augment:
            return obs
        base = self.base if base is None else base
        parts = [obs, base.astype(np.float32)]
        if self.has_estimate:
            est = self.estimate if estimate is None else estimate
            parts.append(np.clip(est, -self.estimate_bound, self.estimate_bound
                                 ).astype(np.float32))
        return np.concatenate(parts, axis=-1)


class ResidualPolicy:
    """Base controller plus a residual policy, behind the batched controller interface.

    ``act(obs (B, N, obs_dim) float64)`` returns the applied normalized action; the residual
    policy ``residual_fn(learner_obs (B, N, obs_dim') float32) -> (B, N, D)`` is queried every
    ``action_repeat`` calls and held in between, exactly as in the wrappers. For rollouts of
    one episode per copy (``uuv_marl.baselines.rollout``); ``estimate`` is the base controller's.
    ``learner_view`` maps the observation to the one the learner was trained on (e.g.
    ``ObsLayout.as_default``); ``safety`` filters the applied action last.
    """

    def __init__(self, controller: Any, residual_fn: Any, alpha: float, augment: bool,
                 action_repeat: int, obs_low: np.ndarray, obs_high: np.ndarray, n_dof: int,
                 estimate_bound: float, learner_view: Any = None, safety: Any = None) -> None:
        _check_options(alpha, action_repeat)
        self.core = ResidualCore(controller, float(alpha), augment, obs_low, obs_high, n_dof,
                                 estimate_bound)
        self.residual_fn, self.action_repeat = residual_fn, int(action_repeat)
        # learner_view: obs -> what the learner was trained on; safety: a filter
        # (obs, action, estimate) -> action after the residual
        # (uuv_marl.baselines.safety.SafetyFilter)
        self.learner_view, self.safety = learner_view, safety
        self._calls = 0
        self._residual: np.ndarray | None = None
        self.estimate: np.ndarray | None = None

    @property
    def filter_stats(self) -> dict[str, np.ndarray] | None:
        """The safety filter's per-copy counts (None without a filter or before a step)."""
        return None if self.safety is None else self.safety.filter_stats

    @property
    def filter_last(self) -> Any:
        """The safety filter's last :class:`uuv_marl.baselines.safety.Filtered` (None without
        a filter or before a step)."""
        return None if self.safety is None else self.safety.last

    def reset(self, batch: int, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        if mask is not None:
            raise ValueError("mask: ResidualPolicy resets all copies at once (mask=None)")
        self.core.controller.reset(batch, seed=seed)
        if self.safety is not None:
            self.safety.reset()
        self._calls = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.core.advance(obs)
        self.estimate = self.core.estimate
        if self._calls % self.action_repeat == 0:
            seen = obs if self.learner_view is None else self.learner_view(obs)
            self._residual = np.asarray(self.residual_fn(self.core.learner_obs(seen)),
                                        dtype=np.float64)
        self._calls += 1
        assert self._residual is not None  # set at the first call (_calls == 0)
        applied = self.core.applied(self._residual)
        if self.safety is None:
            return applied
        return self.safety(obs, applied, self.core.estimate)


def accumulate_infos(acc: dict[str, np.ndarray] | None, infos: Mapping[str, np.ndarray],
                     keep: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Infos over a repeat: the last step's values, ``collision_events`` summed.

    ``keep`` (B, 1) bool: copies whose decision is still running (the others keep ``acc``).
    """
    if acc is None:
        return {k: np.array(infos[k], dtype=np.float64) for k in INFO_KEYS}
    out = {}
    for key in INFO_KEYS:
        new = np.asarray(infos[key], dtype=np.float64)
        if key == "collision_events":
            new = new + acc[key]
        out[key] = new if keep is None else np.where(keep, new, acc[key])
    return out


class ResidualParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv: the learner's residual on top of ``controller`` (module docstring).

    Args:
        env: a ``FormationParallelEnv`` (B = 1).
        controller: the base controller (batched interface, used with B = 1).
        alpha: residual scale α in units of τ_max (default 0.25).
        augment: append the base action and estimate to each observation.
        action_repeat: physics steps per learner decision k >= 1.
    """

    def __init__(self, env: Any, controller: Any, alpha: float = 0.25, augment: bool = False,
                 action_repeat: int = 1) -> None:
        _check_options(alpha, action_repeat)
        self.env, self.controller = env, controller
        self.alpha, self.augment, self.action_repeat = float(alpha), augment, int(action_repeat)
        self.metadata = dict(env.metadata, name=f"residual_{env.metadata['name']}")
        self.render_mode = env.render_mode
        self.possible_agents = list(env.possible_agents)
        self.agents: list[str] = []
        self.core = ResidualCore.for_fleet(env.fleet, controller, self.alpha, augment)
        obs_space = self.core.space()
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}
        self.state_space = env.state_space

    def _fleet_obs(self) -> np.ndarray:
        return self.env.fleet.observe(np.float64)

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def _wrap_obs(self, obs: Mapping[str, np.ndarray], base: np.ndarray | None = None,
                  estimate: np.ndarray | None = None) -> dict[str, np.ndarray]:
        arr = np.stack([obs[a] for a in self.possible_agents])[None]
        out = self.core.learner_obs(arr, base, estimate)[0]
        return {a: out[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.controller.reset(1, seed=seed)
        self.core.advance(self._fleet_obs())
        self.agents = list(self.env.agents)
        return self._wrap_obs(obs), infos

    def step(self, actions: Mapping[str, Any]):
        residual = self.env._action_array(actions)  # validates agents and shapes
        self.env.fleet.check_action(residual, self.possible_agents)
        rewards = dict.fromkeys(self.possible_agents, 0.0)
        total: dict[str, np.ndarray] | None = None
        for _ in range(self.action_repeat):
            applied = self.core.applied(residual)[0]
            base, est = self.core.base, self.core.estimate
            obs, rew, term, trunc, infos = self.env.step(
                {a: applied[i] for i, a in enumerate(self.possible_agents)})
            for a in self.possible_agents:
                rewards[a] += rew[a]
            total = accumulate_infos(total, {k: np.array([infos[a][k] for a in
                                                          self.possible_agents])
                                             for k in INFO_KEYS})
            if not self.env.agents:
                break
            self.core.advance(self._fleet_obs())
            base, est = None, None  # type: ignore[assignment]  # recomputed next pass
        assert total is not None  # the loop ran at least once (action_repeat >= 1)
        infos = {a: {k: float(total[k][i]) for k in INFO_KEYS}
                 for i, a in enumerate(self.possible_agents)}
        self.agents = list(self.env.agents)
        return self._wrap_obs(obs, base, est), rewards, term, trunc, infos

    def state(self) -> np.ndarray:
        return self.env.state()

    def render(self, *args: Any) -> Any:
        return self.env.render(*args)

    def close(self) -> None:
        self.env.close()


class ResidualVectorEnv:
    """The batched counterpart over a ``FormationVectorEnv`` (same-step autoreset).

    Same array conventions as :class:`uuv_marl.vector.FormationVectorEnv`: ``step(residual
    (B, N, D))`` returns observations (B, N, obs_dim') float32, rewards (B, N) float64 (summed
    over the repeat), terminated / truncated (B,) and infos with ``done`` and, where a copy
    ended, ``final_observation``. Ended copies are reset in the same call, and so are their
    controller copies (``controller.reset(B, mask=done)``).

    ``safety``: a filter after the residual (module docstring); ``vec`` must then observe
    relative velocities, and the learner reads the scenario without them
    (:func:`unfiltered`). ``counts``: the
    training counts (module docstring).
    """

    def __init__(self, vec: FormationVectorEnv, controller: Any, alpha: float = 0.25,
                 augment: bool = False, action_repeat: int = 1, safety: Any = None) -> None:
        _check_options(alpha, action_repeat)
        self.vec, self.controller, self.safety = vec, controller, safety
        self.alpha, self.augment, self.action_repeat = float(alpha), augment, int(action_repeat)
        self.cfg, self.fleet = vec.cfg, vec.fleet
        self.num_envs, self.n_agents, self.agents = vec.num_envs, vec.n_agents, vec.agents
        if safety is None:
            self.view, low, high = None, vec.fleet.obs_low, vec.fleet.obs_high
        else:  # the learner reads the scenario as it is without the filter's extra sensing
            self.view, low, high = learner_view(vec.cfg, trained=unfiltered(vec.cfg))
        self.core = ResidualCore(controller, self.alpha, augment, low, high, vec.fleet.d,
                                 vec.cfg.observation.velocity_bound)
        self.single_observation_space = self.core.space()
        self.single_action_space = vec.single_action_space
        self.counts = {"collision_events": 0, "episodes": 0, "physics_steps": 0}
        self._obs64 = np.zeros(0)
        self._started = False

    def _advance(self) -> None:
        """Run the base controller on the fleet's float64 observation (kept for the filter)."""
        self._obs64 = self.fleet.observe(np.float64)
        self.core.advance(self._obs64)

    def _learner_obs(self, obs: np.ndarray, base: np.ndarray | None = None,
                     estimate: np.ndarray | None = None) -> np.ndarray:
        seen = obs if self.view is None else self.view(obs)
        return self.core.learner_obs(seen, base, estimate)

    def _applied(self, residual: np.ndarray) -> np.ndarray:
        applied = self.core.applied(residual)
        if self.safety is None:
            return applied
        return self.safety(self._obs64, applied, self.core.estimate)

    def reset(self, seed: SeedLike = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Reset every copy (seeds as for FormationVectorEnv) and the controller."""
        obs, infos = self.vec.reset(seed=seed)
        self.controller.reset(self.num_envs)
        self._advance()
        self._started = True
        return self._learner_obs(obs), infos

    def step(self, residual: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, dict[str, np.ndarray]]:
        """One learner decision: ``action_repeat`` physics steps under the held residual."""
        if not self._started:
            raise RuntimeError("step() called before reset(); call reset() first")
        residual = self.fleet.check_action(residual)
        b = self.num_envs
        active = np.ones(b, dtype=bool)  # copies still inside this decision
        rewards = np.zeros((b, self.n_agents))
        term, trunc = np.zeros(b, dtype=bool), np.zeros(b, dtype=bool)
        final = None
        total: dict[str, np.ndarray] | None = None
        for _ in range(self.action_repeat):
            base, est = self.core.base, self.core.estimate
            # a copy reset inside this decision runs under the base controller alone (a = 0)
            held = residual if active.all() else np.where(active[:, None, None], residual, 0.0)
            obs, rew, te, tr, infos = self.vec.step(self._applied(held))
            self._count(infos)
            keep = active[:, None]
            rewards += np.where(keep, rew, 0.0)
            total = accumulate_infos(total, infos, keep)
            done = infos["done"] & active
            if done.any():
                if final is None:
                    final = np.zeros(obs.shape[:2] + self.single_observation_space.shape,
                                     dtype=np.float32)
                final[done] = self._learner_obs(infos["final_observation"], base, est)[done]
                term |= te & active
                trunc |= tr & active
            if infos["done"].any():
                self.controller.reset(b, mask=infos["done"])
            active &= ~infos["done"]
            self._advance()
            if not active.any():
                break
        assert total is not None  # the loop ran at least once (action_repeat >= 1)
        out: dict[str, np.ndarray] = dict(total)
        out["done"] = term | trunc
        if final is not None:
            out["final_observation"] = final
        return self._learner_obs(obs), rewards, term, trunc, out

    def _count(self, infos: Mapping[str, np.ndarray]) -> None:
        """Add one physics step to :attr:`counts` (events are the same for every vehicle)."""
        c = self.counts
        c["collision_events"] += int(np.asarray(infos["collision_events"])[:, 0].sum())
        c["episodes"] += int(np.asarray(infos["done"]).sum())
        c["physics_steps"] += self.num_envs

    def close(self) -> None:
        self.vec.close()
