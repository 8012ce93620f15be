"""Test helper: a training config of trainer jax cut down to a few seconds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from uuv_marl.agents.config import TrainConfig, with_overrides


def tiny_jax(cfg: TrainConfig, run_dir: Path, total: int, env: dict[str, Any], copies: int,
             n_steps: int, batch_size: int, every: int, episodes: int, after: float,
             seed: int = 0, **algorithm: Any) -> TrainConfig:
    """``cfg`` with ``total`` timesteps of ``copies`` copies (no wall guard), ``n_steps``
    decisions per update, 2 epochs of ``batch_size`` minibatches, ``episodes`` held-out
    episodes scored after ``after`` s, evaluation and checkpoints every ``every`` timesteps,
    no TensorBoard and no progress bar; ``algorithm``: more algorithm keys."""
    hp = dict(cfg.algorithm.hyperparameters, n_steps=n_steps, batch_size=batch_size, n_epochs=2)
    return with_overrides(
        cfg, seed=seed, env=env,
        algorithm={"total_timesteps": total, "copies": copies, "max_wall_minutes": None,
                   "hyperparameters": hp, **algorithm},
        eval={"episodes": episodes, "every": every, "after": after},
        logging={"run_dir": str(run_dir), "checkpoint_every": every, "progress_bar": False,
                 "tensorboard": False})
