"""Issue 12, the config / YAML / artifact / script part: every bad input is a clear, bounded
error naming the field (or file, or option); every accepted input gives finite outputs; every
artifact is shareable (umask, strict JSON) and safe to load (nothing unpickled).

The cases are generated per class (every float field of every section, every leader and
disturbance kind, every script option) rather than listed one by one, so a new field is
covered without a new test.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import os
import pickle
import shutil
import stat
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from kills import Killed, killed_at
from script_helpers import load_script, one_line_error

from uuv_marl.agents.runs import EVAL_FIELDS, write_csv_rows
from uuv_marl.config import (
    MAX_ALIAS_NODES,
    Config,
    load_config,
    memory_estimate,
    parse_yaml,
    read_yaml,
    to_dict,
)
from uuv_marl.errors import MAX_ALLOWED, MAX_FIELD, MAX_VALUE, ArtifactError, ConfigError
from uuv_marl.io import (
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    check_output_file,
    from_strict_json,
    strict_json,
)

ROOT = Path(__file__).resolve().parents[1]
MAX_MESSAGE = MAX_FIELD + MAX_VALUE + MAX_ALLOWED + 40

ALL_TERMS = [{"kind": "paper", "scale": 1.0},
             {"kind": "gauss_markov", "mean": 0.1, "sigma": 0.2, "tau_c": 10.0},
             {"kind": "waves", "amplitude": 0.3, "periods": [6.0, 9.0]},
             {"kind": "constant", "value": 0.5}]
LEADERS = [{"kind": "helix", "radius": 20.0, "rate": 0.1, "climb": 0.1, "center": [0, 0, 0]},
           {"kind": "circle", "radius": 20.0, "rate": 0.1, "center": [0, 0, 0]},
           {"kind": "line", "start": [0, 0, 0], "velocity": [1, 0, 0]},
           {"kind": "lawnmower", "start": [0, 0, 0], "speed": 0.5, "amplitude": 10.0,
            "period": 60.0}]


def _error(config: Any = "formation_3d", **overrides: Any) -> ConfigError:
    """load_config must raise a ConfigError with a bounded message."""
    with pytest.raises(ConfigError) as info:
        load_config(config, **overrides)
    err = info.value
    assert len(str(err)) <= MAX_MESSAGE, len(str(err))
    assert "allowed" in str(err)
    return err


def _float_leaves(data: Any, path: tuple = ()) -> list[tuple[tuple, float]]:
    """(path of keys/indices, value) of every float in plain config data."""
    if isinstance(data, dict):
        return [x for k, v in data.items() for x in _float_leaves(v, path + (k,))]
    if isinstance(data, list):
        return [x for i, v in enumerate(data) for x in _float_leaves(v, path + (i,))]
    return [(path, data)] if isinstance(data, float) else []


def _set(data: Any, path: tuple, value: Any) -> Any:
    data = json.loads(json.dumps(data))  # a deep copy of plain data
    cur = data
    for key in path[:-1]:
        cur = cur[key]
    cur[path[-1]] = value
    return data


def _dotted(path: tuple) -> str:
    """The field name load_config reports: lists of numbers are reported against the list."""
    out = ""
    for key in path:
        if isinstance(key, int):
            if out.split(".")[-1].split("[")[0] in ("disturbance",):
                out += f"[{key}]"
            else:
                break
        else:
            out += f".{key}" if out else key
    return out


def _scenarios() -> list[dict]:
    base = to_dict(load_config("formation_3d", disturbance=ALL_TERMS))
    out = [base, to_dict(load_config("nonlinear_3d"))]
    out += [to_dict(load_config("formation_3d", leader=leader)) for leader in LEADERS[1:]]
    return out


FLOAT_CASES = [(i, path) for i, data in enumerate(_scenarios())
               for path, _ in _float_leaves(data)]


# --------------------------------------------------------------------------------------------
# configs: every float finite and in range, named in the error
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e308])
def test_every_float_field_rejects_non_finite_and_absurd(bad: float) -> None:
    scenarios = _scenarios()
    for i, path in FLOAT_CASES:
        data = _set(scenarios[i], path, bad)
        if bad == 1e308 and path[0] == "controller":
            continue  # controller ranges belong to baselines (its own loader checks them)
        with pytest.raises(ConfigError) as info:
            load_config(data)
        err = info.value
        assert err.field == _dotted(path) or err.field.startswith(_dotted(path)), \
            (path, err.field)
        assert len(str(err)) <= MAX_MESSAGE


@pytest.mark.parametrize("overrides,field,range_text", [
    ({"tau_max": float("inf")}, "tau_max", "(0, 10000] m/s^2"),
    ({"tau_max": 1e308}, "tau_max", "10000"),
    ({"leader": {"kind": "helix", "rate": math.nan}}, "leader.rate", "rad/s"),
    ({"leader": {"kind": "helix", "center": [0.0, math.nan, 0.0]}}, "leader.center", "entry [1]"),
    ({"leader": {"kind": "helix", "radius": math.inf}}, "leader.radius", "m"),
    ({"leader": {"kind": "helix", "climb": math.inf}}, "leader.climb", "m/s"),
    ({"leader": {"kind": "lawnmower", "speed": math.inf}}, "leader.speed", "m/s"),
    ({"disturbance": [{"kind": "waves", "amplitude": math.nan}]}, "disturbance[0].amplitude",
     "m/s^2"),
    ({"disturbance": [{"kind": "gauss_markov", "sigma": 1e200}]}, "disturbance[0].sigma",
     "m/s^2"),
    ({"plant": {"kind": "nonlinear_5dof", "current": [0.0, math.nan, 0.0]}}, "plant.current",
     "m/s"),
    ({"formation": {"scale": math.inf}}, "formation.scale", "100000"),
    ({"reward": {"collision": math.inf}}, "reward.collision", "weight"),
    ({"safety_radius": math.inf}, "safety_radius", "m"),
    ({"observation": {"position_bound": math.inf}}, "observation.position_bound", "m"),
    ({"observation": {"velocity_bound": 1e30}}, "observation.velocity_bound", "m/s"),
    ({"initial": {"spread": math.inf}}, "initial.spread", "m"),
    ({"dt": 10**400}, "dt", "(0, 1] s"),
    ({"graph": {"adjacency": "random_geometric", "radius": math.nan}}, "graph.radius", ""),
])
def test_listed_examples_name_field_and_range(overrides: dict, field: str,
                                              range_text: str) -> None:
    err = _error(**overrides)
    assert err.field == field
    assert range_text in err.allowed


@pytest.mark.parametrize("overrides,field", [
    ({"n_vehicles": 1, "observation": {"max_neighbors": 1}}, "observation.max_neighbors"),
    ({"graph": {"adjacency": [[0, 1, 0, 1], [1, 0, 1], [0, 1, 0, 1], [1, 0, 1, 0]]}},
     "graph.adjacency"),
    ({"formation": {"offsets": [[0, 0], [1, 0, 0], [0, 1], [1, 1]]}}, "formation.offsets"),
    ({"formation": {"offsets": [[0, 0]] * 3 + [[0, 0, 0, 0]]}}, "formation.offsets"),
    ({"initial": {"positions": [[0.0] * 5, [1.0] * 4, [2.0] * 5, [3.0] * 5]}},
     "initial.positions"),
    ({"initial": {"velocities": [[0.0] * 5] * 3 + [[0.0] * 6]}}, "initial.velocities"),
    ({"graph": {"seed": -1, "adjacency": "random_geometric"}}, "graph.seed"),
    ({"graph": {"seed": 2**70}}, "graph.seed"),
    ({"plant": {"kind": "nonlinear_5dof", "model_error_seed": -3}}, "plant.model_error_seed"),
    ({"initial": {"spread": math.inf}}, "initial.spread"),
    ({"initial": {"min_separation": 1e3}}, "initial.min_separation"),
    ({"initial": {"spread": 0.0, "min_separation": 5.0}}, "initial.min_separation"),
    ({"n_vehicles": 150}, "initial.min_separation"),  # 1000 random redraws cannot meet it
    ({"n_vehicles": 60, "dim": 2, "tau_max": 50.0}, "initial.min_separation"),
    ({"n_vehicles": 10**400}, "n_vehicles"),
    ({"max_cycles": 10**12}, "max_cycles"),
    ({"plant": {"kind": "nonlinear_5dof", "substeps": 10**6}}, "plant.substeps"),
    ({"controller": {"gains": {"c1": math.nan}}}, "controller.gains.c1"),
    ({"controller": {"x": object()}}, "controller.x"),
    ({"leader": {"kind": ["helix"]}}, "leader.kind"),
])
def test_no_accepted_config_fails_later(overrides: dict, field: str) -> None:
    err = _error(**overrides)
    assert err.field == field, err.field


def test_boundary_configs_construct_reset_and_step_finitely() -> None:
    """Accepted values at the ends of the ranges: finite observations, rewards and infos."""
    from uuv_marl.vector import FormationVectorEnv

    cases = [
        dict(n_vehicles=1),
        dict(n_vehicles=2, observation={"max_neighbors": 1}),
        dict(tau_max=1e4, dt=1.0, max_cycles=30,
             disturbance=[{"kind": "gauss_markov", "sigma": 1e4, "mean": 1e4, "tau_c": 1e-3},
                          {"kind": "waves", "amplitude": 1e4, "periods": [1e-3]},
                          {"kind": "constant", "value": -1e4}, {"kind": "paper", "scale": 1e4}],
             reward={"formation": 1e6, "velocity": 1e6, "effort": 1e6, "collision": 1e6,
                     "proximity": 1e6}),
        dict(initial={"spread": 1e5}, formation={"scale": 1e5},
             observation={"position_bound": 1e7, "velocity_bound": 1e5},
             leader={"kind": "lawnmower", "speed": 100.0, "amplitude": 1e5, "period": 1e-3}),
        dict(leader={"kind": "helix", "radius": 1e5, "rate": 100.0, "climb": -100.0,
                     "center": [1e6, -1e6, 1e6]}),
    ]
    rng = np.random.default_rng(0)
    for overrides in cases:
        cfg = load_config("formation_3d", **overrides)
        env = FormationVectorEnv(cfg, 2)
        obs, _ = env.reset(seed=[0, 1])
        for _ in range(20):
            act = rng.uniform(-1, 1, (2, cfg.n_vehicles, cfg.n_dof))
            obs, rew, _, _, infos = env.step(act)
            assert np.isfinite(obs).all() and np.isfinite(rew).all(), overrides
            for key, value in infos.items():
                arr = np.asarray(value)
                if arr.dtype.kind == "f" and key != "final_observation":
                    assert not np.isnan(arr).any(), (key, overrides)
        env.close()


def test_numpy_scalars_and_arrays_are_accepted() -> None:
    cfg = load_config("formation_3d", n_vehicles=np.int64(5), dt=np.float32(0.01),
                      max_cycles=np.int32(10), terminate_on_collision=np.bool_(False),
                      tau_max=np.full(5, 40.0), initial={"noise": np.float64(0.1)},
                      formation={"offsets": np.arange(10.0).reshape(5, 2) * 3})
    assert (cfg.n_vehicles, cfg.dt, cfg.max_cycles) == (5, 0.01, 10)
    assert type(cfg.n_vehicles) is int and type(cfg.dt) is float
    assert cfg.tau_max == (40.0,) * 5 and cfg.formation.offsets[1] == (6.0, 9.0)
    assert load_config(to_dict(cfg)) == cfg
    assert pickle.loads(pickle.dumps(cfg)) == cfg  # configs still pickle


def test_config_errors_pickle_and_keep_their_parts() -> None:
    err = _error(dt=-1.0)
    back = pickle.loads(pickle.dumps(err))
    assert (back.field, back.value, back.allowed, str(back)) == (err.field, err.value,
                                                                  err.allowed, str(err))


def test_error_messages_are_bounded_for_huge_values() -> None:
    huge = list(range(10**6))
    for overrides in ({"tau_max": huge}, {"name": "x" * 10**6}, {"y" * 10**5: 1},
                      {"graph": {"adjacency": [[0.0] * 1000] * 1000}}):
        err = _error(**overrides)
        assert len(str(err)) <= MAX_MESSAGE


def test_a_matrix_of_the_wrong_shape_is_named_before_its_entries_are_read() -> None:
    """The rows of an explicit matrix are counted before any entry is checked: a 3000 x 3000
    adjacency for 4 vehicles (9M entries, a NaN among them) is refused for its row count."""
    big = [[0.0] * 3000 for _ in range(3000)]
    big[7][5] = math.nan
    err = _error(graph={"adjacency": big})
    assert err.field == "graph.adjacency" and "got 3000 rows" in err.allowed
    # the right shape: the NaN is named, entry by entry
    small = [[0.0, 1.0, 0.0, 1.0], [1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0],
             [1.0, 0.0, 1.0, math.nan]]
    err = _error(graph={"adjacency": small})
    assert err.field == "graph.adjacency" and "entry [3][3] is nan" in err.allowed
    # plain rows: YAML integers become floats; a bool or an int beyond float range is named
    cfg = load_config("formation_3d", graph={"adjacency": [[0, 1, 0, 1], [1, 0, 1, 0],
                                                           [0, 1, 0, 1], [1, 0, 1, 0]]})
    assert all(type(x) is float for row in cfg.graph.adjacency for x in row)
    assert _error(tau_max=[1.0, True, 1.0]).field == "tau_max"
    assert _error(tau_max=[1.0, 10**400, 1.0]).field == "tau_max"


# --------------------------------------------------------------------------------------------
# YAML
# --------------------------------------------------------------------------------------------
def test_duplicate_keys_name_key_and_line(tmp_path: Path) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text("name: a\ndt: 0.01\nmax_cycles: 10\ndt: 5.0\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.field == f"{path}: line 4" and "dt" in str(info.value)
    assert "line 2" in str(info.value)
    for text, line in (("initial:\n  noise: 0.1\n  noise: 0.2\n", 3),
                       ("reward: {formation: 1.0, formation: 2.0}\n", 1),
                       ("disturbance:\n  - {kind: paper}\n  - kind: paper\n    kind: none\n", 4)):
        with pytest.raises(ConfigError, match=f"line {line}"):
            parse_yaml(text, "x.yaml")


@pytest.mark.parametrize("text,value", [("1e-2", 0.01), ("1E5", 1e5), ("-3e+2", -300.0),
                                        (".5e1", 5.0), ("2.5", 2.5), ("7", 7), ("1_000", 1000),
                                        ("'1e-2'", "1e-2"), ("0x10", 16)])
def test_numbers_people_write_load_as_numbers(text: str, value: Any) -> None:
    got = parse_yaml(f"x: {text}\n")["x"]
    assert got == value and type(got) is type(value)


def test_scientific_notation_in_a_config_file(tmp_path: Path) -> None:
    path = tmp_path / "sci.yaml"
    path.write_text("dt: 1e-2\ntau_max: 5e1\nreward: {effort: 1e-3}\n")
    cfg = load_config(path)
    assert (cfg.dt, cfg.tau_max, cfg.reward.effort) == (0.01, 50.0, 0.001)
    assert yaml.safe_load("x: 1e-2")["x"] == "1e-2"  # PyYAML itself still would not


def test_non_utf8_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes("name: café\n".encode("latin-1"))
    with pytest.raises(ConfigError) as info:
        read_yaml(path)
    assert str(path) in str(info.value) and "UTF-8" in str(info.value)


@pytest.mark.parametrize("text", ["x: " + "[" * 20000 + "]" * 20000,
                                  "x:\n" + "".join("  " * i + "- \n" for i in range(2000)),
                                  "x: " + "{a: " * 5000 + "1" + "}" * 5000])
def test_deep_nesting_is_a_clear_error(text: str) -> None:
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="levels of nest"):
        parse_yaml(text, "deep.yaml")
    assert time.perf_counter() - start < 2.0


def _bomb(levels: int = 9, width: int = 9, key: str = "a") -> str:
    lines = [f"l0: &l0 [{', '.join(['x'] * width)}]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * width)}]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("text", [
    _bomb(),
    "graph:\n  adjacency: &r [&a [0, 1], *a, *a, *a]\n" + _bomb(12, 10).replace("\n", "\n", 1),
    "a: &a [*a]\n",
    "controller: &c {x: *c}\n",
])
def test_alias_bombs_are_rejected_fast(tmp_path: Path, text: str) -> None:
    path = tmp_path / "bomb.yaml"
    path.write_text(text)
    start = time.perf_counter()
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert time.perf_counter() - start < 1.0
    assert len(str(info.value)) <= MAX_MESSAGE


def test_small_aliases_still_work() -> None:
    data = parse_yaml("g: &g {c1: 1.0, c2: 2.0}\nh: *g\nlist: [&v 1.5, *v]\n")
    assert data["h"] == {"c1": 1.0, "c2": 2.0} and data["list"] == [1.5, 1.5]
    ok = "x: &x [" + ", ".join(["0"] * 100) + "]\ny: [" + ", ".join(["*x"] * 90) + "]\n"
    assert len(parse_yaml(ok)["y"]) == 90  # 9,000 extra values: within the budget
    assert MAX_ALIAS_NODES >= 9000


def test_invalid_yaml_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: a\ndt: [0.01\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: line \d"):
        read_yaml(path)
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        read_yaml(path)
    with pytest.raises(ConfigError, match="readable"):
        read_yaml(tmp_path / "none.yaml")


# --------------------------------------------------------------------------------------------
# fleet size
# --------------------------------------------------------------------------------------------
def test_memory_estimate_refuses_what_does_not_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UUV_MARL_MEMORY_LIMIT_GB", "2")
    start = time.perf_counter()
    err = _error(n_vehicles=10000)
    assert time.perf_counter() - start < 1.0
    assert err.field == "n_vehicles" and "GiB" in err.allowed and "limit is 2 GiB" in err.allowed
    # large but feasible: few neighbour slots
    cfg = load_config("formation_3d", n_vehicles=1000, observation={"max_neighbors": 4},
                      initial={"spread": 200.0})
    assert memory_estimate(cfg) < 2 * 2**30
    monkeypatch.setenv("UUV_MARL_MEMORY_LIMIT_GB", "lots")
    assert _error(n_vehicles=10).field == "UUV_MARL_MEMORY_LIMIT_GB"


@pytest.mark.parametrize("fleet", ["all pairs", "cell list"])
def test_memory_estimate_is_an_upper_bound_of_the_measured_peak(fleet: str) -> None:
    """Within 4x of the measured peak, also with the cell list, whose pairs and links grow as
    N K, not N^2 (the all-pairs count overestimated Swarm1024-v0 4.7x at 2 copies)."""
    import tracemalloc

    from uuv_marl.tasks import get_task
    from uuv_marl.vector import FormationVectorEnv

    cfg = load_config("formation_3d", n_vehicles=150, initial={"min_separation": 0.0}) \
        if fleet == "all pairs" else get_task("Swarm256-v0").base()
    tracemalloc.start()
    try:
        env = FormationVectorEnv(cfg, 2)
        env.reset(seed=0)
        env.step(np.zeros((2, cfg.n_vehicles, cfg.n_dof)))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    est = memory_estimate(cfg, 2)
    assert peak <= est <= 4 * peak, (peak, est)


def test_memory_estimate_reads_the_graph_degree_the_sim_builds() -> None:
    """The sparse channel's links: the largest degree of the graph the Sim builds, for a
    preset (drawn once, however often a config is checked) and an explicit matrix."""
    from uuv_marl import memory
    from uuv_marl.formation import build, largest_degree
    from uuv_marl.tasks import get_task

    swarm = get_task("Swarm256-v0").base()
    explicit = load_config("paper_3d")
    for cfg in (swarm, explicit):
        assert memory._largest_degree(cfg) == largest_degree(build(cfg).adjacency)
    memory._preset_degree.cache_clear()
    for _ in range(3):
        memory_estimate(swarm, 2)
    info = memory._preset_degree.cache_info()
    assert swarm.communication.enabled and swarm.observation.cell_capacity is not None
    assert (info.misses, info.hits) == (1, 2)


# --------------------------------------------------------------------------------------------
# artifacts: permissions, strict JSON, path checks
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_keep_the_umask(tmp_path: Path, mask: int, mode: int) -> None:
    old = os.umask(mask)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        atomic_write_bytes(tmp_path / "sub" / "b.bin", b"x")
    finally:
        os.umask(old)
    for name in ("a.txt", "sub/b.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode
    assert not list(tmp_path.rglob("*.tmp"))


def test_atomic_write_keeps_an_existing_files_mode(tmp_path: Path) -> None:
    path = tmp_path / "private.json"
    path.write_text("{}")
    path.chmod(0o640)
    atomic_write_text(path, "[]")
    assert stat.S_IMODE(path.stat().st_mode) == 0o640 and path.read_text() == "[]"


def test_atomic_write_errors_name_the_users_path(tmp_path: Path) -> None:
    (tmp_path / "dir.json").mkdir()
    with pytest.raises(OSError, match="dir.json"):
        atomic_write_text(tmp_path / "dir.json", "x")
    assert not list(tmp_path.rglob("*.tmp"))


def _reject_constant(name: str) -> None:
    raise AssertionError(f"non-standard JSON constant {name}")


def test_strict_json_has_no_nan_or_infinity() -> None:
    data = {"a": {"mean": math.inf, "std": math.nan, "values": [1.0, -math.inf, np.float64(2)]},
            "b": np.array([1.0, np.nan]), "c": 3}
    text = strict_json(data)
    back = json.loads(text, parse_constant=_reject_constant)
    assert back["a"] == {"mean": None, "std": None, "values": [1.0, None, 2.0]}
    assert back["non_finite"] == {"a.mean": "inf", "a.std": "nan", "a.values[1]": "-inf",
                                  "b[1]": "nan"}
    assert back["c"] == 3 and "non_finite" not in json.loads(strict_json({"x": 1.0}))
    data["d.zip"] = {"x": [math.inf]}  # a key with a dot (a model path)
    restored = from_strict_json(strict_json(data))
    assert restored["a"]["mean"] == math.inf and math.isnan(restored["a"]["std"])
    assert restored["a"]["values"] == [1.0, -math.inf, 2.0]
    assert restored["d.zip"] == {"x": [math.inf]}
    assert math.isnan(restored["b"][1]) and "non_finite" not in restored


def test_results_json_is_strict_and_csv_consistent(tmp_path: Path) -> None:
    script = load_script("eval_baseline")
    summary = {"apf": {"settling_time": {"mean": math.inf, "std": math.nan,
                                         "values": [math.inf, 1.0]},
                       "final_formation_error": {"mean": 0.5, "std": 0.1, "values": [0.4, 0.6]}}}
    script.write_results(tmp_path, summary, {"argv": []})
    data = json.loads((tmp_path / "results.json").read_text(), parse_constant=_reject_constant)
    st = data["results"]["apf"]["settling_time"]
    assert st["mean"] is None and st["values"] == [None, 1.0]
    assert data["non_finite"]["results.apf.settling_time.mean"] == "inf"
    header, row = (tmp_path / "results.csv").read_text().strip().splitlines()
    cells = dict(zip(header.split(","), row.split(","), strict=True))
    assert cells["settling_time_mean"] == "inf" and float(cells["settling_time_mean"]) == math.inf
    assert cells["settling_time_std"] == "nan" and cells["final_formation_error_mean"] == "0.5"


def test_output_path_checks(tmp_path: Path) -> None:
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    with pytest.raises(ConfigError, match="--out.*existing file"):
        check_output_dir(afile, "--out")
    with pytest.raises(ConfigError, match="not a directory"):
        check_output_dir(afile / "sub", "--out")
    with pytest.raises(ConfigError, match="--json.*directory"):
        check_output_file(tmp_path, "--json")
    with pytest.raises(ConfigError, match="not a directory"):
        check_output_file(afile / "x.json", "--json")
    assert check_output_dir(tmp_path / "new" / "deeper", "--out") == tmp_path / "new" / "deeper"
    assert check_output_file(afile, "--json") == afile  # an existing file is replaced


# --------------------------------------------------------------------------------------------
# scripts: one line "error: ..." and exit 2, before any work
# --------------------------------------------------------------------------------------------
def test_eval_baseline_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    main = load_script("eval_baseline").main
    afile = tmp_path / "taken"
    afile.write_text("x")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("dt: -1\n")
    cases = [
        (["--episodes", "0"], "--episodes"), (["--episodes", "x"], "--episodes"),
        (["--seed", "-1"], "--seed"), (["--band", "0"], "--band"), (["--band", "nan"], "--band"),
        (["--init-noise", "-1"], "--init-noise"), (["--current-sigma", "inf"],
                                                   "--current-sigma"),
        (["--after", "1e6"], "--after"), (["--variants", "apf", "apf"], "--variants"),
        (["--config", "no_such"], "no_such"), (["--config", str(bad_yaml)], "dt"),
        (["--out", str(afile)], str(afile)), (["--out", str(afile / "sub")], str(afile)),
    ]
    for argv, needle in cases:
        one_line_error(capsys, main, argv, needle)


def test_train_residual_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    main = load_script("train_residual").main
    cfg = ROOT / "configs" / "residual_ppo.yaml"
    data = yaml.safe_load(cfg.read_text())
    data["algorithm"]["hyperparameters"]["gamma"] = 1.5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    taken = tmp_path / "run"
    taken.mkdir()
    (taken / "eval.csv").write_text("old")
    afile = tmp_path / "file"
    afile.write_text("x")
    cases = [
        (["--total-timesteps", "0"], "--total-timesteps"), (["--seed", "-2"], "--seed"),
        (["--seed", str(2**40)], "--seed"), (["--resume", "--overwrite"], "--overwrite"),
        (["--config", str(bad)], "gamma"), (["--config", str(tmp_path / "no.yaml")], "no.yaml"),
        (["--config", str(cfg), "--run-dir", str(taken)], "--resume"),
        (["--config", str(cfg), "--run-dir", str(afile)], str(afile)),
        (["--config", str(cfg), "--run-dir", str(tmp_path / "empty"), "--resume"],
         "latest.zip"),
    ]
    for argv, needle in cases:
        one_line_error(capsys, main, argv, needle)
    assert (taken / "eval.csv").read_text() == "old"  # nothing touched


def _eval_csv(run: Path, *rows: tuple) -> None:
    """run/eval.csv with rows (timesteps, wall_s, mean_formation_error, collision_events),
    the other columns 1."""
    columns = ("timesteps", "wall_s", "mean_formation_error", "collision_events")
    write_csv_rows(run / "eval.csv", [dict.fromkeys(EVAL_FIELDS, 1)
                                      | dict(zip(columns, r, strict=True)) for r in rows])


def test_eval_residual_and_plot_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    ev = load_script("eval_residual").main
    model = tmp_path / "m.zip"
    model.write_bytes(b"PK not really")
    (tmp_path / "config.yaml").write_text((ROOT / "configs" / "residual_ppo.yaml").read_text())
    for argv, needle in [
        (["--model", str(tmp_path / "none.zip")], "none.zip"),
        (["--model", str(model), "--episodes", "5"], "--episodes"),
        (["--model", str(model), "--seed", "-1"], "--seed"),
        (["--model", str(model), "--json", str(tmp_path)], "--json"),
        (["--model", str(model)], "m.zip"),  # not a zip: ArtifactError naming the file
    ]:
        one_line_error(capsys, ev, argv, needle)
    plot = load_script("plot_learning_curves").main
    (tmp_path / "run").mkdir()
    one_line_error(capsys, plot, [str(tmp_path / "run"), "--out", str(tmp_path / "c.png")],
                    "eval.csv")
    _eval_csv(tmp_path / "run", (1, 1.0, "abc", 0))
    one_line_error(capsys, plot, [str(tmp_path / "run"), "--out", str(tmp_path / "c.png")],
                    "mean_formation_error")
    one_line_error(capsys, plot, [str(tmp_path / "run"), "--out", str(tmp_path)], "--out")
    # the results page: the comparison panels from eval_residual's JSON
    _eval_csv(tmp_path / "run", (1, 1.0, 0.9, 0), (2, 2.0, 0.5, 1))
    score = {"mean": 0.5, "std": 0.1, "values": [0.4, 0.6]}
    both = {"baseline": {"mean_formation_error": score, "collision_events": score},
            "residual": {"mean_formation_error": score, "collision_events": score}}
    good = tmp_path / "eval.json"
    good.write_text(json.dumps({"run/model.zip": both, "non_finite": []}))
    out = tmp_path / "page.png"
    assert plot([str(tmp_path / "run"), "--eval", str(good), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"run/model.zip": {"baseline": {}}}))
    one_line_error(capsys, plot, [str(tmp_path / "run"), "--eval", str(bad), "--out",
                                   str(tmp_path / "x.png")], "bad.json")


def test_plot_both_axes_and_references(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    plot = load_script("plot_learning_curves")
    (tmp_path / "run").mkdir()
    _eval_csv(tmp_path / "run", (1, 5.0, 90.0, 0), (2, 9.0, 5.0, 1))
    score = {"mean_formation_error": {"mean": 0.5, "std": 0.1, "values": [0.4, 0.6]},
             "collision_events": {"mean": 0.0, "std": 0.0, "values": [0, 0]}}
    worse = {k: dict(v, mean=0.7) for k, v in score.items()}
    ref = tmp_path / "eval.json"
    ref.write_text(json.dumps({"a/model.zip": {"baseline": worse, "residual": score},
                               "b/model.zip": {"baseline": worse, "residual": worse}}))
    assert plot.read_reference(f"residual={ref}") == ("residual", pytest.approx(0.6))
    out = tmp_path / "c.png"
    assert plot.main([str(tmp_path / "run"), "--x", "timesteps", "wall_s", "--log-y",
                      "--target", "0", "--reference", f"residual={ref}", "--out",
                      str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for argv, needle in [(["--reference", str(ref)], "--reference"),
                         (["--reference", "x=" + str(tmp_path / "none.json")], "none.json"),
                         (["--target", "100"], "--target")]:
        one_line_error(capsys, plot.main, [str(tmp_path / "run"), *argv, "--out", str(out)],
                        needle)


def test_train_rllib_options_are_validated_at_parse_time(capsys: pytest.CaptureFixture) -> None:
    pytest.importorskip("ray")
    main = load_script("train_rllib").main
    for argv, needle in [(["--iterations", "0"], "--iterations"),
                         (["--num-env-runners", "-1"], "--num-env-runners"),
                         (["--num-cpus", "0"], "--num-cpus"), (["--seed", "-1"], "--seed")]:
        one_line_error(capsys, main, argv, needle)


# --------------------------------------------------------------------------------------------
# training runs: one run per directory, resume without duplicates, damaged files
# --------------------------------------------------------------------------------------------
def _small(run_dir: Path, **algorithm: Any) -> Any:
    from uuv_marl.agents.config import load_train_config, with_overrides

    cfg = load_train_config(ROOT / "configs" / "residual_ppo.yaml")
    return with_overrides(
        cfg, env={"config": "challenge_current", "overrides": {"max_cycles": 100}},
        algorithm={"total_timesteps": 1024, "copies": 2, "max_wall_minutes": None,
                   "hyperparameters": dict(cfg.algorithm.hyperparameters, n_steps=32,
                                           batch_size=256, n_epochs=1), **algorithm},
        eval={"episodes": 2, "every": 512, "after": 0.5},
        logging={"run_dir": str(run_dir), "checkpoint_every": 512, "progress_bar": False,
                 "tensorboard": False})


def _rows(run: Path) -> list[dict[str, str]]:
    import csv

    with open(run / "eval.csv", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_run_dir_resume_and_damaged_checkpoints(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from uuv_marl.agents.config import with_overrides
    from uuv_marl.agents.train import load_checkpoint, make_env, save_checkpoint, train

    run = tmp_path / "run"
    cfg = _small(run)
    train(cfg)
    rows = _rows(run)
    steps = [int(r["timesteps"]) for r in rows]
    assert steps == sorted(set(steps)) and steps[-1] >= 1024  # no double last row
    for name in ("model_vecnormalize.npz", "checkpoints/latest_vecnormalize.npz"):
        assert (run / name).is_file()
    assert not list(run.rglob("*.pkl"))
    for path in run.rglob("*"):
        if path.is_file():
            assert stat.S_IMODE(path.stat().st_mode) & 0o044, path  # shareable (umask 022)
    json.loads((run / "baseline.json").read_text(), parse_constant=_reject_constant)

    # a fresh run into the same directory is refused, also with changed eval settings
    with pytest.raises(ConfigError, match="--resume.*--overwrite"):
        train(with_overrides(cfg, eval={"episodes": 3}))
    # resume with changed held-out settings is refused (baseline.json would be stale)
    with pytest.raises(ConfigError, match="eval.episodes"):
        train(with_overrides(cfg, eval={"episodes": 3}), resume=True)

    # a killed session evaluated past its last checkpoint: that row is redone, not repeated
    with open(run / "eval.csv", "a", encoding="utf-8") as fh:
        fh.write(",".join([str(steps[-1] + 256), "1.0"] + ["0.5"] * 6 + ["0", "8"]) + "\n")
    last_wall = float(rows[-1]["wall_s"])
    train(with_overrides(cfg, algorithm={"total_timesteps": 2048}), resume=True)
    rows = _rows(run)
    steps = [int(r["timesteps"]) for r in rows]
    assert steps == sorted(set(steps)) and steps[-1] >= 2048
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls) and walls[-1] > last_wall  # cumulative wall time

    # a kill at every point of a checkpoint write of this trainer's files: --resume then
    # loads the newest complete checkpoint by itself (no file to rename)
    ck, kept = run / "checkpoints", tmp_path / "kept"
    model, _ = load_checkpoint(cfg, make_env(cfg), run, None)
    assert model.num_timesteps == steps[-1]
    model.num_timesteps += 512  # what the run's next checkpoint holds
    shutil.copytree(ck, kept)
    with killed_at(monkeypatch, None) as made:
        save_checkpoint(model, ck, 99.0)
    replaces = [i for i, call in enumerate(made) if call == "replace"]
    assert len(replaces) == 6  # previous.* from latest.*, then latest.* (3 files each)
    for at in range(len(made)):
        shutil.rmtree(ck)
        shutil.copytree(kept, ck)
        with killed_at(monkeypatch, at), contextlib.suppress(Killed):
            save_checkpoint(model, ck, 99.0)
        loaded, state = load_checkpoint(cfg, make_env(cfg), run, None)
        assert loaded.num_timesteps == state["timesteps"] == \
            steps[-1] + (512 if at > replaces[-1] else 0), at
    capsys.readouterr()
    # killed after the new latest.zip replaced the old one, before its JSON: the whole
    # --resume runs from previous.* (and says so)
    shutil.rmtree(ck)
    shutil.copytree(kept, ck)
    with killed_at(monkeypatch, replaces[3] + 1), contextlib.suppress(Killed):
        save_checkpoint(model, ck, 99.0)
    more = with_overrides(cfg, algorithm={"total_timesteps": steps[-1] + 512})
    train(more, resume=True)
    assert f"resuming from {ck / 'previous.zip'} ({steps[-1]} timesteps)" in \
        capsys.readouterr().err
    assert [int(r["timesteps"]) for r in _rows(run)][-1] >= steps[-1] + 512
    assert not list(ck.glob(".*.tmp"))
    # damaged files: with no complete checkpoint left, the error names each damaged file
    data = (ck / "latest.zip").read_bytes()
    (ck / "latest.zip").write_bytes(data[: len(data) // 2])
    stats = (ck / "previous_vecnormalize.npz").read_bytes()
    (ck / "previous_vecnormalize.npz").write_bytes(stats[:40])
    with pytest.raises(ArtifactError) as info:
        train(more, resume=True)
    for needle in (str(ck / "latest.zip"), "no complete checkpoint", "latest: latest.zip",
                   "previous: previous_vecnormalize.npz", "--overwrite"):
        assert needle in str(info.value), needle
    # --overwrite replaces the run: a single fresh eval.csv and a new baseline
    train(with_overrides(cfg, eval={"episodes": 3}), overwrite=True)
    steps = [int(r["timesteps"]) for r in _rows(run)]
    assert steps == sorted(set(steps)) and steps[-1] < 2048  # only the new run's rows
    baseline = json.loads((run / "baseline.json").read_text())
    assert len(baseline["final_formation_error"]["values"]) == 3  # not the stale 2-episode one


# --------------------------------------------------------------------------------------------
# loading files from others: nothing is executed
# --------------------------------------------------------------------------------------------
class _Payload:
    """Unpickling this writes a marker file: what a crafted checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (exec, (f"open({str(self.marker)!r}, 'w').write('pwned')",))


def _crafted_model(tmp_path: Path, cfg: Any, marker: Path) -> Path:
    from uuv_marl.agents.train import make_env, make_model

    honest = tmp_path / "honest.zip"
    make_model(cfg, make_env(cfg, copies=1), None).save(honest)
    evil = tmp_path / "evil.zip"
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    with zipfile.ZipFile(honest) as src, zipfile.ZipFile(evil, "w") as dst:
        for item in src.infolist():
            content = src.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                for value in data.values():  # every pickled entry carries the payload
                    if isinstance(value, dict) and ":serialized:" in value:
                        value[":serialized:"] = blob
                content = json.dumps(data).encode()
            dst.writestr(item, content)
    return evil


def test_crafted_model_zip_is_not_executed(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    from uuv_marl.agents.evaluate import load_model

    cfg = _small(tmp_path / "run")
    marker = tmp_path / "pwned"
    evil = _crafted_model(tmp_path, cfg, marker)
    model = load_model(evil, cfg)  # our loader: loads the weights, runs nothing
    assert not marker.exists()
    obs = np.zeros((2,) + model.observation_space.shape, np.float32)
    assert np.isfinite(model.predict(obs, deterministic=True)[0]).all()
    # the file really is malicious: SB3's plain load executes it (why we never call it)
    with pytest.raises(Exception):  # noqa: B017 - the payload breaks SB3 after running
        PPO.load(evil, device="cpu")
    assert marker.read_text() == "pwned"


def test_crafted_run_dir_is_not_executed(tmp_path: Path) -> None:
    from uuv_marl.agents.train import make_env, restore_normalizer

    cfg = _small(tmp_path / "run")
    env = make_env(cfg, copies=1)
    marker = tmp_path / "pwned"
    ck = tmp_path / "checkpoints"
    ck.mkdir()
    (ck / "latest_vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ArtifactError, match="pickle"):
        restore_normalizer(env, ck / "latest.zip")  # a legacy pickle is never unpickled
    # an .npz holding a pickled object array is refused too (allow_pickle=False)
    obj = np.empty(1, dtype=object)
    obj[0] = _Payload(marker)
    with open(ck / "latest_vecnormalize.npz", "wb") as fh:
        np.savez(fh, ret_mean=obj, ret_var=obj, ret_count=obj, returns=obj)
    with pytest.raises(ArtifactError, match="latest_vecnormalize.npz"):
        restore_normalizer(env, ck / "latest.zip")
    assert not marker.exists()


def test_model_of_another_config_and_damaged_zip_name_the_file(tmp_path: Path) -> None:
    from uuv_marl.agents.config import as_dict, with_overrides
    from uuv_marl.agents.evaluate import load_model
    from uuv_marl.agents.train import make_env, make_model

    cfg = _small(tmp_path / "run")
    path = tmp_path / "m.zip"
    make_model(cfg, make_env(cfg, copies=1), None).save(path)
    other = with_overrides(cfg, residual=dict(as_dict(cfg)["residual"], augment=False))
    with pytest.raises(ConfigError, match="another config"):
        load_model(path, other)
    raw = path.read_bytes()
    for damaged in (raw[: len(raw) // 3], raw[:-30], b"", b"not a zip at all"):
        path.write_bytes(damaged)
        with pytest.raises(ArtifactError) as info:
            load_model(path, cfg)
        assert str(path) in str(info.value) and len(str(info.value)) <= MAX_MESSAGE


def test_every_bundled_config_still_loads() -> None:
    from uuv_marl.agents.config import load_train_config
    from uuv_marl.agents.grid import load_grid

    for path in sorted((ROOT / "configs").glob("*.yaml")):
        data = yaml.safe_load(path.read_text())
        if "algorithm" in data:  # a training config
            load_train_config(path)
        elif "methods" in data:  # a grid of training runs (uuv_marl.agents.grid)
            assert load_grid(path).tasks
        else:
            assert isinstance(load_config(path), Config)


def test_sensing_radius_without_the_filter_is_refused(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    # accepted before and meaningless: only the safety filter reads beyond r_s
    from uuv_marl.scripts import eval_baseline, eval_residual

    with pytest.raises(SystemExit) as stop:
        eval_baseline.parse_args(["--variants", "smdo_apf", "smdo", "--sensing-radius", "2.0"])
    assert stop.value.code == 2
    assert "--sensing-radius: got 2.0; allowed: only with a '+cbf' variant" in \
        capsys.readouterr().err
    assert eval_baseline.parse_args(["--variants", "smdo_apf", "smdo+cbf", "--sensing-radius",
                                     "2.0"]).sensing_radius == 2.0
    with pytest.raises(SystemExit) as stop:
        eval_residual.parse_args(["--model", "m.zip", "--sensing-radius", "2.0"])
    assert stop.value.code == 2 and "only with --safety-filter" in capsys.readouterr().err
    assert eval_residual.parse_args(["--model", "m.zip", "--safety-filter", "--sensing-radius",
                                     "2.0"]).sensing_radius == 2.0
