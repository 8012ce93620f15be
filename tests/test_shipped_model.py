"""The shipped residual (models/residual_ppo_challenge, ``uuv_marl.models.path``): it loads with
today's code and still beats the paper's law on held-out seeds, so a change that breaks old
models is noticed."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from uuv_marl.agents.config import load_train_config  # noqa: E402
from uuv_marl.agents.evaluate import compare, load_model  # noqa: E402
from uuv_marl.baselines.evaluation import EvalSettings  # noqa: E402
from uuv_marl.models import path  # noqa: E402

MODEL = path("residual_ppo_challenge")  # package data: models/ in a checkout


def test_shipped_residual_still_beats_the_law() -> None:
    cfg = load_train_config(MODEL.parent / "config.yaml")
    model = load_model(MODEL, cfg)
    scores = compare(cfg, model, EvalSettings(episodes=4, seed=10000, after=5.0))
    law = scores["baseline"]["mean_formation_error"].mean()
    learned = scores["residual"]["mean_formation_error"].mean()
    assert learned < 0.7 * law  # BENCHMARKS.md: -58 % on 32 held-out episodes
