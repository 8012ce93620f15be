#!/usr/bin/env python
"""The installed wheel, used as a new user would: ``python smoke_installed.py CHECKOUT``.

.ci/run builds the sdist and the wheel (from the sdist), installs the wheel (not editable)
into a fresh venv and runs this file from a scratch folder outside the checkout. The folder
holds decoy ``configs``, ``agents`` and ``baselines`` packages that fail on import: the
installed package must not care. CHECKOUT is only read, to list what the wheel must hold.
Prints one line per check and exits 1 at the first failure.
"""

from __future__ import annotations

import importlib.metadata
import importlib.resources
import os
import subprocess
import sys
import tomllib
from pathlib import Path

HERE = Path.cwd()
DECOYS = ("configs", "agents", "baselines")


def check(ok: bool, what: str) -> None:
    print(("ok    " if ok else "FAIL  ") + what, flush=True)
    if not ok:
        sys.exit(1)


def plant_decoys() -> None:
    for name in DECOYS:
        (HERE / name).mkdir(exist_ok=True)
        (HERE / name / "__init__.py").write_text(
            f"raise ImportError('the decoy {name} package of the working directory was "
            "imported')\n")
        (HERE / name / "paper_3d.yaml").write_text("not: a config\n")


def run(*cmd: str) -> subprocess.CompletedProcess:
    """A command in the scratch folder, which is then first on the child's sys.path too."""
    env = dict(os.environ, PYTHONPATH=str(HERE))
    return subprocess.run(cmd, cwd=HERE, env=env, capture_output=True, text=True, timeout=600)


def check_top_level_names() -> None:
    dist = importlib.metadata.distribution("uuv-marl")
    tops = set()
    for f in dist.files or []:
        parts = Path(f).parts
        if parts[0] == "..":  # the console script, in the environment's bin/
            continue
        tops.add(parts[0])
    check(tops == {"uuv_marl", f"uuv_marl-{dist.version}.dist-info"},
          f"the wheel installs only uuv_marl (and its dist-info): {sorted(tops)}")
    top_level = dist.read_text("top_level.txt")
    if top_level is not None:
        check(top_level.split() == ["uuv_marl"], f"top_level.txt: {top_level.split()}")


def check_wheel_holds_the_checkout(checkout: Path) -> None:
    """Every .py file of every mapped source folder is installed (the wheel once lacked
    uuv_marl/core)."""
    import uuv_marl

    setup = tomllib.loads((checkout / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapping = setup["package-dir"]
    installed = Path(uuv_marl.__file__).parent
    missing = []
    for name in setup["packages"]:
        # the source folder: the longest mapped package above it, then the rest of the name
        parts = name.split(".")
        k = max(i for i in range(1, len(parts) + 1) if ".".join(parts[:i]) in mapping)
        source = checkout / mapping[".".join(parts[:k])] / Path(*parts[k:])
        target = installed.joinpath(*parts[1:])
        missing += [str(target / p.name) for p in source.glob("*.py")
                    if not (target / p.name).is_file()]
    check(not missing, f"every module of the checkout's packages is installed ({missing[:3]})")


def check_imports_from_site_packages() -> None:
    import uuv_marl

    where = Path(uuv_marl.__file__).resolve()
    check("site-packages" in where.parts, f"uuv_marl comes from the install: {where}")
    for name in DECOYS:
        check(name not in sys.modules, f"the decoy {name} package was not imported")


def check_package_data() -> None:
    from uuv_marl.config import load_config
    from uuv_marl.models import available, path

    names = sorted(p.name[:-5] for p in importlib.resources.files("uuv_marl.configs").iterdir()
                   if p.name.endswith(".yaml"))
    check(len(names) >= 10, f"bundled configs as package data: {len(names)}")
    scenarios = [n for n in names
                 if not n.startswith(("residual_", "ippo_", "mappo_", "grid"))]
    for name in scenarios:
        load_config(name)
    check(True, f"every bundled scenario config loads by name ({len(scenarios)})")
    from uuv_marl.agents.grid import load_grid

    grids = {n: load_grid(n) for n in names if n.startswith("grid")}
    check(len(grids) >= 2 and len(grids["grid"].tasks) == 17,
          f"the bundled grids load by name: { {n: len(g.tasks) for n, g in grids.items()} } "
          "tasks (the learned leaderboard's: 17)")
    check(load_config("paper_3d").n_vehicles == 4, "paper_3d is the paper's 4 vehicles")
    check(available() == ["residual_ppo_challenge"], f"shipped models: {available()}")
    model = path("residual_ppo_challenge")
    check(model.is_file() and model.stat().st_size > 100_000, f"shipped model file: {model}")
    try:
        from uuv_marl.agents.config import load_train_config
        from uuv_marl.agents.evaluate import compare, load_model
        from uuv_marl.baselines.evaluation import EvalSettings
    except ImportError as err:  # the rl extra is not installed
        check(False, f"the rl extra imports: {err}")
    cfg = load_train_config(path("residual_ppo_challenge", "config.yaml"))
    scores = compare(cfg, load_model(model, cfg), EvalSettings(episodes=2, seed=10000, after=5.0))
    law = float(scores["baseline"]["mean_formation_error"].mean())
    learned = float(scores["residual"]["mean_formation_error"].mean())
    check(learned < law, f"the shipped residual loads and beats its law: {learned:.3f} < "
                         f"{law:.3f} m on 2 held-out episodes")


def check_every_task() -> None:
    import gymnasium
    import numpy as np
    import pettingzoo

    from uuv_marl.tasks import task_ids

    ids = task_ids()
    for short in ids:
        task_id = f"uuv_marl/{short}"
        env = gymnasium.make(task_id)
        obs, _ = env.reset(seed=0)
        obs, reward, *_ = env.step(env.action_space.sample())
        check(np.all(np.isfinite(obs)) and np.isfinite(reward), f"gymnasium.make({task_id!r})")
        env.close()
        par = pettingzoo.make("parallel", task_id)
        obs, _ = par.reset(seed=0)
        obs, rewards, *_ = par.step({a: par.action_space(a).sample() for a in par.agents})
        check(len(rewards) == len(par.possible_agents), f"pettingzoo parallel {task_id!r}")
        par.close()
    check(len(ids) >= 17, f"{len(ids)} task ids built and stepped")
    proc = run(sys.executable, "-c", "import gymnasium; e = gymnasium.make("
               "'uuv_marl:uuv_marl/Formation-v0'); e.reset(seed=0); print('made')")
    check(proc.returncode == 0 and "made" in proc.stdout,
          f"gymnasium.make('uuv_marl:uuv_marl/Formation-v0') in a fresh interpreter "
          f"{proc.stderr[-300:]}")


def check_main_job() -> None:
    proc = run("uuv-marl", "eval", "--no-figures", "--out", str(HERE / "results"))
    check(proc.returncode == 0, f"uuv-marl eval exits 0 {proc.stderr[-500:]}")
    lines = proc.stdout.splitlines()
    table = [ln for ln in lines if ln.startswith(("variant", "smdo_apf", "none"))]
    check(len(table) == 3, "uuv-marl eval prints the table")
    widest = max(len(ln) for ln in lines[:-2])  # the last two name files and the wall time
    check(widest <= 100, f"the table fits a terminal: {widest} columns")
    header = next(ln for ln in lines if ln.startswith("variant"))
    for column in ("settle", "e_p final", "d_min", "collisions", "est. RMS"):
        check(column in header, f"column {column!r}")
    for column in ("filtered", "infeasible"):
        check(column not in proc.stdout, f"no all-empty column {column!r}")
    check((HERE / "results" / "results.json").is_file(), "results.json written")
    proc = run(sys.executable, "-m", "uuv_marl", "eval", "--variants", "eso_apf", "--plugin",
               "uuv_marl.examples.eso_observer", "--no-figures", "--out", str(HERE / "eso"))
    check(proc.returncode == 0 and "eso_apf" in proc.stdout,
          f"python -m uuv_marl eval with an installed example plug-in {proc.stderr[-300:]}")
    proc = run("uuv-marl", "nonsense")
    check(proc.returncode == 2 and "allowed" in proc.stderr, "an unknown command exits 2")


def main() -> int:
    checkout = Path(sys.argv[1]).resolve()
    check(checkout not in Path(__file__).resolve().parents and HERE != checkout,
          f"running outside the checkout: {HERE}")
    plant_decoys()
    check_imports_from_site_packages()
    check_top_level_names()
    check_wheel_holds_the_checkout(checkout)
    check_package_data()
    check_every_task()
    check_main_job()
    print("installed package: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
