"""The benchmark tasks of :mod:`uuv_marl.tasks` as BenchMARL tasks (optional extra ``benchmarl``).

BenchMARL (Bettini et al., JMLR 2024) runs its algorithms (IPPO, MAPPO, MASAC, ...) on any
task that implements its ``TaskClass`` interface; a ``Task`` enum lists the tasks of one
environment. Here the environment is ``uuv_marl``, one enum member per registered task
(:func:`uuv_marl.tasks.task_ids`, e.g. ``ChallengeCurrent-v0`` → member
``CHALLENGECURRENT_V0``, BenchMARL name ``uuv_marl/challengecurrent_v0``), and a task's env is
the native batched TorchRL env :class:`uuv_marl.agents.torchrl_env.FormationTorchRLEnv` on the
task's scenario (randomization included, :meth:`uuv_marl.tasks.Task.scenario`): B copies on one
device, group ``agents``, continuous actions in [-1, 1]^D (τ = τ_max ⊙ a: learning from
scratch, no law underneath), with the global state ``"state"`` of the PettingZoo env's
``state()`` (:mod:`uuv_marl.agents.global_state`), which BenchMARL's MAPPO critic reads (IPPO's
critic reads each vehicle's observation).

Task config (:class:`TaskConfig`): ``horizon`` (steps per episode; null: the task's) and
``state`` (output the global state; false: BenchMARL's MAPPO critic falls back to the
concatenated observations of all vehicles).

Programmatic use::

    from uuv_marl.agents.benchmarl_task import UuvMarlTask
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    task = UuvMarlTask.CHALLENGECURRENT_V0.get_task(config={"horizon": None, "state": True})
    mlp = MlpConfig.get_from_yaml()
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=mlp,
               critic_model_config=mlp, seed=0, config=ExperimentConfig.get_from_yaml()).run()

From BenchMARL's own command line (its Hydra app ``benchmarl/run.py``, with this module's
task configs added to Hydra's search path)::

    python -m uuv_marl.agents.benchmarl_task algorithm=mappo task=uuv_marl/challengecurrent_v0 \\
        experiment.max_n_iters=10

Compatibility: BenchMARL 1.5.2 declares ``torchrl<0.12``; with torchrl 0.14 its
``from torchrl.collectors import SyncDataCollector`` fails (the class was renamed
``Collector``). Importing this module first aliases the old name to the new class when it is
missing (:func:`_compat`), which is all BenchMARL 1.5.2 needs from torchrl 0.14 for the
on-policy algorithms exercised in ``tests/test_benchmarl_task.py``.
"""

from __future__ import annotations

import copy
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def _compat() -> None:
    """torchrl >= 0.12 renamed SyncDataCollector to Collector: alias it for BenchMARL 1.5."""
    import torchrl.collectors as collectors

    if not hasattr(collectors, "SyncDataCollector") and hasattr(collectors, "Collector"):
        collectors.SyncDataCollector = collectors.Collector  # type: ignore[attr-defined]


_compat()

from benchmarl.environments import Task, TaskClass, task_config_registry  # noqa: E402
from torchrl.data import Composite  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from uuv_marl.tasks import get_task, task_ids  # noqa: E402

ENV_NAME = "uuv_marl"


@dataclass
class TaskConfig:
    """A BenchMARL task config of ours: ``horizon`` steps per episode (None: the task's);
    ``state``: the env outputs the global state for centralized critics."""

    horizon: int | None = None
    state: bool = True


def member_name(task_id: str) -> str:
    """The enum member of a task id: ``ChallengeCurrent-v0`` -> ``CHALLENGECURRENT_V0``."""
    return task_id.replace("-", "_").upper()


class UuvMarlClass(TaskClass):
    """BenchMARL's TaskClass for our tasks (module docstring)."""

    def _task(self) -> Any:
        return get_task(TASK_IDS[self.name])

    def horizon(self) -> int:
        value = self.config.get("horizon")
        return int(self._task().horizon if value is None else value)

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        from uuv_marl.agents.torchrl_env import FormationTorchRLEnv

        if not continuous_actions:
            raise ValueError(f"continuous_actions: got False for {self.name}; allowed: True "
                             "(the vehicles' accelerations are continuous)")
        cfg = self._task().scenario(max_cycles=self.horizon())
        state = bool(self.config.get("state", True))
        return lambda: FormationTorchRLEnv(copy.deepcopy(cfg), num_envs=num_envs,
                                           device=device, seed=seed, state=state)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return self.horizon()

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return dict(env.group_map)

    def state_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched
        if "state" not in spec.keys():
            return None
        return Composite({"state": spec["state"].clone()})

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._without(env, "info")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._without(env, "observation")

    def _without(self, env: EnvBase, key: str) -> Composite:
        """The per-group observation spec without ``key`` and without the global state."""
        spec = env.full_observation_spec_unbatched.clone()
        for group in self.group_map(env):
            del spec[(group, key)]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return ENV_NAME


class _UuvMarlTask(Task):
    """The enum base of our tasks (members made from the registry below)."""

    @staticmethod
    def associated_class() -> type[TaskClass]:
        return UuvMarlClass


#: enum member name -> task id of uuv_marl.tasks
TASK_IDS: dict[str, str] = {member_name(t): t for t in task_ids()}
#: the BenchMARL Task enum of every registered task (built from the registry)
UuvMarlTask: Any = _UuvMarlTask("UuvMarlTask", list(TASK_IDS))  # type: ignore[call-arg]


def register() -> list[str]:
    """Add our tasks to BenchMARL's registry (``uuv_marl/<member in lower case>``) so its
    Hydra loader finds them; returns their BenchMARL names."""
    names = []
    for member in UuvMarlTask:
        name = f"{ENV_NAME}/{member.name.lower()}"
        task_config_registry[name] = member
        names.append(name)
    return names


def write_hydra_configs(folder: Path) -> Path:
    """Write ``task/uuv_marl/<name>.yaml`` (:class:`TaskConfig`'s defaults) for every task
    under ``folder`` (a Hydra search-path root) and return it."""
    target = folder / "task" / ENV_NAME
    target.mkdir(parents=True, exist_ok=True)
    for member in UuvMarlTask:
        (target / f"{member.name.lower()}.yaml").write_text("horizon: null\nstate: true\n",
                                                          encoding="utf-8")
    return folder


def main(argv: list[str] | None = None) -> None:
    """BenchMARL's Hydra app (``benchmarl.run.hydra_experiment``) with our tasks registered
    and their configs on Hydra's search path; arguments are BenchMARL's overrides."""
    register()
    args = list(sys.argv[1:] if argv is None else argv)
    saved = sys.argv
    with tempfile.TemporaryDirectory(prefix="uuv_marl_benchmarl_") as tmp:
        root = write_hydra_configs(Path(tmp))
        sys.argv = [saved[0], *args, f"hydra.searchpath=[file://{root}]"]  # Hydra reads argv
        try:
            from benchmarl.run import hydra_experiment

            hydra_experiment()
        finally:
            sys.argv = saved


if __name__ == "__main__":
    main()
