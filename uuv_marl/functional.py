"""A gymnax/JaxMARL-style functional view of the simulator core for JAX users.

One copy of the scenario as pure functions over an explicit state, which you ``jax.jit``,
``jax.vmap`` over keys and ``jax.lax.scan`` over time yourself::

    import jax
    jax.config.update("jax_enable_x64", True)   # the counter-based RNG hashes 64-bit integers
    env = FunctionalEnv("paper_3d")              # float32 by default
    obs, state = env.reset(jax.random.key(0))                      # obs (N, F)
    obs, state, reward, done, info = env.step(key, state, action)  # action (N, D) in [-1, 1]
    obs, state = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 1024))

Shapes are per copy (vmap adds the batch axis in front): observation (N, F) as
:class:`uuv_marl.obs.ObsLayout` lays it out, action (N, D) normalized in [-1, 1] (τ = τ_max ⊙
a, m/s^2), reward (N,), ``done`` () bool, ``info`` a dict of (N,) per-vehicle terms
(:data:`uuv_marl.core.sim.INFO_KEYS`) plus ``terminated`` and ``truncated`` (). A copy that
ends resets inside ``step`` (its next episode); ``info["final_obs"]`` is the observation
before that reset.

Non-finite actions: under ``jax.jit`` there is no host value to refuse, so a NaN or inf
entry acts as 0 (no thrust, :meth:`uuv_marl.core.Sim.scale_action`) and is reported:
``info["nonfinite_action"]`` (N,) int64 counts this step's NaN/inf entries per vehicle and
``info["nonfinite_actions"]`` () the copy's running total, kept in the state
(:mod:`uuv_marl.core.action_count`). The state is never poisoned.

Randomness: the copy's whole future is a function of the key given to ``reset`` (its starts,
currents and wave phases are counter-based draws of (copy key, episode, step),
:mod:`uuv_marl.core.rng`), so ``step``'s key is accepted for the gymnax signature and unused,
and a vmapped batch equals :class:`uuv_marl.core.Sim` run batched on the same copy keys.
``params``: the scenario is static (shapes, graph, kinds): the methods take ``params=None``
or the env's own config and refuse another one; build another env for another scenario.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from uuv_marl.config import Config, load_config
from uuv_marl.core import Sim, State, namespace
from uuv_marl.core.action_count import NONFINITE, add_count, count, with_count
from uuv_marl.core.backend import check_real_action
from uuv_marl.errors import abbreviate


class FunctionalEnv:
    """Pure ``reset(key, params)`` / ``step(key, state, action, params)`` of one copy of a
    scenario on JAX (see the module docstring).

    Args:
        config: a bundled config name, YAML path, mapping or :class:`Config`.
        dtype: ``"float32"`` (default) or ``"float64"`` for the state and outputs.
        **overrides: config overrides, as for :func:`uuv_marl.load_config`.
    """

    def __init__(self, config: str | Mapping[str, Any] | Config = "paper_3d",
                 dtype: str = "float32", **overrides: Any) -> None:
        if dtype not in ("float32", "float64"):
            raise ValueError(f"dtype: got {dtype!r}; allowed: 'float32' or 'float64'")
        self.cfg = load_config(config, **overrides)
        self._check(None)
        xp = namespace("jax")
        self.sim = Sim(self.cfg, xp, getattr(xp, dtype))
        self.xp = xp
        self.n_agents, self.n_dof = self.cfg.n_vehicles, self.cfg.n_dof
        self.obs_size = self.sim.layout.size

    @property
    def default_params(self) -> Config:
        """The scenario config (static: see the module docstring)."""
        return self.cfg

    def _check(self, params: Any) -> None:
        import jax
        if not jax.config.read("jax_enable_x64"):
            raise RuntimeError("FunctionalEnv needs 64-bit integers: call "
                               "jax.config.update('jax_enable_x64', True) first (the "
                               "counter-based random streams hash int64 keys and counters)")
        if params is not None and params is not self.cfg and params != self.cfg:
            raise ValueError("params: got another config; allowed: None or env.default_params "
                             "(the scenario is static: build a FunctionalEnv for it)")

    def copy_key(self, key: Any) -> Any:
        """The copy's int64 key (1,) from a JAX PRNG key (typed or raw uint32)."""
        import jax
        import jax.numpy as jnp
        bits = jax.random.bits(key, (1,), jnp.uint64)
        return jax.lax.bitcast_convert_type(bits, jnp.int64)

    def reset(self, key: Any, params: Any = None) -> tuple[Any, State]:
        """The first episode of the copy keyed by ``key``: (obs (N, F), state)."""
        self._check(params)
        state = with_count(self.xp, self.sim.init(self.copy_key(key)))
        return self.sim.observe_state(state)[..., 0], state

    def step(self, key: Any, state: State, action: Any, params: Any = None
             ) -> tuple[Any, State, Any, Any, dict[str, Any]]:
        """One step under ``action`` (N, D) in [-1, 1]: (obs, state, reward, done, info)."""
        self._check(params)
        xp = self.xp
        check_real_action(action)
        if not hasattr(action, "shape"):  # a list, a scalar, None: cast it, or say why not
            try:
                action = xp.asarray(action)
            except (TypeError, ValueError) as err:
                raise ValueError(f"action: got {abbreviate(action, 80)}; allowed: numbers of "
                                 f"shape ({self.n_agents}, {self.n_dof}) in [-1, 1]") from err
        if tuple(action.shape) != (self.n_agents, self.n_dof):
            raise ValueError(f"action: got shape {tuple(action.shape)}; allowed: "
                             f"({self.n_agents}, {self.n_dof}) in [-1, 1] (one copy; vmap for "
                             "more)")
        check_real_action(action)
        act = xp.astype(action, self.sim.dtype)[:, :, None]
        out = self.sim.env_step(state, act, final_obs=True)
        state = add_count(xp, out.state, out.nonfinite)
        info = {k: v[:, 0] for k, v in out.infos.items()}
        info.update(terminated=out.terminated[0], truncated=out.truncated[0],
                    final_obs=out.final_obs[..., 0], nonfinite_action=out.nonfinite[:, 0])
        info[NONFINITE] = count(state)[0]
        return out.obs[..., 0], state, out.reward[:, 0], out.done[0], info
