"""Closed loops compiled into one program: the simulator core and the paper's controllers.

``ClosedLoop(cfg, variants, batch, backend)`` runs B copies of the scenario under the pure
controller functions (:func:`uuv_marl.baselines.controllers.act`) and the pure simulator step
(:meth:`uuv_marl.core.Sim.env_step`), with same-step autoreset and the controller's observer
restarted where a copy reset (its ``fresh`` mask). With several variants, variant k drives
copies [k·E, (k+1)·E) as :class:`uuv_marl.baselines.controllers.StackedPolicy` does. On JAX the step
is one ``jax.jit`` program (``step``) and ``run(steps)`` either calls it per step or compiles
the whole rollout as one ``lax.scan`` (``scan=True``); on numpy and torch it runs eagerly.

The controller reads the observation in the public (B, N, obs_dim) layout; the core keeps
(N, obs_dim, B). The transposes happen inside the compiled program, where XLA fuses them.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

from uuv_marl.baselines.controllers import ControllerParams, act, controller_params, init_state
from uuv_marl.config import Config
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.fleet import SeedLike, seed_sequences
from uuv_marl.streaming import Sample, Scorer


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
        neighbours: the simulator's pair search (:data:`uuv_marl.core.sim.NEIGHBOURS`:
            ``"search"``, the ``"all_pairs"`` reference, ``"cells"``; None: the config's
            choice, ``Sim``'s default).
    """

    def __init__(self, cfg: Config, variants: str | Sequence[str] = "smdo_apf",
                 batch: int = 1, backend_name: str = "numpy", dtype: str = "float64",
                 device: Any = None, shard: bool = False, neighbours: str | None = None) -> None:
        names = [variants] if isinstance(variants, str) else list(variants)
        if not names or batch % len(names):
            raise ValueError(f"batch: got {batch}; allowed: a multiple of the {len(names)} "
                             "variants")
        self.xp = xp = namespace(backend_name)
        self.backend = backend_name
        with backend.x64(xp):
            self.sim = Sim(cfg, xp, getattr(xp, dtype), device, neighbours)
        self.batch, self.block, self.shard = batch, batch // len(names), shard
        self.params: list[ControllerParams] = [controller_params(cfg, v, self.sim.layout)
                                               for v in names]
        self._step = self._make_step()

    def public(self, obs: Any) -> Any:
        """The core's batch-last observation (N, F, B) in the controllers' (B, N, F) layout."""
        return self.xp.permute_dims(obs, (2, 0, 1))

    def control(self, cstates: tuple[Any, ...], obs: Any, fresh: Any
             ) -> tuple[tuple, Any, Any]:
        """Every variant on its block of copies: new controller states, actions and the
        observers' disturbance estimates, both (N, D, B)."""
        xp, e = self.xp, self.block
        pub = self.public(obs)
        new, actions, estimates = [], [], []
        for k, params in enumerate(self.params):
            cs, a, est = act(params, cstates[k], pub[k * e:(k + 1) * e],
                             fresh[k * e:(k + 1) * e])
            new.append(cs)
            actions.append(a)
            estimates.append(est)

        def batch_last(parts: list[Any]) -> Any:
            return xp.permute_dims(parts[0] if len(parts) == 1 else xp.concat(parts, axis=0),
                                   (1, 2, 0))

        return tuple(new), batch_last(actions), batch_last(estimates)

    def _make_step(self) -> Any:
        sim = self.sim

        def step(carry: tuple[Any, ...]) -> tuple[Any, ...]:
            state, obs, cstates, fresh = carry
            cstates, action, _ = self.control(cstates, obs, fresh)
            out = sim.env_step(state, action, final_obs=False)
            return out.state, out.obs, cstates, out.done

        if backend.is_jax(self.xp):
            import jax
            return jax.jit(step, donate_argnums=(0,))
        return step

    def start(self, keys: Any, offsets: Any = None) -> tuple[Any, ...]:
        """The initial carry of the copies keyed by ``keys`` ((B,) int64,
        :func:`uuv_marl.core.initial_keys`): pure, so a caller may ``jax.jit`` it (the same
        values as eagerly, and seconds faster at large B). ``offsets`` (B,) int64: the step
        each copy's first episode starts at (its clock ``t`` and step count set to it, so it
        ends ``max_cycles - offset`` steps later); None: 0."""
        xp, e = self.xp, self.block
        state = self.sim.init(keys)
        if offsets is not None:
            state = state._replace(steps=offsets,
                                   t=xp.astype(offsets, self.sim.dtype) * self.sim.dt)
        obs = self.sim.observe_state(state)
        pub = self.public(obs)
        cstates = tuple(init_state(p, pub[k * e:(k + 1) * e]) for k, p in enumerate(self.params))
        fresh = xp.ones((self.batch,), dtype=xp.bool, device=self.sim.device)
        return state, obs, cstates, fresh

    def reset(self, seed: SeedLike = 0) -> tuple[Any, ...]:
        """The initial carry (state, obs, controller states, fresh) for ``seed`` (an int or
        one per copy, as :meth:`uuv_marl.fleet.Fleet.reset` takes it)."""
        xp = self.xp
        with backend.x64(xp):
            state, obs, cstates, fresh = self.start(initial_keys(seed_sequences(seed,
                                                                                self.batch)))
            if self.shard:  # the core is batch-last, the controllers batch-first
                b = self.batch
                return (backend.shard_copies(state, b), backend.shard_copies(obs, b),
                        backend.shard_copies(cstates, b, 0), backend.shard_copies(fresh, b))
            return backend.commit(xp, (state, obs, cstates, fresh), self.sim.device)

    def score(self, seed: SeedLike, scorer: Scorer, progress: Any = None
              ) -> list[dict[str, np.ndarray]]:
        """Run ``scorer.n_samples - 1`` steps without autoreset, streaming every sample into
        ``scorer`` (:mod:`uuv_marl.streaming`): the scores of
        :func:`uuv_marl.baselines.rollout.rollout` + :func:`uuv_marl.metrics.summarize` without
        recording a series. Returns one dict of (batch / len(variants),) scores per variant, in
        order (``estimation_rms`` for the variants with an observer). ``progress``: a tqdm-like bar
        updated once per sample."""
        sample = self._sampler(scorer)
        xp, e, b = self.xp, self.block, self.batch
        with backend.x64(xp):
            state, obs, cstates, fresh = self.reset(seed)
            der = self.sim.derive(state)
            acc = scorer.init(Sample(der.e_p, der.e_v, der.e_p, der.e_p, der.e_p, der.dist,
                                     der.contact, der.obst_distance))
            carry, stale = backend.commit(xp, ((state, der, cstates, acc),
                                               xp.zeros((b,), dtype=xp.bool,
                                                        device=self.sim.device)))
            for k in range(scorer.n_samples):
                carry = sample[k < scorer.n_samples - 1](carry, fresh if k == 0 else stale)
                if progress is not None:
                    progress.update(1)
            scores = scorer.result(carry[3])
        return [{key: v[i * e:(i + 1) * e] for key, v in scores.items()
                 if key != "estimation_rms" or p.observer is not None}
                for i, p in enumerate(self.params)]

    def _sampler(self, scorer: Scorer) -> dict[bool, Any]:
        """The scoring step, without (False) and with (True) the advance to the next state;
        jitted on JAX."""
        sim = self.sim

        def sample(carry: tuple[Any, ...], fresh: Any, advance: bool) -> tuple[Any, ...]:
            state, der, cstates, acc = carry
            cstates, action, estimate = self.control(cstates, sim.observe(state, der), fresh)
            tau = sim.scale_action(action)
            acc = scorer.update(acc, Sample(der.e_p, der.e_v, tau, sim.scored_disturbance(state),
                                            estimate, der.dist, der.contact, der.obst_distance),
                                sim.terminated(state))
            if advance:
                state, der = sim.step_derive(state, tau)
            return state, der, cstates, acc

        fns = {adv: functools.partial(sample, advance=adv) for adv in (False, True)}
        if backend.is_jax(self.xp):
            import jax
            return {adv: jax.jit(f) for adv, f in fns.items()}
        return fns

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
