"""The batched evaluation engine: stacking variants changes nothing but speed."""

from __future__ import annotations

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.baselines.controllers import FormationController, StackedPolicy
from uuv_marl.baselines.evaluation import EvalSettings, evaluate, scenario, score_policy
from uuv_marl.errors import ConfigError


@pytest.mark.parametrize("episodes", [1, 3])
def test_stacked_variants_equal_separate_rollouts(episodes):
    cfg = load_config("paper_3d", max_cycles=300)
    settings = EvalSettings(episodes=episodes, seed=7, after=1.0)
    variants = ("smdo_apf", "ndo_apf", "none")
    stacked, traces = evaluate(cfg, variants, settings)
    run_cfg = scenario(cfg, settings)
    for v in variants:
        policy = FormationController(run_cfg, v)
        alone, series = score_policy(run_cfg, policy, settings, policy.observer is not None)
        for key, value in alone.items():
            if key != "wall_time":
                np.testing.assert_array_equal(stacked[v][key], value, err_msg=f"{v} {key}")
        np.testing.assert_array_equal(traces[v]["p"], series["p"][:, 0])


def test_randomized_episodes_differ_but_repeat():
    cfg = load_config("paper_3d", max_cycles=200)
    a, _ = evaluate(cfg, ("smdo_apf",), EvalSettings(episodes=4, seed=1, after=1.0))
    b, _ = evaluate(cfg, ("smdo_apf",), EvalSettings(episodes=4, seed=1, after=1.0))
    vals = a["smdo_apf"]["iae_formation"]
    assert len(set(vals.tolist())) == 4  # the copies really are different episodes
    np.testing.assert_array_equal(vals, b["smdo_apf"]["iae_formation"])


def test_stacked_policy_needs_a_multiple_of_its_policies():
    cfg = load_config("paper_3d")
    stacked = StackedPolicy([FormationController(cfg, "none"), FormationController(cfg, "apf")])
    with pytest.raises(ConfigError, match="batch"):
        stacked.reset(3)


def test_unknown_variant_is_rejected():
    with pytest.raises(ConfigError, match="variants"):
        evaluate(load_config("paper_3d"), ("smdo_apf", "pid"), EvalSettings())


@pytest.mark.parametrize("field, value", [("band", float("inf")), ("after", float("nan")),
                                          ("init_noise", float("inf")), ("seed", -1)])
def test_eval_settings_refuse_non_finite_and_negative(field, value):
    with pytest.raises(ConfigError, match=field):
        EvalSettings(**{field: value})
