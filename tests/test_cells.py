"""The cell list (uuv_marl.core.neighbors.cell_candidates, cell_search) against brute force on
numpy, JAX (under jit) and torch: the candidates hold exactly the vehicles within the radius
(with their distances bit for bit), the slots equal the all-pairs search's wherever a slot is
linked or within the radius, a full cell is counted, never silent, and the hashed grid's
aliasing of far cells costs capacity only.
"""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl.core import backend, namespace
from uuv_marl.core import neighbors as nb

BACKENDS = ("numpy", "jax", "torch")
#: a compile of JAX per shape: the unit cases on JAX are these (one in 2-D, one in 3-D with
#: hashed aliasing); numpy and torch run every case
JAX_CASES = (1, 3)


def _namespace(name):
    pytest.importorskip(name)
    return namespace(name)


def _run(xp, fn, *args):
    """``fn(*args)`` jitted on JAX (the static shapes compile), eager elsewhere."""
    if backend.is_jax(xp):
        import jax
        return jax.jit(fn)(*args)
    return fn(*args)


def _same(name, got, want, what=""):
    """Bit for bit on numpy; within 2 ulp under XLA (it fuses the sum of squares, an FMA)
    and torch (tests/test_neighbors.py)."""
    if name == "numpy" or got.dtype.kind != "f":
        np.testing.assert_array_equal(got, want, err_msg=what)
    else:
        np.testing.assert_allclose(got, want, rtol=5e-16, atol=1e-15, err_msg=what)


def _brute(p, s):
    d = np.linalg.norm(p[:, None, :s] - p[None, :, :s], axis=2)  # (N, N, B)
    return np.where(np.eye(p.shape[0], dtype=bool)[:, :, None], np.inf, d)


CASES = [  # N, S, radius, capacity, grid (None: cell_grid), spread m, lattice (ties)
    (2, 3, 1.0, 2, None, 1.0, None), (9, 2, 1.0, 4, None, 2.0, 0.5),
    (20, 3, 1.2, 8, None, 3.0, None), (40, 3, 0.8, 20, 2, 6.0, None),
    (33, 2, 1.5, 8, 3, 5.0, 0.75), (64, 3, 1.0, 16, None, 2.5, 0.5),
]


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize(("n", "s", "radius", "cap", "grid", "spread", "lattice"), CASES)
def test_candidates_hold_every_vehicle_within_the_radius(name, n, s, radius, cap, grid,
                                                         spread, lattice):
    if name == "jax" and CASES.index((n, s, radius, cap, grid, spread, lattice)) not in JAX_CASES:
        pytest.skip("numpy and torch run it; JAX_CASES compile the search under jit")
    xp = _namespace(name)
    rng = np.random.default_rng(n * 10 + s)
    p = rng.uniform(-spread, spread, (n, s + 2, 5)) + rng.uniform(-50, 50, (1, s + 2, 5))
    if lattice is not None:  # exact ties and points on cell faces
        p = np.round(p / lattice) * lattice
    with backend.x64(xp):
        cells = _run(xp, lambda q: nb.cell_candidates(xp, q, s, radius, cap, grid),
                     xp.asarray(p))
        pd = backend.to_numpy(nb.pair_distances(xp, xp.asarray(p), s))
    index, dist = backend.to_numpy(cells.index), backend.to_numpy(cells.dist)
    assert index.shape == (n, 2**s * cap, 5)
    np.testing.assert_array_equal(backend.to_numpy(cells.overflow), 0)
    assert np.all(np.diff(index, axis=1) >= 0)  # ascending j
    want = _brute(p, s) <= radius
    for i in range(n):
        for b in range(5):
            j = index[i, :, b][index[i, :, b] < n]
            assert len(set(j.tolist())) == len(j)  # no vehicle twice
            np.testing.assert_array_equal(np.sort(j[dist[i, :, b][index[i, :, b] < n]
                                                    <= radius]),
                                          np.flatnonzero(want[i, :, b]), err_msg=f"{i} {b}")
            real = (index[i, :, b] < n) & (index[i, :, b] != i)
            got = dist[i, :, b][real]  # the pair distances' bits (the same additions)
            _same(name, got, pd[i, index[i, :, b][real], b])
            assert np.all(np.isinf(dist[i, :, b][~real]))


@pytest.mark.parametrize("name", BACKENDS)
def test_a_full_cell_is_counted(name):
    xp = _namespace(name)
    # copy 0: 7 vehicles in one cell (capacity 3: 4 left out), copy 1: spread apart (none)
    p = np.zeros((7, 3, 2))
    p[:, 0, 0] = 0.1 + 0.01 * np.arange(7)
    p[:, 0, 1] = 10.0 * np.arange(7)
    with backend.x64(xp):
        cells = _run(xp, lambda q: nb.cell_candidates(xp, q, 3, 1.0, 3, 50), xp.asarray(p))
    np.testing.assert_array_equal(backend.to_numpy(cells.overflow), [4, 0])
    index = backend.to_numpy(cells.index)[:, :, 0]
    assert set(index[0][index[0] < 7].tolist()) == {0, 1, 2}  # the first C in index order


def _slots_case(n, k, radius, seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3, 3, (n, 5, 4))
    a = np.triu(rng.uniform(size=(n, n)) < 0.15, 1)
    a = a | a.T
    deg = max(1, int(a.sum(axis=1).max()))
    linked = np.zeros((n, deg), dtype=np.int64)
    valid = np.zeros((n, deg), dtype=bool)
    for i in range(n):
        js = np.flatnonzero(a[i])
        linked[i, :len(js)], valid[i, :len(js)] = js, True
    flat = np.concatenate([a, np.zeros((n, 1), dtype=bool)], axis=1).reshape(-1)
    return p, a, linked, valid, flat


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize(("n", "k", "radius", "seed"), [(12, 4, 1.5, 0), (30, 6, 1.0, 1),
                                                        (25, 10, 2.5, 2), (6, 5, 4.0, 3)])
def test_slots_equal_the_all_pairs_search(name, n, k, radius, seed):
    if name == "jax" and seed != 1:
        pytest.skip("numpy and torch run it; one case compiles the slots under jit")
    xp = _namespace(name)
    p, a, linked, valid, flat = _slots_case(n, k, radius, seed)
    with backend.x64(xp):
        args = [xp.asarray(x) for x in (p, linked, valid, flat)]

        def run(q, lk, va, fl):
            cells = nb.cell_candidates(xp, q, 3, radius, n)
            return nb.cell_search(xp, q, cells, k, 3, radius, lk, va, fl)

        got = [backend.to_numpy(x) for x in _run(xp, run, *args)]
        prio = xp.asarray(nb.priority(a.astype(float)))
        want = [backend.to_numpy(x) for x in nb.search(xp, args[0], k, 3, radius, prio)]
    index, valid_k, rel, dist = got
    w_index, w_valid, w_rel, w_dist = want
    kept = w_valid | a[np.arange(n)[:, None, None], w_index]  # linked or within the radius
    assert kept.any() and (~kept).any()
    for g, w in ((index, w_index), (rel, w_rel), (dist, w_dist), (valid_k, w_valid)):
        keep = kept if g.ndim == 3 else kept[:, :, None]
        _same(name, np.where(keep, g, 0), np.where(keep, w, 0))
    me = np.broadcast_to(np.arange(n)[:, None, None], index.shape)
    np.testing.assert_array_equal(index[~kept], me[~kept])  # empty: i itself
    assert np.all(np.isinf(dist[~kept])) and not valid_k[~kept].any()
    np.testing.assert_array_equal(np.where(kept[:, :, None], 0.0, rel), 0.0)


# ------------------------------------------------------------------ the simulator on the cells
def _swarm(**changes):
    """A dense fleet (24 vehicles, 1.5 m grid slots, a 3 m sensing radius), capped slots with
    relative velocities, autoresets within the run: every vehicle has a neighbour within the
    radius, so the cell list and the all-pairs path must agree on everything."""
    from uuv_marl import load_config

    base = {"n_vehicles": 24, "max_cycles": 25,
            "formation": {"offsets": "square", "scale": 1.5},
            "initial": {"spread": 1.0, "min_separation": 0.3},
            "observation": {"max_neighbors": 6, "sensing_radius": 3.0, "cell_capacity": 12,
                            "relative_velocity": True},
            "reward": {"proximity": 1.0}}
    return load_config("formation_3d", **{**base, **changes})


def _sim_rollout(xp, cfg, mode, steps=30):
    from uuv_marl.core import Sim, initial_keys

    with backend.x64(xp):
        sim = Sim(cfg, xp, neighbours=mode)
        step = sim.env_step
        if backend.is_jax(xp):
            import jax
            step = jax.jit(step)
        state = sim.init(initial_keys(np.random.SeedSequence(5).spawn(3)))
        first = sim.outputs(state)
        rows = [{"obs": first.obs, "reward": first.reward, **first.terms}]
        rng = np.random.default_rng(1)
        for _ in range(steps):
            res = step(state, xp.asarray(rng.uniform(-1, 1, (cfg.n_vehicles, cfg.n_dof, 3))))
            state = res.state
            rows.append({"obs": res.obs, "reward": res.reward, "done": res.done,
                         "final_obs": res.final_obs, **res.infos})
        return [{k: backend.to_numpy(v) for k, v in r.items()} for r in rows], sim


#: the sensors on (own fix, velocity, relative position and velocity: every draw of the step)
SENSING = {"position": {"noise": 0.05, "bias": 0.02, "interval": 2},
           "velocity": {"noise": 0.02, "bias": 0.01},
           "relative": {"position_noise": 0.03, "velocity_noise": 0.02}}


@pytest.mark.parametrize("sensing", [False, True], ids=["truth", "sensors"])
@pytest.mark.parametrize("name", [
    "numpy", "torch", pytest.param("jax", marks=pytest.mark.slow)])  # 2 compiles: minutes
def test_step_equals_all_pairs_within_the_radius(name, sensing):
    """Also through the sensors: the cell list draws the relative sensor's noise at the
    slots' pairs only (rng.normal_at), the all-pairs path the whole (N, N, S) draw. (With
    noise the two fill a slot differently only for a vehicle just beyond the radius that
    is measured within it: the search's slot holds it, the cell list's is empty. So the
    sensors' case takes a radius that every pair stays well within.)"""
    xp = _namespace(name)
    cfg = _swarm(sensing=SENSING, observation={
        "max_neighbors": 6, "sensing_radius": 12.0, "cell_capacity": 24,
        "relative_velocity": True}) if sensing else _swarm()
    got, sim = _sim_rollout(xp, cfg, None)
    want, _ = _sim_rollout(xp, cfg, "all_pairs")
    assert sim.neighbours == "cells" and "cell_overflow" in sim.info_keys
    assert sum(int(r["done"].sum()) for r in want[1:]) >= 3  # crosses episode ends
    assert sum(float(r["collisions"].sum()) for r in want) > 0  # contacts happen
    assert sum(float(r["collision_events"].sum()) for r in want) > 0
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        np.testing.assert_array_equal(g.pop("cell_overflow"), 0)
        assert set(g) == set(w)
        radius = sim.sensing_radius
        assert np.all(w["min_distance"] <= radius)  # the case where both apply
        for key in w:
            if key in ("reward", "reward_proximity"):  # a sum over other candidates: 1e-12
                np.testing.assert_allclose(g[key], w[key], rtol=0, atol=1e-12,
                                           err_msg=f"{key} at step {k}")
            else:
                _same(name, g[key], w[key], f"{key} at step {k}")


def test_derive_and_observe_under_jit_equal_all_pairs():
    """The cell list's derive and observation compiled by JAX (one state of the dense fleet;
    the whole run under jit is the slow test above): the same slots, contacts and
    observation as the all-pairs path within 2 ulp."""
    xp = _namespace("jax")
    import jax

    from uuv_marl.core import Sim, initial_keys

    cfg = _swarm()
    out = {}
    with backend.x64(xp):
        for mode in ("cells", "all_pairs"):
            sim = Sim(cfg, xp, neighbours=mode)
            state = sim.init(initial_keys(np.random.SeedSequence(5).spawn(3)))

            def run(st, sim=sim):
                der = sim.derive(st)
                terms = sim.reward_terms(st, der)
                return sim.observe(st, der), terms["collisions"], terms["min_distance"]

            out[mode] = [backend.to_numpy(x) for x in jax.jit(run)(state)]
    for g, w, what in zip(out["cells"], out["all_pairs"], ("obs", "collisions", "min_d"),
                          strict=True):
        _same("jax", g, w, what)
    assert out["all_pairs"][1].sum() > 0  # contacts at the start of the dense fleet


def test_min_distance_beyond_the_radius_reports_the_radius():
    xp = _namespace("numpy")
    cfg = _swarm(initial={"spread": 0.0, "min_separation": 0.3},
                 formation={"offsets": "square", "scale": 5.0})
    got, sim = _sim_rollout(xp, cfg, None, steps=3)
    want, _ = _sim_rollout(xp, cfg, "all_pairs", steps=3)
    for g, w in zip(got, want, strict=True):
        assert np.all(w["min_distance"] > sim.sensing_radius)  # 5 m apart: none within 3 m
        np.testing.assert_array_equal(g["min_distance"], sim.sensing_radius)


def test_cell_overflow_is_reported():
    xp = _namespace("numpy")
    cfg = _swarm(observation={"max_neighbors": 6, "sensing_radius": 3.0, "cell_capacity": 1})
    got, _ = _sim_rollout(xp, cfg, None, steps=2)
    assert all(r["cell_overflow"].min() > 0 for r in got)  # every copy, every vehicle's row


def test_cells_config_errors():
    from uuv_marl.core import Sim
    from uuv_marl.errors import ConfigError

    with pytest.raises(ConfigError, match="observation.cell_capacity"):
        _swarm(observation={"max_neighbors": 6, "cell_capacity": 0})
    with pytest.raises(ConfigError, match="observation.max_neighbors"):
        _swarm(observation={"max_neighbors": 23, "cell_capacity": 4})
    with pytest.raises(ConfigError, match="observation.max_neighbors"):
        Sim(_swarm(n_vehicles=40, observation={"max_neighbors": 30, "cell_capacity": 1}))
    with pytest.raises(ValueError, match="cell_capacity"):
        Sim(_swarm(observation={"max_neighbors": 6}), neighbours="cells")


COMM = {  # range-limited links with loss and delay (the sparse channel's every branch)
    "ranged_loss": {"neighbours": {"range": 2.5, "loss": {"kind": "bernoulli", "rate": 0.3}}},
    "bursty_delay": {"neighbours": {"range": 3.0, "delay": {"kind": "uniform", "min_steps": 0,
                                                            "max_steps": 3},
                                    "loss": {"kind": "gilbert_elliott"}},
                     "leader": {"loss": {"kind": "bernoulli", "rate": 0.2}}},
}


@pytest.mark.parametrize("name", [
    "numpy", "torch", pytest.param("jax", marks=pytest.mark.slow)])  # 2 compiles: minutes
@pytest.mark.parametrize("comm", sorted(COMM))
def test_links_on_the_cells_equal_the_dense_channel(name, comm):
    """The cell list's channel keeps per-link state on the configured graph's links only
    (N, L): the same messages, losses, delays and ages as the (N, N) channel."""
    if name == "jax" and comm != "bursty_delay":
        pytest.skip("one compiled scenario: the delayed one covers the ring buffers")
    xp = _namespace(name)
    cfg = _swarm(communication=COMM[comm],
                 graph={"adjacency": "random_geometric", "radius": 0.45, "seed": 1,
                        "leader_access": "first"})
    got, sim = _sim_rollout(xp, cfg, None)
    want, ref = _sim_rollout(xp, cfg, "all_pairs")
    assert sim.comm is not None and sim.comm.neighbours.sparse
    assert "lambda2" in ref.info_keys and "lambda2" not in sim.info_keys
    possible = sim.formation.adjacency.sum() * 3  # every link up, in the 3 copies
    assert 0 < min(float(r["links_up"].sum()) for r in want) < possible  # the range cuts
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        np.testing.assert_array_equal(g.pop("cell_overflow"), 0)
        w.pop("lambda2")
        assert set(g) == set(w)
        for key in w:
            if key in ("reward", "reward_proximity", "message_age"):  # sums: 1e-12
                np.testing.assert_allclose(g[key], w[key], rtol=0, atol=1e-12,
                                           err_msg=f"{key} at step {k}")
            else:
                _same(name, g[key], w[key], f"{key} at step {k}")


def test_scores_on_the_cells_equal_the_all_pairs_scores():
    """The rollout's pair scores from the cell list (pair_min, pair_events) give the
    min_distance (capped at the sensing radius) and collision_events that all pairs of the
    recorded positions give."""
    from uuv_marl import metrics
    from uuv_marl.baselines.controllers import FormationController
    from uuv_marl.baselines.evaluation import score_series
    from uuv_marl.baselines.rollout import rollout
    from uuv_marl.tasks import EvalSettings

    cfg = _swarm(max_cycles=60, initial={"spread": 1.5, "min_separation": 0.0})
    series = rollout(cfg, FormationController(cfg, "none"), batch=3, seed=[3, 4, 5])
    settings = EvalSettings(episodes=3, after=0.1)
    got = score_series(cfg, series, settings, observer=False)
    want = metrics.summarize({"p": series["p"]}, cfg.dt, r_c=cfg.collision_radius,
                             n_spatial=cfg.n_spatial)
    assert want["collision_events"].sum() > 0  # pairs meet (no APF)
    np.testing.assert_array_equal(got["collision_events"], want["collision_events"])
    np.testing.assert_array_equal(got["min_distance"],
                                  np.minimum(want["min_distance"], 3.0))
    np.testing.assert_array_equal(got["cell_overflow"], 0)
