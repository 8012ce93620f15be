"""What a trained residual earns in its own training env, against its base law alone.

The held-out scores say whether a residual beats its law; this says where a loss comes from.
:func:`decision_rewards` runs the run's training env (:class:`~uuv_marl.agents.jax_env.
ResidualJaxEnv`: the run's scenario, base law, α, action repeat and dtype) for one horizon on
``copies`` fresh copies, once with the zero residual (the law alone) and once with the trained
policy's mean action, optionally each also with the policy's Gaussian exploration noise (its
``log_std``), and returns the mean reward per vehicle decision of each. If the trained policy
earns less than the zero residual there, the optimizer made the policy worse on the very
objective it maximizes (not a mismatch between the training and evaluation envs).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uuv_marl.agents.config import TrainConfig
from uuv_marl.agents.jax_env import ResidualJaxEnv
from uuv_marl.agents.jax_policy import NumpyPolicy
from uuv_marl.core import backend

#: the policies compared, in order ("+noise": with the trained policy's exploration noise)
POLICIES = ("zero", "trained", "zero+noise", "trained+noise")


def decision_rewards(cfg: TrainConfig, policy: NumpyPolicy, copies: int = 64, seed: int = 0,
                     noise: bool = True) -> dict[str, float]:
    """Mean reward per vehicle decision over one horizon of ``copies`` copies (reset with
    ``seed``, the same starts for every policy) of ``cfg``'s training env, for each of
    :data:`POLICIES` (without the ``+noise`` ones unless ``noise``). The noise draws come
    from ``numpy.random.default_rng(seed)``, the same for both policies."""
    import jax
    import jax.numpy as jnp

    r = cfg.residual
    scenario = cfg.env_scenario()
    env = ResidualJaxEnv(scenario, r.variant, r.alpha, r.augment, r.action_repeat, copies,
                         cfg.jax.dtype, central=False)
    decisions = -(-scenario.max_cycles // r.action_repeat)
    std = np.exp(policy.params["log_std"]).astype(np.float32)
    out: dict[str, float] = {}
    with backend.x64(env.xp):
        decide = jax.jit(env.decide)
        for name in POLICIES if noise else POLICIES[:2]:
            rng = np.random.default_rng(seed)
            carry, total = env.reset(seed), 0.0
            for _ in range(decisions):
                obs = np.asarray(env.observe(carry))  # (B, N, F')
                act = _mean(policy, obs) if name.startswith("trained") else \
                    np.zeros(obs.shape[:2] + (env.n_dof,), np.float32)
                if name.endswith("+noise"):
                    act = act + std * rng.standard_normal(act.shape).astype(np.float32)
                carry, d = decide(carry, jnp.asarray(act))
                total += float(jnp.mean(d.reward))
            out[name] = total / decisions
    return out


def _mean(policy: NumpyPolicy, obs: np.ndarray) -> Any:
    rows = obs.reshape(-1, obs.shape[-1])
    return policy.predict(rows)[0].reshape(obs.shape[:2] + (-1,)).astype(np.float32)


__all__ = ["POLICIES", "decision_rewards"]
