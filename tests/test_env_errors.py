"""Malformed actions and calls on the PettingZoo and vector envs: clear errors naming the agent."""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import formation_v0
from uuv_marl.vector import FormationVectorEnv


@pytest.fixture
def env():
    e = formation_v0.parallel_env("paper_3d")
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("bad, match", [
    (np.zeros((4, 5)), r"actions: got ndarray; allowed: a dict"),
    ([np.zeros(5)] * 4, r"actions: got list; allowed: a dict"),
    ({1: np.zeros(5)}, r"unknown agent 1"),
    ({"uuv_9": np.zeros(5)}, r"unknown agent 'uuv_9'"),
])
def test_pettingzoo_rejects_malformed_action_containers(env, bad, match):
    with pytest.raises(ValueError, match=match):
        env.step(bad)


@pytest.mark.parametrize("value, match", [
    ("abc", r"action for agent uuv_2: got 'abc'"),
    ([1.0, "x", 0, 0, 0], r"action for agent uuv_2"),
    (np.zeros(4), r"action for agent uuv_2: got shape \(4,\)"),
    (np.array([0, 0, np.nan, 0, 0]), r"action for agent uuv_2 \(copy 0\)"),
])
def test_pettingzoo_names_the_agent_of_a_bad_action(env, value, match):
    actions = {a: np.zeros(5) for a in env.agents}
    actions["uuv_2"] = value
    with pytest.raises(ValueError, match=match):
        env.step(actions)


def test_vector_env_seed_errors_are_ours():
    vec = FormationVectorEnv("paper_3d", num_envs=2)
    for bad in (1.5, -1, [0], "7", [0, -3]):
        with pytest.raises(ValueError, match=r"^seed: got"):
            vec.reset(seed=bad)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((2, 4, 5)))
    with pytest.raises(ValueError, match="options"):
        vec.reset(seed=0, options={"x": 1})
    vec.close()
    with pytest.raises(RuntimeError, match="closed"):
        vec.reset(seed=0)


def test_hopeless_random_geometric_radius_is_refused_at_once():
    import time

    from uuv_marl import load_config
    from uuv_marl.errors import ConfigError

    start = time.perf_counter()
    with pytest.raises(ConfigError, match=r"graph\.radius.*connectivity threshold"):
        load_config("formation_3d", n_vehicles=2000,
                    graph={"adjacency": "random_geometric", "radius": 0.001})
    assert time.perf_counter() - start < 2.0
    load_config("formation_3d", n_vehicles=12,  # a feasible radius still loads
                graph={"adjacency": "random_geometric", "radius": 0.6, "seed": 1})


BOOL_AND_COMPLEX = [np.ones(5, dtype=bool), np.full(5, 0.5 + 0.5j)]


@pytest.mark.parametrize("value", BOOL_AND_COMPLEX, ids=["bool", "complex"])
def test_pettingzoo_refuses_boolean_and_complex_actions(env, value):
    # a boolean acts as 0/1 and a complex number loses its imaginary part: both silently
    actions = {a: np.zeros(5) for a in env.agents}
    actions["uuv_2"] = value
    with pytest.raises(ValueError, match=r"action for agent uuv_2: action: got dtype"):
        env.step(actions)


@pytest.mark.parametrize("backend", ["numpy", "jax", "torch"])
@pytest.mark.parametrize("kind", ["bool", "complex"])
def test_vector_env_refuses_boolean_and_complex_actions(backend, kind):
    if backend != "numpy":
        pytest.importorskip(backend)
    vec = FormationVectorEnv("paper_3d", num_envs=2, backend=backend)
    vec.reset(seed=0)
    shape = vec.action_space.shape
    value = np.ones(shape, dtype=bool) if kind == "bool" else np.full(shape, 0.5 + 0.5j)
    if backend == "jax":
        import jax.numpy as jnp
        value = jnp.asarray(value)
    elif backend == "torch":
        import torch
        value = torch.as_tensor(value)
    with pytest.raises(ValueError, match=f"action: got dtype .*{kind}"):
        vec.step(value)
    vec.close()


@pytest.mark.parametrize("kind", ["bool", "complex"])
def test_functional_and_torchrl_envs_refuse_boolean_and_complex_actions(kind):
    jnp = pytest.importorskip("jax.numpy")
    import jax

    from uuv_marl.functional import FunctionalEnv

    old = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)  # FunctionalEnv's int64 random streams
    try:
        fenv = FunctionalEnv("paper_3d")
        obs, state = fenv.reset(jax.random.key(0))
        bad = jnp.ones((4, 5), dtype=bool) if kind == "bool" else jnp.full((4, 5), 0.5 + 0.5j)
        with pytest.raises(ValueError, match=f"action: got dtype .*{kind}"):
            fenv.step(jax.random.key(1), state, bad)
        with pytest.raises(ValueError, match=f"action: got dtype .*{kind}"):
            jax.jit(fenv.step)(jax.random.key(1), state, bad)  # static: refused under jit
    finally:
        jax.config.update("jax_enable_x64", old)
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from uuv_marl.agents.torchrl_env import FormationTorchRLEnv

    tenv = FormationTorchRLEnv("paper_3d", num_envs=2)
    td = tenv.reset()
    dtype = torch.bool if kind == "bool" else torch.complex64
    td.set((tenv.group, "action"), torch.ones((2, 4, 5), dtype=dtype))
    with pytest.raises(ValueError, match=f"action: got dtype .*{kind}"):
        tenv.step(td)
