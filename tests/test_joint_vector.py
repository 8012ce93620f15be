"""The Gymnasium-contract vector view (uuv_marl.vector.JointVectorEnv, issue 24).

- it is, step for step, what Gymnasium's reference SyncVectorEnv over the joint single-agent
  view (CentralizedFormationEnv) returns, in both autoreset modes, with copies whose
  episodes end at different steps: observations, team rewards, flags, every info and mask,
  final_obs and final_info;
- Gymnasium's own vector wrappers run on it and do what they promise (RecordEpisodeStatistics,
  NormalizeReward, NormalizeObservation, ClipAction, RescaleAction, FlattenObservation,
  DictInfoToList, stacked); gymnasium 1.4 ships no checker for vector envs, so the space
  contract (batch_space of the single spaces, values inside them) is checked here;
- bad arguments name the field; FormationVectorEnv's NEXT_STEP mode keeps its episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import batch_space
from gymnasium.wrappers import vector as gvw

from uuv_marl.vector import FormationVectorEnv, JointVectorEnv
from uuv_marl.wrappers import CentralizedFormationEnv

MODES = [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP]
#: vehicles big enough to collide under random saturated actions, episodes ended by a
#: collision: copies end at different steps (asserted)
ENDING = {"max_cycles": 12, "terminate_on_collision": True, "collision_radius": 2.0,
          "safety_radius": 4.5, "initial": {"noise": 3.0}}
SEEDS = [11, 12, 13, 14]


def _pair(mode: AutoresetMode) -> tuple[JointVectorEnv, SyncVectorEnv]:
    joint = JointVectorEnv("paper_2d", len(SEEDS), autoreset_mode=mode, **ENDING)
    ref = SyncVectorEnv([lambda: CentralizedFormationEnv("paper_2d", **ENDING)] * len(SEEDS),
                        autoreset_mode=mode)
    return joint, ref


def _same_infos(ours: dict[str, Any], theirs: dict[str, Any], where: str,
                extra: frozenset[str] = frozenset({"vehicle_reward", "_vehicle_reward"})
                ) -> None:
    """Our per-vehicle infos are the reference's team means; masks and final keys equal;
    ours have ``extra`` keys besides."""
    assert set(ours) - set(theirs) == extra, where
    for key, value in theirs.items():
        if key == "final_obs":
            for mine, ref in zip(ours[key], value, strict=True):
                assert (mine is None) == (ref is None), where
                if ref is not None:
                    np.testing.assert_array_equal(mine.reshape(-1), ref, err_msg=where)
        elif key == "final_info":
            _same_infos(ours[key], value, f"{where} final_info", frozenset())
        elif key.startswith("_"):
            np.testing.assert_array_equal(ours[key], value, err_msg=f"{where} {key}")
        else:
            assert ours[key].shape == (len(SEEDS), 4), (where, key)
            np.testing.assert_allclose(ours[key].mean(axis=1), value, rtol=1e-12,
                                       atol=1e-12, err_msg=f"{where} {key}")


@pytest.mark.parametrize("mode", MODES, ids=[m.value for m in MODES])
def test_the_joint_view_is_sync_vector_env_of_the_joint_single_agent_view(
        mode: AutoresetMode) -> None:
    joint, ref = _pair(mode)
    assert joint.metadata["autoreset_mode"] is mode
    assert joint.observation_space == batch_space(joint.single_observation_space, 4)
    assert joint.action_space == batch_space(joint.single_action_space, 4)
    assert joint.single_observation_space.shape == (4, ref.single_observation_space.shape[0]
                                                    // 4)
    assert joint.single_action_space.shape == (4, joint.cfg.n_dof)
    obs, infos = joint.reset(seed=SEEDS)
    ref_obs, ref_infos = ref.reset(seed=SEEDS)
    np.testing.assert_array_equal(obs.reshape(4, -1), ref_obs)
    _same_infos(infos, ref_infos, "reset", frozenset())
    rng = np.random.default_rng(3)
    ended = []
    for t in range(30):
        action = rng.choice([-1.0, 1.0], joint.action_space.shape).astype(np.float32)
        out, want = joint.step(action), ref.step(action.reshape(4, -1))
        np.testing.assert_array_equal(out[0].reshape(4, -1), want[0], err_msg=str(t))
        assert out[0] in joint.observation_space, t
        assert out[1].shape == (4,) and out[1].dtype == np.float64
        np.testing.assert_allclose(out[1], want[1], rtol=1e-12, atol=1e-12, err_msg=str(t))
        np.testing.assert_allclose(out[4]["vehicle_reward"].mean(axis=1), out[1], rtol=1e-12)
        for ours, theirs in zip(out[2:4], want[2:4], strict=True):
            assert ours.dtype == bool and ours.shape == (4,)
            np.testing.assert_array_equal(ours, theirs, err_msg=str(t))
        _same_infos(out[4], want[4], f"step {t}")
        ended.append(np.logical_or(out[2], out[3]))
    ended = np.array(ended)
    assert any(0 < e.sum() < 4 for e in ended)  # copies ended at different steps
    assert (ended.sum(axis=0) >= 2).all()  # every copy ran more than one episode


def test_gymnasium_vector_wrappers_run_on_the_joint_view() -> None:
    b = 3
    env = gvw.RecordEpisodeStatistics(JointVectorEnv("paper_2d", b, max_cycles=5))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    total = np.zeros(b)
    for _ in range(5):
        _, reward, _, truncated, infos = env.step(
            rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        total += reward
    assert truncated.all() and infos["_episode"].all()
    np.testing.assert_allclose(infos["episode"]["r"], total, rtol=1e-6)
    np.testing.assert_array_equal(infos["episode"]["l"], 5)

    # clipping: out-of-range actions clipped by the wrapper are what the env steps
    clipped, plain = (gvw.ClipAction(JointVectorEnv("paper_2d", b)), JointVectorEnv("paper_2d", b))
    for e in (clipped, plain):
        e.reset(seed=1)
    wide = 3 * rng.standard_normal(plain.action_space.shape).astype(np.float32)
    np.testing.assert_array_equal(clipped.step(wide)[0], plain.step(np.clip(wide, -1, 1))[0])
    rescaled = gvw.RescaleAction(JointVectorEnv("paper_2d", b), np.float32(0), np.float32(2))
    rescaled.reset(seed=1)
    plain.reset(seed=1)
    half = rng.uniform(0, 2, plain.action_space.shape).astype(np.float32)
    np.testing.assert_allclose(rescaled.step(half)[0], plain.step(half - 1.0)[0], atol=1e-6)

    # the stateful wrappers, stacked (NormalizeObservation needs NEXT_STEP), and the rest
    stats = gvw.RecordEpisodeStatistics(JointVectorEnv(
        "paper_2d", b, autoreset_mode=AutoresetMode.NEXT_STEP, max_cycles=4))
    rewards = gvw.NormalizeReward(gvw.ClipAction(stats))
    observations = gvw.NormalizeObservation(rewards)
    stack = gvw.DictInfoToList(gvw.FlattenObservation(observations))
    obs, infos = stack.reset(seed=2)
    shape = stats.env.single_observation_space.shape
    assert obs.shape == (b, shape[0] * shape[1]) and isinstance(infos, list)
    seen = []
    for _ in range(40):
        obs, reward, terminated, truncated, infos = stack.step(
            rng.uniform(-2, 2, stack.action_space.shape).astype(np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward).all() and reward.shape == (b,)
        assert len(infos) == b and all(isinstance(i, dict) for i in infos)
        seen.append(obs)
    # normalized: the running statistics centre the observations, and count every step
    assert abs(float(np.mean(seen[10:]))) < 0.5
    assert observations.obs_rms.count > 40 * b and rewards.return_rms.count > 30
    assert stats.episode_count == 8 * b  # 40 steps: 8 episodes of 4 steps + a reset step


def test_normalize_observation_refuses_same_step_as_gymnasium_says() -> None:
    """Gymnasium's NormalizeObservation accepts NEXT_STEP envs only: the default SAME_STEP
    view is refused by the wrapper itself (its metadata says which mode it is)."""
    with pytest.raises(ValueError, match="NEXT_STEP"):
        gvw.NormalizeObservation(JointVectorEnv("paper_2d", 2))
    gvw.NormalizeObservation(JointVectorEnv("paper_2d", 2, autoreset_mode="NextStep"))


def test_next_step_keeps_the_episodes_of_same_step() -> None:
    """FormationVectorEnv(autoreset_mode=NEXT_STEP): the episodes of SAME_STEP, with one
    reset step (reward 0, action ignored) after each end, and no final_obs keys."""
    same = FormationVectorEnv("paper_2d", 3, **ENDING)
    nxt = FormationVectorEnv("paper_2d", 3, autoreset_mode=AutoresetMode.NEXT_STEP, **ENDING)
    sharded = FormationVectorEnv("paper_2d", 3, threads=3, autoreset_mode="NextStep",
                                 **ENDING)
    assert nxt.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert FormationVectorEnv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    zero = np.zeros(same.action_space.shape, np.float32)
    obs_s, _ = same.reset(seed=4)
    obs_n, _ = nxt.reset(seed=4)
    sharded.reset(seed=4)
    np.testing.assert_array_equal(obs_s, obs_n)
    for _ in range(2 * ENDING["max_cycles"]):
        obs_s, rew_s, term_s, trunc_s, info_s = same.step(zero)
        obs_n, rew_n, term_n, trunc_n, info_n = nxt.step(zero)
        got = sharded.step(zero)  # the same in shards stepped in threads
        for mine, theirs in zip(got[:4], (obs_n, rew_n, term_n, trunc_n), strict=True):
            np.testing.assert_array_equal(mine, theirs)
        assert set(got[4]) == set(info_n)
        for key, value in info_n.items():
            np.testing.assert_array_equal(got[4][key], value, err_msg=key)
        assert not {"final_obs", "_final_obs", "done"} & set(info_n)
        ended = term_s | trunc_s
        if ended.any():
            np.testing.assert_array_equal(obs_n[ended], info_s["final_obs"][ended])
        np.testing.assert_array_equal(obs_n[~ended], obs_s[~ended])
        np.testing.assert_array_equal(rew_n, rew_s)
        if ended.any():  # the next call starts the next episode: SAME_STEP's first obs
            first, rew_n, term_n, _, _ = nxt.step(np.full_like(zero, np.float32(0.7)))
            np.testing.assert_array_equal(first[ended], obs_s[ended])
            np.testing.assert_array_equal(sharded.step(np.full_like(zero, 0.7))[0], first)
            assert (rew_n[ended] == 0).all() and not term_n[ended].any()
            break
    else:
        pytest.fail("no episode ended")


def test_bad_arguments_name_the_field() -> None:
    for bad in ("Disabled", AutoresetMode.DISABLED, 3, None, [1]):
        with pytest.raises(ValueError, match="autoreset_mode: got"):
            JointVectorEnv("paper_2d", 2, autoreset_mode=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="autoreset_mode: got NEXT_STEP with backend 'torch'"):
        FormationVectorEnv("paper_2d", 2, backend="torch", autoreset_mode="NextStep")
    joint = JointVectorEnv("paper_2d", 2)
    joint.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        joint.step(np.zeros((2, 4 * 2), np.float32))  # flattened: the joint action is (N, D)
    joint.close()
    for call in (lambda: joint.reset(seed=0),
                 lambda: joint.step(np.zeros(joint.action_space.shape, np.float32))):
        with pytest.raises(RuntimeError, match="closed JointVectorEnv"):
            call()
