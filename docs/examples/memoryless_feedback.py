"""What a memoryless feedback can do with a from-scratch learner's authority: a reference.

A policy learned from scratch by the grid's MAPPO and IPPO (``configs/grid.yaml``) is an MLP of
the vehicle's current observation, with an authority of 4 m/s² per channel (``alpha = 4 /
tau_max``). It has no memory, so it cannot estimate the disturbance as the SMDO does. Is the
target "within 1.5× the paper law" reachable by such a policy at all? These factories give
one answer: the consensus law without observer and APF (the variant ``none``: a linear
feedback of the observation's leader and neighbour errors plus the leader's acceleration) with
gains c1, c2, its command clipped to the same authority. It needs no training::

    python scripts/benchmark.py --tasks PaperFormation3D --out docs/results/memoryless \\
        --policy uuv_marl.examples.memoryless_feedback:gains_1_2 \\
                 uuv_marl.examples.memoryless_feedback:gains_2_3 \\
                 uuv_marl.examples.memoryless_feedback:gains_4_4 \\
                 uuv_marl.examples.memoryless_feedback:gains_8_6 \\
                 uuv_marl.examples.memoryless_feedback:gains_16_8

Each factory is called with the task's Config and returns a batched policy (``reset``,
``act``) whose actions are in [-1, 1] of ``tau_max``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uuv_marl.agents.grid import config_alpha
from uuv_marl.baselines.controllers import make_policy
from uuv_marl.config import Config, load_config

#: the from-scratch learners' authority (m/s² per channel; configs/grid.yaml's mappo and ippo)
AUTHORITY = 4.0


class Clipped:
    """A batched policy with its actions clipped to ± ``alpha`` (a fraction of tau_max)."""

    estimate = None  # no observer: nothing to score as an estimate

    def __init__(self, policy: Any, alpha: float) -> None:
        self.policy, self.alpha = policy, float(alpha)

    def reset(self, batch: int, seed: Any = None, mask: Any = None) -> None:
        self.policy.reset(batch, seed=seed, mask=mask)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.policy.act(obs), -self.alpha, self.alpha)


def make(cfg: Config, c1: float, c2: float, authority: float = AUTHORITY) -> Clipped:
    """The variant ``none`` with gains c1 (position) and c2 (velocity), clipped to
    ``authority`` m/s² per channel (at most tau_max)."""
    law = make_policy(load_config(cfg, controller={"gains": {"c1": float(c1),
                                                             "c2": float(c2)}}), "none")
    return Clipped(law, config_alpha(cfg, authority))


def gains_1_2(cfg: Config) -> Clipped:
    """The paper's gains (c1 = 1, c2 = 2)."""
    return make(cfg, 1.0, 2.0)


def gains_2_3(cfg: Config) -> Clipped:
    return make(cfg, 2.0, 3.0)


def gains_4_4(cfg: Config) -> Clipped:
    return make(cfg, 4.0, 4.0)


def gains_8_6(cfg: Config) -> Clipped:
    return make(cfg, 8.0, 6.0)


def gains_16_8(cfg: Config) -> Clipped:
    return make(cfg, 16.0, 8.0)
