"""Issue 24: every script refuses bad input with one line ``error: ...`` and exit status 2,
before the long work, with no traceback. One table of (script, argv, needles) per class of
bad input; each script's ``main(argv)`` runs in-process."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from script_helpers import ROOT, load_script, one_line_error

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
