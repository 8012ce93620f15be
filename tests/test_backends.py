"""One meaning across backends: the core on JAX (jit) and torch equals numpy float64.

Over 1,000 steps with autoresets (max_cycles 250, and contacts ending episodes where
``terminate_on_collision``), random actions, for the scenario features that exercise every
code path: the paper's 3-D and 2-D scenarios, a Gauss-Markov current per vehicle (the
counter-based noise), waves and a constant term, a capped neighbour list (slots sorted by
distance per copy), random starts (the rejection loop) and communication (Gilbert-Elliott
loss, random delays, range-limited links, a delayed leader broadcast) with noisy sensors, and
a heterogeneous fleet (per-vehicle τ_max).
float64 must agree to 1e-12 relative; float32 to the tolerance stated in ``FLOAT32_RTOL``
over 200 steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.vector import FormationVectorEnv

B, STEPS = 5, 1000
FLOAT32_RTOL = 2e-4  # measured 1.0e-5 to 2.1e-5 (|a - b| / (1 + |b|)) over 200 steps

SCENARIOS = {
    "paper_3d": dict(config="paper_3d"),
    "paper_2d": dict(config="paper_2d"),
    "current_capped": dict(
        config="formation_3d", n_vehicles=6, observation={"max_neighbors": 2},
        disturbance=[{"kind": "gauss_markov", "sigma": 0.5, "tau_c": 2.0, "per_vehicle": True},
                     {"kind": "waves", "per_vehicle": True}, {"kind": "constant", "value": 0.1}],
        initial={"spread": 1.5, "min_separation": 0.7}, terminate_on_collision=True),
    "challenge": dict(config="challenge_current"),
    "comm_sensing": dict(  # bursty loss, random delays, range-limited links, a delayed
        config="comm_bursty", initial={"noise": 2.0},  # leader, every sensor noisy
        observation={"relative_velocity": True, "sensing_radius": 3.0},
        sensing={"position": {"noise": 0.1, "bias": 0.05, "interval": 3},
                 "velocity": {"noise": 0.02, "bias": 0.01},
                 "relative": {"position_noise": 0.05, "velocity_noise": 0.02}},
        communication={"neighbours": {"delay": {"kind": "uniform", "min_steps": 0,
                                                "max_steps": 6}, "range": 9.0},
                       "leader": {"delay": {"kind": "fixed", "steps": 4}, "range": 25.0}}),
    "heterogeneous": dict(  # each vehicle saturates at its own limits (uniform actions
        config="paper_3d",  # in [-1, 1] reach them all)
        tau_max=[[60.0] * 5, [24.0] * 5, [60.0, 30.0, 10.0, 5.0, 2.0], [3.0] * 5]),
}


def _run(xp, cfg, dtype, actions):
    with backend.x64(xp):
        sim = Sim(cfg, xp, getattr(xp, dtype))
        step = sim.env_step
        if backend.is_jax(xp):
            import jax
            step = jax.jit(step)
        state = sim.init(initial_keys(np.random.SeedSequence(3).spawn(B)))
        out = []
        for a in actions:
            res = step(state, xp.asarray(a, dtype=sim.dtype))
            state = res.state
            out.append([backend.to_numpy(x).astype(np.float64) for x in
                        (res.obs, res.reward, res.final_obs, res.infos["min_distance"])]
                       + [backend.to_numpy(res.done)])
        return out


def _actions(cfg, steps):
    rng = np.random.default_rng(0)
    return rng.uniform(-1, 1, (steps, cfg.n_vehicles, cfg.n_dof, B))


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def scenario(request):
    spec = dict(SCENARIOS[request.param])
    cfg = load_config(spec.pop("config"), max_cycles=250, **spec)
    actions = _actions(cfg, STEPS)
    return cfg, actions, _run(namespace("numpy"), cfg, "float64", actions)


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_float64_equals_numpy(scenario, name):
    pytest.importorskip(name)
    cfg, actions, ref = scenario
    got = _run(namespace(name), cfg, "float64", actions)
    resets = sum(int(r[-1].sum()) for r in ref)
    assert resets >= 2 * B  # the run crosses episode ends
    for k, (g, r) in enumerate(zip(got, ref, strict=True)):
        np.testing.assert_array_equal(g[-1], r[-1], err_msg=f"done flags at step {k}")
        for x, y in zip(g[:-1], r[:-1], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")


@pytest.mark.parametrize("name", ["numpy", "jax", "torch"])
def test_float32_within_tolerance(scenario, name):
    """float32 against float64. Not for the capped scenario: which neighbour fills a slot is
    a discontinuous choice (sorted distances), so float32 may pick another near-tie there."""
    pytest.importorskip(name)
    cfg, actions, ref = scenario
    if cfg.observation.max_neighbors is not None:
        pytest.skip("slot order is a discontinuous function of the state")
    got = _run(namespace(name), cfg, "float32", actions[:200])
    for g, r in zip(got, ref[:200], strict=True):
        for x, y in zip(g[:-1], r[:-1], strict=True):
            np.testing.assert_allclose(x, y, rtol=FLOAT32_RTOL, atol=FLOAT32_RTOL)


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_vector_env_backends_match_numpy(name):
    """The public view: same seed, same actions -> the numpy vector env's numbers."""
    pytest.importorskip(name)
    kw = dict(num_envs=3, max_cycles=40, terminate_on_collision=True)
    ref = FormationVectorEnv("paper_3d", **kw)
    other = FormationVectorEnv("paper_3d", backend=name, dtype="float64", **kw)
    first = FormationVectorEnv("paper_3d", backend=name, dtype="float64", layout="batch_last",
                               **kw)
    o_ref, _ = ref.reset(seed=4)
    o, _ = other.reset(seed=4)
    o_last, _ = first.reset(seed=4)
    np.testing.assert_allclose(backend.to_numpy(o), o_ref, rtol=1e-6)
    rng = np.random.default_rng(1)
    for _ in range(60):
        a = rng.uniform(-1, 1, (3, 4, 5)).astype(np.float32)
        o_ref, r_ref, te_ref, tr_ref, i_ref = ref.step(a)
        o, r, te, tr, i = other.step(namespace(name).asarray(a))
        o_last, r_last, *_ = first.step(namespace(name).asarray(np.moveaxis(a, 0, -1)))
        np.testing.assert_allclose(backend.to_numpy(o), o_ref, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(backend.to_numpy(r), r_ref, rtol=1e-12)
        np.testing.assert_array_equal(backend.to_numpy(tr), tr_ref)
        np.testing.assert_array_equal(backend.to_numpy(i["done"]), i_ref["done"])
        # two compiled programs: XLA may fuse them differently (1 ulp)
        np.testing.assert_allclose(np.moveaxis(backend.to_numpy(o_last), -1, 0),
                                   backend.to_numpy(o), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(backend.to_numpy(r_last).T, backend.to_numpy(r), rtol=1e-14)


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_backend_rejects_bad_actions(name):
    pytest.importorskip(name)
    env = FormationVectorEnv("paper_3d", num_envs=2, backend=name)
    env.reset(seed=0)
    xp = namespace(name)
    with pytest.raises(ValueError, match=r"shape"):
        env.step(xp.zeros((2, 4, 4)))
    bad = np.zeros((2, 4, 5), dtype=np.float32)
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"uuv_2 \(copy 1\)"):
        env.step(xp.asarray(bad))


def test_plant_on_a_backend_it_does_not_declare_is_refused(monkeypatch):
    """A plant kind names its backends (``Plant.backends``); the Sim refuses the others
    (the built-in 5-DOF plant runs on all three: tests/test_nonlinear_backends.py)."""
    pytest.importorskip("torch")
    from uuv_marl.core.plants import Nonlinear5DOF
    monkeypatch.setattr(Nonlinear5DOF, "backends", ("numpy",))
    cfg = load_config("paper_3d", plant={"kind": "nonlinear_5dof"})
    with pytest.raises(ValueError, match="plant.kind"):
        Sim(cfg, namespace("torch"))


def test_closed_env_refuses_calls():
    with FormationVectorEnv("paper_3d", num_envs=2) as env:
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((2, 4, 5)))


def test_sharded_jax_vector_env_matches_numpy():
    """shard=True places the copies on every local JAX device (one here unless XLA_FLAGS
    asks for more); the numbers stay the numpy ones."""
    jax = pytest.importorskip("jax")
    b = 2 * len(jax.devices())
    ref = FormationVectorEnv("paper_3d", num_envs=b, max_cycles=20)
    env = FormationVectorEnv("paper_3d", num_envs=b, backend="jax", shard=True,
                             dtype="float64", max_cycles=20)
    ref.reset(seed=2)
    env.reset(seed=2)
    for k in range(25):
        a = np.random.default_rng(k).uniform(-1, 1, (b, 4, 5)).astype(np.float32)
        _, r_ref, *_ = ref.step(a)
        _, r, *_ = env.step(a)
        np.testing.assert_allclose(backend.to_numpy(r), r_ref, rtol=1e-12)
    with pytest.raises(ValueError, match="shard"):
        FormationVectorEnv("paper_3d", num_envs=2, shard=True)


@pytest.mark.slow  # torch.compile takes 20-40 s on 2 cores
def test_torch_compiled_vector_env_equals_eager():
    pytest.importorskip("torch")
    kw = dict(num_envs=4, backend="torch", dtype="float64", max_cycles=30)
    eager = FormationVectorEnv("paper_3d", **kw)
    comp = FormationVectorEnv("paper_3d", compile=True, **kw)
    eager.reset(seed=5)
    comp.reset(seed=5)
    for k in range(40):  # crosses an autoreset
        a = namespace("torch").asarray(np.random.default_rng(k).uniform(-1, 1, (4, 4, 5)))
        o1, r1, *_ = eager.step(a)
        o2, r2, *_ = comp.step(a)
        np.testing.assert_allclose(backend.to_numpy(o2), backend.to_numpy(o1), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(backend.to_numpy(r2), backend.to_numpy(r1), rtol=1e-12)
