"""The native batched TorchRL env (agents/torchrl_env.py) on the torch backend of the core."""

from __future__ import annotations

import pytest

pytest.importorskip("torchrl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl import collectors  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from uuv_marl import load_config  # noqa: E402
from uuv_marl.agents.torchrl_env import FormationTorchRLEnv  # noqa: E402
from uuv_marl.core import INFO_KEYS, initial_keys  # noqa: E402
from uuv_marl.fleet import Fleet  # noqa: E402
from uuv_marl.vector import FormationVectorEnv  # noqa: E402

# torchrl 0.14 names the single-process collector Collector (earlier: SyncDataCollector)
SyncCollector = getattr(collectors, "Collector", None) or collectors.SyncDataCollector
CAPPED = dict(n_vehicles=6, observation={"max_neighbors": 2})
# random disturbances and starts exercise the counter-based draws; short episodes the resets
RANDOM_WORLD = dict(
    max_cycles=6,
    disturbance=[{"kind": "paper"}, {"kind": "gauss_markov", "sigma": 0.5, "tau_c": 2.0,
                                     "per_vehicle": True},
                 {"kind": "waves", "amplitude": 0.2, "per_vehicle": True}],
    initial={"noise": 0.5},
)
CASES = {
    "paper_3d": ("paper_3d", {}),
    "paper_2d": ("paper_2d", {}),
    "capped": ("formation_3d", CAPPED),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_check_env_specs(case: str, dtype: torch.dtype) -> None:
    name, over = CASES[case]
    env = FormationTorchRLEnv(name, num_envs=3, dtype=dtype, seed=0, max_cycles=4, **over)
    check_env_specs(env, seed=0)
    cfg = load_config(name, **over)
    n, d, f = cfg.n_vehicles, cfg.n_dof, env.sim.obs_low.shape[0]
    td = env.rollout(6, break_when_any_done=False)  # crosses a truncation and its reset
    assert td["agents", "observation"].shape == (3, 6, n, f)
    assert td["agents", "action"].shape == (3, 6, n, d)
    assert td["next", "agents", "reward"].shape == (3, 6, n, 1)
    assert td["next", "done"].shape == (3, 6, 1)
    assert td["next", "truncated"][:, 3].all() and not td["next", "terminated"].any()
    assert set(td["next", "agents", "info"].keys()) == set(INFO_KEYS)
    assert td["agents", "observation"].dtype == dtype
    assert env.group_map == {"agents": [f"uuv_{i}" for i in range(n)]}


def _actions(cfg, batch: int, steps: int, seed: int = 1) -> np.ndarray:
    """(T, B, N, D) float64 actions, some outside [-1, 1] (clipped by both envs)."""
    gen = np.random.default_rng(seed)
    return gen.uniform(-1.2, 1.2, (steps, batch, cfg.n_vehicles, cfg.n_dof))


@pytest.mark.parametrize("case", ["paper_3d", "capped", "paper_2d"])
def test_float64_equals_fleet(case: str) -> None:
    """Observations, rewards, infos and flags over resets equal the numpy Fleet's float64."""
    name, over = CASES[case]
    b, steps, seed = 5, 15, 11
    env = FormationTorchRLEnv(name, num_envs=b, dtype=torch.float64, seed=seed,
                              **RANDOM_WORLD, **over)
    cfg = env.cfg
    fleet = Fleet(cfg, b)
    fleet.reset(seed=seed)
    keys = initial_keys(np.random.SeedSequence(seed).spawn(b))
    np.testing.assert_array_equal(fleet.sim_state.key, keys)  # the seeding the env copies
    np.testing.assert_array_equal(env._keys.numpy(), keys)

    def close(a: torch.Tensor, b_: np.ndarray) -> None:
        np.testing.assert_allclose(a.numpy(), b_, rtol=1e-12, atol=1e-12)

    td = env.reset()
    close(td["agents", "observation"], fleet.observe(np.float64))
    resets = 0
    for a in _actions(cfg, b, steps):
        td["agents", "action"] = torch.as_tensor(a)
        out, td = env.step_and_maybe_reset(td)
        fleet.step(a)
        nxt = out["next"]
        close(nxt["agents", "observation"], fleet.observe(np.float64))
        terms = fleet.reward_terms()
        close(nxt["agents", "reward"][..., 0], fleet.total_reward(terms))
        for k in INFO_KEYS:
            close(nxt["agents", "info", k][..., 0], terms[k])
        np.testing.assert_array_equal(nxt["truncated"][:, 0].numpy(), fleet.truncated)
        np.testing.assert_array_equal(nxt["terminated"][:, 0].numpy(), fleet.terminated)
        done = nxt["done"][:, 0].numpy()
        if done.any():
            resets += int(done.sum())
            fleet.reset(mask=done)
        close(td["agents", "observation"], fleet.observe(np.float64))
    assert resets == 2 * b  # every copy truncated twice (max_cycles = 6 over 15 steps)


def test_float64_equals_vector_env() -> None:
    """The vector env's float32 observations (same-step autoreset) match the env's root
    observations after step_and_maybe_reset."""
    b, steps, seed = 4, 9, 5
    env = FormationTorchRLEnv("paper_3d", num_envs=b, dtype=torch.float64, seed=seed,
                              **RANDOM_WORLD)
    vec = FormationVectorEnv("paper_3d", num_envs=b, **RANDOM_WORLD)
    obs, _ = vec.reset(seed=seed)
    td = env.reset()
    np.testing.assert_allclose(td["agents", "observation"].numpy(), obs, rtol=1e-6, atol=1e-6)
    for a in _actions(env.cfg, b, steps, seed=2):
        td["agents", "action"] = torch.as_tensor(a)
        out, td = env.step_and_maybe_reset(td)
        obs, rew, term, trunc, _ = vec.step(a)
        np.testing.assert_allclose(td["agents", "observation"].numpy(), obs, rtol=1e-6,
                                   atol=1e-6)
        np.testing.assert_array_equal(out["next", "truncated"][:, 0].numpy(), trunc)
    vec.close()


def test_float32_close_to_fleet() -> None:
    b, steps, seed = 4, 10, 3
    env = FormationTorchRLEnv("paper_3d", num_envs=b, seed=seed)
    fleet = Fleet(env.cfg, b)
    fleet.reset(seed=seed)
    td = env.reset()
    for a in _actions(env.cfg, b, steps):
        td["agents", "action"] = torch.as_tensor(a, dtype=torch.float32)
        td = env.step(td)["next"]
        fleet.step(a)
        assert td["agents", "observation"].dtype == torch.float32
        np.testing.assert_allclose(td["agents", "observation"].numpy(), fleet.observe(np.float64),
                                   rtol=1e-4, atol=1e-4)


def test_partial_reset_touches_only_masked_copies() -> None:
    b = 6
    env = FormationTorchRLEnv("paper_3d", num_envs=b, dtype=torch.float64, seed=4,
                              **RANDOM_WORLD)
    td = env.reset()
    for a in _actions(env.cfg, b, 3):
        td["agents", "action"] = torch.as_tensor(a)
        td = env.step(td)["next"]
    before = env.sim_state
    obs_before = td["agents", "observation"].clone()
    mask = torch.tensor([True, False, False, True, False, True])
    td2 = env.reset(td.clone().set("_reset", mask[:, None]))
    after = env.sim_state
    keep, hit = ~mask, mask
    for old, new in zip(before, after, strict=True):
        for x, y in (zip(old, new, strict=True) if isinstance(old, tuple) else [(old, new)]):
            if x is None:
                continue
            assert torch.equal(x[..., keep], y[..., keep])  # untouched copies, bit for bit
    assert (after.steps[hit] == 0).all() and (before.steps[hit] == 3).all()
    assert torch.equal(after.episode[hit], before.episode[hit] + 1)
    assert torch.equal(td2["agents", "observation"][keep], obs_before[keep])
    assert not torch.equal(td2["agents", "observation"][hit], obs_before[hit])
    fresh = FormationTorchRLEnv("paper_3d", num_envs=b, dtype=torch.float64, seed=4,
                                **RANDOM_WORLD)
    fresh.reset()
    ref = fresh.reset()  # episode 1 of every copy: what the masked copies now hold
    assert torch.equal(td2["agents", "observation"][hit], ref["agents", "observation"][hit])


def test_collector_random_policy() -> None:
    b, frames = 4, 4 * 10
    env = FormationTorchRLEnv("paper_2d", num_envs=b, seed=0, max_cycles=7)
    collector = SyncCollector(env, policy=None, frames_per_batch=frames,
                                  total_frames=2 * frames)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    data = batches[0]
    assert data.batch_size == (b, 10)
    n, d = env.cfg.n_vehicles, env.cfg.n_dof
    assert data["agents", "action"].shape == (b, 10, n, d)
    assert data["agents", "action"].abs().max() <= 1.0
    assert data["next", "done"][:, 6].all() and data["next", "done"].sum() == b
    # the step after a truncation starts a new episode: its observation is a reset's
    assert torch.isfinite(data["next", "agents", "reward"]).all()


def _rollout_numbers(seed: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    env = FormationTorchRLEnv("paper_3d", num_envs=3, dtype=dtype, seed=seed, **RANDOM_WORLD)
    acts = torch.as_tensor(_actions(env.cfg, 3, 8), dtype=dtype)
    it = iter(acts)

    def policy(td):
        return td.set(("agents", "action"), next(it))

    td = env.rollout(8, policy=policy, break_when_any_done=False)
    return torch.cat([td["next", "agents", "observation"].flatten(),
                      td["next", "agents", "reward"].flatten()])


def test_same_seed_same_numbers() -> None:
    a, b = _rollout_numbers(9), _rollout_numbers(9)
    assert torch.equal(a, b)
    assert not torch.equal(a, _rollout_numbers(10))
    env = FormationTorchRLEnv("paper_3d", num_envs=3, seed=9, **RANDOM_WORLD)
    first = env.reset()["agents", "observation"]
    env.reset()  # episode 1
    env.set_seed(9)  # back to episode 0 of the same keys
    assert torch.equal(env.reset()["agents", "observation"], first)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        FormationTorchRLEnv("paper_3d", num_envs=0)
    with pytest.raises(ValueError, match="dtype"):
        FormationTorchRLEnv("paper_3d", num_envs=1, dtype=torch.float16)
    with pytest.raises(RuntimeError, match="reset"):
        env = FormationTorchRLEnv("paper_3d", num_envs=1, seed=0)
        env._step(env.full_action_spec.zero())


@pytest.mark.slow
def test_compiled_step_equals_eager() -> None:
    """compile_step=True (torch.compile of the step, ~10-45 s to compile on 2 cores) gives the
    eager numbers in float64 over resets."""
    b, seed = 3, 2
    envs = [FormationTorchRLEnv("paper_3d", num_envs=b, dtype=torch.float64, seed=seed,
                                compile_step=c, **RANDOM_WORLD) for c in (False, True)]
    tds = [e.reset() for e in envs]
    for a in _actions(envs[0].cfg, b, 8, seed=4):
        outs = []
        for i, e in enumerate(envs):
            tds[i]["agents", "action"] = torch.as_tensor(a)
            out, tds[i] = e.step_and_maybe_reset(tds[i])
            outs.append(out["next"])
        for key in (("agents", "observation"), ("agents", "reward"), "done"):
            np.testing.assert_allclose(outs[1][key].numpy(), outs[0][key].numpy(),
                                       rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(tds[1]["agents", "observation"], tds[0]["agents", "observation"],
                                   rtol=1e-12, atol=1e-12)
    assert envs[1].compile_seconds is not None and envs[0].compile_seconds is None
