#!/usr/bin/env python
"""mypy over the package as it installs: ``python .ci/typecheck.py [mypy options]``.

The wheel maps the repository's folders into one namespace (``agents/`` is
``uuv_marl.agents``, pyproject.toml ``[tool.setuptools] package-dir``). mypy cannot follow
setuptools' editable import hook, so this builds the installed layout as a tree of symbolic
links under ``build/typecheck/``, runs mypy on it with the ``[tool.mypy]`` settings of
pyproject.toml, and prints mypy's report with the checkout's paths (``agents/train.py``, not
``build/typecheck/uuv_marl/agents/train.py``). Exit status: mypy's.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREE = ROOT / "build" / "typecheck"


def package_dirs() -> dict[str, Path]:
    """Import name -> source folder, from pyproject.toml's package-dir mapping."""
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {name: ROOT / folder for name, folder in setup["package-dir"].items()}


def build_tree() -> dict[str, str]:
    """The link tree; returns the prefix rewrites (tree path -> checkout path) for the report."""
    shutil.rmtree(TREE, ignore_errors=True)
    rewrites = {}
    for name, folder in sorted(package_dirs().items()):
        target = TREE.joinpath(*name.split("."))
        if "." not in name:  # the top package: link its entries, so subpackages can be added
            target.mkdir(parents=True)
            for entry in folder.iterdir():
                if entry.name != "__pycache__":
                    (target / entry.name).symlink_to(entry)
        else:
            target.symlink_to(folder, target_is_directory=True)
        rewrites[str(target.relative_to(TREE)) + os.sep] = str(folder.relative_to(ROOT)) + os.sep
    return rewrites


def main(argv: list[str]) -> int:
    rewrites = build_tree()
    top = [name for name in package_dirs() if "." not in name]
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
           "--cache-dir", str(ROOT / "build" / "mypy_cache"), *argv, *top]
    proc = subprocess.run(cmd, cwd=TREE, capture_output=True, text=True)
    # longest prefixes first: uuv_marl/agents/ before uuv_marl/
    order = sorted(rewrites, key=len, reverse=True)
    for line in (proc.stdout + proc.stderr).splitlines():
        for prefix in order:
            if line.startswith(prefix):
                line = rewrites[prefix] + line[len(prefix):]
                break
        print(line)
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
