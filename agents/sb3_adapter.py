"""Stable-Baselines3 ``VecEnv`` over the batched simulator: B copies × N vehicles.

Every vehicle of every copy is one SB3 sub-environment, all sharing one policy (parameter
sharing, each vehicle acting on its own observation). Sub-environment ``i = b·N + n`` is
vehicle ``n`` of copy ``b``.

Spaces
    ``observation_space`` / ``action_space``: one vehicle's Box (``single_*`` of the wrapped
    env), e.g. the residual env's learner observation and the residual ``Box(-1, 1, (D,))``.

Step
    ``rewards`` (B·N,) float32 per vehicle; ``dones`` (B·N,) = terminated | truncated of the
    vehicle's copy (all vehicles of a copy end together). The wrapped env autoresets ended
    copies in the same call (SB3 semantics), so the returned observation is the new
    episode's first. ``infos`` is a list of B·N dicts, empty except where a copy ended:
    ``terminal_observation`` (the vehicle's last observation), ``TimeLimit.truncated`` (True
    only when the episode was cut by ``max_cycles``, not terminated) and ``episode``
    ``{"r": return, "l": length, "t": seconds since start}`` for SB3's episode logging.

Seeds
    ``seed(s)`` (what ``model.set_random_seed`` calls) gives sub-env ``i`` seed ``s + i``
    (SB3's convention); the next ``reset()`` seeds copy ``b`` with the seed of its first
    vehicle, ``s + b·N``, so copies are independent and reproducible. Without seeds copies
    continue their own random streams.

Works with any env following :class:`uuv_marl.vector.FormationVectorEnv`'s array interface
(``reset(seed) -> (obs, infos)``, ``step(actions (B, N, D))``, ``single_*_space``), e.g.
:class:`uuv_marl.residual.ResidualVectorEnv`.

The model files (.zip) and normalization statistics are read and written by
:mod:`uuv_marl.agents.sb3_files`.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn


class BatchedVecEnv(VecEnv):
    """The SB3 view of a batched env (see the module docstring).

    Args:
        env: a batched env with ``num_envs`` copies of ``n_agents`` vehicles.
    """

    render_mode = None

    def __init__(self, env: Any) -> None:
        self.env = env
        self.copies, self.n_agents = env.num_envs, env.n_agents
        super().__init__(self.copies * self.n_agents, env.single_observation_space,
                         env.single_action_space)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    def _flat(self, x: np.ndarray) -> np.ndarray:
        return x.reshape((self.num_envs,) + x.shape[2:])

    def _copy_seeds(self) -> list[int] | None:
        seeds = self._seeds[:: self.n_agents]
        if all(s is None for s in seeds):
            return None
        if any(s is None for s in seeds):
            raise ValueError("seeds: got some None and some integers; allowed: all or none")
        return [int(s) for s in seeds]  # type: ignore[arg-type]

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=self._copy_seeds())
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return self._flat(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.copies, self.n_agents, -1)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rewards, terminated, truncated, infos = self.env.step(self._actions)
        self._actions = None
        rew = self._flat(rewards).astype(np.float32)
        done_copy = terminated | truncated
        dones = np.repeat(done_copy, self.n_agents)
        self._returns += rew
        self._lengths += 1
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done_copy.any():
            final = self._flat(infos["final_observation"])
            trunc = np.repeat(truncated & ~terminated, self.n_agents)
            elapsed = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones):
                out[i] = {"terminal_observation": final[i],
                          "TimeLimit.truncated": bool(trunc[i]),
                          "episode": {"r": float(self._returns[i]), "l": int(self._lengths[i]),
                                      "t": elapsed}}
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
        return self._flat(obs), rew, dones, out

    def close(self) -> None:
        self.env.close()

    # ---------------------------------------------------------------- attribute access
    def _count(self, indices: VecEnvIndices) -> int:
        idx = self._get_indices(indices)
        return len(list(idx)) if isinstance(idx, Iterable) else 1

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute, once per requested sub-environment."""
        value = getattr(self, attr_name) if attr_name == "render_mode" else \
            getattr(self.env, attr_name)
        return [value] * self._count(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False] * self._count(indices)
