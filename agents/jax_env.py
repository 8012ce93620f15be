"""The residual env of :mod:`uuv_marl.residual` as pure JAX functions, for a compiled learner.

B copies of the scenario under the base controller (the compiled closed loop of
:class:`uuv_marl.baselines.compiled.ClosedLoop`) plus a learner's residual, with the semantics of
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

From scratch (``variant=None``) there is no law underneath: the base action is zero, so the
learner's action is the whole control (τ = α τ_max ⊙ clip(a, -1, 1)); no controller runs and
the augmented part (if asked for) is zeros. (The baselines' variant ``none`` is not zero: it
is the consensus law without observer and APF.)

Global state (``central=True``, for a centralized critic): :meth:`ResidualJaxEnv.
global_state` is the content of :meth:`uuv_marl.fleet.Fleet.state` (the PettingZoo env's
``state()``) for every copy, (B, 3·N·D + 2·D) float32 (p, v, τ of all vehicles, leader p
and v, clipped to the observation bounds), and each decision also returns it at the final
state of the copies that ended (``Decision.final_state``).

Everything is a pure function of an :class:`EnvCarry`; :meth:`ResidualJaxEnv.decide` traces
into ``jax.jit`` / ``lax.scan`` (run it, and :meth:`ResidualJaxEnv.reset`, with
``jax.enable_x64``: the counter-based random streams hash int64 keys).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from uuv_marl.agents.global_state import global_state, state_size
from uuv_marl.baselines.compiled import ClosedLoop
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
    copies that ended (equal to the next observation elsewhere); final_state (B, S) the same
    for the global state (``central`` envs; None otherwise)."""

    reward: Any
    terminated: Any
    truncated: Any
    done: Any
    final_obs: Any
    final_state: Any = None


class ResidualJaxEnv:
    """B copies of the residual env on JAX (module docstring).

    Args:
        cfg: the scenario the copies simulate.
        variant: the base controller (:data:`uuv_marl.baselines.controllers.VARIANTS`), or None for
            a zero base (learning from scratch).
        alpha: residual scale α (fraction of τ_max).
        augment: append base action and estimate to the learner observation.
        action_repeat: physics steps per decision k >= 1.
        batch: copies B.
        dtype: ``"float32"`` or ``"float64"`` (physics and controller).
        central: also track the global state of the copies that end (a centralized critic).
        stagger: spread the copies' first episodes over the horizon (``jax.stagger_starts``:
            copy b starts at step ⌊b T / B⌋ rounded down to a decision, :meth:`offsets`).
        team: every vehicle's reward is the fleet's mean reward (``algorithm.reward: team``).
    """

    def __init__(self, cfg: Config, variant: str | None, alpha: float, augment: bool,
                 action_repeat: int, batch: int, dtype: str = "float32",
                 central: bool = False, team: bool = False, stagger: bool = False) -> None:
        import jax.numpy as jnp

        # from scratch the loop only starts the copies: its controller ("none") never runs
        self.loop = ClosedLoop(cfg, "none" if variant is None else variant, batch, "jax", dtype)
        self.sim, self.xp = self.loop.sim, self.loop.xp
        self.from_scratch, self.central, self.team = variant is None, bool(central), bool(team)
        self.stagger = bool(stagger)
        self.alpha, self.augment, self.repeat = float(alpha), bool(augment), int(action_repeat)
        self.batch, self.n_agents, self.n_dof = batch, cfg.n_vehicles, cfg.n_dof
        # ResidualCore appends an estimate for every FormationController (zeros without an
        # observer, as ClosedLoop.control returns them): the same layout here; the zero base
        # (uuv_marl.baselines.controllers.ZeroPolicy) has none
        self.has_estimate = not self.from_scratch
        self.bound = float(cfg.observation.velocity_bound)
        extra = (self.n_dof * (1 + self.has_estimate)) if self.augment else 0
        self.obs_size = int(self.sim.layout.size) + extra
        self.state_size = state_size(self.n_agents, self.n_dof)
        self.jnp = jnp

    def control(self, cstates: Any, obs: Any, fresh: Any) -> tuple[Any, Any, Any]:
        """The base controller at ``obs`` (N, F, B): new controller states, action and
        estimate (N, D, B); zeros from scratch."""
        if not self.from_scratch:
            return self.loop.control(cstates, obs, fresh)
        zeros = self.jnp.zeros((self.n_agents, self.n_dof, self.batch), dtype=self.sim.dtype)
        return cstates, zeros, zeros

    def state_of(self, state: Any) -> Any:
        """(B, S) float32 global state of a core state (:func:`uuv_marl.agents.global_state.
        global_state`: the content of :meth:`uuv_marl.fleet.Fleet.state`)."""
        return global_state(self.sim, state)

    def global_state(self, carry: EnvCarry) -> Any:
        """The global state (B, S) float32 of the current copies."""
        return self.state_of(carry.state)

    def reset(self, seed: int) -> EnvCarry:
        """The copies' first episodes (copy i seeded by child i of SeedSequence(seed), as
        :meth:`uuv_marl.fleet.Fleet.reset`), the base controller run on them."""
        import jax

        xp = self.xp

        def start(keys: Any) -> EnvCarry:
            offsets = self.offsets() if self.stagger else None
            state, obs, cstates, fresh = self.loop.start(keys, offsets)
            cstates, base, est = self.control(cstates, obs, fresh)
            return EnvCarry(state, obs, cstates, base, est,
                            xp.zeros((len(COUNTS),), dtype=xp.int64))

        with backend.x64(xp):  # jitted: the same values as ClosedLoop.reset, seconds faster
            keys = initial_keys(seed_sequences(seed, self.batch))
            return backend.commit(xp, jax.jit(start)(keys))

    def offsets(self) -> Any:
        """(B,) int64 the step each copy's first episode starts at with ``stagger``:
        ⌊b T / B⌋ rounded down to a multiple of the action repeat (T = ``max_cycles``)."""
        xp, b, horizon = self.xp, self.batch, self.sim.cfg.max_cycles
        spread = xp.arange(b, dtype=xp.int64) * horizon // b
        return spread // self.repeat * self.repeat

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
        zeros_state = jnp.zeros((b, self.state_size), jnp.float32) if self.central else None

        def observe_last(state: Any) -> tuple[Any, Any]:
            return sim.observe_state(state), (self.state_of(state) if self.central else None)

        def physics(c: tuple[Any, ...], _: Any) -> tuple[tuple[Any, ...], None]:
            (env, active, reward, term, trunc, f_obs, f_base, f_est, f_state) = c
            held = jnp.where(active, res, 0.0)
            applied = jnp.clip(env.base + self.alpha * held, -1.0, 1.0)
            out = sim.env_step(env.state, applied, final_obs=False)
            reward = reward + jnp.where(active, out.reward, 0.0)
            ended = out.done & active
            last_obs, last_state = jax.lax.cond(jnp.any(out.done), observe_last,
                                                lambda _s: (zeros_obs, zeros_state),
                                                out.last_state)
            f_obs = jnp.where(ended, last_obs, f_obs)
            f_base = jnp.where(ended, env.base, f_base)
            f_est = jnp.where(ended, env.est, f_est)
            if self.central:
                f_state = jnp.where(ended[:, None], last_state, f_state)
            term = term | (out.terminated & active)
            trunc = trunc | (out.truncated & active)
            cstates, base, est = self.control(env.cstates, out.obs, out.done)
            step_counts = jnp.stack([jnp.sum(out.infos["collision_events"][0]).astype(jnp.int64),
                                     jnp.sum(out.done).astype(jnp.int64),
                                     jnp.asarray(b, dtype=jnp.int64)])
            env = EnvCarry(out.state, out.obs, cstates, base, est, env.counts + step_counts)
            active = active & ~out.done
            return (env, active, reward, term, trunc, f_obs, f_base, f_est, f_state), None

        init = (carry, ~false, jnp.zeros((self.n_agents, b), dtype=sim.dtype), false, false,
                zeros_obs, jnp.zeros_like(carry.base), jnp.zeros_like(carry.est), zeros_state)
        (env, _, reward, term, trunc, f_obs, f_base, f_est, f_state), _ = jax.lax.scan(
            physics, init, None, length=self.repeat)
        if self.team:  # (N, B): the fleet mean for every vehicle
            reward = jnp.broadcast_to(jnp.mean(reward, axis=0, keepdims=True), reward.shape)
        done = term | trunc
        nxt = self.observe(env)
        final = jnp.where(done[:, None, None], self.learner_obs(f_obs, f_base, f_est), nxt)
        final_state = (jnp.where(done[:, None], f_state, self.global_state(env))
                       if self.central else None)
        return env, Decision(jnp.transpose(reward), term, trunc, done, final, final_state)
