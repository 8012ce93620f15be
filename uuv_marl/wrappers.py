"""Views on top of the fleet: the centralized Gymnasium env.

``CentralizedFormationEnv`` is one agent that controls the whole fleet: the observation is the
concatenation of the N per-vehicle observations (N · obs_dim,), the action the concatenation
of the N per-vehicle actions in [-1, 1] (N · D,), and the reward the team reward, the mean of
the per-vehicle rewards (so its scale does not grow with N). Infos hold the fleet means of the
per-vehicle info keys.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uuv_marl.config import Config
from uuv_marl.errors import check_open
from uuv_marl.fleet import real_action


class CentralizedFormationEnv(gym.Env):
    """The fleet as a single-agent Gymnasium env (joint observation and action, team reward)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(self, config: str | Mapping[str, Any] | Config = "paper_3d",
                 render_mode: str | None = None, **overrides: Any) -> None:
        from uuv_marl.envs.formation_v0 import FormationParallelEnv

        self._par = FormationParallelEnv(config, render_mode=render_mode, **overrides)
        self.cfg: Config = self._par.cfg
        self.render_mode = render_mode
        n, fleet = self.cfg.n_vehicles, self._par.fleet
        self.observation_space = spaces.Box(np.tile(fleet.obs_low, n), np.tile(fleet.obs_high, n),
                                            dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n * self.cfg.n_dof,), dtype=np.float32)
        self._agents = self._par.possible_agents

    def _joint(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs[a] for a in self._agents])

    def _info(self, infos: dict[str, dict[str, float]]) -> dict[str, float]:
        keys = self._par.fleet.sim.info_keys
        return {k: float(np.mean([infos[a][k] for a in self._agents])) for k in keys}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_open(self._par.closed, "reset", "CentralizedFormationEnv")
        super().reset(seed=seed)
        obs, infos = self._par.reset(seed=seed, options=options)
        return self._joint(obs), self._info(infos)

    def step(self, action: np.ndarray):
        check_open(self._par.closed, "step", "CentralizedFormationEnv")
        act = real_action(action, f"shape {self.action_space.shape} (N·D values)")
        if act.shape != self.action_space.shape:
            raise ValueError(f"action: got shape {act.shape}; allowed: "
                             f"{self.action_space.shape} (N·D values in [-1, 1])")
        per = act.reshape(self.cfg.n_vehicles, self.cfg.n_dof)
        obs, rew, term, trunc, infos = self._par.step(
            {a: per[i] for i, a in enumerate(self._agents)})
        reward = float(np.mean([rew[a] for a in self._agents]))
        return (self._joint(obs), reward, bool(term[self._agents[0]]),
                bool(trunc[self._agents[0]]), self._info(infos))

    def render(self):
        return self._par.render()

    def close(self) -> None:
        self._par.close()
