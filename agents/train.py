"""Residual training with Stable-Baselines3: env, model, callbacks, checkpoints, resume.

Run layout (``logging.run_dir``)::

    config.yaml            the resolved training config (every default filled in)
    scenario.yaml          the resolved, randomized scenario trained and evaluated on
    baseline.json          the baseline's held-out scores (the reference of the curves)
    eval.csv               one row per evaluation: timesteps, wall_s, scores of the residual,
                           and the training run's cumulative collision events and episodes
    tb/                    TensorBoard logs (SB3's train/rollout scalars and eval/*)
    checkpoints/latest.zip the latest checkpoint (+ latest_vecnormalize.npz, latest.json)
    checkpoints/previous.* the checkpoint before it (kept in case latest.zip is damaged)
    model.zip              the final model (+ model_vecnormalize.npz)

Every file is written atomically (temporary file + ``os.replace``, :mod:`uuv_marl.io`), so an
interrupted run leaves the previous checkpoint intact and ``--resume`` continues from it.

A run directory describes one run: :func:`train` refuses a non-empty one unless ``resume``
(continue it: the config may change only in the budget and logging keys, eval.csv is
appended without duplicate rows and ``wall_s`` counts the earlier sessions too) or
``overwrite`` (the run's files are removed first). Normalization statistics are ``.npz``
(no pickle); models are loaded with :func:`uuv_marl.agents.sb3_adapter.load_sb3`, which unpickles
nothing from the zip (see docs/SECURITY.md).
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from tqdm import tqdm
from uuv_marl.agents.config import TrainConfig, as_dict
from uuv_marl.agents.evaluate import base_controller, reference_controller, residual_policy, score
from uuv_marl.agents.sb3_adapter import (
    BatchedVecEnv,
    load_normalizer,
    load_sb3,
    normalizer_bytes,
    normalizer_path,
    read_model_data,
)
from uuv_marl.baselines.evaluation import aggregate

from uuv_marl.config import Config, check_memory, to_dict
from uuv_marl.errors import ArtifactError, ConfigError
from uuv_marl.io import atomic_write_bytes, atomic_write_text, csv_value, strict_json
from uuv_marl.residual import ResidualVectorEnv
from uuv_marl.vector import FormationVectorEnv

EVAL_FIELDS = ("timesteps", "wall_s", "mean_formation_error", "iae_formation",
               "final_formation_error", "collision_events", "min_distance", "control_effort",
               "train_collision_events", "train_episodes")
#: the training counts (uuv_marl.residual.ResidualVectorEnv.counts) kept in eval.csv and in
#: the checkpoints' state JSON, so a resumed run counts on from its checkpoint
TRAIN_COUNTS = ("collision_events", "episodes", "physics_steps")


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The SB3 class of ``algorithm.name``."""
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[name]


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
    policy_kwargs: dict[str, Any] = {"net_arch": list(a.net_arch)}
    if a.name == "ppo":
        policy_kwargs["log_std_init"] = a.log_std_init
    return algorithm_class(a.name)(
        "MlpPolicy", env, seed=cfg.seed, device="cpu", verbose=0,
        tensorboard_log=None if tb_dir is None else str(tb_dir),
        policy_kwargs=policy_kwargs, **dict(a.hyperparameters))


# ------------------------------------------------------------------------------- saving
def known_objects(cfg: TrainConfig, obs_space: Any, act_space: Any) -> dict[str, Any]:
    """What :func:`uuv_marl.agents.sb3_adapter.load_sb3` puts in place of the zip's pickled entries:
    rebuilt from the config, so a crafted zip cannot run code through them."""
    cls = algorithm_class(cfg.algorithm.name)
    known: dict[str, Any] = {"policy_class": cls.policy_aliases["MlpPolicy"],
                             "observation_space": obs_space, "action_space": act_space}
    if cfg.algorithm.name == "ppo":  # a float: PPO._setup_model turns it into a schedule
        known["clip_range"] = float(cfg.algorithm.hyperparameters.get("clip_range", 0.2))
    return known


def save_model(model: BaseAlgorithm, path: Path) -> None:
    """Save an SB3 model (and its VecNormalize statistics as .npz) atomically."""
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())
    env = model.get_env()
    if isinstance(env, VecNormalize):
        atomic_write_bytes(normalizer_path(path), normalizer_bytes(env))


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


def checkpoint_ext(cfg: TrainConfig) -> str:
    """The checkpoint's main file type: ``.zip`` (SB3) or ``.npz`` (trainer jax)."""
    return ".npz" if cfg.trainer == "jax" else ".zip"


def _checkpoint_files(folder: Path, stem: str, ext: str = ".zip") -> list[Path]:
    if ext == ".npz":
        return [folder / f"{stem}.npz", folder / f"{stem}.json"]
    return [folder / f"{stem}.zip", folder / f"{stem}{'_vecnormalize.npz'}",
            folder / f"{stem}.json"]


def _read_npz(path: Path) -> None:
    with np.load(path, allow_pickle=False) as data:
        for name in data.files:
            data[name]  # noqa: B018  # every member decompresses (CRC checked)


def _intact(folder: Path, stem: str, ext: str = ".zip") -> int | None:
    """The timesteps of checkpoint ``stem`` when its model file and JSON read back, else
    None."""
    try:
        if ext == ".npz":
            _read_npz(folder / f"{stem}.npz")
        else:
            read_model_data(folder / f"{stem}.zip")
        state = json.loads((folder / f"{stem}.json").read_text(encoding="utf-8"))
        return int(state["timesteps"])
    except (ConfigError, OSError, ValueError, KeyError, TypeError, EOFError):
        return None


def older_checkpoint_note(folder: Path, ext: str = ".zip") -> str:
    """Whether checkpoints/previous.* can replace a damaged latest.* (for error messages)."""
    steps = _intact(folder, "previous", ext)
    if steps is None:
        return "no older checkpoint is usable (start again with --overwrite)"
    names = ", ".join(p.name for p in _checkpoint_files(folder, "previous", ext))
    return (f"the older checkpoint {folder / ('previous' + ext)} ({steps} timesteps) is "
            f"intact: rename {names} to latest.* to resume from it")


def rotate_checkpoint(folder: Path, ext: str = ".zip") -> None:
    """Before writing latest.*: an intact latest.* becomes previous.* (the fallback)."""
    folder.mkdir(parents=True, exist_ok=True)
    if _intact(folder, "latest", ext) is not None:
        for old, new in zip(_checkpoint_files(folder, "latest", ext),
                            _checkpoint_files(folder, "previous", ext), strict=True):
            if old.is_file():
                old.replace(new)


# ------------------------------------------------------------------------------- callbacks
def training_counts(model: BaseAlgorithm) -> dict[str, int]:
    """The training env's cumulative counts (:data:`TRAIN_COUNTS`)."""
    counts = model.get_env().get_attr("counts", [0])[0]  # type: ignore[union-attr]
    return {k: int(counts[k]) for k in TRAIN_COUNTS}


def restore_counts(env: VecEnv, state: dict[str, Any]) -> None:
    """Put a checkpoint's training counts back into the env (zeros for older checkpoints)."""
    env.set_attr("counts", {k: int(state.get(f"train_{k}", 0)) for k in TRAIN_COUNTS})


#: eval.csv columns logged as TensorBoard scalars, and their tags
ROW_SCALARS = {**{k: f"eval/{k}" for k in EVAL_FIELDS[2:-2]},
               "train_collision_events": "train/collision_events",
               "train_episodes": "train/episodes"}


def eval_row(cfg: TrainConfig, run_cfg: Config, model: Any, timesteps: int, wall_s: float,
             counts: dict[str, int]) -> dict[str, Any]:
    """One eval.csv row: the held-out scores of ``model`` (anything with SB3's ``predict``)
    as the residual on ``run_cfg`` (behind the filter with ``residual.safety_filter``), and
    the training counts."""
    policy = residual_policy(cfg, model, run_cfg, safety=cfg.residual.safety_filter)
    scores = score(run_cfg, policy, cfg.settings())
    row: dict[str, Any] = {"timesteps": int(timesteps), "wall_s": round(wall_s, 2)}
    for key in EVAL_FIELDS[2:-2]:
        row[key] = float(np.mean(scores[key]))
    for key in ("collision_events", "episodes"):
        row[f"train_{key}"] = int(counts[key])
    return row


def resume_rows(run_dir: Path, timesteps: int, state: dict[str, Any]) -> tuple[int, float]:
    """On resume: drop the eval.csv rows after the checkpoint (a killed session re-does them);
    returns (timesteps of the last row kept or -1, the earlier sessions' wall seconds)."""
    rows = [r for r in read_csv_rows(run_dir / "eval.csv")
            if int(float(r["timesteps"])) <= timesteps]
    write_csv_rows(run_dir / "eval.csv", rows)
    last_at = int(float(rows[-1]["timesteps"])) if rows else -1
    return last_at, float(state.get("wall_s", float(rows[-1]["wall_s"]) if rows else 0.0))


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
    """checkpoints/latest.zip, latest_vecnormalize.npz and latest.json ({"timesteps",
    "wall_s", "train_<count>"}), atomically; the checkpoint before becomes previous.* (a
    fallback should latest.zip be damaged)."""
    rotate_checkpoint(folder)
    save_model(model, folder / "latest.zip")
    state: dict[str, Any] = {"timesteps": int(model.num_timesteps)}
    state.update({f"train_{k}": v for k, v in training_counts(model).items()})
    if wall_s is not None:
        state["wall_s"] = round(float(wall_s), 2)
    atomic_write_text(folder / "latest.json", json.dumps(state))


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    """The rows of eval.csv ([] when absent); ArtifactError names a file of another layout.
    A file of the older layout, without the training counts, reads with them empty."""
    if not path.is_file():
        return []
    with open(path, encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        names = tuple(reader.fieldnames or ())
        if names and names not in (EVAL_FIELDS, EVAL_FIELDS[:-2]):
            raise ArtifactError(str(path), reader.fieldnames, f"the columns {list(EVAL_FIELDS)}")
        return [{k: row.get(k, "") for k in EVAL_FIELDS} for row in reader]


def write_csv_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    """Rewrite eval.csv with ``rows`` (atomic; non-finite numbers as inf / -inf / nan)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(EVAL_FIELDS))
    writer.writeheader()
    writer.writerows({k: csv_value(v) for k, v in row.items()} for row in rows)
    atomic_write_text(path, buf.getvalue())


def append_csv(path: Path, row: dict[str, Any]) -> None:
    """Rewrite ``path`` with one more row (atomic; the file stays small); a row whose
    timesteps are not beyond the last row's replaces nothing and is dropped (no duplicates)."""
    rows: list[dict[str, Any]] = list(read_csv_rows(path))
    if rows and int(float(rows[-1]["timesteps"])) >= int(row["timesteps"]):
        return
    write_csv_rows(path, rows + [row])


# ------------------------------------------------------------------------------- training
RUN_FILES = ("config.yaml", "scenario.yaml", "baseline.json", "eval.csv", "model.zip",
             "model_vecnormalize.npz", "model_vecnormalize.pkl", "model.npz", "model.json",
             "checkpoints", "tb")
#: keys that may change when a run is resumed: the budget and how it is logged
RESUMABLE = {("algorithm", "total_timesteps"), ("algorithm", "max_wall_minutes"),
             ("logging", "checkpoint_every"), ("logging", "tensorboard"),
             ("logging", "progress_bar"), ("torch_threads",)}


def _differences(old: Any, new: Any, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            out += _differences(old.get(key), new.get(key), path + (str(key),))
        return out
    return [] if old == new else [path]


def _saved_config(path: Path) -> dict[str, Any]:
    """A run's config.yaml with the defaults of keys added since it was written filled in
    (a run saved before ``trainer`` existed resumes); as written if it does not parse."""
    from uuv_marl.config import from_mapping, read_yaml

    data = read_yaml(path)
    try:
        return as_dict(from_mapping(TrainConfig, data, "config"))
    except (ConfigError, TypeError, ValueError):
        return data


def prepare_run_dir(cfg: TrainConfig, run_dir: Path, resume: bool, overwrite: bool) -> None:
    """Enforce "one run per directory" (see the module docstring); ConfigError otherwise."""
    if resume and overwrite:
        raise ConfigError("--resume/--overwrite", "both", "at most one of them")
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError("logging.run_dir", str(run_dir), "a directory; this is a file")
    contents = sorted(p.name for p in run_dir.iterdir()) if run_dir.is_dir() else []
    if resume:
        ext = checkpoint_ext(cfg)
        latest = run_dir / "checkpoints" / f"latest{ext}"
        if not latest.is_file():
            raise ArtifactError(str(latest), "<missing>",
                                "a checkpoint to resume from; "
                                f"{older_checkpoint_note(latest.parent, ext)}; or start "
                                "without --resume")
        saved = run_dir / "config.yaml"
        if saved.is_file():
            changed = [p for p in _differences(_saved_config(saved), as_dict(cfg))
                       if p not in RESUMABLE]
            if changed:
                names = ", ".join(".".join(p) for p in changed[:6])
                raise ConfigError("--resume", str(run_dir),
                                  f"the run's own config except the budget and logging keys; "
                                  f"these differ from {saved}: {names} (start a new run "
                                  "directory, or --overwrite)")
        return
    if contents and not overwrite:
        raise ConfigError("logging.run_dir", str(run_dir),
                          f"an empty or new directory; it holds {', '.join(contents[:6])}"
                          f"{' ...' if len(contents) > 6 else ''}: pass --resume to continue "
                          "that run or --overwrite to replace it")
    if overwrite:  # only this project's run files: never anything else the folder holds
        for name in RUN_FILES:
            target = run_dir / name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()


def write_run_files(cfg: TrainConfig, run_dir: Path) -> None:
    """config.yaml, scenario.yaml and baseline.json at the start of a run (baseline.json is
    kept on resume: the held-out settings cannot change, see :func:`prepare_run_dir`)."""
    atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(as_dict(cfg), sort_keys=False))
    run_cfg = cfg.run_scenario()
    atomic_write_text(run_dir / "scenario.yaml",
                      yaml.safe_dump(to_dict(cfg.env_scenario()), sort_keys=False))
    if not (run_dir / "baseline.json").is_file():
        base = score(run_cfg, reference_controller(cfg, run_cfg), cfg.settings())
        summary = aggregate({"baseline": base})["baseline"]
        summary["mean_formation_error"] = {"mean": float(base["mean_formation_error"].mean()),
                                           "std": float(base["mean_formation_error"].std())}
        atomic_write_text(run_dir / "baseline.json", strict_json(summary))


def load_checkpoint(cfg: TrainConfig, env: VecEnv, run_dir: Path, tb: Path | None
                    ) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """Model and state JSON of checkpoints/latest.*; ArtifactError names a damaged file and
    says whether the older checkpoint is usable."""
    folder = run_dir / "checkpoints"
    latest = folder / "latest.zip"
    try:
        try:
            state = json.loads((folder / "latest.json").read_text(encoding="utf-8"))
            steps = int(state["timesteps"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ArtifactError(str(folder / "latest.json"), "<unreadable>",
                                f'a JSON object {{"timesteps": N}} ({err})') from None
        model, _ = load_sb3(algorithm_class(cfg.algorithm.name), latest,
                            known_objects(cfg, env.observation_space, env.action_space),
                            env=env, device="cpu",
                            tensorboard_log=None if tb is None else str(tb))
        restore_normalizer(env, latest)
    except ArtifactError as err:
        raise ArtifactError(err.field, err.value,
                            f"{err.allowed}; {older_checkpoint_note(folder)}") from None
    if model.num_timesteps != steps:
        raise ArtifactError(str(folder / "latest.json"), steps,
                            f"the timesteps of latest.zip ({model.num_timesteps}); "
                            f"{older_checkpoint_note(folder)}")
    return model, state


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> BaseAlgorithm:
    """Train per ``cfg``; with ``resume`` continue from checkpoints/latest.zip, with
    ``overwrite`` replace the run in a non-empty ``logging.run_dir``."""
    torch.set_num_threads(cfg.torch_threads)
    run_dir = Path(cfg.logging.run_dir)
    prepare_run_dir(cfg, run_dir, resume, overwrite)
    run_dir.mkdir(parents=True, exist_ok=True)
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
