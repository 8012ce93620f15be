"""Issue 24: every script refuses bad input with one line ``error: ...`` and exit status 2,
before the long work, with no traceback. One table of (script, argv, needles) per class of
bad input; each script's ``main(argv)`` runs in-process."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from script_helpers import ROOT, load_script, one_line_error

from uuv_marl.agents.runs import EVAL_FIELDS, read_state, resume_rows
from uuv_marl.errors import ArtifactError
from uuv_marl.io import from_strict_json, strict_json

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
            one_line_error(capsys, load_script(name).main, argv, option, str(place),
                           seconds=5)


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
                ("text-mean", '{"mean_formation_error": {"mean": "x"}}', "'x'"),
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
                   [a.replace("{d}", str(tmp_path)) for a in argv], *needles, seconds=5)


@pytest.mark.parametrize("text,needle", [
    ("{", "not JSON"), ("[1]", "not an object"), ('{"wall_s": 1}', "timesteps"),
    ('{"timesteps": 10, "wall_s": NaN}', "wall_s"), ('{"timesteps": -5}', "timesteps"),
    ('{"timesteps": 10, "train_episodes": 1.5}', "train_episodes"),
    ('{"timesteps": true}', "timesteps")])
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
