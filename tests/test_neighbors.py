"""The neighbour search (uuv_marl.core.neighbors) equals brute force, and the simulator with it
equals the all-pairs reference path, on numpy, JAX (under jit) and torch.

Brute force: the all-pairs differences and a stable argsort of every row (``search_reference``),
on random configurations with exact ties (positions on a coarse grid), vehicles out of range,
a priority (linked vehicles first), N = 1 and 2 and K >= N - 1. The step: ``Sim(neighbours=
"search")`` against ``Sim(neighbours="all_pairs")`` over a run with autoresets on tasks and
on capped neighbour lists (the slots' order per copy), observations, rewards, every info and
the done flags bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.core import neighbors as nb
from uuv_marl.tasks import get_task

BACKENDS = ("numpy", "jax", "torch")
B = 4


def _namespace(name):
    pytest.importorskip(name)
    return namespace(name)


def _same(name, got, want, what):
    """Bit for bit on numpy (eager, the same additions); within 2 ulp under XLA and torch,
    whose sums over the S axis of the reference may add in another order."""
    if name == "numpy" or got.dtype.kind != "f":
        np.testing.assert_array_equal(got, want, err_msg=what)
    else:
        np.testing.assert_allclose(got, want, rtol=5e-16, atol=1e-15, err_msg=what)


def _jit(xp, fn, static=()):
    if backend.is_jax(xp):
        import jax
        return jax.jit(fn, static_argnums=static)
    return fn


CASES = [  # N, K, radius, grid (None: continuous positions), with priority
    (1, 3, None, None, False), (2, 1, 1.0, None, False), (2, 5, None, 1.0, True),
    (5, 2, 1.5, 1.0, True), (8, 3, None, 1.0, False), (8, 7, 2.0, 1.0, True),
    (12, 4, 2.5, None, True), (12, 20, 1.0, 0.5, False), (30, 6, 3.0, 1.0, True),
]


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize(("n", "k", "radius", "grid", "prio"), CASES)
def test_search_equals_brute_force(name, n, k, radius, grid, prio):
    xp = _namespace(name)
    rng = np.random.default_rng(n * 100 + k)
    p = rng.uniform(-3, 3, (n, 3, 7))
    if grid is not None:  # exact ties of distances (and coincident vehicles)
        p = np.round(p / grid) * grid
    linked = rng.uniform(size=(n, n)) < 0.3
    priority = nb.priority(linked) if prio else None
    with backend.x64(xp):
        args = (xp.asarray(p), None if priority is None else xp.asarray(priority))

        def run(pp, pr, kk, rr):
            return nb.search(xp, pp, kk, 3, rr, pr)

        got = _jit(xp, run, (2, 3))(*args, k, radius)
        want = nb.search_reference(xp, args[0], k, 3, radius, args[1])
        assert tuple(got.index.shape) == (n, min(k, n - 1), 7)
        for g, w, field in zip(got, want, nb.Neighbours._fields, strict=True):
            _same(name, backend.to_numpy(g), backend.to_numpy(w), field)
        idx = backend.to_numpy(got.index)
        assert not np.any(idx == np.arange(n)[:, None, None])  # never itself
        if grid is None and n > 1:  # no ties: the nearest by a plain numpy sort
            d = np.linalg.norm(p[:, None, :3] - p[None, :, :3], axis=2)
            key = d - (1e12 * linked[:, :, None] if prio else 0.0) + np.where(
                np.eye(n, dtype=bool), np.inf, 0.0)[:, :, None]
            np.testing.assert_array_equal(idx, np.argsort(key, axis=1)[:, :min(k, n - 1)])


@pytest.mark.parametrize("name", BACKENDS)
def test_smallest_orders_ties_by_index(name):
    xp = _namespace(name)
    key = np.array([[2.0, 1.0, 1.0, 0.0, 1.0, 1.0]])[:, :, None]  # (1, 6, 1)
    with backend.x64(xp):
        got = backend.to_numpy(nb.smallest(xp, xp.asarray(key), 3))
    np.testing.assert_array_equal(got[0, :, 0], [3, 1, 2])


@pytest.mark.parametrize("name", BACKENDS)
def test_pair_distances_match_the_differences(name):
    xp = _namespace(name)
    p = np.random.default_rng(0).normal(size=(9, 5, 6))
    with backend.x64(xp):
        rel = nb.pair_differences(xp, xp.asarray(p), 3)
        want = backend.to_numpy(xp.sqrt(xp.sum(rel * rel, axis=2)))
        got = backend.to_numpy(nb.pair_distances(xp, xp.asarray(p), 3))
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
    if name == "numpy":
        np.testing.assert_array_equal(got, want)


def _task(name, **changes):
    return get_task(name).scenario(**changes)


SCENARIOS = {
    "PaperFormation3D": lambda: _task("PaperFormation3D", max_cycles=30),
    "Fleet16": lambda: _task("Fleet16", max_cycles=30),
    "Fleet16RangeLimited": lambda: _task("Fleet16RangeLimited", max_cycles=30),
    "ObstacleField": lambda: _task("ObstacleField", max_cycles=30),
    "NoisyNavigation": lambda: _task("NoisyNavigation", max_cycles=30),
    "Fleet16_capped": lambda: _task("Fleet16", max_cycles=30,
                                    observation={"max_neighbors": 4,
                                                 "relative_velocity": True}),
    "RangeLimited_capped": lambda: _task("Fleet16RangeLimited", max_cycles=30,
                                         observation={"max_neighbors": 5}),
    "grid_ties_capped": lambda: load_config(  # slots on a grid from fixed starts: exact ties
        "formation_3d", n_vehicles=9, max_cycles=30, observation={"max_neighbors": 3},
        formation={"offsets": "square", "scale": 1.5}, initial={"spread": 0.0}),
}
STEPS = 40
#: under JAX (two compiled programs per scenario and path, a minute each on a loaded 2-core
#: machine) the scenarios that exercise every branch: range-limited links, obstacles, capped
#: slots with relative velocities, exact ties
JAX_SCENARIOS = ("Fleet16RangeLimited", "Fleet16_capped", "ObstacleField", "grid_ties_capped")


def _rollout(xp, cfg, mode):
    with backend.x64(xp):
        sim = Sim(cfg, xp, neighbours=mode)
        step = _jit(xp, sim.env_step)
        state = sim.init(initial_keys(np.random.SeedSequence(11).spawn(B)))
        first = _jit(xp, sim.outputs)(state)
        out = [[first.obs, first.reward, *first.terms.values()]]
        rng = np.random.default_rng(2)
        for _ in range(STEPS):
            a = rng.uniform(-1, 1, (cfg.n_vehicles, cfg.n_dof, B))
            res = step(state, xp.asarray(a))
            state = res.state
            out.append([res.obs, res.reward, res.final_obs, res.done, *res.infos.values()])
        return [[backend.to_numpy(x) for x in row] for row in out]


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_step_equals_all_pairs(name, scenario):
    if name == "jax" and scenario not in JAX_SCENARIOS:
        pytest.skip("numpy and torch run it; JAX_SCENARIOS cover its branches under jit")
    xp = _namespace(name)
    cfg = SCENARIOS[scenario]()
    got, want = _rollout(xp, cfg, "search"), _rollout(xp, cfg, "all_pairs")
    assert sum(int(r[3].sum()) for r in want[1:]) >= B  # the run crosses episode ends
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        for x, y in zip(g, w, strict=True):
            _same(name, x, y, f"step {k}")


def test_derived_without_the_differences():
    cfg = SCENARIOS["Fleet16_capped"]()
    sim, ref = Sim(cfg), Sim(cfg, neighbours="all_pairs")
    state = sim.init(initial_keys(np.random.SeedSequence(1).spawn(3)))
    der, der_ref = sim.derive(state), ref.derive(state)
    assert der.rel is None
    np.testing.assert_array_equal(nb.pair_differences(np, state.p, 3), der_ref.rel)
    np.testing.assert_array_equal(sim.slot_indices(der), ref.slot_indices(der_ref))
    with pytest.raises(ValueError, match="neighbours"):
        Sim(cfg, neighbours="cells")
