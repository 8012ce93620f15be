"""Closed loops compiled into one program: the simulator core and the paper's controllers.

``ClosedLoop(cfg, variants, batch, backend)`` runs B copies of the scenario under the pure
controller functions (:func:`baselines.controllers.act`) and the pure simulator step
(:meth:`uuv_marl.core.Sim.env_step`), with same-step autoreset and the controller's observer
restarted where a copy reset (its ``fresh`` mask). With several variants, variant k drives
copies [k·E, (k+1)·E) as :class:`baselines.controllers.StackedPolicy` does. On JAX the step
is one ``jax.jit`` program (``step``) and ``run(steps)`` either calls it per step or compiles
the whole rollout as one ``lax.scan`` (``scan=True``); on numpy and torch it runs eagerly.

The controller reads the observation in the public (B, N, obs_dim) layout; the core keeps
(N, obs_dim, B). The transposes happen inside the compiled program, where XLA fuses them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.controllers import ControllerParams, act, controller_params, init_state
from uuv_marl.config import Config
from uuv_marl.core import Sim, backend, initial_keys, namespace


class ClosedLoop:
    """B copies of ``cfg`` under the given controller variants (see the module docstring).

    Args:
        cfg: the scenario config.
        variants: one variant name or a list (each drives batch / len(variants) copies).
        batch: number of copies B (a multiple of the number of variants).
        backend: ``"numpy"``, ``"jax"`` or ``"torch"``.
        dtype: ``"float64"`` (default) or ``"float32"``.
        device: torch/JAX device.
        shard: JAX: spread the copies over all local JAX devices
            (:func:`uuv_marl.core.backend.shard_copies`).
    """

    def __init__(self, cfg: Config, variants: str | Sequence[str] = "smdo_apf",
                 batch: int = 1, backend_name: str = "numpy", dtype: str = "float64",
                 device: Any = None, shard: bool = False) -> None:
        names = [variants] if isinstance(variants, str) else list(variants)
        if not names or batch % len(names):
            raise ValueError(f"batch: got {batch}; allowed: a multiple of the {len(names)} "
                             "variants")
        self.xp = xp = namespace(backend_name)
        self.backend = backend_name
        with backend.x64(xp):
            self.sim = Sim(cfg, xp, getattr(xp, dtype), device)
        self.batch, self.block, self.shard = batch, batch // len(names), shard
        self.params: list[ControllerParams] = [controller_params(cfg, v, self.sim.layout)
                                               for v in names]
        self._step = self._make_step()

    def _public(self, obs: Any) -> Any:
        return self.xp.permute_dims(obs, (2, 0, 1))  # (N, F, B) -> (B, N, F)

    def _act(self, cstates: tuple[Any, ...], obs: Any, fresh: Any) -> tuple[tuple, Any]:
        """Every variant on its block of copies: new controller states, actions (N, D, B)."""
        xp, e = self.xp, self.block
        pub = self._public(obs)
        new, actions = [], []
        for k, params in enumerate(self.params):
            cs, a, _ = act(params, cstates[k], pub[k * e:(k + 1) * e], fresh[k * e:(k + 1) * e])
            new.append(cs)
            actions.append(a)
        action = actions[0] if len(actions) == 1 else xp.concat(actions, axis=0)
        return tuple(new), xp.permute_dims(action, (1, 2, 0))

    def _make_step(self) -> Any:
        sim = self.sim

        def step(carry: tuple[Any, ...]) -> tuple[Any, ...]:
            state, obs, cstates, fresh = carry
            cstates, action = self._act(cstates, obs, fresh)
            out = sim.env_step(state, action, final_obs=False)
            return out.state, out.obs, cstates, out.done

        if backend.is_jax(self.xp):
            import jax
            return jax.jit(step, donate_argnums=(0,))
        return step

    def reset(self, seed: int = 0) -> tuple[Any, ...]:
        """The initial carry (state, obs, controller states, fresh) for seed ``seed``."""
        xp, e = self.xp, self.block
        with backend.x64(xp):
            state = self.sim.init(initial_keys(np.random.SeedSequence(seed).spawn(self.batch)))
            obs = self.sim.observe_state(state)
            pub = self._public(obs)
            cstates = tuple(init_state(p, pub[k * e:(k + 1) * e])
                            for k, p in enumerate(self.params))
            fresh = xp.ones((self.batch,), dtype=xp.bool, device=self.sim.device)
            if self.shard:  # the core is batch-last, the controllers batch-first
                b = self.batch
                return (backend.shard_copies(state, b), backend.shard_copies(obs, b),
                        backend.shard_copies(cstates, b, 0), backend.shard_copies(fresh, b))
            return state, obs, cstates, fresh

    def step(self, carry: tuple[Any, ...]) -> tuple[Any, ...]:
        """One closed-loop step of every copy (a jitted program on JAX)."""
        with backend.x64(self.xp):
            return self._step(carry)

    def run(self, carry: tuple[Any, ...], steps: int, scan: bool = False) -> tuple[Any, ...]:
        """``steps`` closed-loop steps; on JAX with ``scan`` one compiled ``lax.scan``."""
        if scan and backend.is_jax(self.xp):
            import jax
            step = self._step

            @jax.jit
            def loop(c: tuple[Any, ...]) -> tuple[Any, ...]:
                return jax.lax.scan(lambda cc, _: (step(cc), None), c, None, length=steps)[0]

            with backend.x64(self.xp):
                return loop(carry)
        for _ in range(steps):
            carry = self.step(carry)
        return carry
