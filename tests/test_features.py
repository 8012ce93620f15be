"""The world-feature interface and the reward-term registry: a new feature is one class plus
one registry line, a new reward term one function plus one registry line; the RL step is one
non-resetting transition plus the autoreset."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from uuv_marl.config import load_config
from uuv_marl.core import Sim, initial_keys, namespace
from uuv_marl.core import sim as sim_module
from uuv_marl.core.features import Feature
from uuv_marl.core.rewards import REWARD_TERMS
from uuv_marl.envs.formation_v0 import parallel_env
from uuv_marl.fleet import seed_sequences
from uuv_marl.vector import FormationVectorEnv

XP = namespace("numpy")
LIMIT = 3  # the beacon ends an episode after this many steps


class Beacon(Feature):
    """A tiny world feature: a per-copy step counter in ``State.extra["beacon"]``, reported
    as an info term, ending the episode at LIMIT steps."""

    name = "beacon"
    info_keys = ("beacon_count",)
    can_terminate = True

    @classmethod
    def build(cls, sim: Sim) -> Beacon:
        return cls()

    def start(self, sim: Sim, state: Any, der: Any) -> Any:
        return self.put(state, sim.zeros(state.t.shape, sim.xp.int64))

    def step(self, sim: Sim, old: Any, new: Any, der: Any) -> Any:
        return self.put(new, self.get(old) + 1)

    def terms(self, sim: Sim, state: Any, der: Any) -> dict[str, Any]:
        count = sim.xp.astype(self.get(state), sim.dtype)
        return {"beacon_count": count[None] + sim.zeros((sim.n, 1))}

    def terminated(self, sim: Sim, state: Any) -> Any:
        return self.get(state) >= LIMIT


def depth_penalty(sim: Sim, state: Any, der: Any, metrics: dict[str, Any]) -> Any:
    """A tiny reward term: -|z| of every vehicle (3-D)."""
    return -sim.xp.abs(state.p[:, 2])


@pytest.fixture
def beacon(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sim_module.FEATURES, "beacon", Beacon.build)  # the one registry line


@pytest.fixture
def depth(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(REWARD_TERMS, "reward_depth", depth_penalty)  # the one registry line


def _keys(b: int) -> np.ndarray:
    return initial_keys(seed_sequences(3, b))


def _action(sim: Sim, b: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.2, 1.2, (sim.n, sim.d, b))


@pytest.mark.usefixtures("beacon")
def test_feature_is_registered_stepped_reported_and_ends_episodes() -> None:
    sim = Sim(load_config("paper_3d"))
    assert sim.info_keys[-1] == "beacon_count" and sim.can_terminate
    st = sim.init(_keys(2))
    assert st.extra["beacon"].tolist() == [0, 0]
    for k in range(1, LIMIT + 1):
        out = sim.env_step(st, _action(sim, 2, k))
        np.testing.assert_array_equal(out.infos["beacon_count"], np.full((sim.n, 2), k))
        assert out.done.tolist() == [k == LIMIT] * 2
        st = out.state
    assert out.terminated.all() and not out.truncated.any()
    assert st.extra["beacon"].tolist() == [0, 0]  # the autoreset started the feature again
    assert st.episode.tolist() == [1, 1]


@pytest.mark.usefixtures("beacon")
def test_feature_state_follows_the_partial_reset() -> None:
    sim = Sim(load_config("paper_3d"))
    st = sim.step(sim.init(_keys(3)), sim.scale_action(_action(sim, 3)))
    st = sim.reset(st, np.array([False, True, False]))
    assert st.extra["beacon"].tolist() == [1, 0, 1]


@pytest.mark.usefixtures("beacon")
def test_feature_reaches_every_view() -> None:
    env = parallel_env("paper_3d")
    _, infos = env.reset(seed=1)
    assert infos["uuv_0"]["beacon_count"] == 0.0
    for _ in range(LIMIT):
        _, _, term, _, infos = env.step({a: np.zeros(env.cfg.n_dof) for a in env.agents})
    assert infos["uuv_0"]["beacon_count"] == LIMIT and all(term.values())
    with FormationVectorEnv("paper_3d", num_envs=2) as venv:
        venv.reset(seed=1)
        for _ in range(LIMIT):
            _, _, term, _, infos = venv.step(np.zeros(venv.action_space.shape))
        assert term.all() and "final_obs" in infos
        np.testing.assert_array_equal(infos["beacon_count"], np.full((2, venv.n_agents), LIMIT))


@pytest.mark.usefixtures("depth")
def test_reward_term_is_registered_and_added_to_the_reward(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    cfg = load_config("paper_3d")
    sim = Sim(cfg)
    assert "reward_depth" in sim.info_keys
    monkeypatch.delitem(REWARD_TERMS, "reward_depth")
    plain = Sim(cfg)
    assert "reward_depth" not in plain.info_keys
    st = sim.init(_keys(2))
    a = _action(sim, 2)
    with_term, without = sim.transition(st, a), plain.transition(st, a)
    depth_term = -np.abs(with_term.state.p[:, 2])
    np.testing.assert_array_equal(with_term.terms["reward_depth"], depth_term)
    np.testing.assert_array_equal(with_term.reward, without.reward + depth_term)


def test_env_step_is_the_transition_plus_the_autoreset() -> None:
    sim = Sim(load_config("paper_3d", max_cycles=2))
    st = sim.init(_keys(2))
    for k in range(3):
        a = _action(sim, 2, k)
        tr, out = sim.transition(st, a), sim.env_step(st, a)
        for field in ("reward", "terminated", "truncated", "done"):
            np.testing.assert_array_equal(getattr(tr, field), getattr(out, field))
        np.testing.assert_array_equal(tr.obs, out.final_obs)
        expected = sim.autoreset(tr.state, tr.done)
        np.testing.assert_array_equal(out.obs, sim.observe_state(expected))
        np.testing.assert_array_equal(out.state.p, expected.p)
        assert tr.truncated.tolist() == [k == 1] * 2
        st = out.state


def test_outputs_at_reset_match_the_parts() -> None:
    sim = Sim(load_config("obstacle_field"))
    st = sim.init(_keys(2))
    tr = sim.outputs(st)
    der = sim.derive(st)
    np.testing.assert_array_equal(tr.obs, sim.observe(st, der))
    terms = sim.reward_terms(st, der)
    assert list(tr.terms) == list(sim.info_keys) == list(terms)
    np.testing.assert_array_equal(tr.reward, Sim.total_reward(terms))
    assert not tr.done.any()


@pytest.mark.usefixtures("beacon")
def test_feature_state_jits_through_the_autoreset_on_jax() -> None:
    jax = pytest.importorskip("jax")
    from uuv_marl.core import backend
    xp = namespace("jax")
    with backend.x64(xp):
        sim = Sim(load_config("paper_3d"), xp)
        st = sim.init(_keys(2))
        step = jax.jit(lambda s, a: sim.env_step(s, a, final_obs=False))
        for k in range(1, LIMIT + 1):
            out = step(st, xp.asarray(_action(sim, 2, k)))
            st = out.state
        np.testing.assert_array_equal(np.asarray(out.infos["beacon_count"]), LIMIT)
        assert np.asarray(out.done).all() and np.asarray(st.extra["beacon"]).tolist() == [0, 0]
