"""How much would both Box–Muller normals of a pair save? (issue 23, part 3: an experiment.)

Times the randomized closed loop of ``bench.py`` (the scenario of ``eval_baseline.py
--episodes``: start noise and a per-vehicle Gauss–Markov current) three ways, interleaved in
one process: with :func:`uuv_marl.core.rng.normals` as it is (one normal per Box–Muller pair),
with a paired version swapped in (both normals of a pair: half the hashes, logarithms and
square roots per normal), and on the paper scenario without randomization (no normal drawn
in the step: the most any change of the random streams could give). The paired version
changes every random stream, so it lives here and not in the library.

    python scripts/rng_pairs.py --batch 2048 --rounds 3

Prints the median agent-steps/s of each case per backend and every round's rate.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from typing import Any

from uuv_marl.core import rng
from uuv_marl.errors import ScriptParser, int_option, script_main
from uuv_marl.scripts.bench import bench_closed_loop

ORIGINAL = rng.normals


def paired(xp: Any, key: Any, counters: Any, shape: tuple[int, ...], dtype: Any = None) -> Any:
    """:func:`rng.normals`' signature and shapes, both normals of each Box–Muller pair used
    (r cos 2πu₂ and r sin 2πu₂, the sine as the cosine a quarter turn on)."""
    dtype = xp.float64 if dtype is None else dtype
    size = math.prod(shape)
    half = (size + 1) // 2
    bits = rng._bits(xp, key, counters, 2 * half)
    k, b = bits.shape[0], key.shape[0]
    bits = xp.reshape(bits, (k, half, 2, b))
    u1 = 1.0 - rng._unit(xp, bits[:, :, 0, :], xp.float64)
    u2 = rng._unit(xp, bits[:, :, 1, :], xp.float64)
    r = xp.sqrt(-2.0 * xp.log(u1))
    z = xp.stack([r * rng.cos_2pi(xp, u2), r * rng.cos_2pi(xp, u2 + 0.75)], axis=2)
    z = xp.reshape(z, (k, 2 * half, b))[:, :size]
    return xp.reshape(xp.astype(z, dtype), (k, *shape, b))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int_option(1, 2**20), default=2048,
                   help="copies (default 2048)")
    p.add_argument("--rounds", type=int_option(1, 100), default=3,
                   help="interleaved rounds (default 3)")
    p.add_argument("--backends", nargs="+", choices=("numpy", "jax", "torch"),
                   default=["numpy", "jax"])
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    return p.parse_args(argv)


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rows: dict[tuple[str, str], list[float]] = {}
    for backend in args.backends:
        for _ in range(args.rounds):
            for name, normals, randomized in (("single", ORIGINAL, True),
                                              ("paired", paired, True),
                                              ("paper", ORIGINAL, False)):
                rng.normals = normals
                try:
                    r = bench_closed_loop(backend, args.batch, args.dtype, True, 3,
                                          randomized=randomized)
                finally:
                    rng.normals = ORIGINAL
                rows.setdefault((backend, name), []).append(r["agent_steps_per_s"])
    for (backend, name), rates in rows.items():
        runs = ", ".join(f"{x / 1e6:.3f}" for x in rates)
        print(f"{backend:6s} {name:7s} median {statistics.median(rates) / 1e6:.3f}M "
              f"agent-steps/s  (rounds: {runs})")
    return 0


def main(argv: list[str] | None = None) -> int:
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
