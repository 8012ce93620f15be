"""Residual training with Stable-Baselines3: env, model, callbacks, checkpoints, resume.

The run folder (``logging.run_dir``: config.yaml, baseline.json, eval.csv, checkpoints/, ...)
and its rules (one run per directory, ``--resume``, ``--overwrite``, atomic writes) are
:mod:`uuv_marl.agents.runs`'s, shared with trainer jax. This trainer writes
checkpoints/latest.zip (+ latest_vecnormalize.npz, latest.json), the final model.zip (+
model_vecnormalize.npz) and SB3's train/rollout scalars with eval/* under tb/.

Normalization statistics are ``.npz`` (no pickle); models are loaded with
:func:`uuv_marl.agents.sb3_files.load_sb3`, which unpickles nothing from the zip (see
docs/SECURITY.md).
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from tqdm import tqdm

from uuv_marl.agents.config import TrainConfig
from uuv_marl.agents.evaluate import base_controller
from uuv_marl.agents.runs import (
    ROW_SCALARS,
    append_csv,
    eval_row,
    prepare_run_dir,
    resume_checkpoint,
    resume_rows,
    write_checkpoint,
    write_run_files,
)
from uuv_marl.agents.sb3_adapter import BatchedVecEnv
from uuv_marl.agents.sb3_files import (
    NORMALIZER_SUFFIX,
    algorithm_class,
    known_objects,
    load_normalizer,
    load_sb3,
    normalizer_bytes,
    normalizer_path,
    policy_kwargs,
)
from uuv_marl.config import Config, check_memory
from uuv_marl.errors import ArtifactError
from uuv_marl.io import atomic_write_bytes
from uuv_marl.residual import ResidualVectorEnv
from uuv_marl.vector import FormationVectorEnv

#: the training counts (uuv_marl.residual.ResidualVectorEnv.counts) kept in eval.csv and in
#: the checkpoints' state JSON, so a resumed run counts on from its checkpoint
TRAIN_COUNTS = ("collision_events", "episodes", "physics_steps")


# ------------------------------------------------------------------------------- environment
def make_env(cfg: TrainConfig, copies: int | None = None) -> VecEnv:
    """B copies of the residual env as an SB3 VecEnv (rewards normalized if configured),
    behind the safety filter with ``residual.safety_filter``."""
    env_cfg = cfg.env_scenario()
    b = cfg.algorithm.copies if copies is None else copies
    check_memory(env_cfg, b)  # refuse before allocating B fleets that cannot fit
    r = cfg.residual
    safety = None
    if r.safety_filter:
        from uuv_marl.baselines.safety import SafetyFilter
        safety = SafetyFilter(env_cfg)
    vec = ResidualVectorEnv(FormationVectorEnv(env_cfg, b),
                            base_controller(cfg, env_cfg), alpha=r.alpha,
                            augment=r.augment, action_repeat=r.action_repeat, safety=safety)
    env: VecEnv = BatchedVecEnv(vec)
    if cfg.algorithm.normalize_reward:
        gamma = float(cfg.algorithm.hyperparameters.get("gamma", 0.99))
        env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=gamma)
    return env


def make_model(cfg: TrainConfig, env: VecEnv, tb_dir: Path | None) -> BaseAlgorithm:
    """A fresh SB3 model, seeded with ``cfg.seed`` (which also seeds the env copies)."""
    a = cfg.algorithm
    return quiet_logger(algorithm_class(a.name)(
        "MlpPolicy", env, seed=cfg.seed, device="cpu", verbose=0,
        tensorboard_log=None if tb_dir is None else str(tb_dir),
        policy_kwargs=policy_kwargs(cfg), **dict(a.hyperparameters)), tb_dir)


def quiet_logger(model: BaseAlgorithm, tb_dir: Path | None) -> BaseAlgorithm:
    """``model``, logging nowhere when there is no TensorBoard folder: SB3's default logger
    for ``verbose=0`` without one still creates an empty ``<tmp>/SB3-<date>`` folder per
    ``learn`` call."""
    if tb_dir is None:
        from stable_baselines3.common.logger import Logger
        model.set_logger(Logger(folder=None, output_formats=[]))
    return model


# ------------------------------------------------------------------------------- saving
def model_files(model: BaseAlgorithm) -> dict[str, bytes]:
    """The bytes of a saved SB3 model by suffix: ``.zip`` and, when its env normalizes
    rewards, the VecNormalize statistics ``_vecnormalize.npz`` (no pickle)."""
    buf = io.BytesIO()
    model.save(buf)
    files = {".zip": buf.getvalue()}
    env = model.get_env()
    if isinstance(env, VecNormalize):
        files[NORMALIZER_SUFFIX] = normalizer_bytes(env)
    return files


def save_model(model: BaseAlgorithm, path: Path) -> None:
    """Save an SB3 model (and its VecNormalize statistics as .npz) atomically."""
    for suffix, data in model_files(model).items():
        atomic_write_bytes(path.with_name(path.stem + suffix), data)


def restore_normalizer(env: VecEnv, path: Path) -> None:
    """Load the VecNormalize return statistics saved next to a model (.npz, no pickle).

    A legacy ``*_vecnormalize.pkl`` is never unpickled (it could run code): ArtifactError.
    """
    if not isinstance(env, VecNormalize):
        return
    stats = normalizer_path(path)
    legacy = path.with_name(path.stem + "_vecnormalize.pkl")
    if stats.is_file():
        load_normalizer(env, stats)
    elif legacy.is_file():
        raise ArtifactError(str(legacy), "<pickle>", f"{stats.name} (.npz): pickle files are "
                            "not loaded because unpickling can run arbitrary code; this run "
                            "was saved by an older version: start a new run")
    else:
        raise ArtifactError(str(stats), "<missing>", "the VecNormalize statistics saved with "
                            f"{path.name} (the run normalizes rewards)")


# ------------------------------------------------------------------------------- callbacks
def training_counts(model: BaseAlgorithm) -> dict[str, int]:
    """The training env's cumulative counts (:data:`TRAIN_COUNTS`)."""
    counts = model.get_env().get_attr("counts", [0])[0]  # type: ignore[union-attr]
    return {k: int(counts[k]) for k in TRAIN_COUNTS}


def restore_counts(env: VecEnv, state: dict[str, Any]) -> None:
    """Put a checkpoint's training counts back into the env (zeros for older checkpoints)."""
    env.set_attr("counts", {k: int(state.get(f"train_{k}", 0)) for k in TRAIN_COUNTS})


class EvalLogger(BaseCallback):
    """Every ``every`` timesteps: held-out evaluation logged to TensorBoard and eval.csv.

    With ``residual.safety_filter`` the residual is evaluated behind the filter (as trained).
    Each row also carries the training run's cumulative collision events and episodes
    (``train/collision_events``, ``train/episodes`` in TensorBoard): the safe-exploration
    figure of the run.

    ``wall_offset``: wall seconds of the earlier sessions of a resumed run (``wall_s`` is
    cumulative). At most one row per timestep count: the final evaluation is skipped when a
    periodic one just ran at the same count.
    """

    def __init__(self, cfg: TrainConfig, run_dir: Path, every: int, start_wall: float,
                 wall_offset: float = 0.0, last_at: int = -1) -> None:
        super().__init__()
        self.cfg, self.run_dir, self.every = cfg, run_dir, every
        self.run_cfg: Config = cfg.env_scenario()
        self.next_at = 0
        self.start_wall, self.wall_offset = start_wall, wall_offset
        self.last_at = last_at

    def _on_training_start(self) -> None:
        self.next_at = (self.num_timesteps // self.every + 1) * self.every if self.every else 0

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps >= self.next_at:
            self.evaluate()
            self.next_at = (self.num_timesteps // self.every + 1) * self.every
        return True

    def wall(self) -> float:
        """Cumulative training wall time (s), earlier sessions included."""
        return self.wall_offset + time.time() - self.start_wall

    def evaluate(self) -> dict[str, float] | None:
        """Evaluate now; append a row to eval.csv and log eval/* scalars (None: done already
        at this timestep count)."""
        if self.model.num_timesteps <= self.last_at:
            return None
        row = eval_row(self.cfg, self.run_cfg, self.model, self.model.num_timesteps,
                       self.wall(), training_counts(self.model))
        for key, tag in ROW_SCALARS.items():
            self.logger.record(tag, row[key])
        self.logger.dump(self.model.num_timesteps)
        append_csv(self.run_dir / "eval.csv", row)
        self.last_at = self.model.num_timesteps
        return row


class Checkpointer(BaseCallback):
    """Every ``every`` timesteps: checkpoints/latest.zip (+ state JSON), atomically."""

    def __init__(self, run_dir: Path, every: int, wall: Any = None) -> None:
        super().__init__()
        self.dir, self.every, self.next_at = run_dir / "checkpoints", every, 0
        self.wall = wall

    def _on_training_start(self) -> None:
        self.next_at = (self.num_timesteps // self.every + 1) * self.every if self.every else 0

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps >= self.next_at:
            save_checkpoint(self.model, self.dir, None if self.wall is None else self.wall())
            self.next_at = (self.num_timesteps // self.every + 1) * self.every
        return True


class ProgressBar(BaseCallback):
    """A tqdm bar over the timesteps still to run."""

    def __init__(self, total: int, enabled: bool) -> None:
        super().__init__()
        self.total, self.enabled = total, enabled
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, initial=self.num_timesteps, unit="step",
                        desc="train", disable=not self.enabled or None, smoothing=0.05)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class WallClockLimit(BaseCallback):
    """Stop training once ``minutes`` of wall time have passed since ``start``."""

    def __init__(self, minutes: float | None, start: float) -> None:
        super().__init__()
        self.limit = None if minutes is None else 60.0 * minutes
        self.start = start

    def _on_step(self) -> bool:
        return self.limit is None or time.time() - self.start < self.limit


def save_checkpoint(model: BaseAlgorithm, folder: Path, wall_s: float | None = None) -> None:
    """checkpoints/latest.zip, latest_vecnormalize.npz and latest.json, written so that a
    kill at any point leaves a complete checkpoint (:func:`uuv_marl.agents.runs.
    write_checkpoint`); the checkpoint before becomes previous.*."""
    write_checkpoint(folder, ".zip", model_files(model), model.num_timesteps,
                     training_counts(model), wall_s)


def load_checkpoint(cfg: TrainConfig, env: VecEnv, run_dir: Path, tb: Path | None
                    ) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """Model and state JSON of the newest complete checkpoint (latest.*, else previous.*,
    :func:`uuv_marl.agents.runs.resume_checkpoint`) whose model loads with the statistics
    and timesteps its JSON names; ArtifactError naming each damaged file when none does."""

    def load(path: Path, state: dict[str, Any]) -> BaseAlgorithm:
        model, _ = load_sb3(algorithm_class(cfg.algorithm.name), path,
                            known_objects(cfg, env.observation_space, env.action_space),
                            env=env, device="cpu",
                            tensorboard_log=None if tb is None else str(tb))
        quiet_logger(model, tb)
        restore_normalizer(env, path)
        if model.num_timesteps != int(state["timesteps"]):
            raise ArtifactError(str(path.with_suffix(".json")), state["timesteps"],
                                f"the timesteps of {path.name} ({model.num_timesteps})")
        return model

    return resume_checkpoint(run_dir / "checkpoints", ".zip", load)


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> BaseAlgorithm:
    """Train per ``cfg``; with ``resume`` continue from checkpoints/latest.zip, with
    ``overwrite`` replace the run in a non-empty ``logging.run_dir``."""
    torch.set_num_threads(cfg.torch_threads)
    run_dir = Path(cfg.logging.run_dir)
    with prepare_run_dir(cfg, run_dir, resume, overwrite):  # locked for the whole run
        return _train(cfg, run_dir, resume)


def _train(cfg: TrainConfig, run_dir: Path, resume: bool) -> BaseAlgorithm:
    """The run of :func:`train` in its prepared, locked ``run_dir``."""
    start = time.time()
    env = make_env(cfg)
    tb = run_dir / "tb" if cfg.logging.tensorboard else None
    wall_offset, last_at = 0.0, -1
    if resume:
        model, state = load_checkpoint(cfg, env, run_dir, tb)
        restore_counts(env, state)
        last_at, wall_offset = resume_rows(run_dir, model.num_timesteps, state)
    else:
        model = make_model(cfg, env, tb)
    write_run_files(cfg, run_dir)
    total = cfg.algorithm.total_timesteps
    evaluator = EvalLogger(cfg, run_dir, cfg.eval.every, start, wall_offset, last_at)
    callbacks = [evaluator, Checkpointer(run_dir, cfg.logging.checkpoint_every, evaluator.wall),
                 ProgressBar(total, cfg.logging.progress_bar),
                 WallClockLimit(cfg.algorithm.max_wall_minutes, start)]
    model.learn(total_timesteps=max(total - model.num_timesteps, 0), callback=callbacks,
                reset_num_timesteps=not resume, tb_log_name="run")
    evaluator.evaluate()
    save_model(model, run_dir / "model.zip")
    save_checkpoint(model, run_dir / "checkpoints", evaluator.wall())
    return model
