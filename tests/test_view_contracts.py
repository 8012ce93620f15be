"""Contracts every view keeps (issue 24): a non-finite action never poisons a state (refused
where the view sees the action on the host, neutralized and counted inside a compiled step),
finite actions give the same bits as before the check, ``final_obs`` follows Gymnasium's
``SAME_STEP`` convention on every backend, and the TorchRL env ends at ``max_cycles``."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.core import Sim, initial_keys, namespace
from uuv_marl.fleet import seed_sequences
from uuv_marl.vector import FormationVectorEnv

SMALL = dict(max_cycles=4)


@pytest.fixture
def x64() -> Any:
    jax = pytest.importorskip("jax")
    with jax.enable_x64(True):
        yield jax


def _actions(seed: int, shape: tuple[int, ...]) -> np.ndarray:
    """Finite actions, some outside [-1, 1] (the clip is part of the scaled path)."""
    return np.random.default_rng(seed).uniform(-1.5, 1.5, shape)


def _reference(sim: Sim, state: Any, action: Any) -> Any:
    """The step as composed before the non-finite check: outputs(step_derive(clip(a) τ_max))."""
    return sim.outputs(*sim.step_derive(state, sim.xp.clip(action, -1.0, 1.0) * sim.tau_max))


def _rollout_pairs(sim: Sim, conv: Any, wrap: Any = lambda f: f) -> None:
    """Five steps of ``transition`` and of the reference from the same states: equal bits."""
    new, old = wrap(sim.transition), wrap(lambda s, a: _reference(sim, s, a))
    st = sim.init(initial_keys(seed_sequences(3, 2)))
    for t in range(5):
        a = conv(_actions(t, (sim.n, sim.d, 2)))
        got, want = new(st, a), old(st, a)
        for x, y in ((got.obs, want.obs), (got.reward, want.reward), (got.state.p, want.state.p),
                     (got.state.v, want.state.v), *((got.terms[k], want.terms[k])
                                                    for k in sim.info_keys)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert not np.asarray(got.nonfinite).any()
        st = got.state


def test_finite_actions_give_the_same_bits_on_numpy() -> None:
    _rollout_pairs(Sim(load_config("paper_3d", **SMALL)), np.asarray)


def test_finite_actions_give_the_same_bits_on_torch() -> None:
    torch = pytest.importorskip("torch")
    sim = Sim(load_config("paper_3d", **SMALL), namespace("torch"), torch.float64)
    _rollout_pairs(sim, torch.as_tensor)


def test_finite_actions_give_the_same_bits_under_jit(x64: Any) -> None:
    sim = Sim(load_config("paper_3d", **SMALL), namespace("jax"))
    _rollout_pairs(sim, x64.numpy.asarray, x64.jit)


@pytest.fixture
def functional(x64: Any) -> Any:
    old = x64.config.jax_enable_x64
    x64.config.update("jax_enable_x64", True)
    from uuv_marl.functional import FunctionalEnv
    yield FunctionalEnv("paper_3d", dtype="float64", **SMALL)
    x64.config.update("jax_enable_x64", old)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_functional_env_under_jit_neutralizes_and_counts_nonfinite_actions(
        functional: Any, bad: float) -> None:
    import jax
    import jax.numpy as jnp
    env = functional
    step = jax.jit(env.step)
    _, state = env.reset(jax.random.key(0))
    _, ref = env.reset(jax.random.key(0))
    action = _actions(0, (env.n_agents, env.n_dof))
    poisoned = action.copy()
    poisoned[1, 2] = poisoned[2, 0] = bad
    zeroed = np.where(np.isfinite(poisoned), poisoned, 0.0)
    total = 0
    for t in range(6):  # past max_cycles: the count survives the autoreset
        a = poisoned if t % 2 == 0 else action
        obs, state, reward, _, info = step(None, state, jnp.asarray(a))
        obs_ref, ref, reward_ref, _, _ = step(None, ref, jnp.asarray(zeroed if t % 2 == 0
                                                                     else action))
        assert np.isfinite(np.asarray(obs)).all() and np.isfinite(np.asarray(reward)).all()
        np.testing.assert_allclose(np.asarray(obs), np.asarray(obs_ref), rtol=1e-12, atol=1e-12)
        expected = [0, 1, 1, 0] if t % 2 == 0 else [0, 0, 0, 0]
        assert np.asarray(info["nonfinite_action"]).tolist() == expected
        total += sum(expected)
        assert int(info["nonfinite_actions"]) == total


def test_functional_env_count_is_part_of_a_scan_carry(functional: Any) -> None:
    import jax
    import jax.numpy as jnp
    env = functional
    _, state = env.reset(jax.random.key(1))
    acts = jnp.full((5, env.n_agents, env.n_dof), jnp.nan)

    def body(s: Any, a: Any) -> Any:
        _, s, r, _, info = env.step(None, s, a)
        return s, (r, info["nonfinite_actions"])

    _, (rewards, counts) = jax.jit(lambda s: jax.lax.scan(body, s, acts))(state)
    assert np.isfinite(np.asarray(rewards)).all()
    assert np.asarray(counts).tolist() == [20 * (t + 1) for t in range(5)]


@pytest.mark.parametrize("backend", ["numpy", "jax", "torch"])
def test_vector_env_refuses_nonfinite_actions_with_the_eager_error(backend: str) -> None:
    if backend != "numpy":
        pytest.importorskip(backend)
    env = FormationVectorEnv("paper_3d", num_envs=2, backend=backend, **SMALL)
    env.reset(seed=0)
    action = np.zeros((2, 4, 5), dtype=np.float32)
    action[1, 2, 4] = np.nan
    if backend == "jax":
        import jax.numpy as jnp
        action = jnp.asarray(action)
    elif backend == "torch":
        import torch
        action = torch.as_tensor(action)
    with pytest.raises(ValueError, match=r"action for agent uuv_2 \(copy 1\): got .*nan.*; "
                                         r"allowed: finite numbers"):
        env.step(action)
    env.close()


# ------------------------------------------------------------------------ final_obs
@pytest.mark.parametrize("backend", ["numpy", "jax", "torch"])
def test_final_obs_only_on_steps_where_a_copy_ended(backend: str) -> None:
    """Gymnasium 1.x SAME_STEP (SyncVectorEnv): ``final_obs`` is added where an env ended;
    the masks are there at every step."""
    if backend != "numpy":
        pytest.importorskip(backend)
    env = FormationVectorEnv("paper_3d", num_envs=2, backend=backend, **SMALL)
    env.reset(seed=0)
    for k in range(1, 6):
        _, _, term, trunc, infos = env.step(np.zeros((2, 4, 5), dtype=np.float32))
        ended = bool(np.asarray(term).any() or np.asarray(trunc).any())
        assert ended == (k == 4)
        assert ("final_obs" in infos) == ended == ("final_observation" in infos)
        assert "_final_obs" in infos and "done" in infos
        assert np.asarray(infos["_final_obs"]).tolist() == [ended, ended]
    env.close()


# ------------------------------------------------------------------------ TorchRL
@pytest.fixture
def torchrl_env() -> Any:
    pytest.importorskip("torchrl")
    from uuv_marl.agents.torchrl_env import FormationTorchRLEnv
    env = FormationTorchRLEnv("paper_3d", num_envs=2, seed=0, **SMALL)
    yield env
    env.close()


def _zero_action(env: Any) -> Any:
    import torch
    td = env.reset()
    td.set(("agents", "action"), torch.zeros(2, 4, 5))
    return td


def test_torchrl_env_truncates_at_max_cycles_and_refuses_a_step_past_it(torchrl_env: Any
                                                                       ) -> None:
    env = torchrl_env
    td = _zero_action(env)
    for k in range(1, 5):
        out = env.step(td)["next"]
        assert out["truncated"].flatten().tolist() == [k == 4] * 2
    p = env.sim_state.p.clone()
    with pytest.raises(RuntimeError, match=r"copies \[0, 1\] whose episode ended"):
        env.step(td)
    assert (env.sim_state.p == p).all()  # nothing integrated


def test_torchrl_env_step_and_maybe_reset_runs_past_max_cycles(torchrl_env: Any) -> None:
    env = torchrl_env
    td = _zero_action(env)
    for k in range(1, 10):
        out, td = env.step_and_maybe_reset(td)
        assert out["next", "truncated"].flatten().tolist() == [k % 4 == 0] * 2
        assert int(env.sim_state.steps.max()) == k % 4


def test_torchrl_env_partial_reset_lets_only_the_reset_copy_step(torchrl_env: Any) -> None:
    import torch
    env = torchrl_env
    td = _zero_action(env)
    for _ in range(4):
        env.step(td)
    mask = td.empty()
    mask.set("_reset", torch.tensor([[True], [False]]))
    env.reset(mask)
    with pytest.raises(RuntimeError, match=r"copies \[1\]"):
        env.step(td)


def test_torchrl_env_refuses_nonfinite_actions(torchrl_env: Any) -> None:
    env = torchrl_env
    td = _zero_action(env)
    td.get(("agents", "action"))[0, 1, 3] = float("inf")
    with pytest.raises(ValueError, match=r"action for agent uuv_1 \(copy 0\): got .*inf"):
        env.step(td)
    assert np.isfinite(env.sim_state.p.numpy()).all()
