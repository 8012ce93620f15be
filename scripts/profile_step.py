#!/usr/bin/env python
"""Where a step's time goes: the parts of Fleet.step / observe / reward_terms, timed alone.

Usage: python scripts/profile_step.py [--config paper_3d] [--batch 8192] [--steps 50]
Prints ms per call of each part and its share of the vector env's step (see BENCHMARKS.md).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.vector import FormationVectorEnv


def per_call(fn, steps: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - start) / steps * 1e3


def run(argv: list[str] | None = None) -> int:
    p = ScriptParser(description=__doc__)
    p.add_argument("--config", default="paper_3d", help="bundled config name or YAML path")
    p.add_argument("--batch", type=int_option(1, 2**22), default=8192)
    p.add_argument("--steps", type=int_option(1, 10**6), default=50)
    args = p.parse_args(argv)
    vec = FormationVectorEnv(args.config, num_envs=args.batch, max_cycles=10**9)
    vec.reset(seed=0)
    f = vec.fleet
    act = np.random.default_rng(0).uniform(-1, 1, vec.action_space.shape)
    tau = f.scale_action(act)
    total = per_call(lambda: vec.step(act), args.steps)
    parts = {
        "physics (disturbance, exact step, errors, pair geometry)": lambda: f.apply(tau),
        "  of which pair geometry and errors (Sim.derive)": lambda: f.sim.derive(f.sim_state),
        "observation assembly": f.observe,
        "reward and info terms": f.reward_terms,
        "action checks": lambda: f.check_action(act),
    }
    print(f"{args.config}, B = {args.batch}: vector env step {total:.3f} ms")
    for name, fn in parts.items():
        ms = per_call(fn, args.steps)
        print(f"  {name:58s} {ms:8.3f} ms  {100 * ms / total:5.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(script_main(run))
