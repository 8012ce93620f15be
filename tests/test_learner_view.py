"""The learner reads in evaluation what it read in training.

On a scenario with communication (message ages) or obstacles (obstacle slots), the held-out
evaluation used to hand the learner the default observation (ages and obstacle slots
stripped), fewer values than it was trained on: SB3 and the JAX trainer failed at their first
evaluation on MessageLoss30, BurstyLoss, MessageDelay, Fleet16RangeLimited and ObstacleField.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uuv_marl.agents.config import load_train_config, with_overrides
from uuv_marl.agents.evaluate import learner_spaces, residual_policy, score
from uuv_marl.agents.train import make_env
from uuv_marl.baselines.evaluation import EvalSettings
from uuv_marl.config import load_config
from uuv_marl.obs import ObsLayout
from uuv_marl.residual import learner_view

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "residual_ppo.yaml"


class Probe:
    """A model that records the observations it is given and acts with zero."""

    def __init__(self, size: int, n_dof: int) -> None:
        self.size, self.n_dof, self.seen = size, n_dof, []

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        assert obs.shape[-1] == self.size, (obs.shape, self.size)
        self.seen.append(np.array(obs))
        return np.zeros((obs.shape[0], self.n_dof), dtype=np.float32), None


def run_config(scenario: str, safety: bool, **overrides: object):
    return with_overrides(load_train_config(CONFIG),
                          env={"config": scenario, "overrides": {"max_cycles": 40, **overrides}},
                          residual={"safety_filter": safety},
                          eval={"episodes": 2, "after": 0.1})


@pytest.mark.parametrize("safety", [False, True], ids=["plain", "filter"])
@pytest.mark.parametrize("scenario", ["comm_loss30", "comm_delay", "obstacle_field",
                                      "challenge_current"])
def test_training_and_evaluation_read_one_layout(scenario: str, safety: bool) -> None:
    cfg = run_config(scenario, safety)
    space, _ = learner_spaces(cfg, cfg.run_scenario())
    env = make_env(cfg, copies=2)
    assert env.observation_space.shape == space.shape  # what the learner is trained on
    obs = env.reset()
    assert obs.shape[-1] == space.shape[0]
    run_cfg = cfg.env_scenario()  # the evaluation's scenario: the filter's sensing with it
    probe = Probe(space.shape[0], run_cfg.n_dof)
    policy = residual_policy(cfg, probe, run_cfg, safety=safety)
    scores = score(run_cfg, policy, EvalSettings(episodes=2, seed=10000, after=0.1))
    assert probe.seen and np.all(np.isfinite(scores["mean_formation_error"]))


def test_fleet16_range_limited_trains_and_evaluates_on_its_own_layout() -> None:
    from uuv_marl.tasks import get_task

    task = get_task("Fleet16RangeLimited-v0")
    scenario = task.scenario(max_cycles=40)
    # the train config reads a scenario by name: write the task's scenario as overrides
    cfg = with_overrides(load_train_config(CONFIG),
                         env={"config": "formation_3d",
                              "overrides": {"max_cycles": 40, "n_vehicles": 16,
                                            "formation": {"offsets": "square", "scale": 1.5},
                                            "graph": {"adjacency": "complete",
                                                      "leader_access": "first"},
                                            "communication": {"neighbours": {
                                                "range": 4.0,
                                                "loss": {"kind": "bernoulli", "rate": 0.3}}}}},
                         eval={"episodes": 2, "after": 0.1})
    assert ObsLayout.of(cfg.run_scenario()) == ObsLayout.of(scenario)
    space, _ = learner_spaces(cfg, cfg.run_scenario())
    run_cfg = cfg.run_scenario()
    probe = Probe(space.shape[0], run_cfg.n_dof)
    score(run_cfg, residual_policy(cfg, probe, run_cfg),
          EvalSettings(episodes=2, seed=10000, after=0.1))
    assert probe.seen


def test_a_default_trained_learner_still_reads_a_communication_scenario_without_ages() -> None:
    # the shipped model's case: trained on the default observation (trained=None)
    cfg = load_config("comm_delay")
    view, low, high = learner_view(cfg)
    assert view is not None and low.shape == (ObsLayout(5, 3, 3).size,)
    same, *_ = learner_view(cfg, trained=cfg)  # trained on this very scenario: nothing to do
    assert same is None


def test_as_layout_refuses_a_target_with_fields_of_other_sizes() -> None:
    rich = ObsLayout(5, 3, 3, message_age=True, obstacles=4)
    assert rich.as_layout(np.zeros((2, rich.size)), ObsLayout(5, 3, 3, obstacles=4)).shape == (
        2, ObsLayout(5, 3, 3, obstacles=4).size)
    with pytest.raises(ValueError, match="target layout"):
        rich.as_layout(np.zeros((2, rich.size)), ObsLayout(5, 3, 3, obstacles=2))
