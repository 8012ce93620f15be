"""Training throughput (for scripts/bench.py): SB3 PPO through the batched adapter, and the
JAX trainer's compiled PPO iteration (env + learner in one program)."""

from __future__ import annotations

import time
from typing import Any

import torch

from uuv_marl.agents.config import load_train_config, with_overrides
from uuv_marl.agents.train import make_env, make_model


def ppo_steps_per_second(total_timesteps: int = 16384, config: str = "configs/residual_ppo.yaml",
                         copies: int = 16) -> dict[str, Any]:
    """Sub-env (vehicle) decisions per second of ``PPO.learn`` on the residual env.

    Uses the training YAML's hyperparameters; one torch thread, no TensorBoard, no evaluation.
    Each decision is ``action_repeat`` physics steps of the batched fleet with the baseline in
    the loop, so physics agent-steps/s = decisions/s × action_repeat.
    """
    cfg = with_overrides(load_train_config(config), algorithm={"copies": copies})
    torch.set_num_threads(1)
    env = make_env(cfg)
    model = make_model(cfg, env, tb_dir=None)
    start = time.perf_counter()
    model.learn(total_timesteps=total_timesteps)
    sec = time.perf_counter() - start
    repeat = cfg.residual.action_repeat
    return {"steps_per_s": total_timesteps / sec,
            "physics_agent_steps_per_s": total_timesteps * repeat / sec,
            "describe": f"{copies} copies × {env.num_envs // copies} vehicles, action_repeat "
                        f"{repeat}, {total_timesteps} decisions in {sec:.1f} s"}


def jax_ppo_steps_per_second(iterations: int = 5, config: str = "configs/residual_ppo_jax.yaml",
                             copies: int | None = None, devices: int = 1) -> dict[str, Any]:
    """Vehicle decisions per second of the JAX trainer's PPO iterations (env, base controller,
    rollout, GAE and update: :meth:`uuv_marl.agents.jax_ppo.PPO.iteration`), after the compiling
    first iteration; no evaluation, checkpoints or logging. physics agent-steps/s = decisions/s ×
    action_repeat, as for :func:`ppo_steps_per_second`. ``devices`` > 1 needs as many JAX
    devices in this process (``XLA_FLAGS=--xla_force_host_platform_device_count``)."""
    from uuv_marl.agents.jax_train import make_learner
    from uuv_marl.core import backend

    cfg = with_overrides(load_train_config(config), jax={"devices": devices})
    start = time.perf_counter()
    ppo = make_learner(cfg, copies)
    with backend.x64(ppo.env.xp):
        state = ppo.init()
        state, metrics = ppo.iteration(state)
        float(metrics["value_loss"])  # waits for the first (compiling) iteration
        first = time.perf_counter() - start
        t0 = time.perf_counter()
        for _ in range(iterations):
            state, metrics = ppo.iteration(state)
        float(metrics["value_loss"])
        sec = time.perf_counter() - t0
    steps, repeat = iterations * ppo.samples, cfg.residual.action_repeat
    a = cfg.algorithm
    return {"steps_per_s": steps / sec, "physics_agent_steps_per_s": steps * repeat / sec,
            "first_iteration_s": first,
            "describe": f"{ppo.env.batch} copies × {ppo.env.n_agents} vehicles, action_repeat "
                        f"{repeat}, n_steps {a.hyperparameters.get('n_steps')}, "
                        f"{cfg.jax.dtype}, {devices} device(s), {steps} decisions in "
                        f"{sec:.1f} s after a first iteration (compile) of {first:.1f} s"}
