"""Checkpoint writes survive a kill at any point (issue 24): ``--resume`` then finds a complete
checkpoint by itself, with no file to rename.

A kill is simulated at every file-system call of :func:`uuv_marl.agents.runs.write_checkpoint`
in turn (``os.open``, ``write``, ``fsync``, ``chmod``, ``link``, ``replace``, ``unlink``;
:func:`kills.killed_at`): the call at the kill point is not made (a ``write`` is made with
half its bytes: partial output) and every later one raises too, so no clean-up runs,
exactly the files a killed process leaves. The trainers' own checkpoints are exercised the
same way in test_hardening.py (SB3) and test_jax_trainer.py (JAX).
"""

from __future__ import annotations

import io
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from kills import Killed, killed_at

from uuv_marl.agents import runs
from uuv_marl.agents.runs import (
    complete_checkpoints,
    resume_checkpoint,
    write_checkpoint,
)
from uuv_marl.errors import ArtifactError

COUNTS = {"episodes": 3}


def _files(tag: bytes, ext: str) -> dict[str, bytes]:
    """Distinct checkpoint files (their content is not parsed when the JSON lists them)."""
    if ext == ".npz":
        buf = io.BytesIO()
        np.savez(buf, leaf0000=np.frombuffer(tag * 64, dtype=np.uint8))
        return {".npz": buf.getvalue()}
    return {".zip": tag * 3000, "_vecnormalize.npz": tag * 100}


def _read(folder: Path, stem: str, ext: str) -> dict[str, bytes]:
    return {s: (folder / f"{stem}{s}").read_bytes() for s in runs.CHECKPOINT_SUFFIXES[ext]
            if (folder / f"{stem}{s}").is_file()}


def _start(folder: Path, case: str, ext: str) -> dict[int, dict[str, bytes]]:
    """The checkpoints before the write of case ``case``: {timesteps: files} of the
    complete ones."""
    if case == "empty":
        return {}
    write_checkpoint(folder, ext, _files(b"P", ext), 100, COUNTS, 1.0)
    if case == "one":
        return {100: _files(b"P", ext)}
    write_checkpoint(folder, ext, _files(b"L", ext), 200, COUNTS, 2.0)
    if case == "two":
        return {100: _files(b"P", ext), 200: _files(b"L", ext)}
    if case == "latest cut short":  # an earlier kill: latest's main file of a write to come
        (folder / f"latest{ext}").write_bytes(b"half of a newer checkpoint")
        return {100: _files(b"P", ext)}
    assert case == "unlisted"  # a checkpoint of an earlier version: no sha256 in its JSON
    state = runs.read_state(folder, ext)
    del state["sha256"]
    (folder / "latest.json").write_text(runs.json.dumps(state))
    (folder / "previous.json").unlink()
    return {200: _files(b"L", ext)}


CASES = [("empty", ".zip"), ("one", ".zip"), ("two", ".zip"), ("latest cut short", ".zip"),
         ("two", ".npz"), ("unlisted", ".npz")]


@pytest.mark.parametrize(("case", "ext"), CASES, ids=[f"{c}{e}" for c, e in CASES])
def test_a_kill_at_any_point_of_a_checkpoint_write_leaves_one_to_resume(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: str, ext: str) -> None:
    template = tmp_path / "template"
    before = _start(template, case, ext)
    new = _files(b"N", ext)
    with killed_at(monkeypatch, None) as made:  # how many calls a whole write makes
        write_checkpoint(tmp_path / "count", ext, new, 300, COUNTS, 3.0)
    assert {"write", "fsync", "replace"} <= set(made)
    resumed_at = []
    for at in range(len(made) + 1):
        folder = tmp_path / f"kill{at}"
        if template.exists():
            shutil.copytree(template, folder)
        with killed_at(monkeypatch, at if at < len(made) else None):
            try:
                write_checkpoint(folder, ext, new, 300, COUNTS, 3.0)
            except Killed:
                pass
        complete = {300: new, **before}
        try:  # what --resume does: the newest complete checkpoint, its files as written
            files, state = resume_checkpoint(folder, ext,
                                             lambda path, _: _read(path.parent,
                                                                   path.stem, ext))
        except ArtifactError as err:  # only a first checkpoint that never landed
            assert not before and "no complete checkpoint" in str(err), (at, err)
            resumed_at.append(0)
            continue
        steps = int(state["timesteps"])
        assert steps in complete and files == complete[steps], (at, steps)
        assert steps >= max(before, default=0), at  # never an older one than there was
        assert not list(folder.glob(".*.tmp")), at  # the kill's temporary files are gone
        resumed_at.append(steps)
        # the run goes on from there: its next write keeps that checkpoint as previous.*
        write_checkpoint(folder, ext, _files(b"X", ext), steps + 50, COUNTS, 4.0)
        found, _ = complete_checkpoints(folder, ext)
        assert [(stem, int(s["timesteps"])) for stem, s in found] == \
            [("latest", steps + 50), ("previous", steps)], at
        assert _read(folder, "previous", ext) == complete[steps], at
    # the old checkpoint until the new latest.json lands, the new one from then on
    assert resumed_at == sorted(resumed_at) and resumed_at[-1] == 300
    assert resumed_at[0] == max(before, default=0)


def test_resume_falls_back_to_previous_and_says_why(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    folder = tmp_path / "checkpoints"
    write_checkpoint(folder, ".zip", _files(b"P", ".zip"), 100, COUNTS, 1.0)
    write_checkpoint(folder, ".zip", _files(b"L", ".zip"), 200, COUNTS, 2.0)
    stats = folder / "latest_vecnormalize.npz"
    stats.write_bytes(b"l" + stats.read_bytes()[1:])  # one byte changed
    files, state = resume_checkpoint(folder, ".zip", lambda path, _: _read(folder, path.stem,
                                                                           ".zip"))
    assert state["timesteps"] == 100 and files == _files(b"P", ".zip")
    note = capsys.readouterr().err
    assert str(folder / "previous.zip") in note and "latest_vecnormalize.npz" in note
    # a file the loader refuses (here: latest, complete but not of this config) counts too

    def refuse_latest(path: Path, state: dict[str, Any]) -> int:
        if path.stem == "latest":
            raise ArtifactError(str(path), "<other config>", "a checkpoint of this config")
        return int(state["timesteps"])

    write_checkpoint(folder, ".zip", _files(b"M", ".zip"), 300, COUNTS, 3.0)
    assert resume_checkpoint(folder, ".zip", refuse_latest)[0] == 100
    assert "other config" in capsys.readouterr().err


def test_no_complete_checkpoint_names_each_reason(tmp_path: Path) -> None:
    folder = tmp_path / "checkpoints"
    write_checkpoint(folder, ".npz", _files(b"P", ".npz"), 100, COUNTS, 1.0)
    write_checkpoint(folder, ".npz", _files(b"L", ".npz"), 200, COUNTS, 2.0)
    (folder / "latest.npz").write_bytes(b"not an npz")
    (folder / "previous.json").write_text('{"timesteps": -1}')
    with pytest.raises(ArtifactError, match="no complete checkpoint") as info:
        resume_checkpoint(folder, ".npz", lambda path, state: None)
    text = str(info.value)
    assert "latest: latest.npz is not the file latest.json lists" in text
    assert "previous:" in text and "timesteps" in text and "--overwrite" in text
    with pytest.raises(ArtifactError, match="latest.json is missing"):
        resume_checkpoint(tmp_path / "none", ".npz", lambda path, state: None)
    with pytest.raises(ValueError, match="files"):  # a writer's slip, not a user's input
        write_checkpoint(folder, ".npz", {".zip": b""}, 1, COUNTS, None)
