"""The package as it installs: one top-level name, every package folder in the wheel, the
console entry point. (.ci/run also builds the wheel, installs it into a fresh venv and runs
.ci/smoke_installed.py outside the checkout.)"""

from __future__ import annotations

import ast
import fnmatch
import importlib.util
from pathlib import Path

import pytest

from uuv_marl.cli import COMMANDS, main
from uuv_marl.errors import ConfigError

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SETUP = PROJECT["tool"]["setuptools"]


def source_packages() -> dict[str, Path]:
    """Every folder with an ``__init__.py`` below a mapped folder, as its import name."""
    found = {}
    for name, folder in SETUP["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            if "__pycache__" not in rel.parts:
                found[".".join((name, *rel.parts))] = init.parent
    return found


def test_every_package_folder_is_in_the_wheel() -> None:
    # the wheel once lacked uuv_marl.core: an explicit list must name every package folder
    assert sorted(source_packages()) == sorted(SETUP["packages"])


def test_the_wheel_takes_no_top_level_name_but_its_own() -> None:
    assert {name.split(".")[0] for name in SETUP["packages"]} == {"uuv_marl"}
    assert {name.split(".")[0] for name in SETUP["package-dir"]} == {"uuv_marl"}
    assert PROJECT["project"]["scripts"] == {"uuv-marl": "uuv_marl.cli:main"}


def test_package_data_holds_the_configs_and_the_shipped_model() -> None:
    data = SETUP["package-data"]
    for package, pattern_dir in (("uuv_marl.configs", "configs"), ("uuv_marl.models", "models")):
        files = [p.relative_to(ROOT / pattern_dir).as_posix()
                 for p in (ROOT / pattern_dir).rglob("*") if p.is_file()
                 and p.suffix not in (".py", ".pyc")]
        assert files, pattern_dir
        for f in files:
            assert any(fnmatch.fnmatch(f, pat) for pat in data[package]), (package, f)


def test_shipped_model_is_found_as_package_data() -> None:
    from uuv_marl.models import available, path

    assert available() == ["residual_ppo_challenge"]
    assert path("residual_ppo_challenge").name == "model.zip"
    assert path("residual_ppo_challenge", "config.yaml").is_file()
    with pytest.raises(ConfigError, match="model.*residual_ppo_challenge"):
        path("nope")
    with pytest.raises(ConfigError, match="file.*config.yaml"):
        path("residual_ppo_challenge", "weights.bin")


def test_every_command_is_a_program_with_main() -> None:
    for command, (module, _) in COMMANDS.items():
        spec = importlib.util.find_spec(f"uuv_marl.scripts.{module}")
        assert spec is not None and spec.origin is not None, command
        tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
        assert any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)


def test_cli_usage_and_unknown_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    usage = capsys.readouterr().out
    assert all(command in usage for command in COMMANDS)
    assert main(["evaluate"]) == 2
    err = capsys.readouterr().err
    assert "command" in err and "'evaluate'" in err and "'eval'" in err


def test_cli_runs_a_program_under_its_command_name(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["eval", "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: uuv-marl eval") and "--wide" in out


def test_training_configs_load_by_bundled_name() -> None:
    from uuv_marl.agents.config import as_dict, bundled_train_configs, load_train_config

    assert {"residual_ppo", "residual_ppo_jax", "mappo_challenge"} <= set(bundled_train_configs())
    by_name = load_train_config("residual_ppo_jax")
    by_path = load_train_config(ROOT / "configs" / "residual_ppo_jax.yaml")
    assert as_dict(by_name) == as_dict(by_path)
    with pytest.raises(ConfigError, match=r"--config: got 'paper_3d'.*residual_ppo_jax"):
        load_train_config("paper_3d")  # a scenario, not a training config
