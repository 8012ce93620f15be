"""``trainer: jax``: residual PPO compiled end to end on JAX, with the SB3 trainer's run files.

The env (:mod:`uuv_marl.agents.jax_env`) and the learner (:mod:`uuv_marl.agents.jax_ppo`) run as
one jitted program per PPO iteration; the host only loops over iterations, evaluates,
checkpoints and logs. The run directory is the one of :mod:`uuv_marl.agents.runs` (shared with
trainer sb3)::

    config.yaml, scenario.yaml, baseline.json, eval.csv   as with trainer sb3 (same columns)
    tb/run_1/              TensorBoard scalars (train/*, eval/*, time/*) if a writer exists
    checkpoints/latest.npz the whole training state (parameters, Adam moments, reward
                           statistics, every copy's simulator and controller state, PRNG key)
                           as flat arrays, + latest.json; previous.* the one before
    model.npz, model.json  the final policy (:mod:`uuv_marl.agents.jax_policy`)

Nothing is pickled. ``--resume`` continues from checkpoints/latest.npz exactly where it
stopped: a run resumed after an iteration has the parameters of the uninterrupted run, bit
for bit. The held-out evaluation is the SB3 trainer's (:func:`uuv_marl.agents.runs.eval_row`,
the numpy float64 rollouts of ``uuv_marl.baselines.evaluation``) with the policy's mean
action as the residual, so the numbers compare with SB3 runs.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from uuv_marl.agents.config import TrainConfig
from uuv_marl.agents.evaluate import learner_spaces
from uuv_marl.agents.jax_env import COUNTS, ResidualJaxEnv
from uuv_marl.agents.jax_policy import NumpyPolicy, save_policy
from uuv_marl.agents.jax_ppo import EPS, PPO, PPOSettings, TrainState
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
from uuv_marl.core import backend
from uuv_marl.errors import ArtifactError, ConfigError
from uuv_marl.io import load_npz


@dataclass
class JaxRun:
    """What :func:`train_jax` returns: the final policy and the timesteps trained."""

    policy: NumpyPolicy
    num_timesteps: int
    state: TrainState


def make_learner(cfg: TrainConfig, copies: int | None = None) -> PPO:
    """The env copies and the compiled PPO of ``cfg`` (seeded with ``cfg.seed``)."""
    import jax

    r, a = cfg.residual, cfg.algorithm
    if cfg.jax.devices > len(jax.devices()):
        raise ConfigError("jax.devices", cfg.jax.devices,
                          f"at most the {len(jax.devices())} JAX devices of this process; on a "
                          "CPU set XLA_FLAGS=--xla_force_host_platform_device_count="
                          f"{cfg.jax.devices} before JAX starts (scripts/train_residual.py "
                          "does)")
    env = ResidualJaxEnv(cfg.env_scenario(), r.variant, r.alpha, r.augment, r.action_repeat,
                         a.copies if copies is None else copies, cfg.jax.dtype,
                         central=a.critic == "central", team=a.reward == "team",
                         stagger=cfg.jax.stagger_starts)
    settings = PPOSettings.of(a.hyperparameters, a.net_arch, a.log_std_init,
                              a.normalize_reward, a.critic, a.policy, a.set_arch,
                              a.normalize_observation)
    return PPO(env, settings, cfg.seed, cfg.jax.devices, a.total_timesteps)


# ------------------------------------------------------------------------------- checkpoints
def counts_of(state: TrainState) -> dict[str, int]:
    """The training counts (collision events, episodes, physics steps) of ``state``."""
    values = np.asarray(state.env.counts)
    return {k: int(values[i]) for i, k in enumerate(COUNTS)}


def save_checkpoint(state: TrainState, folder: Path, timesteps: int, wall_s: float) -> None:
    """checkpoints/latest.npz (every leaf of ``state``) + latest.json, written so that a kill
    at any point leaves a complete checkpoint (:func:`uuv_marl.agents.runs.write_checkpoint`);
    the checkpoint before becomes previous.*."""
    import jax

    leaves = jax.tree_util.tree_leaves(state)
    buf = io.BytesIO()
    arrays: dict[str, Any] = {f"leaf{i:04d}": np.asarray(x) for i, x in enumerate(leaves)}
    np.savez(buf, **arrays)
    write_checkpoint(folder, ".npz", {".npz": buf.getvalue()}, timesteps, counts_of(state),
                     wall_s)


def _saved_leaves(path: Path, leaves: list[Any], learner: int) -> list[np.ndarray]:
    """The arrays of checkpoint ``path`` (archive limits and array headers checked before
    reading, :func:`uuv_marl.io.load_npz`), checked against this config's ``leaves``: names,
    shapes, dtypes, and finite numbers in the first ``learner`` (the learner's)."""
    what = "a checkpoint of trainer jax"
    data = load_npz(path, what)
    names = [f"leaf{i:04d}" for i in range(len(leaves))]
    if sorted(data) != names:
        raise ArtifactError(str(path), sorted(data)[:4], f"{what} (arrays {names[0]} ... "
                            f"{names[-1]}: the state of this config)")
    saved = [data[name] for name in names]
    for i, (old, new) in enumerate(zip(saved, leaves, strict=True)):
        if old.shape != tuple(new.shape) or old.dtype != np.dtype(new.dtype):
            raise ArtifactError(str(path), f"array {i}: {old.shape} {old.dtype}",
                                f"the training state of this config ({tuple(new.shape)} "
                                f"{np.dtype(new.dtype)}): the checkpoint is of another config "
                                "(copies, network, scenario)")
        if i < learner and old.dtype.kind == "f" and not np.isfinite(old).all():
            raise ArtifactError(str(path), f"array {i}: not finite", what)
    return saved


def load_checkpoint(ppo: PPO, template: TrainState, folder: Path
                    ) -> tuple[TrainState, dict[str, Any]]:
    """The state saved in the newest complete checkpoint (latest.npz, else previous.npz,
    :func:`uuv_marl.agents.runs.resume_checkpoint`) whose arrays fit this config
    (:func:`_saved_leaves`) and the timesteps its JSON names; ArtifactError naming each
    damaged file when none does."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(template)
    # the learner's leaves come first (NamedTuple order) and must be finite; the copies'
    # state may hold inf by design (e.g. "never" trackers)
    learner = len(jax.tree_util.tree_leaves(template[:6]))
    per_iteration = ppo.s.n_epochs * (ppo.samples // ppo.s.batch_size)

    def load(path: Path, meta: dict[str, Any]) -> TrainState:
        state = ppo.place(jax.tree_util.tree_unflatten(treedef,
                                                       _saved_leaves(path, leaves, learner)))
        steps = int(meta["timesteps"])
        if int(np.asarray(state.adam_t)) * ppo.samples != steps * per_iteration:
            raise ArtifactError(str(path.with_suffix(".json")), steps,
                                f"the timesteps of {path.name} "
                                f"({int(np.asarray(state.adam_t))} updates)")
        return state

    return resume_checkpoint(folder, ".npz", load)


def host_params(state: TrainState) -> dict[str, np.ndarray]:
    """The parameters of ``state`` in numpy, with ``normalize_observation`` also the running
    observation statistics the policy reads its input through (``obs_mean``, ``obs_std``)."""
    params = {k: np.asarray(v) for k, v in state.params.items()}
    if state.obs_rms is not None:
        rms = np.asarray(state.obs_rms)
        params.update(obs_mean=rms[1], obs_std=np.sqrt(rms[2] + EPS))
    return params


def host_policy(ppo: PPO, state: TrainState, obs_space: Any, timesteps: int) -> NumpyPolicy:
    """The deterministic policy of ``state``'s parameters, in numpy."""
    return NumpyPolicy(host_params(state), obs_space.low, obs_space.high, timesteps, ppo.net)


# ------------------------------------------------------------------------------- logging
class Scalars:
    """TensorBoard scalars under tb/run_1 when a writer is installed (torch's or
    tensorboardX), else nothing (said once)."""

    def __init__(self, folder: Path | None) -> None:
        self.writer: Any = None
        if folder is None:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            try:
                from tensorboardX import SummaryWriter  # type: ignore[no-redef]
            except ImportError:
                print("note: no TensorBoard writer installed (tensorboard or tensorboardX); "
                      "eval.csv still has every evaluation")
                return
        self.writer = SummaryWriter(str(folder / "run_1"))

    def log(self, values: dict[str, float], step: int) -> None:
        if self.writer is not None:
            for tag, value in values.items():
                self.writer.add_scalar(tag, float(value), step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


# ------------------------------------------------------------------------------- training
def train_jax(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> JaxRun:
    """Train per ``cfg`` (``trainer: jax``); ``resume`` / ``overwrite`` as
    :func:`uuv_marl.agents.runs.prepare_run_dir`."""
    run_dir = Path(cfg.logging.run_dir)
    with prepare_run_dir(cfg, run_dir, resume, overwrite):  # locked for the whole run
        return _train_jax(cfg, run_dir, resume)


def _train_jax(cfg: TrainConfig, run_dir: Path, resume: bool) -> JaxRun:
    """The run of :func:`train_jax` in its prepared, locked ``run_dir``."""
    start = time.time()
    ppo = make_learner(cfg)
    run_cfg = cfg.env_scenario()
    obs_space = learner_spaces(cfg, run_cfg)[0]
    folder = run_dir / "checkpoints"
    with backend.x64(ppo.env.xp):
        state = ppo.init()
        timesteps, wall_offset, last_at = 0, 0.0, -1
        if resume:
            state, meta = load_checkpoint(ppo, state, folder)
            timesteps = int(meta["timesteps"])
            last_at, wall_offset = resume_rows(run_dir, timesteps, meta)
        write_run_files(cfg, run_dir)
        scalars = Scalars(run_dir / "tb" if cfg.logging.tensorboard else None)
        a, lg = cfg.algorithm, cfg.logging

        def wall() -> float:
            return wall_offset + time.time() - start

        def evaluate() -> None:
            nonlocal last_at
            if timesteps <= last_at:
                return
            policy = host_policy(ppo, state, obs_space, timesteps)
            row = eval_row(cfg, run_cfg, policy, timesteps, wall(), counts_of(state))
            scalars.log({tag: row[key] for key, tag in ROW_SCALARS.items()}, timesteps)
            append_csv(run_dir / "eval.csv", row)
            last_at = timesteps

        def due(every: int) -> int:
            return (timesteps // every + 1) * every if every else 0

        next_eval, next_ckpt = due(cfg.eval.every), due(lg.checkpoint_every)
        limit = None if a.max_wall_minutes is None else 60.0 * a.max_wall_minutes
        bar = tqdm(total=a.total_timesteps, initial=timesteps, unit="step", desc="train jax",
                   disable=not lg.progress_bar or None, smoothing=0.05)
        physics = ppo.samples * cfg.residual.action_repeat
        while timesteps < a.total_timesteps and (limit is None or time.time() - start < limit):
            t0 = time.perf_counter()
            state, metrics = ppo.iteration(state)
            metrics = {f"train/{k}": float(v) for k, v in metrics.items()}  # waits for it
            sec = time.perf_counter() - t0
            timesteps += ppo.samples
            bar.update(ppo.samples)
            metrics["time/physics_agent_steps_per_s"] = physics / sec
            scalars.log(metrics, timesteps)
            if cfg.eval.every and timesteps >= next_eval:
                evaluate()
                next_eval = due(cfg.eval.every)
            if lg.checkpoint_every and timesteps >= next_ckpt:
                save_checkpoint(state, folder, timesteps, wall())
                next_ckpt = due(lg.checkpoint_every)
        bar.close()
        evaluate()
        policy = host_policy(ppo, state, obs_space, timesteps)
        save_policy(run_dir / "model.npz", policy.params, obs_space.low, obs_space.high,
                    timesteps, a.net_arch, ppo.net, a.critic)
        save_checkpoint(state, folder, timesteps, wall())
        scalars.close()
    return JaxRun(policy, timesteps, state)
