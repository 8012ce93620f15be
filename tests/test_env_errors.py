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
