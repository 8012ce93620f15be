#!/usr/bin/env python
"""Throughput benchmarks against peers measured in the same run (see BENCHMARKS.md).

Measures, on this machine, N = 4 vehicles, 3-D (paper_3d), pre-drawn random actions:
  1. the PettingZoo parallel env (B = 1) vs mpe2 simple_spread (N = 4, continuous);
  2. the numpy vector env at B in --batches, bare (1 thread and thread shards) and with the
     paper's controller (smdo_apf) in the loop, vs VMAS simple_spread on CPU at the same B;
  3. the core on every backend at B in --backend-batches: JAX (jit) and torch, float32 and
     float64, the public (B, N, ·) layout and the batch-last one an on-device learner reads,
     JAX sharded over one device per core; compile/warm-up time of the first call;
  4. closed loops: the core with the paper's controller (smdo_apf) in one compiled program,
     on the paper scenario and on the randomized one of eval_baseline.py --episodes, and
     with the safety filter after the law (smdo_apf+cbf: the filter's cost);
  5. peak memory of the numpy vector env, scaling with N, the default paper evaluation,
     training throughput: SB3 PPO through the batched adapter and the JAX trainer's compiled
     PPO iteration (configs/residual_ppo.yaml / residual_ppo_jax.yaml, both on the challenge);
  6. optionally (--legacy PATH) the vector env of an older checkout, same timing code;
  7. the lean step (``infos=False``) against the full one and the --legacy checkout's, on
     the batch-last path of numpy (the core), JAX and torch, in turns (section "lean").

Every rate is the median of --repeats timed runs after a warm-up. A missing peer (mpe2, VMAS,
JAX, torch) is reported as missing, loudly, and recorded under "missing" in the JSON.

Usage: python scripts/bench.py [--quick] [--json PATH] [--skip-peers] [--skip-train]
                               [--device cuda] [--torch-compile] [--legacy PATH]
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

N_AGENTS = 4
SECTIONS = ("parallel", "numpy", "backends", "closed_loop", "filter", "scaling", "eval",
            "train", "lean")
MISSING: list[str] = []


def missing(what: str, why: str) -> None:
    """Record and print, loudly, a peer or backend that could not be measured."""
    line = f"{what}: {why}"
    MISSING.append(line)
    print(f"  !! NOT MEASURED — {line}", flush=True)


def timed(fn: Callable[[], None], steps: int, repeats: int,
          sync: Callable[[], None] = lambda: None) -> float:
    """Median seconds per call of fn over ``repeats`` runs of ``steps`` calls (after warm-up).

    ``sync`` waits for asynchronous backends (JAX, CUDA) at the end of each timed run.
    """
    for _ in range(max(1, steps // 10)):
        fn()
    sync()
    runs = []
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        sync()
        runs.append((time.perf_counter() - t0) / steps)
    return statistics.median(runs)


def steps_for(batch: int, quick: bool) -> int:
    budget = 2e5 if quick else 1e6  # vehicle-copies stepped per timed run
    return int(min(2000, max(10, budget / batch)))


def rate(batch: int, sec: float, n: int = N_AGENTS) -> dict[str, float]:
    return {"env_steps_per_s": batch / sec, "agent_steps_per_s": batch * n / sec,
            "ms_per_step": 1e3 * sec}


# ------------------------------------------------------------------ PettingZoo parallel env
def bench_pettingzoo(env: Any, low: float, quick: bool, repeats: int) -> dict[str, float]:
    """env-steps/s of a PettingZoo parallel env under pre-drawn uniform actions in [low, 1]."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(low, 1, env.action_space(a).shape).astype(np.float32)
             for a in env.possible_agents} for _ in range(64)]
    k = [0]

    def step() -> None:
        env.step(acts[k[0] % 64])
        k[0] += 1

    sec = timed(step, 500 if quick else 3000, repeats)
    return {"env_steps_per_s": 1 / sec, "agent_steps_per_s": len(env.possible_agents) / sec}


def bench_parallel(quick: bool, repeats: int) -> dict[str, float]:
    from uuv_marl import formation_v0

    env = formation_v0.parallel_env("paper_3d", max_cycles=10**9)
    return bench_pettingzoo(env, -1.0, quick, repeats)


def bench_mpe2(quick: bool, repeats: int) -> tuple[str, dict[str, float]] | None:
    """mpe2's simple_spread under either name (v3 until mpe2 1.1, v4 from 1.2)."""
    try:
        import mpe2
    except ImportError:
        missing("mpe2", "not installed (pip install -c constraints.txt -e '.[bench]')")
        return None
    import importlib
    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            mod = importlib.import_module(f"mpe2.{name}")
        except ImportError:
            continue
        env = mod.parallel_env(N=N_AGENTS, continuous_actions=True, max_cycles=10**9)
        # mpe2's continuous actions are in [0, 1]
        return f"mpe2 {name} ({mpe2.__version__})", bench_pettingzoo(env, 0.0, quick, repeats)
    missing("mpe2", f"version {mpe2.__version__} has neither simple_spread_v3 nor v4")
    return None


# ------------------------------------------------------------------ numpy vector env
def bench_vector(batch: int, quick: bool, repeats: int, controller: bool,
                 n_vehicles: int = N_AGENTS, config: str = "paper_3d",
                 threads: int = 1) -> dict[str, float]:
    from uuv_marl.vector import FormationVectorEnv

    default = n_vehicles == N_AGENTS and config == "paper_3d"
    over: dict[str, Any] = {} if default else {"n_vehicles": n_vehicles}
    vec = FormationVectorEnv(config, num_envs=batch, max_cycles=10**9, threads=threads, **over)
    obs, _ = vec.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (4, batch, n_vehicles, vec.cfg.n_dof)).astype(np.float32)
    k = [0]
    if controller:
        from uuv_marl.baselines.controllers import FormationController

        policy = FormationController(vec.cfg, "smdo_apf")
        policy.reset(batch)
        state = {"obs": obs}

        def step() -> None:
            state["obs"] = vec.step(policy.act(state["obs"]))[0]
    else:
        def step() -> None:
            vec.step(acts[k[0] % 4])
            k[0] += 1

    sec = timed(step, steps_for(batch * n_vehicles // N_AGENTS, quick), repeats)
    vec.close()
    return rate(batch, sec, n_vehicles)


def peak_memory(batch: int) -> float:
    """Peak traced bytes (MiB) of building, resetting and stepping a B-copy vector env."""
    from uuv_marl.vector import FormationVectorEnv

    gc.collect()
    tracemalloc.start()
    vec = FormationVectorEnv("paper_3d", num_envs=batch, max_cycles=10**9)
    vec.reset(seed=0)
    act = np.zeros((batch, N_AGENTS, 5), dtype=np.float32)
    for _ in range(3):
        vec.step(act)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del vec
    return peak / 2**20


def bench_vmas(batch: int, quick: bool, repeats: int, device: str) -> dict[str, float] | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    env = vmas.make_env("simple_spread", num_envs=batch, device=device,
                        continuous_actions=True, n_agents=N_AGENTS, max_steps=None, seed=0)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [[(torch.rand(batch, 2, generator=gen) * 2 - 1).to(device)
             for _ in range(N_AGENTS)] for _ in range(4)]
    k = [0]

    def step() -> None:
        with torch.no_grad():
            env.step(acts[k[0] % 4])
        k[0] += 1

    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    return rate(batch, timed(step, steps_for(batch, quick), repeats, sync))


# ------------------------------------------------------------------ core backends
def _sync_for(name: str) -> Callable[[Any], None]:
    if name == "jax":
        import jax
        return jax.block_until_ready
    import torch
    return lambda _: torch.cuda.synchronize() if torch.cuda.is_available() else None


def bench_backend(name: str, batch: int, dtype: str, layout: str, quick: bool, repeats: int,
                  device: str, shard: bool = False, compile: bool = False,
                  infos: bool | None = None) -> dict[str, Any]:
    """The vector env on backend ``name``: agent-steps/s and the first (compiling) call;
    ``infos`` (None: the env's default, which an older checkout without the option also
    runs): ``FormationVectorEnv(infos=...)``, False the lean step."""
    from uuv_marl.core import namespace
    from uuv_marl.vector import FormationVectorEnv

    xp = namespace(name)
    dev = None
    if device == "cuda":
        if name == "jax":
            import jax
            dev = jax.devices("gpu")[0]
        else:
            dev = "cuda"
    lean: dict[str, Any] = {} if infos is None else {"infos": infos}
    env = FormationVectorEnv("paper_3d", num_envs=batch, max_cycles=10**9, backend=name,
                             dtype=dtype, layout=layout, device=dev, shard=shard,
                             compile=compile, **lean)
    env.reset(seed=0)
    shape = env.action_space.shape
    rng = np.random.default_rng(0)
    acts = [xp.asarray(rng.uniform(-1, 1, shape).astype(dtype)) for _ in range(4)]
    if dev is not None and name == "torch":
        acts = [a.to(dev) for a in acts]
    sync = _sync_for(name)
    t0 = time.perf_counter()
    sync(env.step(acts[0])[0])
    first = time.perf_counter() - t0
    k = [0]
    last: list[Any] = [None]

    def step() -> None:
        last[0] = env.step(acts[k[0] % 4])[0]
        k[0] += 1

    sec = timed(step, steps_for(batch, quick), repeats, lambda: sync(last[0]))
    env.close()
    return {**rate(batch, sec), "first_call_s": first}


def bench_closed_loop(name: str, batch: int, dtype: str, quick: bool, repeats: int,
                      scan: bool = False, randomized: bool = False,
                      variant: str = "smdo_apf") -> dict[str, Any]:
    """The core + smdo_apf in one program (uuv_marl.baselines.compiled.ClosedLoop); ``randomized``:
    the scenario of ``eval_baseline.py --episodes`` (start noise and an extra per-vehicle
    Gauss-Markov current: four counter-based normals per channel and step)."""
    from uuv_marl.baselines.compiled import ClosedLoop
    from uuv_marl.baselines.evaluation import EvalSettings, scenario
    from uuv_marl.config import load_config

    cfg = load_config("paper_3d", max_cycles=10**9)
    if randomized:
        cfg = scenario(cfg, EvalSettings(episodes=2))
    if variant.endswith("+cbf"):  # the safety filter reads the relative velocities
        cfg = load_config(cfg, observation={"relative_velocity": True})
    loop = ClosedLoop(cfg, variant, batch, name, dtype)
    carry = [loop.reset(0)]
    sync = _sync_for(name) if name != "numpy" else (lambda _: None)
    t0 = time.perf_counter()
    carry[0] = loop.step(carry[0])
    sync(carry[0])
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    carry[0] = loop.step(carry[0])  # a second compilation would show here
    sync(carry[0])
    second = time.perf_counter() - t0
    if scan:
        steps = steps_for(batch, quick)
        t0 = time.perf_counter()
        carry[0] = loop.run(carry[0], steps, scan=True)  # compiles the scan
        sync(carry[0])
        first = time.perf_counter() - t0
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            carry[0] = loop.run(carry[0], steps, scan=True)
            sync(carry[0])
            runs.append((time.perf_counter() - t0) / steps)
        return {**rate(batch, statistics.median(runs)), "first_call_s": first,
                "second_call_s": second}

    def step() -> None:
        carry[0] = loop.step(carry[0])

    sec = timed(step, steps_for(batch, quick), repeats, lambda: sync(carry[0]))
    return {**rate(batch, sec), "first_call_s": first, "second_call_s": second}


#: the vehicles of every row of the neighbour-search scaling table (B = this // N copies)
SCALING_VEHICLES = 65536


#: vehicles per cell of the scaling rows' cell list (their sparse random starts: a full cell
#: is reported in the rows, ``overflow``)
CELL_CAPACITY = 4


def cells_apply(n: int) -> bool:
    """Whether the cell list runs at ``n`` vehicles in the scaling rows (capped slots)."""
    return min(8, n - 1) < n - 1


def scaling_config(n: int, variant: str | None = None) -> Any:
    """formation_3d with ``n`` vehicles (ring graph, ring offsets), K = min(8, N - 1)
    neighbour slots, random starts spread 8 (N/4)^(2/3) m around the slots (the expected
    number of pairs closer than min_separation then stays that of N = 4, so the reset's
    redraws succeed at any N); with the relative velocities the safety filter reads when
    ``variant`` ends with +cbf; where K < N - 1, a cell capacity of CELL_CAPACITY (the cell
    list's mode, ``Sim(neighbours="cells")``; the other modes ignore it)."""
    from uuv_marl.config import load_config

    obs: dict[str, Any] = {"max_neighbors": min(8, n - 1)}
    if min(8, n - 1) < n - 1:
        obs["cell_capacity"] = CELL_CAPACITY
    if variant is not None and variant.endswith("+cbf"):
        obs["relative_velocity"] = True
    return load_config("formation_3d", n_vehicles=n, max_cycles=10**9, observation=obs,
                       initial={"spread": 8.0 * (n / 4) ** (2 / 3)})


def _scaling_stepper(name: str, cfg: Any, b: int, mode: str, variant: str | None
                     ) -> tuple[Callable[[], None], Callable[[], None], Callable[[], int]]:
    """(step, wait, overflow) of one copy of the scaling run: the core's env_step under
    random actions (jitted on JAX), or with ``variant`` the closed loop, with pair search
    ``mode``; overflow() the vehicles a full cell leaves out in the current state (cells)."""
    from uuv_marl.core import Sim, backend, initial_keys, namespace

    xp = namespace(name)
    sync = _sync_for(name) if name != "numpy" else (lambda _: None)
    carry: list[Any] = []
    if variant is not None:
        from uuv_marl.baselines.compiled import ClosedLoop

        loop = ClosedLoop(cfg, variant, b, name, "float64", neighbours=mode)
        carry.append(loop.reset(0))
        sim = loop.sim

        def state() -> Any:
            return carry[0][0]

        def step() -> None:
            carry[0] = loop.step(carry[0])
    else:
        with backend.x64(xp):
            sim = Sim(cfg, xp, xp.float64, neighbours=mode)
            run = sim.env_step
            if backend.is_jax(xp):
                import jax
                run = jax.jit(run)
            acts = [xp.asarray(np.random.default_rng(k).uniform(-1, 1, (cfg.n_vehicles,
                                                                        cfg.n_dof, b)))
                    for k in range(2)]
            carry.append(sim.init(initial_keys(np.random.SeedSequence(0).spawn(b))))
        count = [0]

        def state() -> Any:
            return carry[0]

        def step() -> None:
            count[0] += 1
            with backend.x64(xp):
                carry[0] = run(carry[0], acts[count[0] % 2]).state

    def overflow() -> int:
        if mode != "cells":
            return 0
        with backend.x64(xp):
            return int(backend.to_numpy(sim.derive(state()).cells.overflow).sum())

    return step, lambda: sync(carry[0]), overflow


def bench_scaling(name: str, n: int, modes: list[str], quick: bool, repeats: int,
                  variant: str | None = None) -> dict[str, Any]:
    """One step of SCALING_VEHICLES vehicles (N = ``n``, B = SCALING_VEHICLES // n), float64,
    for each pair search in ``modes`` (``Sim(neighbours=...)``: "search", the "all_pairs"
    reference, the "cells" list; ``overflow``: the vehicles its full cells left out in the
    last state, summed over the copies): the core's ``env_step``, or with ``variant`` the
    closed loop (core + controller, e.g. smdo_apf+cbf: the law and the safety filter) in one
    program. The modes run in one process, their timed runs interleaved (A B A B ...), so a
    change of the machine's load hits both alike; each run lasts about 1 s (0.3 s quick),
    >= 2 steps."""
    b = SCALING_VEHICLES // n
    cfg = scaling_config(n, variant)
    runs: dict[str, tuple[Callable[[], None], Callable[[], None], Callable[[], int]]] = {}
    out: dict[str, Any] = {}
    warm = 0.0
    for mode in modes:
        step, wait, _ = runs[mode] = _scaling_stepper(name, cfg, b, mode, variant)
        t0 = time.perf_counter()
        step()
        wait()
        out[mode] = {"first_call_s": time.perf_counter() - t0}
        t0 = time.perf_counter()
        step()
        wait()
        warm = max(warm, time.perf_counter() - t0)
    steps = max(2, min(100, round((0.3 if quick else 1.0) / warm)))
    times: dict[str, list[float]] = {mode: [] for mode in modes}
    for _ in range(repeats):
        for mode, (step, wait, _) in runs.items():
            gc.collect()
            t0 = time.perf_counter()
            for _ in range(steps):
                step()
            wait()
            times[mode].append((time.perf_counter() - t0) / steps)
    for mode in modes:
        sec = statistics.median(times[mode])
        out[mode] |= {**rate(b, sec, n), "us_per_vehicle_step": 1e6 * sec / (b * n),
                      "min_us_per_vehicle_step": 1e6 * min(times[mode]) / (b * n),
                      "overflow": runs[mode][2]()}
    return out


def scaling_rows(args: Any) -> list[dict[str, Any]]:
    """The neighbour search against the all-pairs reference at an equal B·N, per backend."""
    names = [n for n in args.scaling_backends if n == "numpy" or _importable(n)]
    for name in sorted(set(args.scaling_backends) - set(names)):
        missing(f"backend {name} (scaling)", "not installed (extra 'jax' / 'rl')")
    print(f"\nScaling at an equal B·N = {SCALING_VEHICLES:,} vehicles (formation_3d, ring, K = "
          "min(8, N - 1) slots, float64): µs per vehicle-step, core env_step; all_pairs = "
          "the reference path, search = the neighbour search (Sim(neighbours=...)), timed "
          "interleaved in one process")
    print(f"  {'backend':>7} {'N':>5} {'B':>6} {'all_pairs':>10} {'search':>10} "
          f"{'cells':>10} {'speed-up':>8} {'search/N=4':>10} {'cells/N=4':>10}")
    rows: list[dict[str, Any]] = []
    for name in names:
        base: float | None = None
        for n in args.scaling_n:
            modes = ["all_pairs", "search"] if n <= args.scaling_reference_max else ["search"]
            if cells_apply(n):
                modes.append("cells")
            r = isolated("bench_scaling", name=name, n=n, modes=modes, quick=args.quick,
                         repeats=args.repeats)
            new = r["search"]["us_per_vehicle_step"]
            old = r["all_pairs"]["us_per_vehicle_step"] if "all_pairs" in r else None
            cell = r["cells"]["us_per_vehicle_step"] if "cells" in r else None
            base = new if base is None else base  # the first N's search: the peer of both
            rows.append({"backend": name, "n_vehicles": n, "batch": SCALING_VEHICLES // n,
                         **r})
            fastest = {m: f"{v['min_us_per_vehicle_step']:.3f}" for m, v in r.items()}
            print(f"  {name:>7} {n:>5} {SCALING_VEHICLES // n:>6} "
                  f"{f'{old:.3f}' if old else '—':>10} {new:>10.3f} "
                  f"{f'{cell:.3f}' if cell else '—':>10} "
                  f"{ratio(old, cell or new):>8} {new / base:>9.2f}x "
                  f"{f'{cell / base:.2f}x' if cell else '—':>10}   (fastest runs: {fastest}"
                  f"{'; cells overflow ' + str(r['cells']['overflow']) if cell else ''})",
                  flush=True)
    for variant in args.scaling_law:
        for name in names:
            for n in (4, max(args.scaling_n)):
                mode = "cells" if cells_apply(n) else "search"
                r = isolated("bench_scaling", name=name, n=n, modes=[mode],
                             quick=args.quick, repeats=args.repeats, variant=variant)[mode]
                rows.append({"backend": name, "n_vehicles": n, "variant": variant,
                             mode: r})
                print(f"  {name:>7} {n:>5} {SCALING_VEHICLES // n:>6} closed loop {variant}, "
                      f"{mode}: {r['us_per_vehicle_step']:.3f} µs per vehicle-step "
                      f"(first call {r['first_call_s']:.1f} s)", flush=True)
    return rows


#: the "crowded" start of the filter section: four vehicles on a 0.7 m square (every vehicle
#: has two neighbours within r_s = 0.8 m), each closing on the centre at 0.5 m/s, so every
#: vehicle's constraints are violated and the filter runs its full Dykstra iterations
CROWDED = {"positions": [[0.35, 0.35, 0, 0, 0], [-0.35, 0.35, 0, 0, 0], [-0.35, -0.35, 0, 0, 0],
                         [0.35, -0.35, 0, 0, 0]],
           "velocities": [[-0.35, -0.35, 0, 0, 0], [0.35, -0.35, 0, 0, 0],
                          [0.35, 0.35, 0, 0, 0], [-0.35, 0.35, 0, 0, 0]]}


def bench_stage(name: str, batch: int, dtype: str, quick: bool, repeats: int,
                crowded: bool) -> dict[str, Any]:
    """Seconds per call of the paper's law alone (``command`` of smdo_apf: consensus, SMDO,
    APF) and of the safety filter alone (``safety.apply`` on that command), on the same
    (B, N, obs) observations of paper_3d: at its start (no pair within r_s) or ``crowded``."""
    from uuv_marl.baselines import safety
    from uuv_marl.baselines.compiled import ClosedLoop
    from uuv_marl.baselines.controllers import command, init_state
    from uuv_marl.config import load_config

    over: dict[str, Any] = {"observation": {"relative_velocity": True}}
    if crowded:
        over["initial"] = CROWDED
    cfg = load_config("paper_3d", max_cycles=10**9, **over)
    loop = ClosedLoop(cfg, "smdo_apf+cbf", batch, name, dtype)
    _, obs, _, _ = loop.reset(0)
    obs = loop.public(obs)
    params = loop.params[0]
    safe = params.safety
    if safe is None:  # the +cbf variant always has them
        raise RuntimeError("smdo_apf+cbf: got no safety parameters")
    law = dataclasses.replace(params, safety=None)
    state = init_state(law, obs)

    def law_fn(o: Any) -> Any:
        return command(law, state, o)[1]

    def filter_fn(o: Any, tau: Any, est: Any) -> Any:
        return safety.apply(safe, params.layout.split(o), tau, est,
                            params.collision_radius, params.tau_max, params.n_spatial).tau

    if name == "jax":
        import jax
        law_fn, filter_fn = jax.jit(law_fn), jax.jit(filter_fn)
    tau = law_fn(obs)
    est = tau * 0
    sync = _sync_for(name) if name != "numpy" else (lambda _: None)
    last: list[Any] = [None]
    steps = steps_for(batch, quick)

    def run_law() -> None:
        last[0] = law_fn(obs)

    def run_filter() -> None:
        last[0] = filter_fn(obs, tau, est)

    out = {}
    for key, fn in (("law", run_law), ("filter", run_filter)):
        fn()
        sync(last[0])
        out[f"{key}_ms"] = 1e3 * timed(fn, steps, repeats, lambda: sync(last[0]))
    out["filter_over_law"] = out["filter_ms"] / out["law_ms"]
    return out


def filter_rows(args: Any) -> list[dict[str, Any]]:
    """The filter's cost against the law's own, per backend, at the --backend-batches."""
    names = ["numpy"] + [n for n in ("jax", "torch") if _importable(n)]
    print("\nSafety filter alone vs the paper's law alone (smdo_apf command), float32, ms per "
          "call\n  (start: no pair within r_s; crowded: every vehicle's constraints violated)")
    rows = []
    for b in args.backend_batches:
        for name in names:
            for crowded in (False, True):
                r = isolated("bench_stage", name=name, batch=b, dtype="float32",
                             quick=args.quick, repeats=args.repeats, crowded=crowded)
                rows.append({"batch": b, "backend": name, "crowded": crowded, **r})
                print(f"  {b:>6} {name:>6} {'crowded' if crowded else 'start':>8}  law "
                      f"{r['law_ms']:8.3f}  filter {r['filter_ms']:8.3f}  filter/law "
                      f"{r['filter_over_law']:.2f}x", flush=True)
    return rows


def _importable(name: str) -> bool:
    import importlib.util
    return importlib.util.find_spec(name) is not None


def backend_rows(args: Any) -> list[dict[str, Any]]:
    """Section 3 and 4: every backend and layout at the --backend-batches."""
    rows: list[dict[str, Any]] = []
    available = []
    for name in ("jax", "torch"):
        if _importable(name):
            available.append(name)
        else:
            missing(f"backend {name}", "not installed (extras 'jax' / 'rl')")
    shard_ok = "jax" in available and (os.cpu_count() or 1) > 1  # see isolated()
    plans: list[tuple[str, str, str, bool, bool]] = []  # backend, dtype, layout, shard, compile
    for name in available:
        for dtype in ("float32", "float64"):
            plans.append((name, dtype, "batch_first", False, False))
        plans.append((name, "float32", "batch_last", False, False))
    if shard_ok and args.device == "cpu":
        plans.append(("jax", "float32", "batch_last", True, False))
        plans.append(("jax", "float32", "batch_first", True, False))
    if args.torch_compile and "torch" in available:
        plans.append(("torch", "float32", "batch_last", False, True))
    print(f"\nCore on each backend ({args.device}), N = 4, 3-D, agent-steps/s (first call = "
          "compile + first step)")
    print(f"  {'B':>6} {'backend':>7} {'dtype':>8} {'layout':>12} {'shard':>5} "
          f"{'agent-steps/s':>14} {'first call':>10}")
    for b in args.backend_batches:
        for name, dtype, layout, shard, comp in plans:
            try:
                r = isolated("bench_backend", name=name, batch=b, dtype=dtype, layout=layout,
                             quick=args.quick, repeats=args.repeats, device=args.device,
                             shard=shard, compile=comp)
            except RuntimeError as err:  # a backend that cannot run here: say so, go on
                missing(f"{name} {dtype} {layout} B={b}", str(err))
                continue
            tag = name + ("+compile" if comp else "")
            rows.append({"batch": b, "backend": tag, "dtype": dtype, "layout": layout,
                         "shard": shard, **r})
            print(f"  {b:>6} {tag:>7} {dtype:>8} {layout:>12} {'yes' if shard else 'no':>5} "
                  f"{fmt(r['agent_steps_per_s']):>14} {r['first_call_s']:>9.2f}s", flush=True)
    return rows


def closed_loop_rows(args: Any) -> list[dict[str, Any]]:
    names = ["numpy"] + [n for n in ("jax", "torch") if _importable(n)]
    print("\nClosed loop: core + smdo_apf in one program (uuv_marl.baselines.compiled), "
          "agent-steps/s")
    rows = []
    cases = (("float64", False, False, "smdo_apf"), ("float32", False, False, "smdo_apf"),
             ("float32", True, False, "smdo_apf"), ("float32", False, True, "smdo_apf"),
             ("float32", False, False, "smdo_apf+cbf"))
    for b in args.backend_batches:
        for name in names:
            for dtype, scan, randomized, variant in cases:
                if name != "jax" and scan:
                    continue
                r = isolated("bench_closed_loop", name=name, batch=b, dtype=dtype,
                             quick=args.quick, repeats=args.repeats, scan=scan,
                             randomized=randomized, variant=variant)
                rows.append({"batch": b, "backend": name, "dtype": dtype, "scan": scan,
                             "randomized": randomized, "variant": variant, **r})
                kind = ("lax.scan" if scan else "step, randomized" if randomized else
                        "step, +cbf filter" if variant.endswith("+cbf") else "step")
                print(f"  {b:>6} {name:>6} {dtype:>8} {kind:>16} "
                      f"{fmt(r['agent_steps_per_s']):>10}   first call "
                      f"{r['first_call_s']:.2f}s, second {r['second_call_s']:.3f}s", flush=True)
    return rows


def bench_core_numpy(batch: int, quick: bool, repeats: int,
                     infos: bool | None = None) -> dict[str, Any]:
    """The core's own batch-last step on numpy (``Sim.env_step`` on a float64 state, actions
    (N, D, B), the final observation not asked for): agent-steps/s. ``infos`` as for
    :func:`bench_backend` (False: ``env_step(..., infos=())``, the lean step)."""
    from uuv_marl.config import load_config
    from uuv_marl.core import Sim, initial_keys, namespace

    cfg = load_config("paper_3d", max_cycles=10**9)
    sim = Sim(cfg, namespace("numpy"))
    state = [sim.init(initial_keys(np.random.SeedSequence(0).spawn(batch)))]
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (cfg.n_vehicles, cfg.n_dof, batch)) for _ in range(4)]
    lean: dict[str, Any] = {} if infos is None or infos else {"infos": ()}
    k = [0]

    def step() -> None:
        state[0] = sim.env_step(state[0], acts[k[0] % 4], final_obs=False, **lean).state
        k[0] += 1

    return rate(batch, timed(step, steps_for(batch, quick), repeats))


#: the batch-last rows of the lean-step section: (backend, worker function, its kwargs)
LEAN_ROWS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("numpy", "bench_core_numpy", {}),
    ("jax", "bench_backend", {"name": "jax", "dtype": "float32", "layout": "batch_last",
                              "device": "cpu"}),
    ("torch", "bench_backend", {"name": "torch", "dtype": "float32", "layout": "batch_last",
                                "device": "cpu"}))


def lean_rows(args: Any) -> list[dict[str, Any]]:
    """The lean step (infos off) against the full one and against the --legacy checkout's
    full step, on the batch-last path of every backend at the --backend-batches: each
    variant in its own process, the three run in turn for --lean-rounds rounds (so a change
    of the machine's load hits all alike); the rates are the medians over the rounds."""
    names = [n for n in ("numpy", "jax", "torch") if n == "numpy" or _importable(n)]
    print(f"\nThe lean step (issue 23, part 2): batch-last, N = 4, 3-D, float32 (numpy: the "
          f"core's float64 env_step), agent-steps/s, median of {args.lean_rounds} rounds; "
          "legacy = the --legacy checkout (default infos), full = this one's default, lean "
          "= infos=False")
    print(f"  {'B':>6} {'backend':>7} {'legacy':>10} {'full':>10} {'lean':>10} "
          f"{'lean/legacy':>11} {'lean/full':>9}")
    rows: list[dict[str, Any]] = []
    for b in args.backend_batches:
        for name, func, kw in LEAN_ROWS:
            if name not in names:
                continue
            variants: list[tuple[str, str | None, bool | None]] = [("full", None, None),
                                                                   ("lean", None, False)]
            if args.legacy:
                variants.insert(0, ("legacy", args.legacy, None))
            runs: dict[str, list[float]] = {v: [] for v, _, _ in variants}
            packages: dict[str, str | None] = {}
            for _ in range(args.lean_rounds):
                for key, path, infos in variants:
                    try:
                        r = isolated(func, pythonpath=path, batch=b, quick=args.quick,
                                     repeats=args.repeats, **kw,
                                     **({} if infos is None else {"infos": infos}))
                    except RuntimeError as err:
                        missing(f"lean section {name} {key} B={b}", str(err))
                        continue
                    runs[key].append(r["agent_steps_per_s"])
                    packages[key] = r.get("package")
            med: dict[str, float | None] = {k: statistics.median(v) if v else None
                                            for k, v in runs.items()}
            rows.append({"batch": b, "backend": name, "runs": runs, "packages": packages,
                         **med})
            cols = [fmt(v) if v else "—" for v in (med.get("legacy"), med["full"], med["lean"])]
            print(f"  {b:>6} {name:>7} {cols[0]:>10} {cols[1]:>10} {cols[2]:>10} "
                  f"{ratio(med['lean'], med.get('legacy')):>11} "
                  f"{ratio(med['lean'], med['full']):>9}", flush=True)
    return rows


# ------------------------------------------------------------------ isolation
def isolated(func: str, pythonpath: str | None = None, **kwargs: Any) -> Any:
    """``func(**kwargs)`` of this script in a fresh interpreter, its result as JSON.

    Each backend and peer runs in its own process: torch's OpenMP threads spin after every op
    (OMP_WAIT_POLICY=active, its default, which VMAS is measured with) and took the cores from
    XLA when both ran in one process. ``pythonpath``: a checkout whose packages the worker
    imports first (the legacy peer). Raises RuntimeError with the worker's last error line.
    """
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps([func, kwargs])]
    env = dict(os.environ)
    if kwargs.get("shard") or kwargs.get("devices", 1) > 1:  # one XLA host device per core
        # (only here: it slowed the others)
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={os.cpu_count() or 1}"
    if pythonpath is not None:
        env["PYTHONPATH"] = os.path.abspath(pythonpath)
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=pythonpath)
    if res.returncode:
        lines = res.stderr.strip().splitlines() or ["no output"]
        raise RuntimeError(lines[-1][:300])
    return json.loads(res.stdout.strip().splitlines()[-1])


def worker(spec: str) -> int:
    func, kwargs = json.loads(spec)
    res = globals()[func](**kwargs)
    pkg = sys.modules.get("uuv_marl")
    if isinstance(res, dict) and pkg is not None and pkg.__file__:  # which checkout ran
        res = {**res, "package": os.path.dirname(pkg.__file__)}
    print(json.dumps(res))
    return 0


# ------------------------------------------------------------------ legacy checkout
def legacy_rates(threads: int, batches: list[int]) -> dict[str, float]:
    """Best bare agent-steps/s per B of the vector env importable here (run by
    :func:`bench_legacy` in a process whose sys.path starts with an older checkout; it uses
    only ``uuv_marl.vector.FormationVectorEnv``, whose API the older versions share)."""
    return {str(b): bench_vector(b, False, 3, controller=False,
                                 threads=min(threads, b))["agent_steps_per_s"]
            for b in batches}


def bench_legacy(path: str, batches: list[int], threads: int) -> dict[str, float] | None:
    try:
        return isolated("legacy_rates", pythonpath=path, threads=threads, batches=batches)
    except RuntimeError as err:
        missing(f"legacy checkout {path}", str(err))
        return None


# ------------------------------------------------------------------ evaluation and training
def bench_eval() -> dict[str, float]:
    from uuv_marl.baselines.evaluation import DEFAULT_VARIANTS, EvalSettings, evaluate
    from uuv_marl.config import load_config

    cfg = load_config("paper_3d")
    t0 = time.perf_counter()
    evaluate(cfg, DEFAULT_VARIANTS, EvalSettings())
    return {"seconds": time.perf_counter() - t0, "variants": len(DEFAULT_VARIANTS)}


def bench_train(quick: bool) -> dict[str, float] | None:
    try:
        from uuv_marl.agents.bench import ppo_steps_per_second
    except ImportError:  # the rl extra (torch, stable-baselines3) is not installed
        missing("SB3 PPO", "the rl extra is not installed")
        return None
    return ppo_steps_per_second(total_timesteps=4096 if quick else 16384)


def jax_train_rates(iterations: int, devices: int = 1) -> dict[str, Any]:
    """The JAX trainer's throughput (run by :func:`bench_train_jax` in its own process)."""
    from uuv_marl.agents.bench import jax_ppo_steps_per_second

    return jax_ppo_steps_per_second(iterations=iterations, devices=devices)


def bench_train_jax(quick: bool, devices: int) -> dict[str, Any] | None:
    try:
        return isolated("jax_train_rates", iterations=2 if quick else 5, devices=devices)
    except RuntimeError as err:
        missing(f"JAX trainer on {devices} device(s)", str(err))
        return None


# ------------------------------------------------------------------ report
def fmt(x: float) -> str:
    for div, unit in ((1e6, "M"), (1e3, "k")):
        if x >= div:
            return f"{x / div:.2f}{unit}"
    return f"{x:.1f}"


def ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:.2f}×" if a and b else "—"


def summary(out: dict[str, Any], big: int) -> None:
    """The targets of issue 10 at B = ``big`` from this run's numbers."""
    vm = next((r["vmas"] for r in out.get("batched", []) if r["batch"] == big and r["vmas"]),
              None)
    rows = [r for r in out.get("backends", []) if r["batch"] == big]
    if not rows:
        return
    best = max(rows, key=lambda r: r["agent_steps_per_s"])
    public = max((r for r in rows if r["layout"] == "batch_first"),
                 key=lambda r: r["agent_steps_per_s"], default=None)
    loops = [r for r in out.get("closed_loop", []) if r["batch"] == big]
    loop = max(loops, key=lambda r: r["agent_steps_per_s"], default=None)
    print(f"\nAt B = {big}:")
    print(f"  best layout: {fmt(best['agent_steps_per_s'])} agent-steps/s ({best['backend']} "
          f"{best['dtype']} {best['layout']}{' sharded' if best['shard'] else ''})")
    if public:
        vmas_rate = vm["agent_steps_per_s"] if vm else None
        print(f"  public (B, N, ·): {fmt(public['agent_steps_per_s'])} ({public['backend']} "
              f"{public['dtype']}{' sharded' if public['shard'] else ''}) = "
              f"{ratio(public['agent_steps_per_s'], vmas_rate)} VMAS")
    leg = out.get("legacy")
    if leg and str(big) in leg and public:
        print(f"  legacy checkout: {fmt(leg[str(big)])} -> public now "
              f"{ratio(public['agent_steps_per_s'], leg[str(big)])}")
    if loop:
        print(f"  closed loop (+smdo_apf): {fmt(loop['agent_steps_per_s'])} "
              f"({loop['backend']} {loop['dtype']}{' scan' if loop['scan'] else ''})")
    out["summary"] = {"batch": big, "best": best, "public": public, "closed_loop": loop}


def run(argv: list[str] | None = None) -> int:
    import argparse

    from uuv_marl.errors import ScriptParser, int_option
    from uuv_marl.io import atomic_write_text, check_output_file, strict_json

    p = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="fewer steps (noisier)")
    p.add_argument("--repeats", type=int_option(1, 100), default=3)
    p.add_argument("--json", default=None, help="also write all numbers to this JSON file")
    p.add_argument("--skip-peers", action="store_true", help="do not run mpe2 / VMAS")
    p.add_argument("--skip-train", action="store_true",
                   help="do not time training (SB3 PPO and the JAX trainer)")
    p.add_argument("--batches", type=int_option(1, 2**22), nargs="+",
                   default=[1, 64, 1024, 8192])
    p.add_argument("--backend-batches", type=int_option(1, 2**22), nargs="+",
                   default=[1024, 8192])
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu",
                   help="device of the jax/torch rows and of VMAS")
    p.add_argument("--torch-compile", action="store_true",
                   help="also time torch.compile (20-40 s to compile on 2 cores)")
    p.add_argument("--legacy", default=None, metavar="PATH",
                   help="also time the vector env of an older checkout at PATH")
    p.add_argument("--scaling-n", type=int_option(2, 4096), nargs="+",
                   default=[4, 32, 64, 256],
                   help="fleet sizes of the neighbour-search scaling rows (B = 65536 // N)")
    p.add_argument("--scaling-backends", nargs="+", choices=["numpy", "jax", "torch"],
                   default=["numpy", "jax"], help="backends of the neighbour-search rows")
    p.add_argument("--scaling-reference-max", type=int_option(2, 4096), default=256,
                   metavar="N", help="time the all-pairs reference only up to this N (its "
                   "(N, N, S, B) differences need 24 B·N² bytes)")
    p.add_argument("--scaling-law", nargs="*", default=[], metavar="VARIANT",
                   help="also time these closed loops (e.g. smdo_apf+cbf: the law and the "
                   "safety filter) with the search at N = 4 and the largest --scaling-n")
    p.add_argument("--scaling-only-new", action="store_true",
                   help="in the scaling section, skip the older B = 256 vector-env rows")
    p.add_argument("--lean-rounds", type=int_option(1, 20), default=3,
                   help="rounds of the lean section (legacy, full and lean in turn)")
    p.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                   help="run only these sections (default: all)")
    args = p.parse_args(argv)
    if args.json:
        check_output_file(args.json, "--json")
    out: dict[str, Any] = {"machine": {"python": platform.python_version(),
                                       "numpy": np.__version__, "cpu": platform.processor()
                                       or platform.machine(), "cores": os.cpu_count()}}

    if "parallel" in args.sections:
        par = bench_parallel(args.quick, args.repeats)
        print("PettingZoo parallel env (B = 1), N = 4, random actions")
        print(f"  uuv_marl formation_v0        {fmt(par['env_steps_per_s'])} env-steps/s")
        mpe = None if args.skip_peers else bench_mpe2(args.quick, args.repeats)
        out["parallel"] = {"uuv_marl": par, "mpe2": mpe[1] if mpe else None,
                           "mpe2_name": mpe[0] if mpe else None}
        if mpe:
            print(f"  {mpe[0]:<28} {fmt(mpe[1]['env_steps_per_s'])} env-steps/s   ratio "
                  f"{ratio(par['env_steps_per_s'], mpe[1]['env_steps_per_s'])}")

    if "numpy" in args.sections:
        threads = min(2, os.cpu_count() or 1)
        print(f"\nnumpy vector env, N = 4, 3-D, agent-steps/s. bare: 1 thread; bare x{threads}: "
              f"{threads} shards in threads; +smdo_apf: the paper's controller in the loop; "
              "ratio = best bare / VMAS")
        print(f"  {'B':>6} {'bare':>10} {f'bare x{threads}':>10} {'+smdo_apf':>10} "
              f"{'VMAS':>10} {'ratio':>7} {'peak MiB':>9}")
        rows = []
        have_vmas = True
        for b in args.batches:
            bare = bench_vector(b, args.quick, args.repeats, controller=False)
            par2 = (bench_vector(b, args.quick, args.repeats, controller=False, threads=threads)
                    if threads > 1 and b >= 1024 else None)
            ctl = bench_vector(b, args.quick, args.repeats, controller=True)
            vm = None
            if not args.skip_peers and have_vmas:
                vm = isolated("bench_vmas", batch=b, quick=args.quick, repeats=args.repeats,
                              device=args.device)
                if vm is None:
                    have_vmas = False
                    missing("VMAS", "not installed (pip install -c constraints.txt -e '.[bench]')")
            mem = peak_memory(b)
            best = max(bare["agent_steps_per_s"], par2["agent_steps_per_s"] if par2 else 0.0)
            rows.append({"batch": b, "bare": bare, "threaded": par2, "threads": threads,
                         "controller": ctl, "vmas": vm, "peak_mib": mem})
            vmr = vm["agent_steps_per_s"] if vm else None
            print(f"  {b:>6} {fmt(bare['agent_steps_per_s']):>10} "
                  f"{fmt(par2['agent_steps_per_s']) if par2 else '—':>10} "
                  f"{fmt(ctl['agent_steps_per_s']):>10} "
                  f"{fmt(vmr) if vmr else '—':>10} {ratio(best, vmr):>7} {mem:>9.1f}", flush=True)
        out["batched"] = rows
        if args.legacy:
            out["legacy"] = bench_legacy(args.legacy, args.batches, threads)
            if out["legacy"]:
                print(f"  legacy checkout ({args.legacy}), best bare: " + ", ".join(
                    f"B={k}: {fmt(v)}" for k, v in out["legacy"].items()))

    if "backends" in args.sections:
        out["backends"] = backend_rows(args)

    if "closed_loop" in args.sections:
        out["closed_loop"] = closed_loop_rows(args)

    if "lean" in args.sections:
        out["lean"] = lean_rows(args)

    if "filter" in args.sections:
        out["filter"] = filter_rows(args)

    if "scaling" in args.sections:
        print("\nScaling with N (numpy bare, B = 256): ms per step, agent-steps/s")
        scale_n = []
        for n in () if args.scaling_only_new else (4, 8, 16, 32, 64):
            r = bench_vector(256, True, args.repeats, controller=False, n_vehicles=n,
                             config="formation_3d")
            scale_n.append({"n_vehicles": n, **r})
            print(f"  N = {n:>3}: {r['ms_per_step']:8.3f} ms   {fmt(r['agent_steps_per_s'])}")
        out["scaling_n"] = scale_n
        out["scaling_neighbours"] = scaling_rows(args)

    if "eval" in args.sections:
        ev = bench_eval()
        out["eval_baseline"] = ev
        print(f"\nDefault paper evaluation ({ev['variants']} variants × 3000 steps): "
              f"{ev['seconds']:.2f} s")

    if not args.skip_train and "train" in args.sections:
        tr = bench_train(args.quick)
        out["sb3_ppo"] = tr
        if tr:
            print(f"SB3 PPO through the batched adapter: {fmt(tr['steps_per_s'])} "
                  f"decisions/s = {fmt(tr['physics_agent_steps_per_s'])} physics agent-steps/s "
                  f"({tr['describe']})")
        out["jax_ppo"] = []
        for devices in sorted({1, min(2, os.cpu_count() or 1)}):
            jx = bench_train_jax(args.quick, devices)
            out["jax_ppo"].append(jx)
            if jx:
                sb3 = tr["physics_agent_steps_per_s"] if tr else None
                print(f"JAX trainer (configs/residual_ppo_jax.yaml), env + learner compiled: "
                      f"{fmt(jx['steps_per_s'])} decisions/s = "
                      f"{fmt(jx['physics_agent_steps_per_s'])} physics agent-steps/s "
                      f"({jx['describe']}); ratio to SB3 "
                      f"{ratio(jx['physics_agent_steps_per_s'], sb3)}")
    summary(out, max(args.backend_batches))
    out["missing"] = MISSING
    if MISSING:
        print("\n!! Not measured in this run:\n" + "\n".join(f"   - {m}" for m in MISSING))
    if args.json:
        atomic_write_text(args.json, strict_json(out, indent=2))
        print(f"\nwrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from uuv_marl.errors import script_main

    return script_main(run, argv)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:  # the subprocess of isolated()
        sys.exit(worker(sys.argv[2]))
    sys.exit(main())
