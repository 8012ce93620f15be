"""The residual env of :mod:`uuv_marl.residual` as pure JAX functions, for a compiled learner.

B copies of the scenario under the base controller (the compiled closed loop of
:class:`baselines.compiled.ClosedLoop`) plus a learner's residual, with the semantics of
:class:`uuv_marl.residual.ResidualVectorEnv`:

- applied action ``clip(a_base + α·clip(a, -1, 1), -1, 1)``; the base controller runs after
  every physics step on the new observation (its observer restarted where a copy reset), so a
  zero residual reproduces the closed loop of the law bit for bit;
- a decision holds the residual for ``action_repeat`` physics steps; its reward (B, N) is the
  sum of the per-step rewards; a copy whose episode ends inside a decision is reset at once and
  runs the rest of it under the base controller alone, rewards not counted;
- the learner observation (B, N, F') float32 is the env observation followed (``augment``) by
  the base action (D, normalized) and the observer's estimate (D, m/s^2, clipped to
  ± ``observation.velocity_bound``); at an episode end the final observation carries the base
  action and estimate of the last step;
- training counts (collision events, episodes, physics steps), over every copy and step.

Everything is a pure function of an :class:`EnvCarry`; :meth:`ResidualJaxEnv.decide` traces
into ``jax.jit`` / ``lax.scan`` (run it, and :meth:`ResidualJaxEnv.reset`, with
``jax.enable_x64``: the counter-based random streams hash int64 keys).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from baselines.compiled import ClosedLoop
from uuv_marl.config import Config
from uuv_marl.core import backend, initial_keys
from uuv_marl.fleet import seed_sequences

#: indices of :attr:`EnvCarry.counts`, the names of ``ResidualVectorEnv.counts``
COUNTS = ("collision_events", "episodes", "physics_steps")


class EnvCarry(NamedTuple):
    """State of the B copies between decisions (a pytree).

    state: the core state (batch-last); obs (N, F, B) the current observation; cstates the
    controller states; base, est (N, D, B) the base controller's action and estimate at
    ``obs``; counts (3,) int64 (:data:`COUNTS`).
    """

    state: Any
    obs: Any
    cstates: Any
    base: Any
    est: Any
    counts: Any


class Decision(NamedTuple):
    """What one decision returns: reward (B, N) summed over the repeat; terminated, truncated,
    done (B,) bool; final_obs (B, N, F') the learner observation before the reset of the
    copies that ended (equal to the next observation elsewhere)."""

    reward: Any
    terminated: Any
    truncated: Any
    done: Any
    final_obs: Any


class ResidualJaxEnv:
    """B copies of the residual env on JAX (module docstring).

    Args:
        cfg: the scenario the copies simulate.
        variant: the base controller (:data:`baselines.controllers.VARIANTS`).
        alpha: residual scale α (fraction of τ_max).
        augment: append base action and estimate to the learner observation.
        action_repeat: physics steps per decision k >= 1.
        batch: copies B.
        dtype: ``"float32"`` or ``"float64"`` (physics and controller).
    """

    def __init__(self, cfg: Config, variant: str, alpha: float, augment: bool,
                 action_repeat: int, batch: int, dtype: str = "float32") -> None:
        import jax.numpy as jnp

        self.loop = ClosedLoop(cfg, variant, batch, "jax", dtype)
        self.sim, self.xp = self.loop.sim, self.loop.xp
        self.alpha, self.augment, self.repeat = float(alpha), bool(augment), int(action_repeat)
        self.batch, self.n_agents, self.n_dof = batch, cfg.n_vehicles, cfg.n_dof
        # ResidualCore appends an estimate for every FormationController (zeros without an
        # observer, as ClosedLoop.control returns them): the same layout here
        self.has_estimate = True
        self.bound = float(cfg.observation.velocity_bound)
        extra = (self.n_dof * (1 + self.has_estimate)) if self.augment else 0
        self.obs_size = int(self.sim.layout.size) + extra
        self.jnp = jnp

    def reset(self, seed: int) -> EnvCarry:
        """The copies' first episodes (copy i seeded by child i of SeedSequence(seed), as
        :meth:`uuv_marl.fleet.Fleet.reset`), the base controller run on them."""
        import jax

        xp = self.xp

        def start(keys: Any) -> EnvCarry:
            state, obs, cstates, fresh = self.loop.start(keys)
            cstates, base, est = self.loop.control(cstates, obs, fresh)
            return EnvCarry(state, obs, cstates, base, est,
                            xp.zeros((len(COUNTS),), dtype=xp.int64))

        with backend.x64(xp):  # jitted: the same values as ClosedLoop.reset, seconds faster
            keys = initial_keys(seed_sequences(seed, self.batch))
            return backend.commit(xp, jax.jit(start)(keys))

    def learner_obs(self, obs: Any, base: Any, est: Any) -> Any:
        """(B, N, F') float32 from batch-last obs (N, F, B), base and estimate (N, D, B)."""
        jnp = self.jnp
        parts = [obs]
        if self.augment:
            parts.append(base)
            if self.has_estimate:
                parts.append(jnp.clip(est, -self.bound, self.bound))
        joined = jnp.concatenate(parts, axis=1).astype(jnp.float32)
        return jnp.transpose(joined, (2, 0, 1))

    def observe(self, carry: EnvCarry) -> Any:
        """The learner observation of the current state (B, N, F')."""
        return self.learner_obs(carry.obs, carry.base, carry.est)

    def decide(self, carry: EnvCarry, residual: Any) -> tuple[EnvCarry, Decision]:
        """One decision under ``residual`` (B, N, D): ``action_repeat`` physics steps (pure;
        inside ``jax.jit`` with x64)."""
        import jax

        jnp, sim, b = self.jnp, self.sim, self.batch
        res = jnp.transpose(jnp.clip(residual, -1.0, 1.0), (1, 2, 0)).astype(sim.dtype)
        false = jnp.zeros((b,), dtype=bool)
        zeros_obs = jnp.zeros_like(carry.obs)

        def physics(c: tuple[Any, ...], _: Any) -> tuple[tuple[Any, ...], None]:
            (env, active, reward, term, trunc, f_obs, f_base, f_est) = c
            held = jnp.where(active, res, 0.0)
            applied = jnp.clip(env.base + self.alpha * held, -1.0, 1.0)
            out = sim.env_step(env.state, applied, final_obs=False)
            reward = reward + jnp.where(active, out.reward, 0.0)
            ended = out.done & active
            last_obs = jax.lax.cond(jnp.any(out.done), sim.observe_state,
                                    lambda _s: zeros_obs, out.last_state)
            f_obs = jnp.where(ended, last_obs, f_obs)
            f_base = jnp.where(ended, env.base, f_base)
            f_est = jnp.where(ended, env.est, f_est)
            term = term | (out.terminated & active)
            trunc = trunc | (out.truncated & active)
            cstates, base, est = self.loop.control(env.cstates, out.obs, out.done)
            step_counts = jnp.stack([jnp.sum(out.infos["collision_events"][0]).astype(jnp.int64),
                                     jnp.sum(out.done).astype(jnp.int64),
                                     jnp.asarray(b, dtype=jnp.int64)])
            env = EnvCarry(out.state, out.obs, cstates, base, est, env.counts + step_counts)
            active = active & ~out.done
            return (env, active, reward, term, trunc, f_obs, f_base, f_est), None

        init = (carry, ~false, jnp.zeros((self.n_agents, b), dtype=sim.dtype), false, false,
                zeros_obs, jnp.zeros_like(carry.base), jnp.zeros_like(carry.est))
        (env, _, reward, term, trunc, f_obs, f_base, f_est), _ = jax.lax.scan(
            physics, init, None, length=self.repeat)
        done = term | trunc
        nxt = self.observe(env)
        final = jnp.where(done[:, None, None], self.learner_obs(f_obs, f_base, f_est), nxt)
        return env, Decision(jnp.transpose(reward), term, trunc, done, final)
