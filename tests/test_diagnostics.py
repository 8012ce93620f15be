"""The error budget (baselines/diagnostics.py): its parts add up to the evaluation's mean
formation error, and each vehicle-step lands in the first part whose condition holds."""

from __future__ import annotations

import numpy as np

from uuv_marl.baselines.controllers import FormationController
from uuv_marl.baselines.diagnostics import PARTS, error_budget
from uuv_marl.baselines.evaluation import EvalSettings, scenario, score_policy
from uuv_marl.config import load_config


def test_parts_add_up_to_the_mean_formation_error() -> None:
    settings = EvalSettings(episodes=3, seed=5, after=2.0)
    cfg = scenario(load_config("challenge_current", max_cycles=400), settings)
    scores, series = score_policy(cfg, FormationController(cfg), settings)
    budget = error_budget(series, cfg.dt, cfg.tau_max, 1.1, settings.after, cfg.n_spatial)
    total = sum(budget[p]["error"] for p in PARTS)
    np.testing.assert_allclose(total, scores["mean_formation_error"].mean(), rtol=1e-12)
    np.testing.assert_allclose(budget["total"]["error"], total, rtol=1e-12)
    np.testing.assert_allclose(sum(budget[p]["time"] for p in PARTS), 1.0, rtol=1e-12)
    # t < 2 s: samples 0..199 of the 401
    np.testing.assert_allclose(budget["transient"]["time"]
                               + budget["transient_saturated"]["time"], 200 / 401)


def test_each_step_lands_in_the_first_part_that_holds() -> None:
    t, b, n, d = 5, 1, 2, 3  # 2-D: x, y spatial, psi not classified
    e_p = np.zeros((t, b, n, d))
    e_p[..., 0] = 1.0  # every vehicle-step has error 1 m
    tau = np.zeros((t, b, n, d))
    omega = np.zeros((t, b, n, d))
    tau[0, 0, 0, 0] = 4.0  # step 0 (transient), vehicle 0 saturated
    tau[3, 0, 0, 1] = -4.0  # step 3, vehicle 0 saturated
    tau[3, 0, 1, 2] = 4.0  # step 3, vehicle 1: the yaw channel is not classified
    omega[3, 0, 0, 0] = 2.0  # saturated wins over beyond the gain
    omega[4, 0, 1, 1] = -1.5  # step 4, vehicle 1 beyond K = 1.1
    out = error_budget({"e_p": e_p, "tau": tau, "omega": omega}, dt=1.0, tau_max=4.0,
                       gain=1.1, after=2.0, n_spatial=2)
    steps = {p: round(out[p]["time"] * t * n) for p in PARTS}
    assert steps == {"transient_saturated": 1, "transient": 3, "saturated": 1,
                     "beyond_gain": 1, "nominal": 4}
    # error contributions: steps x 1 m / ((T - 1) N)
    assert out["saturated"]["error"] == 1 / 8 and out["total"]["error"] == 10 / 8
