"""The compiled closed loop (uuv_marl.baselines.compiled) against the stateful rollout it
replaces."""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.baselines.compiled import ClosedLoop
from uuv_marl.baselines.controllers import FormationController, StackedPolicy
from uuv_marl.baselines.rollout import rollout
from uuv_marl.core import backend

STEPS = 300


def test_numpy_closed_loop_equals_rollout_bit_for_bit():
    """Same seed, same law: the pure loop and Fleet + FormationController give equal states."""
    cfg = load_config("paper_3d")
    variants = ["smdo_apf", "ndo_apf"]
    ref = rollout(cfg, StackedPolicy([FormationController(cfg, v) for v in variants]),
                  batch=4, seed=0, steps=STEPS)
    loop = ClosedLoop(cfg, variants, batch=4)
    carry = loop.run(loop.reset(0), STEPS)
    np.testing.assert_array_equal(np.moveaxis(carry[0].p, -1, 0), ref["p"][-1])


@pytest.mark.parametrize("scan", [False, True])
def test_jax_closed_loop_matches_numpy(scan):
    """One jitted program (per step or one lax.scan) equals numpy float64 to 1e-12 for the
    smooth variants; SMDO's sign switching is left out (it amplifies rounding)."""
    pytest.importorskip("jax")
    cfg = load_config("challenge_current", max_cycles=120)  # autoresets inside the run
    variants = ["ndo_apf", "apf"]
    ref = ClosedLoop(cfg, variants, batch=4)
    jit = ClosedLoop(cfg, variants, batch=4, backend_name="jax")
    a = ref.run(ref.reset(1), STEPS)
    b = jit.run(jit.reset(1), STEPS, scan=scan)
    np.testing.assert_allclose(backend.to_numpy(b[0].p), a[0].p, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(backend.to_numpy(b[0].episode), a[0].episode)
    assert a[0].episode.min() >= 2  # the run crossed two episode ends


def test_closed_loop_rejects_a_batch_the_variants_do_not_divide():
    with pytest.raises(ValueError, match="multiple of the 2 variants"):
        ClosedLoop(load_config("paper_3d"), ["smdo_apf", "apf"], batch=3)
