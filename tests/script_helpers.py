"""Test helpers: load a script as a module, and assert the scripts' error convention."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str) -> Any:
    """``scripts/<name>.py`` imported as the module ``name``."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[name] = module  # dataclasses in the scripts resolve their module
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def one_line_error(capsys: pytest.CaptureFixture, main: Any, argv: list[str],
                   *needles: str, seconds: float = 20) -> None:
    """``main(argv)`` returns (or exits with) 2 after one stderr line ``error: ...`` holding
    every needle, within ``seconds`` (refused before the work), with no traceback."""
    start = time.perf_counter()
    try:
        rc = main(argv)
    except SystemExit as stop:  # argparse errors exit from inside parse_args
        rc = stop.code
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, (argv, rc, err)
    assert len(err) == 1 and err[0].startswith("error: "), (argv, err)
    assert "Traceback" not in err[0]
    for needle in needles:
        assert needle in err[0], (argv, needle, err[0])
    assert elapsed < seconds, (argv, elapsed)
