"""Config loading and validation: every rule raises ConfigError naming the field; presets;
keyword overrides (uuv_marl.config, uuv_marl.formation)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uuv_marl import formation, formation_v0, load_config
from uuv_marl.config import Config, ConfigError, to_dict
from uuv_marl.formation import GRAPH_PRESETS, OFFSET_PRESETS

RING4 = [[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]]


def _raises(field: str, config: str = "formation_3d", **overrides) -> ConfigError:
    """load_config must raise ConfigError whose field is (or ends with) ``field``."""
    with pytest.raises(ConfigError) as info:
        load_config(config, **overrides)
    err = info.value
    assert err.field == field or err.field.endswith("." + field), (err.field, field)
    assert field.split(".")[-1].split("[")[0] in str(err)  # the message names the field
    assert "allowed" in str(err)
    return err


# --------------------------------------------------------------------------------------------
# the bundled configs
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper_3d", "paper_2d", "formation_3d", "formation_2d"])
def test_bundled_configs_load_and_round_trip(name: str) -> None:
    cfg = load_config(name)
    assert isinstance(cfg, Config)
    assert cfg.name == name
    assert load_config(to_dict(cfg)) == cfg  # plain data -> same frozen config
    assert load_config(cfg) == cfg


def test_paper_3d_is_section_4_and_table_1() -> None:
    cfg = load_config("paper_3d")
    f = formation.build(cfg)
    np.testing.assert_array_equal(f.adjacency, formation.PAPER_ADJACENCY)
    np.testing.assert_array_equal(f.leader_access, [0, 0, 1, 1])
    assert cfg.initial.positions == ((-10.0, 10.0, 0.0, 0.0, 0.0), (0.0, -10.0, 0.0, 0.0, 0.0),
                                     (0.0, 0.0, -10.0, 0.0, 0.0), (-5.0, -5.0, 0.0, 0.0, 0.0))
    assert (cfg.collision_radius, cfg.safety_radius) == (0.3, 0.8)
    assert cfg.leader.kind == "helix" and (cfg.leader.radius, cfg.leader.rate) == (20.0, 0.1)
    assert [t.kind for t in cfg.disturbance] == ["paper"]
    gains = cfg.controller["gains"]
    assert (gains["c1"], gains["c2"], gains["mu1"], gains["mu2"]) == (1.0, 2.0, 1.0, 2.0)


def test_paper_2d_is_the_planar_counterpart() -> None:
    c2, c3 = load_config("paper_2d"), load_config("paper_3d")
    assert (c2.dim, c2.n_dof) == (2, 3)
    p3 = np.asarray(c3.initial.positions)
    np.testing.assert_array_equal(np.asarray(c2.initial.positions), p3[:, [0, 1, 4]])
    f2, f3 = formation.build(c2), formation.build(c3)
    np.testing.assert_array_equal(f2.adjacency, f3.adjacency)
    np.testing.assert_array_equal(f2.leader_access, f3.leader_access)
    np.testing.assert_array_equal(f2.offsets[:, :2], f3.offsets[:, :2])
    assert c2.leader.kind == "circle" and (c2.leader.radius, c2.leader.rate) == (20.0, 0.1)
    assert (c2.collision_radius, c2.safety_radius, c2.dt) == (0.3, 0.8, c3.dt)
    assert c2.controller == c3.controller


# --------------------------------------------------------------------------------------------
# graph and leader access (Assumption 3)
# --------------------------------------------------------------------------------------------
def test_adjacency_not_square() -> None:
    _raises("graph.adjacency", graph={"adjacency": [[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]]})
    _raises("graph.adjacency", graph={"adjacency": [[0, 1, 0], [1, 0, 1], [0, 1, 0], [1, 0, 1]]})


def test_adjacency_not_symmetric() -> None:
    err = _raises("graph.adjacency",
                  graph={"adjacency": [[0, 1, 0, 1], [0, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]]})
    assert "symmetric" in err.allowed


def test_adjacency_nonzero_diagonal() -> None:
    err = _raises("graph.adjacency",
                  graph={"adjacency": [[1, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]]})
    assert "diagonal" in err.allowed


def test_adjacency_disconnected() -> None:
    err = _raises("graph.adjacency",
                  graph={"adjacency": [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]]})
    assert "connected" in err.allowed


@pytest.mark.parametrize("bad", [2, 0.5, -1])
def test_adjacency_not_zero_one(bad: float) -> None:
    adj = [row[:] for row in RING4]
    adj[0][1] = adj[1][0] = bad
    err = _raises("graph.adjacency", graph={"adjacency": adj})
    assert "{0, 1}" in err.allowed


def test_no_informed_vehicle() -> None:
    err = _raises("graph.leader_access", graph={"leader_access": [0, 0, 0, 0]})
    assert "Assumption 3" in err.allowed
    _raises("graph.leader_access", graph={"leader_access": [0, 1, 0]})  # wrong length
    _raises("graph.leader_access", graph={"leader_access": [0, 2, 0, 0]})  # not a flag
    _raises("graph.leader_access", graph={"leader_access": "some"})  # unknown preset


def test_unknown_graph_preset() -> None:
    _raises("graph.adjacency", graph={"adjacency": "hypercube"})
    _raises("graph.adjacency", n_vehicles=5, graph={"adjacency": "paper"})


# --------------------------------------------------------------------------------------------
# offsets, initial state, numbers
# --------------------------------------------------------------------------------------------
def test_wrong_number_of_offsets() -> None:
    _raises("formation.offsets", formation={"offsets": [[0, 0, 0], [1, 0, 0], [0, 1, 0]]})
    _raises("formation.offsets", formation={"offsets": [[0, 0, 0, 0]] * 4})  # 4 columns
    _raises("formation.offsets", formation={"offsets": "hexagon"})


def test_wrong_number_of_initial_positions() -> None:
    three = [[-10.0, 10.0, 0.0, 0.0, 0.0], [0.0, -10.0, 0.0, 0.0, 0.0], [0.0, 0.0, -10.0, 0.0, 0.0]]
    _raises("initial.positions", config="paper_3d", initial={"positions": three})
    short_rows = [row[:3] for row in load_config("paper_3d").initial.positions]
    _raises("initial.positions", config="paper_3d", initial={"positions": short_rows})
    _raises("initial.positions", config="paper_3d", initial={"positions": "scattered"})
    _raises("initial.velocities", config="paper_3d", initial={"velocities": [[0.0] * 5] * 3})


@pytest.mark.parametrize("dt", [0.0, -0.01, float("inf")])
def test_dt_must_be_positive(dt: float) -> None:
    _raises("dt", dt=dt)


@pytest.mark.parametrize("r_s", [0.6, 0.5, 0.1])
def test_safety_radius_exceeds_twice_collision_radius(r_s: float) -> None:
    err = _raises("safety_radius", collision_radius=0.3, safety_radius=r_s)
    assert "2 r_c" in err.allowed
    load_config("formation_3d", collision_radius=0.3, safety_radius=0.61)  # just above: fine


def test_tau_max_length() -> None:
    _raises("tau_max", tau_max=[1.0, 2.0, 3.0])  # 3-D needs 5
    _raises("tau_max", config="formation_2d", tau_max=[1.0, 2.0, 3.0, 4.0, 5.0])  # 2-D needs 3
    _raises("tau_max", tau_max=[1.0, 2.0, 3.0, 4.0, 0.0])  # positive
    assert load_config("formation_2d", tau_max=[1.0, 2.0, 3.0]).tau_max == (1.0, 2.0, 3.0)


def test_other_numeric_fields() -> None:
    _raises("dim", dim=4)
    _raises("n_vehicles", n_vehicles=0)
    _raises("max_cycles", max_cycles=0)
    _raises("collision_radius", collision_radius=-0.3)
    _raises("reward.collision", reward={"collision": -1.0})
    _raises("observation.max_neighbors", observation={"max_neighbors": 4})  # N - 1 = 3
    _raises("disturbance[0].tau_c", disturbance=[{"kind": "gauss_markov", "tau_c": 0.0}])
    _raises("disturbance[0].sigma", disturbance=[{"kind": "gauss_markov", "sigma": -0.1}])
    _raises("disturbance[0].periods", disturbance=[{"kind": "waves", "periods": []}])


# --------------------------------------------------------------------------------------------
# strict keys and types
# --------------------------------------------------------------------------------------------
def test_unknown_top_level_key() -> None:
    err = _raises("max_cycle", max_cycle=10)
    assert "max_cycles" in err.allowed  # the known keys are listed


def test_unknown_nested_key() -> None:
    _raises("initial.nosie", initial={"nosie": 0.1})
    _raises("reward.formaton", reward={"formaton": 1.0})
    _raises("graph.adjacencies", graph={"adjacencies": "ring"})


def test_unknown_key_in_a_yaml_file(tmp_path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("dim: 3\nn_vehicles: 4\nsafety_radius: 0.8\ncolision_radius: 0.3\n")
    with pytest.raises(ConfigError, match="colision_radius"):
        load_config(str(path))
    with pytest.raises(ConfigError, match="no_such_config"):
        load_config("no_such_config")


def test_wrong_types() -> None:
    _raises("dt", dt="fast")
    _raises("n_vehicles", n_vehicles=4.5)
    _raises("terminate_on_collision", terminate_on_collision="yes")


def test_wrong_leader_kind() -> None:
    err = _raises("leader.kind", leader={"kind": "spiral"})
    assert "helix" in err.allowed
    _raises("leader.kind", leader={"radius": 3.0})  # kind missing


def test_wrong_disturbance_kind() -> None:
    err = _raises("disturbance[0].kind", disturbance=[{"kind": "tsunami"}])
    assert "gauss_markov" in err.allowed
    _raises("disturbance[1].kind", disturbance=[{"kind": "paper"}, {"kind": "tides"}])


def test_key_not_used_by_the_kind() -> None:
    _raises("disturbance[0].tau_c", disturbance=[{"kind": "paper", "tau_c": 1.0}])
    _raises("disturbance[0].sigma", disturbance=[{"kind": "waves", "sigma": 0.1}])
    _raises("leader.radius", leader={"kind": "line", "radius": 5.0})
    _raises("leader.climb", leader={"kind": "circle", "climb": 0.1})


def test_leader_parameters() -> None:
    _raises("leader.radius", leader={"kind": "helix", "radius": 0.0})
    _raises("leader.center", leader={"kind": "circle", "center": [0.0, 0.0]})
    _raises("leader.period", leader={"kind": "lawnmower", "period": -1.0})


# --------------------------------------------------------------------------------------------
# presets
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,n", list(itertools.product(
    [g for g in GRAPH_PRESETS if g != "paper"], [2, 3, 4, 5, 8, 13])))
def test_graph_presets_are_connected_and_undirected(name: str, n: int) -> None:
    a = formation.graph_preset(name, n, radius=0.6, seed=n)
    assert a.shape == (n, n)
    assert np.isin(a, (0.0, 1.0)).all()
    np.testing.assert_array_equal(a, a.T)
    np.testing.assert_array_equal(np.diag(a), 0.0)
    assert formation.is_connected(a)
    # and the config built on it validates
    cfg = load_config("formation_3d", n_vehicles=n, graph={"adjacency": name, "seed": n})
    np.testing.assert_array_equal(formation.build(cfg).adjacency, a)


def test_graph_preset_shapes() -> None:
    n = 6
    assert formation.graph_preset("complete", n).sum() == n * (n - 1)
    assert formation.graph_preset("ring", n).sum(axis=1).tolist() == [2] * n
    assert formation.graph_preset("line", n).sum() == 2 * (n - 1)
    star = formation.graph_preset("star", n)
    assert star[0].sum() == n - 1 and star[1:].sum(axis=1).tolist() == [1] * (n - 1)
    np.testing.assert_array_equal(formation.graph_preset("paper", 4), formation.PAPER_ADJACENCY)
    # random geometric: reproducible from the seed, different across seeds
    a1 = formation.graph_preset("random_geometric", 10, 0.5, seed=1)
    np.testing.assert_array_equal(a1, formation.graph_preset("random_geometric", 10, 0.5, seed=1))
    others = [formation.graph_preset("random_geometric", 10, 0.5, seed=s) for s in range(2, 6)]
    assert any(not np.array_equal(a1, a) for a in others)
    with pytest.raises(ConfigError, match="graph.radius"):
        formation.graph_preset("random_geometric", 30, radius=0.01, seed=0)


def test_laplacian() -> None:
    a = formation.PAPER_ADJACENCY
    lap = formation.laplacian(a)
    np.testing.assert_array_equal(lap.sum(axis=1), 0.0)
    np.testing.assert_array_equal(np.diag(lap), a.sum(axis=1))
    assert formation.build(load_config("paper_3d")).laplacian.tolist() == lap.tolist()


@pytest.mark.parametrize("name,n", list(itertools.product(OFFSET_PRESETS, [1, 2, 3, 4, 7, 9])))
def test_offset_presets_have_n_distinct_rows(name: str, n: int) -> None:
    off = formation.offset_preset(name, n)
    assert off.shape == (n, 2) and np.isfinite(off).all()
    if n > 1:
        d = np.linalg.norm(off[:, None] - off[None], axis=-1) + np.eye(n)
        assert d.min() > 0.5  # distinct slots, unit scale
    for config, d_dof in (("formation_3d", 5), ("formation_2d", 3)):
        cfg = load_config(config, n_vehicles=n, graph={"adjacency": "complete"},
                          formation={"offsets": name, "scale": 2.5})
        eps = formation.build(cfg).offsets
        assert eps.shape == (n, d_dof)
        np.testing.assert_allclose(eps[:, :2], 2.5 * off)
        np.testing.assert_array_equal(eps[:, 2:], 0.0)


def test_explicit_offsets_pad_angle_columns() -> None:
    cfg = load_config("paper_3d")
    eps = formation.build(cfg).offsets
    assert eps.shape == (4, 5)
    np.testing.assert_array_equal(eps[:, 3:], 0.0)
    full = load_config("paper_3d", formation={"offsets": [[1, 2, 3, 4, 5]] * 4})
    np.testing.assert_array_equal(formation.build(full).offsets, [[1, 2, 3, 4, 5]] * 4)


# --------------------------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------------------------
def test_override_dt() -> None:
    env = formation_v0.parallel_env("paper_3d", dt=0.005)
    assert env.cfg.dt == 0.005 and env.fleet.dt == 0.005
    env.reset(seed=0)
    env.step({a: np.zeros(5, dtype=np.float32) for a in env.agents})
    assert env.fleet.t[0] == 0.005


def test_override_merges_into_sections() -> None:
    cfg = load_config("paper_3d", initial={"noise": 0.5})
    base = load_config("paper_3d")
    assert cfg.initial.noise == 0.5
    assert cfg.initial.positions == base.initial.positions  # the other keys kept
    cfg = load_config("paper_3d", leader={"kind": "line"})  # a leader is replaced whole
    assert cfg.leader.kind == "line"
    cfg = load_config("paper_3d", disturbance={"kind": "none"})  # one term without a list
    assert [t.kind for t in cfg.disturbance] == ["none"]


def test_fleet_size_override() -> None:
    with pytest.raises(ConfigError) as info:
        formation_v0.parallel_env("paper_3d", n_vehicles=8)
    # one of paper_3d's explicit 4-row arrays is named, with the fleet size it should have
    assert info.value.field in ("initial.positions", "graph.adjacency", "graph.leader_access",
                                "formation.offsets")
    assert "8" in info.value.allowed
    for config in ("formation_3d", "formation_2d"):
        env = formation_v0.parallel_env(config, n_vehicles=8)
        assert env.possible_agents == [f"uuv_{i}" for i in range(8)]
        obs, _ = env.reset(seed=0)
        assert len(obs) == 8


def test_yaml_numbers_and_booleans_resolve_as_in_yaml_1_2() -> None:
    from uuv_marl.yaml_io import parse_yaml

    got = parse_yaml("a: 010\nb: 1e-3\nc: yes\nd: off\ne: true\nf: 0o17\ng: 0x1F\nh: -7\n")
    assert got == {"a": 10, "b": 1e-3, "c": "yes", "d": "off", "e": True, "f": 15, "g": 31,
                   "h": -7}
    with pytest.raises(ConfigError) as err:  # a word where a boolean goes is refused by name
        load_config("paper_3d", observation={"relative_velocity": "yes"})
    assert err.value.field.endswith("relative_velocity")
