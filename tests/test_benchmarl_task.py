"""uuv_marl.agents.benchmarl_task: our tasks in BenchMARL (skipped when BenchMARL is not installed).

- every registered task is a member of the BenchMARL Task enum and in BenchMARL's registry;
- the task's TorchRL env gives the specs BenchMARL asks for, and its global state is the
  PettingZoo env's state() content (Fleet.state) for the same seeds;
- BenchMARL's MAPPO runs an iteration on a task with its critic on that state, and
  BenchMARL's own Hydra command line runs IPPO on another.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

if importlib.util.find_spec("benchmarl") is None:
    pytest.skip("BenchMARL is not installed (pip install --no-deps benchmarl==1.5.2, "
                "docs/GUIDE.md)", allow_module_level=True)

import torch  # noqa: E402

from uuv_marl.agents.benchmarl_task import (  # noqa: E402
    ENV_NAME,
    TASK_IDS,
    UuvMarlTask,
    main,
    member_name,
    register,
)
from uuv_marl.agents.torchrl_env import FormationTorchRLEnv  # noqa: E402
from uuv_marl.fleet import Fleet  # noqa: E402
from uuv_marl.tasks import get_task, task_ids  # noqa: E402


def _experiment_config(folder: Path) -> object:
    from benchmarl.experiment import ExperimentConfig

    ec = ExperimentConfig.get_from_yaml()
    ec.max_n_iters, ec.on_policy_collected_frames_per_batch = 1, 80
    ec.on_policy_n_envs_per_worker, ec.on_policy_minibatch_size = 2, 40
    ec.on_policy_n_minibatch_iters, ec.evaluation, ec.render = 1, False, False
    ec.loggers, ec.save_folder = ["csv"], str(folder)
    return ec


def test_every_task_is_registered() -> None:
    from benchmarl.environments import task_config_registry

    assert sorted(TASK_IDS.values()) == sorted(task_ids())
    names = register()
    assert f"{ENV_NAME}/challengecurrent_v0" in names
    for name in names:
        member = task_config_registry[name]
        assert TASK_IDS[member.name] == get_task(TASK_IDS[member.name]).short_id
    assert member_name("Fleet16RangeLimited-v0") == "FLEET16RANGELIMITED_V0"


def test_specs_and_the_global_state() -> None:
    task = UuvMarlTask.PAPERFORMATION3D_V0.get_task(config={"horizon": 40, "state": True})
    env = task.get_env_fun(2, True, 3, "cpu")()
    assert task.max_steps(env) == 40 and task.group_map(env) == {"agents": env.agent_names}
    assert list(task.observation_spec(env)["agents"].keys()) == ["observation"]
    assert list(task.info_spec(env)["agents"].keys()) == ["info"]
    state_spec = task.state_spec(env)
    assert state_spec["state"].shape == (3 * 4 * 5 + 2 * 5,)
    with pytest.raises(ValueError, match="continuous_actions"):
        task.get_env_fun(2, False, 3, "cpu")
    # float64: the TorchRL env's state is Fleet.state() of the same seeds, after a step too
    cfg = get_task("PaperFormation3D-v0").scenario(max_cycles=40)
    env64 = FormationTorchRLEnv(cfg, num_envs=2, dtype=torch.float64, seed=3, state=True)
    fleet = Fleet(cfg, 2)
    fleet.reset(seed=3)
    td = env64.reset()
    np.testing.assert_allclose(td["state"].numpy(), fleet.state(), rtol=1e-6, atol=1e-6)
    action = np.random.default_rng(0).uniform(-1, 1, (2, 4, 5))
    td["agents", "action"] = torch.as_tensor(action)
    out = env64.step(td)["next"]
    fleet.step(action)
    np.testing.assert_allclose(out["state"].numpy(), fleet.state(), rtol=1e-6, atol=1e-6)
    assert "state" not in FormationTorchRLEnv(cfg, num_envs=1).reset().keys()  # off by default


def test_mappo_runs_with_the_state_critic(tmp_path: Path) -> None:
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    task = UuvMarlTask.CHALLENGECURRENT_V0.get_task(config={"horizon": 40, "state": True})
    mlp = MlpConfig.get_from_yaml()
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=mlp,
                     critic_model_config=mlp, seed=0, config=_experiment_config(tmp_path))
    assert exp.algorithm.state_spec is not None  # the centralized critic reads "state"
    exp.run()
    assert exp.total_frames == 80 and exp.n_iters_performed == 1


def test_benchmarl_command_line_runs_ippo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    monkeypatch.chdir(tmp_path)
    main(["algorithm=ippo", f"task={ENV_NAME}/paperformation2d_v0", "task.horizon=40",
          "experiment.max_n_iters=1", "experiment.on_policy_collected_frames_per_batch=80",
          "experiment.on_policy_n_envs_per_worker=2", "experiment.on_policy_minibatch_size=40",
          "experiment.on_policy_n_minibatch_iters=1", "experiment.loggers=[csv]",
          "experiment.render=false", "experiment.evaluation=false",
          f"experiment.save_folder={tmp_path}"])
    assert list(tmp_path.glob("ippo_paperformation2d_v0_mlp_*"))
