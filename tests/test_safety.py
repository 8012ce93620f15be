"""Safe residual RL (issue 11): the relative-velocity observation and the safety filter."""

from __future__ import annotations

import numpy as np

from uuv_marl import load_config
from uuv_marl.fleet import Fleet


def crowded(**over):
    """Four vehicles started close together: pairs within r_s from the first steps."""
    return load_config("formation_2d", initial={"positions": "random", "spread": 1.2,
                                                "min_separation": 0.7},
                       formation={"offsets": "ring", "scale": 0.5}, **over)


def test_relative_velocity_slots_match_the_state():
    cfg = crowded(observation={"relative_velocity": True})
    fleet = Fleet(cfg, 3)
    fleet.reset(seed=1)
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(30):
        fleet.step(rng.uniform(-0.05, 0.05, (3, cfg.n_vehicles, cfg.n_dof)))
        parts = fleet.sim.layout.split(fleet.observe(np.float64))
        j = fleet.slot_indices()  # (N, K): slot k of vehicle i holds vehicle j
        v = fleet.v[..., : cfg.n_spatial]
        want = v[:, :, None, :] - v[:, j, :]
        near = parts.near[..., None] > 0.5
        np.testing.assert_allclose(parts.rel_velocity, np.where(near, want, 0.0), atol=1e-12)
        seen += int(near.sum())
    assert seen > 0  # some pairs were within r_s


def test_relative_velocity_is_off_by_default():
    base = Fleet(load_config("paper_3d"), 1)
    assert base.sim.layout.size == 71  # the layout the trained models read
    on = Fleet(load_config("paper_3d", observation={"relative_velocity": True}), 1)
    assert on.sim.layout.size == 71 + 3 * 3  # K = 3 slots × S = 3
