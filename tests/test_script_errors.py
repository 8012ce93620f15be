"""Issue 24: every script refuses bad input with one line ``error: ...`` and exit status 2,
before the long work, with no traceback. One table of (script, argv, needles) per class of
bad input; each script's ``main(argv)`` runs in-process."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from script_helpers import ROOT, load_script, one_line_error

import uuv_marl.io as uuv_io
from uuv_marl.agents.jax_policy import load_policy, save_policy
from uuv_marl.agents.runs import EVAL_FIELDS, read_state, resume_rows
from uuv_marl.agents.sb3_files import read_model_data
from uuv_marl.errors import ArtifactError
from uuv_marl.io import from_strict_json, load_npz, strict_json

TRAIN_YAML = ROOT / "configs" / "residual_ppo.yaml"


def _places(tmp_path: Path) -> list[Path]:
    """Folders nothing can be written under: below a file, a pseudo file system (even for
    root), and (not for root, who may write anywhere) a read-only folder."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    places = [afile / "sub"]
    if Path("/proc/self").is_dir():
        places.append(Path("/proc/uuv_marl_none/sub"))
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        places.append(locked / "sub")
    return places


def _blocker(place: Path) -> Path:
    """The nearest existing folder above ``place``: the one a write probe fails in."""
    return next(p for p in (place, *place.parents) if p.exists())


def _output_cases(tmp_path: Path, place: Path) -> list[tuple[str, list[str], str]]:
    """(script, argv, option) for every output option of every script that writes."""
    model = tmp_path / "m.zip"
    model.write_bytes(b"")
    (tmp_path / "config.yaml").write_text(TRAIN_YAML.read_text())
    return [
        ("eval_baseline", ["--out", str(place)], "--out"),
        ("eval_residual", ["--model", str(model), "--json", str(place / "r.json")], "--json"),
        ("benchmark", ["--policy", "smdo_apf", "--out", str(place)], "--out"),
        ("benchmark", ["--policy", "smdo_apf", "--out", str(tmp_path / "b"),
                       "--markdown", str(place / "b.md")], "--markdown"),
        ("bench", ["--json", str(place / "b.json")], "--json"),
        ("record", ["--task", "PaperFormation3D-v0", "--policy", "smdo_apf",
                    "--out", str(place / "v.gif")], "--out"),
        ("summarize_runs", [str(tmp_path), "--json", str(place / "s.json")], "--json"),
        ("plot_learning_curves", [str(tmp_path), "--out", str(place / "c.png")], "--out"),
        ("train_residual", ["--config", str(TRAIN_YAML), "--run-dir", str(place / "run")],
         "run_dir"),
    ]


def test_unwritable_outputs_are_refused_up_front(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    for place in _places(tmp_path):
        for name, argv, option in _output_cases(tmp_path, place):
            # the reason names, in full, the folder that blocks the write (the user's path
            # itself may be shortened in the "got" part of a long message)
            one_line_error(capsys, load_script(name).main, argv, option, str(_blocker(place)))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
def test_a_fifo_is_no_output_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    one_line_error(capsys, load_script("summarize_runs").main,
                   [str(tmp_path), "--json", str(fifo)], "--json", "not a regular file")
    assert fifo.exists() and not fifo.is_file()  # neither opened (it would block) nor replaced


def _leaderboard(**changes: object) -> str:
    doc = from_strict_json((ROOT / "docs" / "leaderboard" / "leaderboard.json").read_text())
    doc.update(changes)
    return strict_json(doc)


def _eval_csv(*cells: str, header: str = ",".join(EVAL_FIELDS)) -> str:
    """An eval.csv: the header, a good row, and one row of ``cells`` (the rest of a good
    row filled in), if given."""
    good = ["100", "5.0", "0.5", "0.6", "0.4", "0", "1.2", "30.0", "0", "10"]
    rows = [good] + ([[*cells, *good[len(cells):]]] if cells else [])
    return "\n".join([header, *(",".join(r) for r in rows)]) + "\n"


BASELINE = '{"mean_formation_error": {"mean": 0.7, "std": 0.1}}'
#: (case, eval.csv, what the error names)
BAD_EVAL_CSV = [
    ("header", _eval_csv(header="a,b,c"), "header"),
    ("text", _eval_csv("200", "6.0", "abc"), "mean_formation_error"),
    ("nan-wall", _eval_csv("200", "nan"), "wall_s"),
    ("inf-timesteps", _eval_csv("inf"), "timesteps"),
    ("nan-mean", _eval_csv("200", "6.0", "nan"), "mean_formation_error"),
    ("inf-mean", _eval_csv("200", "6.0", "inf"), "mean_formation_error"),
    ("negative-count", _eval_csv(*"200 6 .5 .6 .4 0 1.2 30 -3".split()),
     "train_collision_events"),
    ("fraction-count", _eval_csv(*"200 6 .5 .6 .4 0 1.2 30 0 2.5".split()), "train_episodes"),
    ("backwards", _eval_csv("50"), "timesteps"),
    ("truncated", _eval_csv() + "200,6.0,0.5\n", "truncated"),
    ("extra-cell", _eval_csv() + ",".join(["200"] + ["1"] * 10) + "\n", "cells"),
    ("not-utf8", _eval_csv().encode() + b"\xff\n", "not UTF-8"),
]
#: (case, baseline.json, what the error names)
BAD_BASELINE = [("not-json", "{", "not JSON"), ("a-list", "[]", "mean_formation_error"),
                ("no-mean", '{"mean_formation_error": 1}', "mean_formation_error.mean"),
                ("text-mean", '{"mean_formation_error": {"mean": "0.5"}}', "'0.5'"),
                ("negative", '{"mean_formation_error": {"mean": -1}}', "-1")]

UPDATE = ["--policy", "smdo_apf", "--tasks", "ObstacleField", "--update", "--out", "{d}"]
MARKDOWN = ["--policy", "smdo_apf", "--tasks", "ObstacleField", "--out", "{d}",
            "--markdown", "{d}/LB.md"]

#: (case, script, {file under the temporary folder: content}, argv ({d}: the folder), needles)
DAMAGED_FILES: list[tuple[str, str, dict[str, str | bytes], list[str], tuple[str, ...]]] = [
    ("update-not-json", "benchmark", {"leaderboard.json": "{oops"}, UPDATE,
     ("leaderboard.json", "not JSON")),
    ("update-not-utf8", "benchmark", {"leaderboard.json": b"\xff\xfe{}"}, UPDATE,
     ("leaderboard.json", "not UTF-8")),
    ("update-a-list", "benchmark", {"leaderboard.json": "[1, 2]"}, UPDATE,
     ("leaderboard.json", "top level")),
    ("update-foreign", "benchmark", {"leaderboard.json": '{"results": {}}'}, UPDATE,
     ("leaderboard.json", '"command"')),
    ("update-bad-row", "benchmark",
     {"leaderboard.json": _leaderboard(results={"smdo_apf": {"ObstacleField": "x"}})}, UPDATE,
     ("leaderboard.json", "results.smdo_apf")),
    ("update-bad-updates", "benchmark", {"leaderboard.json": _leaderboard(updates={"a": 1})},
     UPDATE, ("leaderboard.json", '"updates"')),
    ("markdown-not-utf8", "benchmark", {"LB.md": b"# board\n\xff\n"}, MARKDOWN,
     ("LB.md", "not UTF-8")),
    *[(f"{script}-{case}", script, {"eval.csv": text, "baseline.json": BASELINE}, argv,
       ("eval.csv", needle)) for case, text, needle in BAD_EVAL_CSV
      for script, argv in (("summarize_runs", ["{d}"]),
                           ("plot_learning_curves", ["{d}", "--out", "{d}/c.png"]))],
    ("log-y-zero", "plot_learning_curves",
     {"eval.csv": _eval_csv("200", "6.0", "0"), "baseline.json": BASELINE},
     ["{d}", "--log-y", "--out", "{d}/c.png"], ("line 3", "mean_formation_error", "--log-y")),
    ("out-suffix", "plot_learning_curves", {"eval.csv": _eval_csv(), "baseline.json": BASELINE},
     ["{d}", "--out", "{d}/c.xyz"], ("--out", "c.xyz", ".png")),
    *[(f"baseline-{case}", "summarize_runs", {"eval.csv": _eval_csv(), "baseline.json": text},
       ["{d}"], ("baseline.json", needle)) for case, text, needle in BAD_BASELINE],
]


@pytest.mark.parametrize("case,script,files,argv,needles", DAMAGED_FILES,
                         ids=[c[0] for c in DAMAGED_FILES])
def test_damaged_files_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture,
                                     case: str, script: str, files: dict[str, str | bytes],
                                     argv: list[str], needles: tuple[str, ...]) -> None:
    for name, content in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    one_line_error(capsys, load_script(script).main,
                   [a.replace("{d}", str(tmp_path)) for a in argv], *needles)


@pytest.mark.parametrize("text,needle", [
    ("{", "not JSON"), ("[1]", "not an object"), ('{"wall_s": 1}', "timesteps"),
    ('{"timesteps": 10, "wall_s": NaN}', "wall_s"), ('{"timesteps": -5}', "timesteps"),
    ('{"timesteps": 10, "train_episodes": 1.5}', "train_episodes"),
    ('{"timesteps": true}', "timesteps"), ('{"timesteps": "10"}', "timesteps"),
    ('{"timesteps": 10, "sha256": {".zip": "abc"}}', "sha256"),
    ('{"timesteps": 10, "sha256": {"../x": "%s"}}' % ("0" * 64), "sha256")])
def test_corrupt_latest_json_is_an_artifact_error(tmp_path: Path, text: str,
                                                  needle: str) -> None:
    (tmp_path / "latest.json").write_text(text)
    with pytest.raises(ArtifactError, match="latest.json") as info:
        read_state(tmp_path)
    assert needle in str(info.value) and "no older checkpoint" in str(info.value)


@pytest.mark.parametrize("case,text,needle", BAD_EVAL_CSV, ids=[c[0] for c in BAD_EVAL_CSV])
def test_resume_reads_eval_csv_through_the_same_checks(tmp_path: Path, case: str,
                                                       text: str | bytes, needle: str) -> None:
    path = tmp_path / "eval.csv"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ArtifactError, match=needle):
        resume_rows(tmp_path, 150, {"timesteps": 150})
    assert path.read_bytes() == (text if isinstance(text, bytes) else text.encode())


@pytest.mark.parametrize("suffix,magic", [(".jpg", b"\xff\xd8\xff"), (".pdf", b"%PDF"),
                                          (".PNG", b"\x89PNG"), (".svg", b"<?xml")])
def test_plot_writes_the_format_its_suffix_names(tmp_path: Path, suffix: str,
                                                 magic: bytes) -> None:
    (tmp_path / "eval.csv").write_text(_eval_csv("200"))
    out = tmp_path / f"curves{suffix}"
    assert load_script("plot_learning_curves").main([str(tmp_path), "--log-y",
                                                     "--out", str(out)]) == 0
    assert out.read_bytes().startswith(magic)


# --------------------------------------------------------------------------------------------
# model files: checked entry by entry, archive sizes before anything is decompressed
# --------------------------------------------------------------------------------------------
def _params(f: int = 5, h: int = 8, d: int = 3) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    shapes = {"pi0_w": (f, h), "pi0_b": (h,), "pi1_w": (h, d), "pi1_b": (d,),
              "vf0_w": (7, h), "vf0_b": (h,), "vf1_w": (h, 4), "vf1_b": (4,), "log_std": (d,)}
    return {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()}


def _save(folder: Path, params: dict[str, np.ndarray], **meta: object) -> Path:
    path = folder / "model.npz"
    save_policy(path, params, -np.ones(5), np.ones(5), 10, (8,))
    np.savez(path, **params, space_low=-np.ones(5, np.float32),  # keep the dtypes as given
             space_high=np.ones(5, np.float32))
    if meta:
        data = json.loads(path.with_suffix(".json").read_text())
        path.with_suffix(".json").write_text(json.dumps({**data, **meta}))
    return path


def _drop(name: str) -> dict[str, np.ndarray]:
    return {k: v for k, v in _params().items() if k != name}


#: (case, parameters, model.json changes, what the error names)
BAD_MODELS = [
    ("missing-layer", _drop("pi1_b"), {}, "pi1_b"),
    ("extra-layer", {**_params(), "pi2_w": np.zeros((3, 3), np.float32)}, {}, "pi2_w"),
    ("wrong-shape", {**_params(), "pi0_w": np.zeros((5, 9), np.float32)}, {}, "pi0_w"),
    ("vf-chain", {**_params(), "vf1_w": np.zeros((9, 4), np.float32)}, {}, "vf1_w"),
    ("nan-weight", {**_params(), "pi1_w": np.full((8, 3), np.nan, np.float32)}, {}, "pi1_w"),
    ("inf-log-std", {**_params(), "log_std": np.full(3, np.inf, np.float32)}, {}, "log_std"),
    ("int-weights", {**_params(), "pi0_b": np.zeros(8, np.int64)}, {}, "pi0_b"),
    ("nan-timesteps", _params(), {"timesteps": math.nan}, "timesteps"),
    ("negative-timesteps", _params(), {"timesteps": -1}, "timesteps"),
    ("net-arch", _params(), {"net_arch": [0]}, "net_arch"),
    ("huge-net-arch", _params(), {"net_arch": [10**9]}, "net_arch"),
    ("foreign", _params(), {"format": "x"}, "format"),
]


def test_a_good_jax_model_loads(tmp_path: Path) -> None:
    policy = load_policy(_save(tmp_path, _params()))
    action, _ = policy.predict(np.zeros((2, 5), np.float32))
    assert action.shape == (2, 3) and policy.num_timesteps == 10


@pytest.mark.parametrize("case,params,meta,needle", BAD_MODELS, ids=[c[0] for c in BAD_MODELS])
def test_bad_jax_models_name_the_entry(tmp_path: Path, capsys: pytest.CaptureFixture,
                                       case: str, params: dict, meta: dict,
                                       needle: str) -> None:
    model = _save(tmp_path, params, **meta)
    (tmp_path / "config.yaml").write_text((ROOT / "configs" / "residual_ppo_jax.yaml").read_text())
    one_line_error(capsys, load_script("eval_residual").main, ["--model", str(model)],
                   "model.", needle)


def _npy_header(shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue()


def test_npz_header_cannot_allocate_more_than_the_file_holds(tmp_path: Path) -> None:
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w") as archive:  # 8 GB declared, 16 bytes given
        archive.writestr("a.npy", _npy_header((10**9,)) + b"\0" * 16)
    start = time.perf_counter()
    with pytest.raises(ArtifactError, match="bomb.npz.*a.npy"):
        load_npz(path, "a test array")
    assert time.perf_counter() - start < 1.0


def test_npz_objects_and_other_members_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "obj.npz"
    np.savez(path, a=np.array([{"x": 1}], dtype=object))
    with pytest.raises(ArtifactError, match="object"):
        load_npz(path, "a test array")
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", b"{}")
    with pytest.raises(ArtifactError, match="not an .npy"):
        load_npz(path, "a test array")


@pytest.mark.parametrize("limit,member", [("MAX_ARCHIVE_BYTES", False),
                                          ("MAX_ARCHIVE_MEMBER", True)])
def test_archive_sizes_are_read_from_the_directory(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   limit: str, member: bool) -> None:
    path = tmp_path / "big.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in ("data", "policy.pth") if not member else ("data",):
            archive.writestr(name, b"\0" * 2**20)  # 1 MiB each, a few KB compressed
    path.with_suffix(".json").write_text(json.dumps(
        {"format": "uuv_marl.jax_ppo", "version": 1, "timesteps": 0, "net_arch": [8]}))
    monkeypatch.setattr(uuv_io, limit, 2**20 + (2**19 if not member else -1))

    def no_inflating(*args: object, **kwargs: object) -> None:
        raise AssertionError("decompressed before the sizes were checked")

    monkeypatch.setattr(zipfile.ZipFile, "open", no_inflating)
    for load in (read_model_data, lambda p: load_npz(p, "x"), lambda p: load_policy(p)):
        with pytest.raises(ArtifactError, match="big.zip.*uncompressed"):
            load(path)


@pytest.mark.parametrize("loader", ["model", "checkpoint"])
def test_truncated_jax_files_are_artifact_errors(tmp_path: Path, loader: str) -> None:
    path = _save(tmp_path, _params())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtifactError, match="model.npz.*not an intact zip"):
        load_policy(path) if loader == "model" else load_npz(path, "a checkpoint")


SHIPPED = ROOT / "models" / "residual_ppo_challenge"


def _crafted_zip(folder: Path, **entries: object) -> Path:
    """The shipped model with its data entries changed (or added)."""
    path = folder / "model.zip"
    with zipfile.ZipFile(SHIPPED / "model.zip") as src, zipfile.ZipFile(path, "w") as dst:
        for info in src.infolist():
            raw = src.read(info)
            if info.filename == "data":
                raw = json.dumps({**json.loads(raw), **entries}).encode()
            dst.writestr(info, raw)
    (folder / "config.yaml").write_text((SHIPPED / "config.yaml").read_text())
    return path


#: (case, data entries, what the error names)
BAD_DATA = [("batch-size-0", {"batch_size": 0}, "data.batch_size"),
            ("n-steps-1e8", {"n_steps": 1e8}, "data.n_steps"),
            ("predict", {"predict": 1}, "data.predict"), ("learn", {"learn": 1}, "data.learn"),
            ("gamma", {"gamma": 2.0}, "data.gamma"),
            ("buffer-kwargs", {"rollout_buffer_kwargs": {"buffer_size": 10**12}},
             "data.rollout_buffer_kwargs"),
            ("n-envs", {"n_envs": 10**9}, "data.n_envs"),
            ("policy-kwargs", {"policy_kwargs": [1]}, "data.policy_kwargs")]


@pytest.mark.parametrize("case,entries,needle", BAD_DATA, ids=[c[0] for c in BAD_DATA])
def test_sb3_data_entries_are_checked_before_they_are_applied(
        tmp_path: Path, capsys: pytest.CaptureFixture, case: str, entries: dict,
        needle: str) -> None:
    model = _crafted_zip(tmp_path, **entries)
    one_line_error(capsys, load_script("eval_residual").main, ["--model", str(model)],
                   "model.zip", needle)


def test_sizes_of_a_model_come_from_the_config(tmp_path: Path) -> None:
    from uuv_marl.agents.config import load_train_config
    from uuv_marl.agents.evaluate import load_model

    model = _crafted_zip(tmp_path, n_steps=4096, policy_kwargs={"net_arch": [4096] * 8})
    cfg = load_train_config(tmp_path / "config.yaml")
    loaded = load_model(model, cfg)
    assert loaded.n_steps == cfg.algorithm.hyperparameters["n_steps"]
    assert loaded.policy_kwargs["net_arch"] == list(cfg.algorithm.net_arch)


# --------------------------------------------------------------------------------------------
# the run-directory lock
# --------------------------------------------------------------------------------------------
HOLD = ("import fcntl, os, sys, time\n"
        "f = open(sys.argv[1], 'a+'); fcntl.flock(f, fcntl.LOCK_EX); f.seek(0); f.truncate()\n"
        "f.write(str(os.getpid()))\n"
        "f.flush(); print('held', flush=True); time.sleep(60)\n")


@pytest.mark.skipif(sys.platform == "win32", reason="fcntl")
def test_a_locked_run_dir_is_refused_at_once(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "eval.csv").write_text("x")
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run / ".lock")],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        main = load_script("train_residual").main
        for extra in ([], ["--resume"], ["--overwrite"]):
            one_line_error(capsys, main, ["--config", str(TRAIN_YAML), "--run-dir", str(run),
                                          *extra], "run directory is in use by pid "
                           f"{holder.pid}")
        assert (run / "eval.csv").read_text() == "x"  # --overwrite removed nothing
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.skipif(sys.platform == "win32", reason="fcntl")
def test_train_rllib_takes_the_run_dir_lock(tmp_path: Path, capsys: pytest.CaptureFixture,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """scripts/train_rllib.py holds the trainers' lock for its whole run (taken before Ray
    starts), and a second trainer on its folder is refused with one line."""
    import fcntl

    script = load_script("train_rllib")
    run = tmp_path / "run"
    argv = ["--config", str(TRAIN_YAML), "--run-dir", str(run)]
    held = []

    def train(cfg: object, args: object, run_dir: Path) -> int:  # instead of Ray's run
        with open(run_dir / ".lock") as other, pytest.raises(BlockingIOError):
            fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.append(run_dir)
        return 0

    monkeypatch.setattr(script, "_train", train)
    assert script.main(argv) == 0 and held == [run]
    with open(run / ".lock") as other:  # released at the end
        fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    monkeypatch.undo()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run / ".lock")],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        one_line_error(capsys, script.main, argv, "--run-dir",
                       f"run directory is in use by pid {holder.pid}")
        assert not (run / "config.yaml").exists()  # refused before writing anything
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.skipif(sys.platform == "win32", reason="fcntl")
def test_the_lock_is_released_and_a_stale_lock_file_blocks_nothing(tmp_path: Path) -> None:
    import fcntl

    from uuv_marl.agents.config import load_train_config, with_overrides
    from uuv_marl.agents.runs import prepare_run_dir

    run = tmp_path / "run"
    run.mkdir()
    (run / ".lock").write_text("999999999\n")  # left by a process that died
    cfg = with_overrides(load_train_config(TRAIN_YAML), logging={"run_dir": str(run)})
    with prepare_run_dir(cfg, run, resume=False, overwrite=False) as lock:
        assert (run / ".lock").read_text().strip() == str(os.getpid())
        with open(run / ".lock") as other, pytest.raises(OSError):
            fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    assert lock.path == run / ".lock"
    with open(run / ".lock") as other:  # released
        fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    with pytest.raises(ArtifactError):  # a refused resume leaves no new folder behind
        prepare_run_dir(cfg, tmp_path / "new", resume=True, overwrite=False)
    assert not (tmp_path / "new").exists()


# --------------------------------------------------------------------------------------------
# close(): every view refuses step and reset afterwards
# --------------------------------------------------------------------------------------------
def _view(name: str) -> tuple[object, object, object]:
    """(env, its step call, its reset call) of the numpy view ``name``."""
    from uuv_marl.envs.formation_v0 import env, parallel_env
    from uuv_marl.vector import FormationVectorEnv, JointVectorEnv
    from uuv_marl.wrappers import CentralizedFormationEnv

    if name == "parallel":
        par = parallel_env()
        zeros = {a: np.zeros(5, np.float32) for a in par.possible_agents}
        return par, lambda: par.step(zeros), par.reset
    if name == "aec":
        aec = env()
        return aec, lambda: aec.step(np.zeros(5, np.float32)), aec.reset
    if name == "gymnasium":
        one = CentralizedFormationEnv()
        return one, lambda: one.step(np.zeros(one.action_space.shape, np.float32)), one.reset
    if name == "joint":
        joint = JointVectorEnv(num_envs=2)
        return joint, lambda: joint.step(np.zeros((2, 4, 5), np.float32)), joint.reset
    vec = FormationVectorEnv(num_envs=2)
    return vec, lambda: vec.step(np.zeros((2, 4, 5), np.float32)), vec.reset


@pytest.mark.parametrize("name", ["parallel", "aec", "gymnasium", "vector", "joint"])
def test_every_view_refuses_step_and_reset_after_close(name: str) -> None:
    view, step, reset = _view(name)
    reset()  # type: ignore[operator]
    step()  # type: ignore[operator]
    view.close()  # type: ignore[attr-defined]
    for call, fn in (("step", step), ("reset", reset)):
        with pytest.raises(RuntimeError, match=f"{call}\\(\\) called on a closed"):
            fn()  # type: ignore[operator]
    view.close()  # type: ignore[attr-defined]  # closing twice is fine


# --------------------------------------------------------------------------------------------
# options that reach internals, batches that cannot fit
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["rollout_buffer_kwargs={}", "rollout_buffer_class=null",
                                 "replay_buffer_kwargs={}", "action_noise=null",
                                 "_init_setup_model=false"])
def test_set_keys_reaching_sb3_internals_are_refused(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture,
                                                     key: str) -> None:
    name = key.partition("=")[0]
    argv = ["--config", str(TRAIN_YAML), "--run-dir", str(tmp_path / "run"),
            "--set", f"algorithm.hyperparameters.{key}"]
    one_line_error(capsys, load_script("train_residual").main, argv,
                   f"algorithm.hyperparameters.{name}", "not an SB3 internal")
    assert not (tmp_path / "run").exists()


def test_benchmark_refuses_a_batch_that_cannot_fit(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UUV_MARL_MEMORY_LIMIT_GB", "0.05")
    one_line_error(capsys, load_script("benchmark").main,
                   ["--policy", "smdo_apf", "--episodes", "5000", "--out", str(tmp_path / "b")],
                   "--episodes", "5000", "fits in memory")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize(("limit_gb", "needles"), [
    (None, ("fits in memory",)),  # this machine's limit: the batch is refused first
    ("1e9", ("at most 15635 for PaperFormation3D-v0", "< 65536")),  # it fits: the seeds
])
def test_benchmark_names_episodes_for_a_huge_count(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   limit_gb: str | None,
                                                   needles: tuple[str, ...]) -> None:
    """A huge --episodes is refused naming --episodes, never the task's ``seed``: by the
    memory check, or (where the batch would fit) because its held-out seeds reach below
    the training seeds."""
    if limit_gb is None:
        monkeypatch.delenv("UUV_MARL_MEMORY_LIMIT_GB", raising=False)
    else:
        monkeypatch.setenv("UUV_MARL_MEMORY_LIMIT_GB", limit_gb)
    for tasks in (["--tasks", "PaperFormation3D-v0"], []):
        one_line_error(capsys, load_script("benchmark").main,
                       ["--policy", "smdo_apf", "--episodes", "1000000", "--horizon", "2",
                        "--out", str(tmp_path / "b"), *tasks],
                       "error: --episodes: got 1000000", *needles)
    assert not (tmp_path / "b").exists()


def test_jax_checkpoint_arrays_are_checked(tmp_path: Path) -> None:
    pytest.importorskip("jax")
    from uuv_marl.agents.jax_train import _saved_leaves

    leaves = [np.zeros(3, np.float32), np.zeros(2, np.float64)]
    path = tmp_path / "latest.npz"
    np.savez(path, leaf0000=np.zeros(3, np.float32), leaf0001=np.full(2, np.inf))
    assert len(_saved_leaves(path, leaves, learner=1)) == 2  # the copies' state may be inf
    with pytest.raises(ArtifactError, match="array 1: not finite"):
        _saved_leaves(path, leaves, learner=2)
    np.savez(path, leaf0000=np.zeros(3, np.float32), other=np.zeros(2))
    with pytest.raises(ArtifactError, match="leaf0000"):
        _saved_leaves(path, leaves, learner=1)
    np.savez(path, leaf0000=np.zeros(4, np.float32), leaf0001=np.zeros(2))
    with pytest.raises(ArtifactError, match="another config"):
        _saved_leaves(path, leaves, learner=1)
    path.write_bytes(path.read_bytes()[:100])  # truncated: the promised error, no BadZipFile
    with pytest.raises(ArtifactError, match="latest.npz.*not an intact zip"):
        _saved_leaves(path, leaves, learner=1)
