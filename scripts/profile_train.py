#!/usr/bin/env python
"""Where a JAX trainer iteration's time goes: rollout and update, and the parts of one physics
step, each compiled and timed alone (see BENCHMARKS.md, "JAX trainer: where the time goes").

Usage: python scripts/profile_train.py [--config configs/residual_ppo_jax.yaml]
       [--copies 256] [--repeats 3]

Prints ms per PPO iteration of the rollout (env, base controller, policy sampling) and of the
rest (GAE and the gradient steps), and ms per ``n_steps x action_repeat`` physics steps of the
simulator's parts under the base action: the disturbance draws, the whole step, the step with
observation and reward, and ``Sim.env_step``. The last block times the Box-Muller cosine of
those draws: XLA's float64 ``cos`` against :func:`uuv_marl.core.rng.cos_2pi`. Times are this
process's CPU time (all its threads), which other jobs on the machine disturb less than wall
time; compare rows of one run.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any

from uuv_marl.errors import ScriptParser, int_option, script_main


def per_call(fn: Callable[[Any], Any], arg: Any, repeats: int) -> float:
    """CPU ms (this process, all threads) per call of the jitted ``fn(arg)`` after a
    compiling call: less disturbed than wall time by other jobs on the machine."""
    import jax

    jax.block_until_ready(fn(arg))
    start = time.process_time()
    for _ in range(repeats):
        jax.block_until_ready(fn(arg))
    return (time.process_time() - start) / repeats * 1e3


def physics_parts(ppo: Any, steps: int) -> tuple[dict[str, Callable[[Any], Any]], Any]:
    """The simulator's parts over ``steps`` steps under the base action, as scans of state,
    and the simulator state they start from."""
    import jax

    sim, carry = ppo.env.sim, ppo.init().env
    tau = sim.scale_action(carry.base)

    def scan(body: Callable[[Any], tuple[Any, Any]]) -> Callable[[Any], Any]:
        return jax.jit(lambda s: jax.lax.scan(lambda st, _: body(st), s, None, length=steps))

    def draws(st: Any) -> tuple[Any, Any]:
        nodes, dist = sim.disturbance_nodes(st)
        return st._replace(dist=dist, steps=st.steps + 1), sum(x.sum() for x in nodes
                                                                if not isinstance(x, float))

    def step_obs_reward(st: Any) -> tuple[Any, Any]:
        last, der = sim.step_derive(st, tau)
        reward = sim.total_reward(sim.reward_terms(last, der))
        return last, sim.observe(last, der).sum() + reward.sum()

    return {
        "disturbance draws and nodes": scan(draws),
        "physics step (Sim.step)": scan(lambda st: (sim.step(st, tau), None)),
        "step + observation + reward": scan(step_obs_reward),
        "Sim.env_step (+ autoreset)": scan(
            lambda st: (sim.env_step(st, carry.base, final_obs=False).state, None)),
    }, carry.state


def run(argv: list[str] | None = None) -> int:
    p = ScriptParser(description=__doc__)
    p.add_argument("--config", default="configs/residual_ppo_jax.yaml",
                   help="training YAML with trainer: jax")
    p.add_argument("--copies", type=int_option(1, 2**16), default=None,
                   help="copies B (default: the config's algorithm.copies)")
    p.add_argument("--repeats", type=int_option(1, 1000), default=3)
    args = p.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from uuv_marl.agents.config import load_train_config
    from uuv_marl.agents.jax_train import make_learner
    from uuv_marl.core import backend, rng

    cfg = load_train_config(args.config)
    ppo = make_learner(cfg, args.copies)
    steps = ppo.s.n_steps * cfg.residual.action_repeat
    with backend.x64(ppo.env.xp):
        state = ppo.init()
        rollout = per_call(jax.jit(ppo._rollout), state, args.repeats)
        iteration = per_call(jax.jit(ppo._iteration), state, args.repeats)
        print(f"{args.config}: {ppo.env.batch} copies x {ppo.env.n_agents} vehicles, "
              f"{steps} physics steps per iteration")
        print(f"  PPO iteration (CPU ms)            {iteration:9.1f} ms")
        print(f"    rollout                         {rollout:9.1f} ms  "
              f"{100 * rollout / iteration:5.1f} %")
        print(f"    GAE + update                    {iteration - rollout:9.1f} ms  "
              f"{100 * (iteration - rollout) / iteration:5.1f} %")
        parts, sim_state = physics_parts(ppo, steps)
        print(f"  simulator parts, CPU ms per {steps} steps:")
        for name, fn in parts.items():
            print(f"    {name:32s}{per_call(fn, sim_state, args.repeats):9.1f} ms")
        # the Gauss-Markov currents draw 4 normals per state element and step (GL nodes + end)
        size = 4 * sum(math.prod(d.shape) for d in sim_state.dist if d is not None)
        u = jax.random.uniform(jax.random.PRNGKey(0), (size,), jnp.float64)

        def cosines(fn: Callable[[Any], Any]) -> Callable[[Any], Any]:
            return jax.jit(lambda x: jax.lax.scan(
                lambda acc, i: (acc + fn(x * (1.0 - 1e-9 * i)).sum(), None), 0.0,
                jnp.arange(steps, dtype=jnp.float64))[0])

        libm = per_call(cosines(lambda x: jnp.cos((2.0 * math.pi) * x)), u, args.repeats)
        poly = per_call(cosines(lambda x: rng.cos_2pi(jnp, x)), u, args.repeats)
        print(f"  Box-Muller cosine, {size} float64 a step, CPU ms per {steps} steps:")
        print(f"    XLA cos                         {libm:9.1f} ms")
        print(f"    rng.cos_2pi                     {poly:9.1f} ms  ({libm / poly:.1f}x faster)")
    return 0


if __name__ == "__main__":
    sys.exit(script_main(run))
