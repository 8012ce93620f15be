#!/usr/bin/env python
"""Where a step's time goes: the parts of Fleet.step / observe / reward_terms, timed alone.

Usage: python scripts/profile_step.py [--config paper_3d] [--batch 8192] [--steps 50]
                                      [--backend numpy|jax|torch] [--lean]
Prints ms per call of each part and its share of the vector env's step (see BENCHMARKS.md).
With ``--backend jax`` or ``torch`` it profiles the batch-last float32 vector env instead
(``--lean``: ``infos=False``): on JAX the XLA operations of the compiled step that take the
most time (``jax.profiler``), on torch the operators each part of the step dispatches (a
count, the same on any machine) and the step's time.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.vector import FormationVectorEnv

#: the XLA operations of the compiled step listed by --backend jax
TOP_OPS = 8


def per_call(fn, steps: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - start) / steps * 1e3


def _actions(vec: FormationVectorEnv) -> list:
    xp = vec.sim.xp
    rng = np.random.default_rng(0)
    return [xp.asarray(rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32))
            for _ in range(4)]


def profile_jax(vec: FormationVectorEnv, steps: int) -> None:
    """ms per step of the XLA operations of the compiled step that take the most time (and
    of the whole vector env step), from a ``jax.profiler`` trace of ``steps`` steps."""
    import collections
    import glob
    import gzip
    import json
    import tempfile

    import jax

    acts = _actions(vec)
    for k in range(10):
        last = vec.step(acts[k % 4])[0]
    jax.block_until_ready(last)
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp, create_perfetto_trace=True)
        for k in range(steps):
            last = vec.step(acts[k % 4])[0]
        jax.block_until_ready(last)
        jax.profiler.stop_trace()
        path = glob.glob(f"{tmp}/**/*.trace.json.gz", recursive=True)[0]
        with gzip.open(path) as fh:
            trace = json.load(fh)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    total: collections.Counter[str] = collections.Counter()
    for e in events:
        if e.get("ph") == "X":
            total[e["name"]] += e["dur"]
    step = next((v for k, v in total.items() if k.endswith(" step") and "vector.py" in k
                 and "FormationVectorEnv" not in k), None)
    xla = [(k, v) for k, v in total.most_common() if "fusion" in k or k.startswith(
        ("copy", "cond", "gather", "wrapped_", "concatenate"))]
    print(f"  vector env step (traced) {step / steps / 1e3:8.3f} ms" if step else "")
    for name, us in xla[:TOP_OPS]:
        print(f"  {name:40s} {us / steps / 1e3:8.3f} ms")
    print(f"  the largest fusion ({xla[0][0]}) computes: {fusion_content(vec, xla[0][0])}")


def fusion_content(vec: FormationVectorEnv, name: str) -> str:
    """What the fusion ``name`` of the compiled step evaluates: its shape and how many
    sine / cosine / gather operations its fused computation holds (each evaluated once per
    element it feeds: the leader's trigonometric terms inside the observation's
    concatenation are recomputed for every vehicle, slot and channel)."""
    import re

    from uuv_marl.core import backend as bk

    compiled = vec._compiled  # the jax/torch vector env's compiled step
    assert compiled is not None
    with bk.x64(compiled.xp):
        act = compiled.xp.zeros(vec.action_space.shape, dtype=compiled.sim.dtype)
        text = compiled._step.lower(compiled.state, act).compile().as_text()  # type: ignore
    head = re.search(rf"%{re.escape(name)} = (\S+) fusion\(.*calls=%([\w.]+)", text)
    if head is None:
        return "(not found in the compiled text)"
    body = re.search(rf"^%{re.escape(head.group(2))} .*?^}}", text, re.S | re.M)
    code = body.group(0) if body else ""
    counts = {op: len(re.findall(rf" {op}\(", code)) for op in ("sine", "cosine", "gather")}
    return f"{head.group(1)}, " + ", ".join(f"{v} {k}" for k, v in counts.items())


def profile_torch(vec: FormationVectorEnv, steps: int, lean: bool) -> None:
    """The aten operators each part of the batch-last torch step dispatches."""
    import collections

    from torch.utils._python_dispatch import TorchDispatchMode

    class Count(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.ops: collections.Counter[str] = collections.Counter()

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001
            self.ops[func.overloadpacket.__name__] += 1
            return func(*args, **(kwargs or {}))

    acts = _actions(vec)
    vec.step(acts[0])
    sim, state = vec.sim, vec.state
    der = sim.derive(state)
    parts = {
        "vector env step": lambda: vec.step(acts[1]),
        "  physics and derived quantities (Sim.step_derive)":
            lambda: sim.step_derive(state, sim.scale_action(acts[1])),
        "    of which Sim.derive": lambda: sim.derive(state),
        "  observation (Sim.observe)": lambda: sim.observe(state, der),
        "  reward and info terms (Sim.reward_terms)":
            lambda: sim.reward_terms(state, der, () if lean else None),
    }
    for name, fn in parts.items():
        with Count() as count:
            fn()
        print(f"  {name:58s} {sum(count.ops.values()):5d} operators")
    print(f"  vector env step {per_call(lambda: vec.step(acts[2]), steps):8.3f} ms")


def run(argv: list[str] | None = None) -> int:
    p = ScriptParser(description=__doc__)
    p.add_argument("--config", default="paper_3d", help="bundled config name or YAML path")
    p.add_argument("--batch", type=int_option(1, 2**22), default=8192)
    p.add_argument("--steps", type=int_option(1, 10**6), default=50)
    p.add_argument("--backend", choices=["numpy", "jax", "torch"], default="numpy",
                   help="jax/torch: profile the batch-last float32 vector env")
    p.add_argument("--lean", action="store_true", help="jax/torch: with infos=False")
    args = p.parse_args(argv)
    if args.backend != "numpy":
        vec = FormationVectorEnv(args.config, num_envs=args.batch, max_cycles=10**9,
                                 backend=args.backend, layout="batch_last",
                                 infos=not args.lean)
        vec.reset(seed=0)
        print(f"{args.config}, B = {args.batch}, {args.backend} batch-last float32"
              f"{', infos=False' if args.lean else ''}:")
        if args.backend == "jax":
            profile_jax(vec, args.steps)
        else:
            profile_torch(vec, args.steps, args.lean)
        return 0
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
