"""Test helper: a controller wrapper that records what its observer sees."""

from __future__ import annotations

import numpy as np

from uuv_marl.baselines.controllers import FormationController


class Recorder:
    """Wraps a FormationController; records what its observer sees and its state after act."""

    def __init__(self, inner: FormationController) -> None:
        self.inner = inner
        self.v: list[np.ndarray] = []
        self.u: list[np.ndarray] = []
        self.used: list[np.ndarray] = []
        self.e_o: list[np.ndarray] = []
        self.cmd: list[np.ndarray] = []

    def reset(self, batch, seed=None, mask=None) -> None:
        self.inner.reset(batch, seed, mask)

    @property
    def estimate(self):
        return self.inner.estimate

    def act(self, obs):
        parts = self.inner.layout.split(np.asarray(obs, dtype=np.float64))
        self.v.append(parts.own_velocity.copy())
        self.u.append(parts.last_control.copy())
        action = self.inner.act(obs)
        self.cmd.append(self.inner.tau.copy())
        self.used.append(self.inner.state.used.copy() if self.inner.observer else 0 * action)
        if hasattr(self.inner.state, "e_o"):
            self.e_o.append(self.inner.state.e_o.copy())
        return action
