"""The env in other RL libraries, with the real clients (skipped where one is not installed).

- TorchRL: ``PettingZooWrapper`` passes ``check_env_specs`` (the plain and the residual env)
  and a 100-step rollout with resets runs, every info key coming through;
- RLlib (new API stack): PPO with 2 env runners and one shared policy trains on
  ``ParallelPettingZooEnv`` and logs a finite episode return; ``scripts/train_rllib.py``
  runs one iteration of the residual PPO from a YAML and saves a checkpoint;
- ``pettingzoo.make`` / ``gymnasium.make`` by id from a fresh interpreter;
- every ```python block of docs/GUIDE.md runs.

The SuperSuit → SB3 route is ``tests/test_residual.py::test_supersuit_route_runs``.
"""

from __future__ import annotations

import importlib.util
import math
import re
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import yaml

from uuv_marl import formation_v0
from uuv_marl.agents.config import as_dict, load_train_config, with_overrides
from uuv_marl.baselines.controllers import FormationController
from uuv_marl.fleet import INFO_KEYS
from uuv_marl.residual import ResidualParallelEnv

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "GUIDE.md"
TRAIN_YAML = ROOT / "configs" / "residual_ppo.yaml"
CLIENTS = ("torchrl", "tensordict", "ray", "supersuit", "stable_baselines3", "torch")


def _residual_env(max_cycles: int) -> ResidualParallelEnv:
    base = formation_v0.parallel_env("challenge_current", max_cycles=max_cycles)
    return ResidualParallelEnv(base, FormationController(base.cfg), alpha=0.5, augment=True,
                               action_repeat=2)


def _small_train_config(max_cycles: int, n_steps: int, copies: int = 2) -> Any:
    """The residual YAML with tiny batches (n_steps × copies env steps per iteration)."""
    cfg = load_train_config(TRAIN_YAML)
    return with_overrides(
        cfg, env={"config": "challenge_current", "overrides": {"max_cycles": max_cycles}},
        algorithm={"copies": copies, "hyperparameters": dict(
            cfg.algorithm.hyperparameters, n_steps=n_steps, batch_size=2 * n_steps,
            n_epochs=1)},
        eval={"episodes": 2, "after": 0.0})


# --------------------------------------------------------------------------------------------
# TorchRL
# --------------------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")
@pytest.mark.parametrize("kind", ["formation", "residual"])
def test_torchrl_check_env_specs_and_rollout(kind: str) -> None:
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    max_cycles = 40
    par = (formation_v0.parallel_env("paper_3d", max_cycles=max_cycles) if kind == "formation"
           else _residual_env(2 * max_cycles))  # action repeat 2: 40 decisions per episode
    env = PettingZooWrapper(par, seed=0)
    assert env.group_map == {"uuv": par.possible_agents}
    check_env_specs(env)
    td = env.rollout(100, break_when_any_done=False)
    n, obs_dim = len(par.possible_agents), par.observation_space("uuv_0").shape[0]
    assert td["next", "uuv", "observation"].shape == (100, n, obs_dim)
    info = td["next", "uuv", "info"]
    assert set(info.keys()) == set(INFO_KEYS)
    for key in INFO_KEYS:
        assert info[key].shape == (100, n) and bool(info[key].isfinite().all()), key
    assert bool((info["formation_error"] > 0).all())
    # truncation at max_cycles, reported as truncated (not terminated), then a reset
    trunc = td["next", "truncated"].squeeze(-1)
    assert trunc.nonzero().squeeze(-1).tolist() == [max_cycles - 1, 2 * max_cycles - 1]
    assert not bool(td["next", "terminated"].any())
    assert bool(td["next", "uuv", "reward"].isfinite().all())


# --------------------------------------------------------------------------------------------
# RLlib
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_ray() -> Iterator[ModuleType]:
    """One local Ray (2 CPUs) for the RLlib tests of this module."""
    pytest.importorskip("ray.rllib")
    import ray

    from uuv_marl.agents.rllib import register_envs

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    register_envs()
    yield ray
    if started:
        ray.shutdown()


def test_rllib_ppo_shared_policy(local_ray: ModuleType) -> None:
    """PPO on ParallelPettingZooEnv(formation_v0): 2 env runners, one module for all agents."""
    from uuv_marl.agents.rllib import FORMATION_ENV, SHARED, episode_return, ppo_config

    start = time.perf_counter()
    cfg = _small_train_config(max_cycles=50, n_steps=50)  # one 50-step episode per runner
    config = ppo_config(cfg, num_env_runners=2, env=FORMATION_ENV,
                        env_config={"config": "paper_3d", "max_cycles": 50})
    algo = config.build_algo()
    try:
        results = [algo.train() for _ in range(2)]
    finally:
        algo.stop()
    returns = [episode_return(r) for r in results]
    assert all(math.isfinite(r) for r in returns), returns
    assert all(r < 0 for r in returns)  # the reward is a cost
    for r in results:  # one module, trained on every vehicle's experience
        assert set(r["learners"]) - {"__all_modules__"} == {SHARED}
        assert set(r["env_runners"]["module_episode_returns_mean"]) == {SHARED}
        assert set(r["env_runners"]["agent_episode_returns_mean"]) == {
            f"uuv_{i}" for i in range(4)}
    print(f"RLlib PPO, 2 iterations: returns {returns}, {time.perf_counter() - start:.1f} s")


def _script(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses in the script resolve their module
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def test_train_rllib_script_one_iteration(local_ray: ModuleType, tmp_path: Path,
                                          capsys: pytest.CaptureFixture) -> None:
    """scripts/train_rllib.py: the residual PPO from the YAML, 1 iteration, checkpoint.
    Sampled in the driver (``--num-env-runners 0``): remote env runners are
    test_rllib_ppo_shared_policy's, and starting two more here took 2 of CI's minutes."""
    # action repeat 20 (the YAML's): 200 physics steps = 10 decisions = one episode
    cfg = _small_train_config(max_cycles=200, n_steps=10)
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(as_dict(cfg)))
    run = tmp_path / "run"
    rc = _script("train_rllib").main(["--config", str(path), "--iterations", "1",
                                      "--num-env-runners", "0", "--run-dir", str(run)])
    assert rc == 0
    out = capsys.readouterr().out
    assert re.search(r"iter\s+1 .*episode return -?\d", out), out
    rows = (run / "progress.csv").read_text().splitlines()
    assert len(rows) == 2 and math.isfinite(float(rows[1].split(",")[4]))
    assert (run / "checkpoint" / "rllib_checkpoint.json").is_file()
    assert load_train_config(run / "config.yaml") == cfg


def test_rllib_hyperparameter_mapping() -> None:
    pytest.importorskip("ray.rllib")
    from uuv_marl.agents.rllib import iterations_for, ppo_settings

    cfg = load_train_config(TRAIN_YAML)
    hp = cfg.algorithm.hyperparameters
    s = ppo_settings(cfg, num_env_runners=2)
    t = s.training
    assert t["lr"] == hp["learning_rate"] and t["gamma"] == hp["gamma"]
    assert t["lambda_"] == hp["gae_lambda"] and t["clip_param"] == hp["clip_range"]
    assert t["minibatch_size"] == hp["batch_size"] and t["num_epochs"] == hp["n_epochs"]
    assert t["grad_clip"] == hp["max_grad_norm"] and t["grad_clip_by"] == "global_norm"
    assert t["vf_loss_coeff"] == 0.5 and t["vf_clip_param"] == math.inf  # SB3's defaults
    assert t["use_kl_loss"] is False
    # SB3's n_steps × copies × N samples = RLlib's batch of env steps × N agents
    assert t["train_batch_size_per_learner"] == hp["n_steps"] * cfg.algorithm.copies
    assert s.num_envs_per_env_runner == cfg.algorithm.copies // 2
    assert set(s.unmapped) == {"log_std_init", "normalize_reward"}
    n = cfg.scenario().n_vehicles
    assert iterations_for(cfg, n) == math.ceil(cfg.algorithm.total_timesteps
                                               / (hp["n_steps"] * cfg.algorithm.copies * n))


# --------------------------------------------------------------------------------------------
# registration from a fresh interpreter
# --------------------------------------------------------------------------------------------
def test_make_by_id_from_a_fresh_interpreter() -> None:
    code = textwrap.dedent("""
        import sys
        import gymnasium
        env = gymnasium.make("uuv_marl:uuv_marl/Formation-v0", config="paper_2d", max_cycles=3)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        for _ in range(3):
            obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert trunc and not term, (term, trunc)

        import pettingzoo
        import uuv_marl  # PettingZoo has no "module:id" syntax: import registers the ids
        par = pettingzoo.make("parallel", "uuv_marl/Formation-v0", max_cycles=3)
        par.reset(seed=0)
        while par.agents:
            par.step({a: par.action_space(a).sample() for a in par.agents})
        aec = pettingzoo.make("aec", "uuv_marl/Formation-v0", max_cycles=3)
        aec.reset(seed=0)
        for agent in aec.agent_iter():
            _, _, term, trunc, _ = aec.last()
            aec.step(None if term or trunc else aec.action_space(agent).sample())
        print("ok", type(par).__name__, type(aec.unwrapped).__name__)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "ok FormationParallelEnv" in proc.stdout


# --------------------------------------------------------------------------------------------
# the guide's snippets
# --------------------------------------------------------------------------------------------
def guide_snippets() -> list[str]:
    """The ```python blocks of docs/GUIDE.md, in order."""
    return re.findall(r"^```python\n(.*?)^```", GUIDE.read_text(encoding="utf-8"),
                      flags=re.S | re.M)


def _clients_used(code: str) -> list[str]:
    imported = re.findall(r"^\s*(?:from|import)\s+([A-Za-z_][\w]*)", code, flags=re.M)
    return [m for m in dict.fromkeys(imported) if m in CLIENTS]


def test_guide_has_snippets() -> None:
    assert len(guide_snippets()) >= 8


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")
@pytest.mark.parametrize("index", range(len(guide_snippets())))
def test_guide_snippets(index: int) -> None:
    code = guide_snippets()[index]
    for module in _clients_used(code):
        pytest.importorskip(module)
    ray_was_running = _ray_running()
    exec(compile(code, f"{GUIDE.name} python block {index + 1}", "exec"),
         {"__name__": f"guide_{index + 1}"})
    if _ray_running() and not ray_was_running:  # a snippet started Ray: stop it here
        sys.modules["ray"].shutdown()


def _ray_running() -> bool:
    ray = sys.modules.get("ray")
    return ray is not None and bool(ray.is_initialized())
