"""The run folder of a training run (``logging.run_dir``), for both trainers and the scripts.

Layout::

    config.yaml            the resolved training config (every default filled in)
    scenario.yaml          the resolved, randomized scenario trained and evaluated on
    baseline.json          the baseline's held-out scores (the reference of the curves)
    eval.csv               one row per evaluation: timesteps, wall_s, scores of the residual,
                           and the training run's cumulative collision events and episodes
    tb/                    TensorBoard logs
    checkpoints/latest.*   the latest checkpoint + latest.json ({"timesteps", "wall_s",
                           "train_<count>", "sha256": {suffix: digest of each file}});
                           trainer sb3: latest.zip (+ latest_vecnormalize.npz), trainer
                           jax: latest.npz
    checkpoints/previous.* the checkpoint before it (previous.json describes its files)
    model.*                the final model (sb3: model.zip (+ model_vecnormalize.npz); jax:
                           model.npz + model.json)

Every file is written atomically (temporary file + fsync + ``os.replace``,
:mod:`uuv_marl.io`). A checkpoint is several files, written in an order
(:func:`write_checkpoint`) that keeps a complete one at every instant: a kill at any point
of a checkpoint write leaves latest.* or previous.* complete (each file has the sha256 its
JSON lists), and ``--resume`` takes the newest complete checkpoint by itself
(:func:`resume_checkpoint`), saying so when it is not latest.*; no file needs renaming.

A run directory describes one run: :func:`prepare_run_dir` refuses a non-empty one unless
``resume`` (continue it: the config may change only in the budget and logging keys, eval.csv
is appended without duplicate rows and ``wall_s`` counts the earlier sessions too) or
``overwrite`` (the run's files are removed first).

Nothing here imports torch, Stable-Baselines3 or JAX: the trainers
(:mod:`uuv_marl.agents.train`, :mod:`uuv_marl.agents.jax_train`) write through it, and the
scripts that summarize and plot runs read through it. ``baseline.json`` is strict JSON (a
non-finite mean is null; NaN / Infinity of older runs read too).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import shutil
import sys
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

from uuv_marl.agents.config import TrainConfig, as_dict
from uuv_marl.agents.evaluate import reference_controller, residual_policy, score
from uuv_marl.agents.sb3_files import read_model_data
from uuv_marl.baselines.evaluation import aggregate
from uuv_marl.config import Config, from_mapping, read_yaml, to_dict
from uuv_marl.errors import ArtifactError, ConfigError
from uuv_marl.io import (
    atomic_write_text,
    csv_value,
    load_npz,
    read_json_file,
    read_text_file,
    strict_json,
    write_temp,
)

EVAL_FIELDS = ("timesteps", "wall_s", "mean_formation_error", "iae_formation",
               "final_formation_error", "collision_events", "min_distance", "control_effort",
               "train_collision_events", "train_episodes")
#: eval.csv columns logged as TensorBoard scalars, and their tags
ROW_SCALARS = {**{k: f"eval/{k}" for k in EVAL_FIELDS[2:-2]},
               "train_collision_events": "train/collision_events",
               "train_episodes": "train/episodes"}
#: what ``overwrite`` removes: only this project's run files, never anything else the
#: folder holds
RUN_FILES = ("config.yaml", "scenario.yaml", "baseline.json", "eval.csv", "model.zip",
             "model_vecnormalize.npz", "model_vecnormalize.pkl", "model.npz", "model.json",
             "checkpoints", "tb")
#: keys that may change when a run is resumed: the budget, how it is logged, and where the
#: run folder is (a moved folder resumes; its config.yaml is rewritten with the new place)
RESUMABLE = {("algorithm", "total_timesteps"), ("algorithm", "max_wall_minutes"),
             ("logging", "checkpoint_every"), ("logging", "tensorboard"),
             ("logging", "progress_bar"), ("logging", "run_dir"), ("torch_threads",)}


# ------------------------------------------------------------------------------- checks
def _finite(value: Any) -> float | None:
    """``value`` (a number or its text, not a bool) as a finite float, else None."""
    if isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return number if math.isfinite(number) else None


def _count(value: Any) -> int | None:
    """``value`` as a whole number >= 0, else None."""
    number = _finite(value)
    return int(number) if number is not None and number >= 0 and number == int(number) else None


def _nonnegative(value: Any) -> float | None:
    """``value`` as a finite float >= 0, else None."""
    number = _finite(value)
    return number if number is not None and number >= 0 else None


# ------------------------------------------------------------------------------- baseline.json
def baseline_error(run: Path) -> float | None:
    """The baseline's held-out mean formation error of ``run`` (m): None when the run has no
    baseline.json or its mean is null (not finite); ArtifactError names a file of another
    layout and the field."""
    path = run / "baseline.json"
    if not path.is_file():
        return None
    what = 'a baseline.json of scripts/train_residual.py ({"mean_formation_error": {"mean"}})'
    data = read_json_file(path, what)
    score = data.get("mean_formation_error") if isinstance(data, dict) else None
    if not isinstance(score, dict) or "mean" not in score:
        raise ArtifactError(f"{path}: mean_formation_error.mean", "<missing>", what)
    value = score["mean"]
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None  # strict JSON's null; NaN / Infinity of older files
    if isinstance(value, str) or _nonnegative(value) is None:
        raise ArtifactError(f"{path}: mean_formation_error.mean", value,
                            "a finite number >= 0 (m), or null")
    return float(value)


# ------------------------------------------------------------------------------- eval.csv
#: eval.csv columns that are finite numbers >= 0 (min_distance may also be inf: no pair)
_FINITE_SCORES = ("mean_formation_error", "iae_formation", "final_formation_error",
                  "collision_events", "control_effort")


def _cell_problem(column: str, text: str, old_layout: bool) -> str | None:
    """What is wrong with one eval.csv cell (None: nothing)."""
    if column == "timesteps" or column.startswith("train_"):
        if old_layout and column.startswith("train_") and text == "":
            return None
        return None if _count(text) is not None else "a whole number >= 0"
    if column == "wall_s" or column in _FINITE_SCORES:
        return None if _nonnegative(text) is not None else "a finite number >= 0"
    try:
        ok = float(text) >= 0  # min_distance: inf allowed, nan is not >= 0
    except ValueError:
        ok = False
    return None if ok else "a number >= 0 (inf allowed)"


def _row_problem(row: dict[str | None, Any], old_layout: bool, last: int
                 ) -> tuple[str, Any, str] | None:
    """(column, value, what is allowed) of what is wrong with one eval.csv row, or None."""
    if None in row:
        return "cells", row[None], "as many cells as the header (one row per line)"
    if any(v is None for v in row.values()):
        return "cells", "<a truncated row>", "as many cells as the header"
    for column in EVAL_FIELDS:
        problem = _cell_problem(column, row[column], old_layout) if column in row else None
        if problem:
            return column, row[column], problem
    if int(float(row["timesteps"])) <= last:  # checked above
        return "timesteps", row["timesteps"], f"more than the row before ({last})"
    return None


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    """The rows of eval.csv ([] when absent), every cell checked: the header, whole numbers
    >= 0 for timesteps (increasing) and the counts, finite numbers >= 0 for wall_s and the
    scores, no missing or extra cell. ArtifactError names the file, the line and the column.
    A file of the older layout, without the training counts, reads with them empty. The one
    reader of eval.csv: the trainers' resume bookkeeping and the scripts use it."""
    if not path.is_file():
        return []
    what = "an eval.csv of scripts/train_residual.py"
    reader = csv.DictReader(io.StringIO(read_text_file(path, f"{what} (UTF-8)"), newline=""))
    rows: list[dict[str, str]] = []
    try:
        names = tuple(reader.fieldnames or ())
        if names and names not in (EVAL_FIELDS, EVAL_FIELDS[:-2]):
            raise ArtifactError(f"{path}: header", list(names),
                                f"the columns {list(EVAL_FIELDS)}")
        for row in reader:
            last = int(float(rows[-1]["timesteps"])) if rows else -1
            problem = _row_problem(row, names != EVAL_FIELDS, last)  # type: ignore[arg-type]
            if problem:
                column, value, allowed = problem
                raise ArtifactError(f"{path}: line {reader.line_num}, {column}", value, allowed)
            rows.append({k: row.get(k, "") for k in EVAL_FIELDS})
    except csv.Error as err:
        raise ArtifactError(str(path), "<not CSV>", f"{what} ({err})") from None
    return rows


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


def resume_rows(run_dir: Path, timesteps: int, state: dict[str, Any]) -> tuple[int, float]:
    """On resume: drop the eval.csv rows after the checkpoint (a killed session re-does them);
    returns (timesteps of the last row kept or -1, the earlier sessions' wall seconds)."""
    rows = [r for r in read_csv_rows(run_dir / "eval.csv")
            if int(float(r["timesteps"])) <= timesteps]
    write_csv_rows(run_dir / "eval.csv", rows)
    last_at = int(float(rows[-1]["timesteps"])) if rows else -1
    return last_at, float(state.get("wall_s", float(rows[-1]["wall_s"]) if rows else 0.0))


def eval_row(cfg: TrainConfig, run_cfg: Config, model: Any, timesteps: int, wall_s: float,
             counts: dict[str, int]) -> dict[str, Any]:
    """One eval.csv row: the held-out scores of ``model`` (anything with SB3's ``predict``)
    as the residual on ``run_cfg`` (behind the filter with ``residual.safety_filter``), and
    the training counts (``collision_events``, ``episodes``)."""
    policy = residual_policy(cfg, model, run_cfg, safety=cfg.residual.safety_filter)
    scores = score(run_cfg, policy, cfg.settings())
    row: dict[str, Any] = {"timesteps": int(timesteps), "wall_s": round(wall_s, 2)}
    for key in EVAL_FIELDS[2:-2]:
        row[key] = float(np.mean(scores[key]))
    for key in ("collision_events", "episodes"):
        row[f"train_{key}"] = int(counts[key])
    return row


# ------------------------------------------------------------------------------- checkpoints
#: a run's checkpoints, newest first: latest.* and the one before it, previous.*
STEMS = ("latest", "previous")
#: the data files of a checkpoint after its stem, by its main file type
#: (:func:`checkpoint_ext`); the checkpoint's JSON lists the sha256 of each one it has
CHECKPOINT_SUFFIXES = {".zip": (".zip", "_vecnormalize.npz"), ".npz": (".npz",)}
_SHA256 = re.compile(r"[0-9a-f]{64}")
T = TypeVar("T")


def checkpoint_ext(cfg: TrainConfig) -> str:
    """The checkpoint's main file type: ``.zip`` (SB3) or ``.npz`` (trainer jax)."""
    return ".npz" if cfg.trainer == "jax" else ".zip"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _unlisted_problem(folder: Path, stem: str, ext: str) -> str | None:
    """What makes checkpoint ``stem`` of an earlier version (its JSON lists no sha256)
    unusable: its main file must read back (every member decompresses, CRC checked)."""
    path = folder / f"{stem}{ext}"
    try:
        if ext == ".npz":
            load_npz(path, "a checkpoint of trainer jax")
        else:
            read_model_data(path)
    except (ConfigError, OSError, ValueError, KeyError, TypeError, EOFError) as err:
        return str(err)
    return None


def checkpoint_state(folder: Path, stem: str, ext: str = ".zip"
                     ) -> tuple[dict[str, Any] | None, str]:
    """``(state JSON, "")`` of checkpoint ``stem`` (``folder/stem.json`` and its files) when
    it is complete: the JSON reads with every field checked and each file it lists has the
    listed sha256 (an earlier version's JSON lists none: its main file reads back); else
    ``(None, why not)``."""
    path = folder / f"{stem}.json"
    if not path.is_file():
        return None, f"{path.name} is missing"
    try:
        state = _read_state_file(path)
    except ArtifactError as err:
        return None, str(err)
    digests = state.get("sha256")
    if digests is None:
        problem = _unlisted_problem(folder, stem, ext)
        return (None, problem) if problem else (state, "")
    if ext not in digests:
        return None, f"{path.name} lists no {stem}{ext}"
    for suffix, digest in digests.items():
        file = folder / f"{stem}{suffix}"
        try:
            same = _sha256(file) == digest
        except OSError as err:
            return None, f"{file.name} is unreadable ({err.strerror})"
        if not same:
            return None, (f"{file.name} is not the file {path.name} lists (a checkpoint write "
                          "cut short, or a changed file)")
    return state, ""


def complete_checkpoints(folder: Path, ext: str = ".zip"
                         ) -> tuple[list[tuple[str, dict[str, Any]]], list[str]]:
    """The complete checkpoints of ``folder`` (:func:`checkpoint_state`) as ``(stem, state)``,
    the most timesteps first (latest first on a tie), and why each other one is not."""
    found, problems = [], []
    for stem in STEMS:
        state, why = checkpoint_state(folder, stem, ext)
        if state is None:
            problems.append(f"{stem}: {why}")
        else:
            found.append((stem, state))
    found.sort(key=lambda item: -int(item[1]["timesteps"]))  # stable: latest first on a tie
    return found, problems


def no_checkpoint_error(folder: Path, ext: str, problems: list[str]) -> ArtifactError:
    """The error of a ``--resume`` that finds no usable checkpoint, with each one's reason."""
    return ArtifactError(str(folder / f"latest{ext}"), "<no complete checkpoint>",
                         f"a complete checkpoint (latest.*, else previous.*) to resume from; "
                         f"{'; '.join(problems)}; start again with --overwrite (or without "
                         "--resume)")


def remove_temporaries(folder: Path) -> None:
    """Remove the temporary files (``.*.tmp``) a killed write left in checkpoints/ (called
    under the run's lock: no other writer is at work)."""
    for path in folder.glob(".*.tmp"):
        with contextlib.suppress(OSError):
            path.unlink()


def _fsync_dir(folder: Path) -> None:
    """Make the renames in ``folder`` durable (where directories can be opened: not Windows)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _link_temp(source: Path, dest: Path) -> Path:
    """A temporary name beside ``dest`` for the contents of ``source``: a hard link (no copy),
    or a copied file where the file system has no hard links."""
    tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        os.link(source, tmp)
    except OSError:
        return write_temp(dest, source.read_bytes())
    return tmp


def _replace_all(pairs: list[tuple[Path, Path]], folder: Path) -> None:
    """``os.replace`` each (temporary, destination) in order, then fsync ``folder``."""
    for tmp, dest in pairs:
        os.replace(tmp, dest)
    _fsync_dir(folder)


def write_checkpoint(folder: Path, ext: str, files: Mapping[str, bytes], timesteps: int,
                     counts: Mapping[str, int], wall_s: float | None) -> None:
    """Write checkpoint latest.* so that a kill at any point leaves a complete checkpoint
    (this one or the one before) for ``--resume`` (:func:`resume_checkpoint`).

    Args:
        folder: the run's checkpoints/ (created if needed).
        ext: the main file type (:func:`checkpoint_ext`).
        files: the bytes of each data file by its suffix after the stem
            (:data:`CHECKPOINT_SUFFIXES`: ``{".zip": ..., "_vecnormalize.npz": ...}`` or
            ``{".npz": ...}``).
        timesteps, counts, wall_s: latest.json's ``timesteps``, ``train_<count>`` and
            ``wall_s`` (cumulative seconds; left out when None).

    Order: (1) each file and latest.json (which also lists each file's sha256) is staged
    as an fsynced temporary file; (2) a complete latest.* is copied to previous.* (hard
    links; previous.json last), latest.* staying complete; (3) the staged files replace
    latest.*, latest.json last, previous.* staying complete. A checkpoint whose files do
    not match its JSON is incomplete (:func:`checkpoint_state`); an incomplete latest.* is
    never copied over a complete previous.*. Temporary files a kill leaves are removed by
    the next write and by a resume.
    """
    if ext not in files or not set(files) <= set(CHECKPOINT_SUFFIXES[ext]):
        raise ValueError(f"files: got {sorted(files)}; allowed: {ext} and any of "
                         f"{CHECKPOINT_SUFFIXES[ext]}")
    folder.mkdir(parents=True, exist_ok=True)
    remove_temporaries(folder)
    state: dict[str, Any] = {"timesteps": int(timesteps)}
    if wall_s is not None:
        state["wall_s"] = round(float(wall_s), 2)
    state.update({f"train_{k}": int(v) for k, v in counts.items()})
    state["sha256"] = {suffix: hashlib.sha256(data).hexdigest()
                       for suffix, data in files.items()}
    staged: list[tuple[Path, Path]] = []  # (temporary, destination), in replace order
    copies: list[tuple[Path, Path]] = []
    try:
        for suffix, data in [*files.items(), (".json", json.dumps(state).encode())]:
            dest = folder / f"latest{suffix}"
            staged.append((write_temp(dest, data), dest))
        old, _ = checkpoint_state(folder, "latest", ext)
        if old is not None:
            listed = old.get("sha256") or {s: "" for s in CHECKPOINT_SUFFIXES[ext]
                                           if (folder / f"latest{s}").is_file()}
            for suffix in [*listed, ".json"]:
                dest = folder / f"previous{suffix}"
                copies.append((_link_temp(folder / f"latest{suffix}", dest), dest))
            _replace_all(copies, folder)
        _replace_all(staged, folder)
    except BaseException:
        for tmp, _ in staged + copies:  # those not yet in place
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise


def resume_checkpoint(folder: Path, ext: str, load: Callable[[Path, dict[str, Any]], T]
                      ) -> tuple[T, dict[str, Any]]:
    """``(load(main file, state), state)`` of the newest complete checkpoint that ``load``
    accepts (it raises ArtifactError for a file it cannot use): latest.*, else previous.*,
    with a note on stderr saying which and why latest.* was skipped. ArtifactError
    (:func:`no_checkpoint_error`) when none is usable. Removes a killed write's temporary
    files."""
    remove_temporaries(folder)
    found, problems = complete_checkpoints(folder, ext)
    for stem, state in found:
        path = folder / f"{stem}{ext}"
        try:
            loaded = load(path, state)
        except ArtifactError as err:
            problems.append(f"{stem}: {err}")
            continue
        if stem != STEMS[0]:
            print(f"note: resuming from {path} ({state['timesteps']} timesteps), the newest "
                  f"complete checkpoint; not {'; '.join(problems)}", file=sys.stderr)
        return loaded, state
    raise no_checkpoint_error(folder, ext, problems)


def _state_problem(state: Any) -> tuple[str, Any, str] | None:
    """(key, value, what is allowed) of what is wrong with a latest.json, or None."""
    if not isinstance(state, dict):
        return ".", "<not an object>", 'a JSON object {"timesteps": N, ...}'
    if "timesteps" not in state:
        return "timesteps", "<missing>", "a whole number >= 0"
    suffixes = {s for group in CHECKPOINT_SUFFIXES.values() for s in group}
    for key, value in state.items():
        number = None if isinstance(value, str) else value  # JSON numbers, not their text
        if key == "wall_s" and _nonnegative(number) is None:
            return key, value, "a finite number of seconds >= 0"
        if (key == "timesteps" or key.startswith("train_")) and _count(number) is None:
            return key, value, "a whole number >= 0"
        if key == "sha256" and not (
                isinstance(value, dict) and set(value) <= suffixes
                and all(isinstance(v, str) and _SHA256.fullmatch(v) for v in value.values())):
            return key, value, (f"an object {{file suffix: sha256 hex}} of the suffixes "
                                f"{sorted(suffixes)}")
    return None


def _read_state_file(path: Path) -> dict[str, Any]:
    """A checkpoint's state JSON, every field checked; ArtifactError names it and the field."""
    state = read_json_file(path, 'a JSON object {"timesteps": N, "wall_s": s, '
                                 '"train_<count>": n, "sha256": {...}}')
    problem = _state_problem(state)
    if problem:
        key, value, allowed = problem
        raise ArtifactError(f"{path}: {key}", value, allowed)
    return dict(state)


def older_checkpoint_note(folder: Path, ext: str = ".zip") -> str:
    """Whether checkpoints/previous.* is complete, so that ``--resume`` falls back to it
    (for error messages)."""
    state, _ = checkpoint_state(folder, "previous", ext)
    if state is None:
        return "no older checkpoint is usable (start again with --overwrite)"
    return (f"the older checkpoint {folder / ('previous' + ext)} ({state['timesteps']} "
            "timesteps) is complete: --resume falls back to it")


def read_state(folder: Path, ext: str = ".zip") -> dict[str, Any]:
    """checkpoints/latest.json (:func:`write_checkpoint`), every field checked; ArtifactError
    names it and the field when it does not read, and says whether the older checkpoint is
    usable. (Its files are not checked: :func:`checkpoint_state` does.)"""
    try:
        return _read_state_file(folder / "latest.json")
    except ArtifactError as err:
        raise ArtifactError(err.field, err.value, f"{err.allowed}; "
                            f"{older_checkpoint_note(folder, ext)}") from None


# ------------------------------------------------------------------------------- the folder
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
    data = read_yaml(path)
    try:
        return as_dict(from_mapping(TrainConfig, data, "config"))
    except (ConfigError, TypeError, ValueError):
        return data


# ------------------------------------------------------------------------------- the lock
LOCK_FILE = ".lock"
#: the run-directory locks this process holds, by resolved folder
_HELD: dict[Path, RunLock] = {}


class RunLock:
    """An exclusive, non-blocking ``flock`` on ``run_dir/.lock`` (holding the holder's pid),
    held while a trainer uses the folder; released by :meth:`release`, on leaving a ``with``
    block, or by the kernel when the process ends (a lock file left by a dead process blocks
    nothing). Where ``fcntl`` does not exist (Windows) nothing is locked."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / LOCK_FILE
        self._fh: Any = None
        key = run_dir.resolve()
        if key in _HELD:  # a run of this process that ended (trainers are synchronous)
            _HELD.pop(key).release()
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows
            return
        fh = open(self.path, "a+", encoding="utf-8")  # noqa: SIM115  # held for the run
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = " ".join(fh.read(32).split()) or "?"  # one line, whatever it holds
            fh.close()
            raise ConfigError("logging.run_dir", str(run_dir),
                              f"a folder no other trainer uses; this run directory is in use "
                              f"by pid {holder} (its lock {self.path}): wait for it, or use "
                              "another --run-dir") from None
        except OSError:  # a file system without flock (some network mounts): not locked
            fh.close()
            return
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        self._fh = fh
        _HELD[key] = self

    def release(self) -> None:
        """Unlock (closing the file releases the flock); the lock file stays, harmless."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def prepare_run_dir(cfg: TrainConfig, run_dir: Path, resume: bool, overwrite: bool
                    ) -> RunLock:
    """Enforce "one run per directory" (see the module docstring); ConfigError otherwise.
    Creates ``run_dir`` and returns its :class:`RunLock`, taken before anything is checked
    or removed: a second trainer or a ``--resume`` beside a running one fails at once. The
    caller holds it for the whole run (``with prepare_run_dir(...):``)."""
    if resume and overwrite:
        raise ConfigError("--resume/--overwrite", "both", "at most one of them")
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError("logging.run_dir", str(run_dir), "a directory; this is a file")
    existed = run_dir.is_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    lock = RunLock(run_dir)
    try:
        _check_run_dir(cfg, run_dir, resume, overwrite)
    except BaseException:
        lock.release()
        if not existed:  # refused: leave no folder behind
            with contextlib.suppress(OSError):
                lock.path.unlink()
                run_dir.rmdir()
        raise
    return lock


def _check_run_dir(cfg: TrainConfig, run_dir: Path, resume: bool, overwrite: bool) -> None:
    """The checks and removals of :func:`prepare_run_dir`, under its lock."""
    contents = sorted(p.name for p in run_dir.iterdir() if p.name != LOCK_FILE)
    if resume:
        ext = checkpoint_ext(cfg)
        found, problems = complete_checkpoints(run_dir / "checkpoints", ext)
        if not found:
            raise no_checkpoint_error(run_dir / "checkpoints", ext, problems)
        saved = run_dir / "config.yaml"
        if saved.is_file():
            changed = [p for p in _differences(_saved_config(saved), as_dict(cfg))
                       if p not in RESUMABLE]
            if changed:
                names = ", ".join(".".join(p) for p in changed[:6])
                free = ", ".join(sorted(".".join(p) for p in RESUMABLE))
                raise ConfigError("--resume", str(run_dir),
                                  f"the run's own config except {free}; these differ from "
                                  f"{saved}: {names} (start a new run directory, or "
                                  "--overwrite)")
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


def write_config(cfg: TrainConfig, run_dir: Path) -> None:
    """config.yaml: the resolved training config (every default filled in), atomically."""
    atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(as_dict(cfg), sort_keys=False))


def write_run_files(cfg: TrainConfig, run_dir: Path) -> None:
    """config.yaml, scenario.yaml and baseline.json at the start of a run (baseline.json is
    kept on resume: the held-out settings cannot change, see :func:`prepare_run_dir`)."""
    write_config(cfg, run_dir)
    run_cfg = cfg.run_scenario()
    atomic_write_text(run_dir / "scenario.yaml",
                      yaml.safe_dump(to_dict(cfg.env_scenario()), sort_keys=False))
    if not (run_dir / "baseline.json").is_file():
        base = score(run_cfg, reference_controller(cfg, run_cfg), cfg.settings())
        summary = aggregate({"baseline": base})["baseline"]
        summary["mean_formation_error"] = {"mean": float(base["mean_formation_error"].mean()),
                                           "std": float(base["mean_formation_error"].std())}
        atomic_write_text(run_dir / "baseline.json", strict_json(summary))
