"""Formation-v0: multi-UUV formation keeping under unknown disturbances (PettingZoo Parallel).

Description
    N feedback-linearized UUVs (paper Eq. 4: ṗ_i = v_i, v̇_i = τ_i + ω) follow a virtual leader
    (Eq. 5) in a formation given by offsets ε_i, exchanging information over an undirected
    graph A; vehicles with θ_i = 1 also receive the leader's state. Each agent is one vehicle.
    The physics is :class:`uuv_marl.fleet.Fleet` with B = 1 (the same code as the batched view).

Agents
    ``uuv_0 … uuv_{N-1}``, all alive until the episode ends (collisions do not remove agents).

Action space
    ``Box(-1, 1, (D,), float32)`` per agent; τ_i = τ_max ⊙ a_i (m/s^2, rad/s^2). D = 5 in 3-D:

    =====  ==================  ==========  ===========
    index  meaning             units       bounds
    =====  ==================  ==========  ===========
    0      x acceleration      m/s^2       ±τ_max[0]
    1      y acceleration      m/s^2       ±τ_max[1]
    2      z acceleration      m/s^2       ±τ_max[2]
    3      pitch θ accel.      rad/s^2     ±τ_max[3]
    4      yaw ψ accel.        rad/s^2     ±τ_max[4]
    =====  ==================  ==========  ===========

    In 2-D, D = 3: (x, y, ψ). Finite actions outside [-1, 1] are clipped to the Box (the
    applied, clipped control is what the next observation reports); NaN/inf, a wrong shape or
    an unknown agent raise ValueError naming the agent.

Observation space
    ``Box(low, high, (5D + 1 + K(2 + 2D + S),), float32)`` per agent: own velocity, last
    applied control, leader flag, errors and acceleration (zeros unless θ_i = 1), then K slots
    with link mask and relative errors, proximity mask and relative position. The full table
    is in :mod:`uuv_marl.obs`; quantities are clipped to the finite bounds (the sensor range).
    ``state()`` gives the global state (positions, velocities, controls, leader) for
    centralized critics, bounded by ``state_space``.

Reward
    r_i = -(w_f ‖e_pi‖ + w_v ‖e_vi‖ + w_u ‖τ_i / τ_max‖² + w_c c_i + w_p h_i), with e_pi, e_vi
    the true leader errors (Eq. 6) after the step, c_i the number of vehicles within 2 r_c of
    i, h_i = Σ_j clip((r_s - ‖d_ij‖) / (r_s - 2 r_c), 0, 1) a proximity hinge, and the weights
    ``reward.{formation, velocity, effort, collision, proximity}`` (proximity 0 by default).
    Each weighted term is in the infos as ``reward_formation`` … ``reward_termination``; their
    sum is the reward.

Infos (per agent, floats; the same keys at reset and at every step)
    formation_error ‖e_pi‖, velocity_error ‖e_vi‖, collisions c_i, collision_events (pairs of
    the fleet entering contact this step), min_distance to the nearest vehicle (m), the five
    weighted reward terms, and out_of_envelope (1 when the nonlinear plant's vehicle left its
    pitch envelope; always 0 for the double integrator).

Starting state
    The config's initial positions (the paper's for ``paper_3d``), optionally perturbed by
    ``initial.noise``, or random around the formation slots; velocities zero unless given.

Episode end
    Truncation after ``max_cycles`` steps. Termination if ``terminate_on_collision`` and any
    contact occurs, or, with ``plant.kind: nonlinear_5dof``, when a vehicle leaves the pitch
    envelope (info ``out_of_envelope``); either ends the episode for every agent. Stepping an
    ended (or never reset) episode raises RuntimeError.

Arguments
    ``parallel_env(config="paper_3d", render_mode=None, **overrides)``: a bundled config name,
    a YAML path, a mapping or a Config; overrides replace top-level keys (``n_vehicles=8``,
    ``dt=0.005``) or merge into sections (``initial={"noise": 0.5}``).

Version history
    v0: initial release.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from uuv_marl.config import Config, load_config
from uuv_marl.core.backend import check_real_action
from uuv_marl.errors import check_open
from uuv_marl.fleet import Fleet


class FormationParallelEnv(ParallelEnv):
    """The PettingZoo parallel view of one fleet (B = 1). See the module docstring."""

    metadata: dict[str, Any] = {"name": "uuv_formation_v0", "render_modes": ["rgb_array", "human"],
                "render_fps": 20, "is_parallelizable": True}

    def __init__(self, config: str | Mapping[str, Any] | Config = "paper_3d",
                 render_mode: str | None = None, **overrides: Any) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: got {render_mode!r}; allowed: None or one of "
                             f"{self.metadata['render_modes']}")
        self.cfg = load_config(config, **overrides)
        self.render_mode = render_mode
        self.fleet = Fleet(self.cfg, batch=1)
        self.possible_agents = [f"uuv_{i}" for i in range(self.cfg.n_vehicles)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        obs_space = spaces.Box(self.fleet.obs_low, self.fleet.obs_high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.cfg.n_dof,), dtype=np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        low, high = self.fleet.state_bounds()
        self.state_space = spaces.Box(low, high, dtype=np.float32)
        self._renderer: Any = None  # uuv_marl.render.Renderer, made on the first render
        self._frame: dict[str, Any] = {}  # the last recorded state's time and contacts
        self._needs_reset = True
        self.closed = False

    # PettingZoo wants the same object back every call: the dicts above hold one Box each
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def _obs(self) -> dict[str, np.ndarray]:
        obs = self.fleet.observe()[0]
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self, terms: dict[str, np.ndarray] | None = None
               ) -> dict[str, dict[str, float]]:
        # the core's (N, B = 1) terms side by side: one (N, keys) table, one tolist
        terms = self.fleet.reward_terms(batch_last=True) if terms is None else terms
        keys = self.fleet.sim.info_keys
        table = np.concatenate([terms[k] for k in keys], axis=1).tolist()
        return {a: dict(zip(keys, row, strict=True))
                for a, row in zip(self.possible_agents, table, strict=True)}

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, float]]]:
        check_open(self.closed, "reset", "FormationParallelEnv")
        self.fleet.reset(seed=None if seed is None else [seed])
        self.agents = list(self.possible_agents)
        self._needs_reset = False
        if self._renderer is not None:
            self._renderer.reset()
        self._record_frame()
        return self._obs(), self._infos()

    def _action_array(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions: got {type(actions).__name__}; allowed: a dict "
                             f"{{agent: action of shape ({self.cfg.n_dof},)}} for the agents "
                             f"{self.agents}")
        unknown = [a for a in actions if not isinstance(a, str) or a not in self._index]
        if unknown:
            raise ValueError(f"actions: unknown agent {unknown[0]!r}; allowed agents: "
                             f"{self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for agent {missing[0]!r}; every live agent "
                             f"needs one: {self.agents}")
        out = np.empty((1, self.cfg.n_vehicles, self.cfg.n_dof))
        for agent, act in actions.items():
            try:
                check_real_action(act)
            except ValueError as err:
                raise ValueError(f"action for agent {agent}: {err}") from None
            try:
                arr = np.asarray(act, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"action for agent {agent}: got {str(act)[:60]!r}; allowed: "
                                 f"{self.cfg.n_dof} numbers in [-1, 1]") from None
            if arr.shape != (self.cfg.n_dof,):
                raise ValueError(f"action for agent {agent}: got shape {arr.shape}; allowed: "
                                 f"({self.cfg.n_dof},) in [-1, 1]")
            out[0, self._index[agent]] = arr
        return out

    def step(self, actions: Mapping[str, Any]):
        check_open(self.closed, "step", "FormationParallelEnv")
        if self._needs_reset:
            raise RuntimeError("step() called before reset() or after the episode ended; "
                               "call reset() first")
        tr = self.fleet.transition(self._action_array(actions), self.possible_agents)
        term, trunc = bool(tr.terminated[0]), bool(tr.truncated[0])
        obs = {a: tr.obs[0, i] for i, a in enumerate(self.possible_agents)}
        infos = self._infos(tr.terms)
        rewards = dict(zip(self.possible_agents, tr.reward[:, 0].tolist(), strict=True))
        terminations = {a: term for a in self.possible_agents}
        truncations = {a: trunc for a in self.possible_agents}
        if term or trunc:
            self.agents = []
            self._needs_reset = True
        self._record_frame()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self.fleet.state()[0]

    # ---------------------------------------------------------------- rendering
    def _record_frame(self) -> None:
        if self.render_mode is None:
            return
        from uuv_marl.render import Renderer, show_fleet  # matplotlib only when rendering

        if self._renderer is None:
            self._renderer = Renderer(self.cfg.dim, self.cfg.collision_radius,
                                      self.cfg.safety_radius)
        self._frame = show_fleet(self._renderer, self.fleet)

    def render(self, *args: Any) -> np.ndarray | None:
        """rgb_array: an (H, W, 3) uint8 frame; human: a window, or a warning when headless.

        Extra positional arguments (RLlib passes a mode) are accepted and ignored only if
        they equal the configured render mode.
        """
        if args and args[0] not in (None, self.render_mode):
            raise ValueError(f"render mode: got {args[0]!r}; this env was made with "
                             f"render_mode={self.render_mode!r}")
        if self.render_mode is None:  # Gymnasium's convention: warn, draw nothing
            gymnasium.logger.warn("render() called without a render_mode; create the env "
                                  "with render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            raise RuntimeError("render() called before reset()")
        if self.render_mode == "rgb_array":
            return self._renderer.rgb_array(**self._frame)
        self._renderer.human(**self._frame)
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.closed = True


class FormationAECEnv(parallel_to_aec_wrapper):
    """PettingZoo's AEC conversion of the parallel env, with the close() convention on every
    agent's step (the conversion reaches the parallel env only on the last agent's)."""

    def step(self, action: Any) -> None:
        check_open(self.env.closed, "step", "FormationAECEnv")
        super().step(action)

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        check_open(self.env.closed, "reset", "FormationAECEnv")
        super().reset(seed=seed, options=options)


def parallel_env(config: str | Mapping[str, Any] | Config = "paper_3d",
                 render_mode: str | None = None, **overrides: Any) -> FormationParallelEnv:
    """The parallel env (see the module docstring)."""
    return FormationParallelEnv(config, render_mode=render_mode, **overrides)


def raw_env(config: str | Mapping[str, Any] | Config = "paper_3d",
            render_mode: str | None = None, **overrides: Any):
    """The AEC env converted from the parallel one (no extra wrappers)."""
    return OrderEnforcingWrapper(FormationAECEnv(parallel_env(config, render_mode=render_mode,
                                                                **overrides)))


def env(config: str | Mapping[str, Any] | Config = "paper_3d",
        render_mode: str | None = None, **overrides: Any):
    """The AEC env (PettingZoo's ``env()`` convention)."""
    return raw_env(config, render_mode=render_mode, **overrides)
