#!/usr/bin/env python
"""A digest of everything the vector env returns, to compare two checkouts bit for bit.

For each bundled scenario, backend (numpy batch-first; jax and torch batch-last, float32 and
float64) it resets 8 copies (seed 1), takes 30 steps under fixed random actions with
``max_cycles`` 12 (so the same-step autoreset runs) and hashes the observations, rewards,
flags and every info (sorted by key). Run it in two checkouts and compare the lines, e.g.
``PYTHONPATH=/path/to/old python scripts/step_digest.py > old.txt`` (BENCHMARKS.md, "A lean
step"). ``--infos none`` builds the envs with ``infos=False`` (the lean step);
``--hash autoreset`` hashes of the infos only the autoreset keys (what the lean step returns),
so a lean run compares with a full one, of this checkout or an older one.

Usage: python scripts/step_digest.py [--configs NAME ...] [--infos all|none]
                                     [--hash all|autoreset]
"""

from __future__ import annotations

import hashlib
import sys
from typing import Any

import numpy as np

from uuv_marl.errors import ScriptParser, script_main
from uuv_marl.vector import FormationVectorEnv

CONFIGS = ("paper_3d", "paper_2d", "challenge_current", "comm_bursty", "comm_delay",
           "noisy_nav", "obstacle_field", "formation_3d", "nonlinear_3d")
AUTORESET_KEYS = ("done", "_final_obs", "final_obs", "final_observation")


def digest(config: str, backend: str, dtype: str, lean: bool, autoreset_only: bool) -> str:
    """The first 16 hex digits of the SHA-256 of one run (see the module docstring)."""
    kw: dict[str, Any] = {} if backend == "numpy" else {"backend": backend, "dtype": dtype,
                                                        "layout": "batch_last"}
    if lean:
        kw["infos"] = False
    env = FormationVectorEnv(config, num_envs=8, max_cycles=12, **kw)
    h = hashlib.sha256()
    obs, info = env.reset(seed=1)
    h.update(np.asarray(obs).tobytes())
    keys = AUTORESET_KEYS if autoreset_only else None
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1, 1, env.action_space.shape).astype(dtype)
        if backend != "numpy":
            act = env.sim.xp.asarray(act)
        *arrays, info = env.step(act)
        for x in arrays:
            h.update(np.asarray(x).tobytes())
        for k in sorted(info):
            if keys is None or k in keys:
                h.update(k.encode())
                h.update(np.asarray(info[k]).tobytes())
    env.close()
    return h.hexdigest()[:16]


def run(argv: list[str] | None = None) -> int:
    p = ScriptParser(description=__doc__)
    p.add_argument("--configs", nargs="+", default=list(CONFIGS))
    p.add_argument("--infos", choices=["all", "none"], default="all",
                   help="none: FormationVectorEnv(infos=False), the lean step")
    p.add_argument("--hash", choices=["all", "autoreset"], default="all",
                   help="the infos hashed: all, or the autoreset keys only")
    args = p.parse_args(argv)
    for config in args.configs:
        for backend, dtype in (("numpy", "float32"), ("jax", "float32"), ("jax", "float64"),
                               ("torch", "float32"), ("torch", "float64")):
            h = digest(config, backend, dtype, args.infos == "none", args.hash == "autoreset")
            print(f"{config:18s} {backend:6s} {dtype:8s} {h}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(script_main(run))
