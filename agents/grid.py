"""The learned leaderboard's grid: every method trained on every task, several seeds each.

A grid (``configs/grid.yaml``, :func:`load_grid`) names a sample budget, the methods (a
bundled training config each, the seeds and the learner's authority) and the tasks (the
residual's base law on each). A :class:`Cell` is one run, (task, method, seed), and is
independent of every other: :func:`cell_config` builds its training config from the
method's config and the task, :func:`run_cell` trains it with the JAX trainer
(:mod:`uuv_marl.agents.jax_train`) and scores the final policy on the task's own held-out
episodes (:func:`uuv_marl.baselines.benchmark.run_task`, the leaderboard's engine), behind
the safety filter too. :func:`run_grid` runs the cells as Ray tasks, locally
on this machine's cores by default or on a cluster (``address``).

The grid is resumable: a cell is done when its folder holds ``score.json`` written for the
same training config (its digest); a cell interrupted in training continues from its last
checkpoint (``--resume``), and an unfinished one without a checkpoint starts again.

Folder of a cell: ``<out>/<task id>/<method>/seed<k>/`` — the trainer's run folder
(:mod:`uuv_marl.agents.runs`: config.yaml, eval.csv with the learning curve on the
validation seeds, model.npz, checkpoints) plus ``score.json``::

    {"cell": {"task", "method", "seed"}, "digest": sha256 of config.yaml's content,
     "timesteps", "train_wall_s", "score_wall_s", "resumed", "commit": the code's git commit,
     "machine": the CPU and jaxlib it trained on (:func:`machine`),
     "rows": {"<method>": leaderboard row, "<method>+cbf": row behind the filter},
     "rows_added": {"<row>": commit} for rows scored after the cell (optional)}

The budget is counted in samples (vehicle decisions), not in wall-clock time, so that a cell
gives the same numbers on a loaded or a quiet machine (the trainer is deterministic for a
seed); the wall time of each run is recorded beside it. Another CPU is another machine: the
same commit and seed trained a different model on two x86-64 CPUs (XLA compiles float32 code
for the CPU it runs on), so ``score.json`` names the machine too.
"""

from __future__ import annotations

import functools
import hashlib
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from uuv_marl.agents.config import (
    TrainConfig,
    as_dict,
    load_train_config,
    train_config,
    with_settings,
)
from uuv_marl.agents.runs import read_state
from uuv_marl.baselines.controllers import FILTER_SUFFIX, VARIANTS
from uuv_marl.config import Config, config_path, read_yaml
from uuv_marl.config import _merge as merge_overrides
from uuv_marl.errors import ArtifactError, require
from uuv_marl.io import atomic_write_text, from_strict_json, strict_json
from uuv_marl.schema import from_mapping
from uuv_marl.tasks import Task, get_task


@dataclass(frozen=True)
class Validation:
    """The in-training evaluations (the learning curves): ``episodes`` seeded from
    SeedSequence(``seed``), randomized as the task's held-out episodes but not them."""

    episodes: int
    seed: int


@dataclass(frozen=True)
class Method:
    """A learner: its bundled training ``config``, the number of training ``seeds`` (0, 1,
    ...) and its ``authority`` (m/s²): the residual or the whole action reaches at most
    ``min(1, authority / max τ_max)`` of τ_max (``residual.alpha``); ``set``: ``dotted.key=
    value`` changes of the cell's config, applied last (an ablation is a method with a
    ``set``, e.g. ``algorithm.hyperparameters.gamma=0.99``)."""

    config: str
    seeds: int
    authority: float
    set: tuple[str, ...] = ()


@dataclass(frozen=True)
class TaskEntry:
    """A task's settings in the grid: ``law``, the baseline variant under the residual."""

    law: str


@dataclass(frozen=True)
class Grid:
    """A whole grid (see the module docstring and ``configs/grid.yaml``)."""

    budget: int
    curve_points: int
    validation: Validation
    methods: Mapping[str, Method]
    tasks: Mapping[str, TaskEntry]


@dataclass(frozen=True)
class Cell:
    """One run of the grid: ``method`` trained on ``task`` (short id) with seed ``seed``."""

    task: str
    method: str
    seed: int

    def folder(self, out: Path) -> Path:
        """``<out>/<task>/<method>/seed<k>``."""
        return Path(out) / self.task / self.method / f"seed{self.seed}"


def load_grid(path: str | Path = "grid") -> Grid:
    """Read a grid YAML (a path, or the bundled ``grid``) strictly: ConfigError names an
    unknown key, a bad value, a task that is not registered or a law that is not a variant."""
    p = Path(path)
    data = read_yaml(p if p.is_file() else config_path(str(path)))
    require(isinstance(data, Mapping), "grid", data, "a mapping")
    for key in ("methods", "tasks"):
        require(isinstance(data.get(key), Mapping) and data[key], f"grid.{key}",
                data.get(key), "a non-empty mapping")
    methods = {name: from_mapping(Method, entry, f"grid.methods.{name}")
               for name, entry in data["methods"].items()}
    tasks = {name: from_mapping(TaskEntry, entry, f"grid.tasks.{name}")
             for name, entry in data["tasks"].items()}
    rest = {k: v for k, v in data.items() if k not in ("methods", "tasks")}
    grid = from_mapping(Grid, {**rest, "methods": {}, "tasks": {}}, "grid")
    grid = Grid(grid.budget, grid.curve_points, grid.validation, methods, tasks)
    _validate(grid)
    return grid


def _validate(grid: Grid) -> None:
    require(1 <= grid.budget <= 10**12, "grid.budget", grid.budget, "an integer in [1, 10**12]")
    require(1 <= grid.curve_points <= 1000, "grid.curve_points", grid.curve_points,
            "an integer in [1, 1000]")
    require(1 <= grid.validation.episodes <= 10**5, "grid.validation.episodes",
            grid.validation.episodes, "an integer in [1, 100000]")
    for name, m in grid.methods.items():
        require(name.isidentifier(), "grid.methods", name, "identifiers as method names")
        require(1 <= m.seeds <= 1000, f"grid.methods.{name}.seeds", m.seeds,
                "an integer in [1, 1000]")
        require(0 < m.authority <= 1e4, f"grid.methods.{name}.authority", m.authority,
                "a finite number in (0, 10000] m/s^2")
    for short_id, entry in grid.tasks.items():
        task = get_task(short_id)
        require(task.short_id == short_id, "grid.tasks", short_id,
                f"a versioned task id ({task.short_id})")
        require(entry.law in VARIANTS, f"grid.tasks.{short_id}.law", entry.law,
                f"one of {sorted(VARIANTS)} (without the filter: the JAX trainer trains "
                "without it)")


def cells(grid: Grid, tasks: Sequence[str] | None = None, methods: Sequence[str] | None = None,
          seeds: Sequence[int] | None = None) -> list[Cell]:
    """The grid's cells (restricted to ``tasks`` / ``methods`` / ``seeds`` when given), seed
    by seed: every task's first seed comes before any task's second, so a partial grid covers
    the tasks first."""
    tasks = list(grid.tasks) if tasks is None else [get_task(t).short_id for t in tasks]
    for t in tasks:
        require(t in grid.tasks, "--tasks", t, f"tasks of the grid: {list(grid.tasks)}")
    methods = list(grid.methods) if methods is None else list(methods)
    for m in methods:
        require(m in grid.methods, "--methods", m, f"methods of the grid: {list(grid.methods)}")
    top = max(grid.methods[m].seeds for m in methods)
    chosen = range(top) if seeds is None else seeds
    return [Cell(t, m, s) for s in chosen for m in methods for t in tasks
            if s < grid.methods[m].seeds or seeds is not None]


def authority_alpha(task: Task, authority: float) -> float:
    """``residual.alpha`` giving ``authority`` m/s² of the task's largest τ_max (at most 1)."""
    return config_alpha(task.scenario(), authority)


def config_alpha(cfg: Config, authority: float) -> float:
    """The fraction of ``cfg``'s largest τ_max that is ``authority`` m/s² (at most 1)."""
    return min(1.0, authority / float(cfg.vehicle_tau_max.max()))


def cell_config(grid: Grid, cell: Cell, out: Path) -> TrainConfig:
    """The training config of ``cell``: the method's config on the task's scenario (its
    config and overrides, the method config's own env overrides on top, the task's horizon),
    randomized as the task's held-out episodes, with the grid's budget, validation and the
    cell's seed and folder; for a residual the task's law underneath."""
    task, method = get_task(cell.task), grid.methods[cell.method]
    data = as_dict(load_train_config(method.config))
    overrides = merge_overrides({**dict(task.overrides), "max_cycles": task.horizon},
                                data["env"]["overrides"])
    data["env"] = {"config": task.config, "overrides": overrides}
    residual = dict(data["residual"], alpha=authority_alpha(task, method.authority))
    if residual["variant"] is not None:
        residual["variant"] = grid.tasks[cell.task].law
    data["residual"] = residual
    data["algorithm"] = dict(data["algorithm"], total_timesteps=grid.budget,
                             max_wall_minutes=None)
    s = task.settings
    every = max(1, grid.budget // grid.curve_points)
    data["eval"] = dict(data["eval"], episodes=grid.validation.episodes,
                        seed=grid.validation.seed, every=every, init_noise=s.init_noise,
                        current_sigma=s.current_sigma, band=s.band, after=s.after)
    data["logging"] = dict(data["logging"], run_dir=str(cell.folder(out)),
                           checkpoint_every=every, tensorboard=False, progress_bar=False)
    data["seed"] = cell.seed
    cfg = train_config(data)
    return with_settings(cfg, list(method.set)) if method.set else cfg


def digest(cfg: TrainConfig) -> str:
    """sha256 of the config's YAML form without its run folder: what a score belongs to."""
    data = as_dict(cfg)
    data["logging"] = dict(data["logging"], run_dir="")
    return hashlib.sha256(yaml.safe_dump(data, sort_keys=True).encode()).hexdigest()


def read_score(folder: Path) -> dict[str, Any] | None:
    """A cell's score.json, or None when there is none; ArtifactError for a damaged one."""
    path = folder / "score.json"
    if not path.is_file():
        return None
    try:
        score = from_strict_json(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ArtifactError(str(path), "<unreadable>", f"a cell's score JSON ({err}); delete "
                            "it to run the cell again") from None
    for key in ("cell", "digest", "rows", "timesteps", "train_wall_s"):
        if key not in score:
            raise ArtifactError(str(path), f"<no {key}>", "a cell's score JSON with cell, "
                                "digest, rows, timesteps, train_wall_s; delete it to rerun")
    return score


def done(grid: Grid, cell: Cell, out: Path, cfg: TrainConfig | None = None
         ) -> dict[str, Any] | None:
    """The cell's score if it is finished for this grid's config of it (``cfg``, built when
    not given), else None; ArtifactError when its score.json belongs to another config
    (another budget or method config): a grid does not mix runs of two configs in one
    folder."""
    folder = cell.folder(out)
    score = read_score(folder)
    if score is None:
        return None
    if score["digest"] != digest(cfg or cell_config(grid, cell, out)):
        raise ArtifactError(str(folder / "score.json"), score["digest"][:12],
                            "the score of this grid's config of the cell; the grid or a "
                            "method config changed: choose another --out or delete the cell")
    return score


def row_names(method: str) -> list[str]:
    """The rows a cell of ``method`` is scored as: the policy alone and behind the safety
    filter (``<method>+cbf``), a residual's and a learner's from scratch alike."""
    return [method, method + FILTER_SUFFIX]


def missing_rows(score: Mapping[str, Any], method: str) -> list[str]:
    """The rows of :func:`row_names` a finished cell's score does not hold yet (a cell scored
    before a row was added to the scorer)."""
    return [name for name in row_names(method) if name not in score["rows"]]


def score_rows(cfg: TrainConfig, method: str, task: Task,
               names: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    """The trained policy of ``cfg``'s run folder on the task's held-out episodes: the rows
    ``names`` (default :func:`row_names`), alone and behind the safety filter."""
    from uuv_marl.agents.policy_spec import model_builder
    from uuv_marl.baselines.benchmark import run_task

    model = Path(cfg.logging.run_dir) / "model.npz"
    return {name: run_task(task, model_builder(model, None,
                                               safety=name.endswith(FILTER_SUFFIX)))
            for name in (row_names(method) if names is None else names)}


def add_rows(cfg: TrainConfig, cell: Cell, score: dict[str, Any], names: Sequence[str]
             ) -> dict[str, Any]:
    """A finished cell's score with the rows ``names`` scored and added, not retrained: its
    training fields stay, ``score_wall_s`` grows by the new rows' time and ``rows_added``
    names the commit each new row was scored at; score.json is rewritten (atomically)."""
    start = time.perf_counter()
    rows = score_rows(cfg, cell.method, get_task(cell.task), names)
    commit = _commit()
    score = {**score, "rows": {**score["rows"], **rows},
             "score_wall_s": score["score_wall_s"] + time.perf_counter() - start,
             "rows_added": {**score.get("rows_added", {}), **dict.fromkeys(rows, commit)}}
    atomic_write_text(Path(cfg.logging.run_dir) / "score.json", strict_json(score))
    return score


def trained_steps(folder: Path) -> int | None:
    """The timesteps of a run folder's latest checkpoint (None without one, or with one the
    trainer's resume will name as damaged)."""
    if not (folder / "checkpoints" / "latest.json").is_file():
        return None
    try:
        return int(read_state(folder / "checkpoints", ".npz")["timesteps"])
    except ArtifactError:
        return None


def run_cell(grid: Grid, cell: Cell, out: Path) -> dict[str, Any]:
    """Train and score one cell (see the module docstring); its score. A finished cell is
    read back, not redone (a row the scorer gained since is scored and added:
    :func:`add_rows`); a trained one without its score.json is scored again, not
    retrained."""
    from uuv_marl.agents.jax_train import train_jax

    cfg = cell_config(grid, cell, out)
    score = done(grid, cell, out, cfg)
    if score is not None:
        missing = missing_rows(score, cell.method)
        return add_rows(cfg, cell, score, missing) if missing else score
    folder = cell.folder(out)
    start = time.perf_counter()
    steps = trained_steps(folder)
    # the cell's own budget: a method's set: may raise the grid's (a run continued longer)
    budget = cfg.algorithm.total_timesteps
    if steps is not None and steps >= budget and (folder / "model.npz").is_file():
        timesteps, resume = steps, True  # trained, not scored: score it
    else:
        resume = (folder / "checkpoints" / "latest.json").is_file()
        timesteps = train_jax(cfg, resume=resume, overwrite=not resume).num_timesteps
    trained = time.perf_counter() - start
    rows = score_rows(cfg, cell.method, get_task(cell.task))
    score = {"cell": {"task": cell.task, "method": cell.method, "seed": cell.seed},
             "digest": digest(cfg), "timesteps": timesteps,
             "train_wall_s": trained, "score_wall_s": time.perf_counter() - start - trained,
             "resumed": resume, "commit": _commit(), "machine": machine(), "rows": rows}
    atomic_write_text(folder / "score.json", strict_json(score))
    return score


@functools.cache
def _cpuinfo() -> dict[str, str]:
    """The first CPU's fields of /proc/cpuinfo ({} where there is none: not Linux)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in info.splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_flags() -> str:
    """A digest (8 hex digits) of this CPU's instruction-set flags, "" where unknown: what XLA
    compiles for, so two CPUs with the same digest run the same float32 code."""
    flags = _cpuinfo().get("flags", "")
    return hashlib.sha256(" ".join(sorted(flags.split())).encode()).hexdigest()[:8] \
        if flags else ""


def machine() -> str:
    """What a cell's numbers depend on besides the code and the seed: the CPU model, the
    digest of its flags (:func:`cpu_flags`), the core count and the jaxlib version, e.g.
    ``"AMD EPYC, flags e9d92046, 2 cores, jaxlib 0.10.2"``."""
    import os
    import platform
    from importlib.metadata import PackageNotFoundError, version

    model = _cpuinfo().get("model name") or platform.processor() or platform.machine()
    flags = cpu_flags()
    try:
        jaxlib = version("jaxlib")
    except PackageNotFoundError:
        jaxlib = "none"
    return ", ".join(part for part in (model, f"flags {flags}" if flags else "",
                                       f"{os.cpu_count()} cores", f"jaxlib {jaxlib}") if part)


def _commit() -> str | None:
    """The git commit of the checkout the code runs from (None outside a git checkout)."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _remote_cell(grid_path: str, cell: Cell, out: str) -> dict[str, Any]:
    """A Ray task: :func:`run_cell`, the grid read again in the worker."""
    return run_cell(load_grid(grid_path), cell, Path(out))


def run_grid(grid_path: str | Path, todo: Iterable[Cell], out: Path, workers: int = 2,
             address: str | None = None,
             report: Callable[[Cell, dict[str, Any]], None] | None = None,
             remote: Callable[[str, Cell, str], dict[str, Any]] = _remote_cell,
             ) -> dict[Cell, dict[str, Any]]:
    """Run the cells not done yet as Ray tasks (one CPU each; ``workers`` local CPUs, or the
    cluster at ``address``), ``report(cell, score)`` as each one finishes; ``workers=0``
    runs them one after another in this process, without Ray. ``remote(grid_path, cell,
    out)``: what a Ray task runs (:func:`_remote_cell`)."""
    grid = load_grid(grid_path)
    scores: dict[Cell, dict[str, Any]] = {}
    pending = []
    for cell in todo:
        score = done(grid, cell, out)
        if score is None or missing_rows(score, cell.method):
            pending.append(cell)
        else:
            scores[cell] = score
    if workers == 0:
        for cell in pending:
            scores[cell] = run_cell(grid, cell, out)
            if report is not None:
                report(cell, scores[cell])
        return scores
    if not pending:
        return scores
    import ray

    if address is None:
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(remote)
        refs = {task.remote(str(grid_path), c, str(Path(out).resolve())): c for c in pending}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            cell = refs.pop(ready[0])
            scores[cell] = ray.get(ready[0])
            if report is not None:
                report(cell, scores[cell])
    finally:
        ray.shutdown()
    return scores


def collect(grid: Grid, out: Path) -> dict[Cell, dict[str, Any]]:
    """Every finished cell's score under ``out`` (cells of this grid only)."""
    found = {}
    for cell in cells(grid):
        score = read_score(cell.folder(out))
        if score is not None:
            found[cell] = score
    return found


