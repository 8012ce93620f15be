"""``algorithm.policy: deepsets`` (uuv_marl.agents.set_policy): one policy for any fleet size.

- an MLP config's YAML (a run's config.yaml, a grid cell's digest) has no new key (and an
  MLP iteration is bit for bit what it was: tests/test_jax_trainer.py);
- config errors name the field;
- the numpy forward equals the JAX forward; permuting the slots, or adding empty ones, gives
  the same action;
- model.npz round trip, and a damaged one names its entry;
- a tiny deepsets run trains and saves, and its model, trained with 6 slots, runs on
  Fleet16 (15 slots) and 32 vehicles (31) through the benchmark's builder and
  scripts/eval_fleet_sizes.py, behind the filter too; an MLP model there is skipped.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

jax = pytest.importorskip("jax")

from script_helpers import load_script, one_line_error  # noqa: E402
from tiny_runs import tiny_jax  # noqa: E402

from uuv_marl.agents.config import (  # noqa: E402
    SetArchSection,
    as_dict,
    load_train_config,
    train_config,
    with_overrides,
)
from uuv_marl.agents.evaluate import learner_spaces  # noqa: E402
from uuv_marl.agents.jax_policy import NumpyPolicy, load_policy, save_policy  # noqa: E402
from uuv_marl.agents.jax_ppo import PPOSettings, init_set_params  # noqa: E402
from uuv_marl.agents.jax_train import train_jax  # noqa: E402
from uuv_marl.agents.policy_spec import builder  # noqa: E402
from uuv_marl.agents.set_policy import SetLayout, SetNet  # noqa: E402
from uuv_marl.baselines.benchmark import run_task  # noqa: E402
from uuv_marl.config import read_yaml  # noqa: E402
from uuv_marl.errors import ArtifactError, ConfigError  # noqa: E402
from uuv_marl.obs import ObsLayout  # noqa: E402
from uuv_marl.tasks import get_task, shortened  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MLP_CONFIG = ROOT / "configs" / "residual_ppo_jax.yaml"
SETS_CONFIG = ROOT / "configs" / "residual_deepsets.yaml"
def test_an_mlp_config_writes_no_deepsets_key() -> None:
    for name in ("residual_ppo_jax", "mappo_challenge"):
        data = as_dict(load_train_config(name))
        assert not {"policy", "set_arch"} & set(data["algorithm"]), name
    cfg = load_train_config(SETS_CONFIG)
    data = as_dict(cfg)
    assert data["algorithm"]["policy"] == "deepsets"
    assert data["algorithm"]["set_arch"] == {"phi": [64], "rho": [64, 64], "pool": "mean"}
    assert train_config(data) == cfg


def test_initial_weights_have_the_shapes_of_the_network() -> None:
    net = _net("mean_sum")[0]
    for central in (False, True):
        s = PPOSettings.of({}, (9,), -1.0, True, "central" if central else "local",
                           "deepsets", net.arch)
        shape = (40, 8) if central else None
        params = jax.eval_shape(lambda key, s=s, shape=shape: init_set_params(
            key, net, 5, s, shape), jax.random.PRNGKey(0))  # shapes only: nothing compiled
        want = _net("mean_sum", central)[1]
        assert {k: (v.shape, v.dtype) for k, v in params.items()} == \
            {k: (v.shape, np.float32) for k, v in want.items()}


@pytest.mark.parametrize(("config", "algorithm", "field"), [
    (SETS_CONFIG, {"policy": "transformer"}, "algorithm.policy"),
    (SETS_CONFIG, {"set_arch": {"phi": []}}, "algorithm.set_arch.phi"),
    (SETS_CONFIG, {"set_arch": {"rho": [64, 0]}}, "algorithm.set_arch.rho"),
    (SETS_CONFIG, {"set_arch": {"phi": [5000]}}, "algorithm.set_arch.phi"),
    (SETS_CONFIG, {"set_arch": {"pool": "max"}}, "algorithm.set_arch.pool"),
    (SETS_CONFIG, {"set_arch": {"psi": [8]}}, "config.algorithm.set_arch.psi"),
    (MLP_CONFIG, {"set_arch": {"phi": [8]}}, "algorithm.set_arch"),
    (ROOT / "configs" / "residual_ppo.yaml", {"policy": "deepsets"}, "algorithm.policy"),
])
def test_config_errors_name_the_field(config: Path, algorithm: dict, field: str) -> None:
    data = read_yaml(config)  # not validated first: SB3 stays unimported
    data["algorithm"] = {**data["algorithm"], **algorithm}
    if "set_arch" in data["algorithm"] and "set_arch" in algorithm:
        data["algorithm"]["set_arch"] = {**read_yaml(SETS_CONFIG)["algorithm"]["set_arch"],
                                         **algorithm["set_arch"]}
    with pytest.raises(ConfigError) as info:
        train_config(data)
    assert info.value.field == field
    if field == "algorithm.policy":
        assert "mlp" in info.value.allowed


# ------------------------------------------------------------------------------- the network
LAYOUT = SetLayout.of(ObsLayout(5, 3, 6), ObsLayout(5, 3, 6).size + 10)  # the config's


def _net(pool: str = "mean", central: bool = False) -> tuple[SetNet, dict[str, np.ndarray]]:
    """A network of :data:`LAYOUT` (random weights of unit gain: outputs far from 0; with
    ``central`` the central critic's MLP instead of the local critic)."""
    net = SetNet(LAYOUT, SetArchSection((8, 6), (7,), pool))
    rng = np.random.default_rng(3)
    layers = {**net.sizes("pi", 5), **({"vf": (40, 9, 8)} if central else net.sizes("vf", 1))}
    params = {"log_std": np.full(5, -1.0, np.float32)}
    for name, sizes in layers.items():
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            params[f"{name}{i}_w"] = (rng.normal(size=(a, b)) / a ** 0.5).astype(np.float32)
            params[f"{name}{i}_b"] = rng.normal(size=b).astype(np.float32) * 0.1
    return net, params


def _observations(rows: int, k: int, seed: int = 0) -> np.ndarray:
    """Learner observations with K = ``k`` slots, about half of them valid, the invalid ones
    zero (as the env writes them)."""
    rng = np.random.default_rng(seed)
    lay = LAYOUT
    slots = rng.normal(size=(rows, k, lay.slot))
    flags = rng.integers(0, 2, size=(rows, k, len(lay.flags)))
    slots[..., list(lay.flags)] = flags
    slots *= flags.max(axis=-1, keepdims=True)
    head, tail = rng.normal(size=(rows, lay.head)), rng.normal(size=(rows, lay.tail))
    return np.concatenate([head, slots.reshape(rows, -1), tail], axis=1).astype(np.float32)


@pytest.mark.parametrize("pool", ["mean", "mean_sum"])
def test_the_numpy_forward_is_the_jax_forward(pool: str) -> None:
    net, params = _net(pool)
    x = _observations(64, 6)
    jparams = {k: jax.numpy.asarray(v) for k, v in params.items()}
    for name in ("pi", "vf"):
        got = net.apply(np, params, name, x)
        want = np.asarray(jax.jit(lambda p, v, n=name: net.apply(jax.numpy, p, n, v))(
            jparams, jax.numpy.asarray(x)))
        assert got.dtype == np.float32 and got.shape == (64, 5 if name == "pi" else 1)
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=1e-5)
        assert np.abs(got).max() > 0.1  # outputs far from zero: the comparison means something


def test_permuted_or_padded_slots_give_the_same_action() -> None:
    net, params = _net("mean_sum")
    policy = NumpyPolicy(params, -np.ones(LAYOUT.head + 6 * LAYOUT.slot + LAYOUT.tail),
                         np.ones(LAYOUT.head + 6 * LAYOUT.slot + LAYOUT.tail), 0, net)
    x = _observations(32, 6, seed=1)
    action, _ = policy.predict(x)
    assert 0.05 < np.abs(action).max() and np.abs(action).min() < 1  # not all saturated
    lay, rng = LAYOUT, np.random.default_rng(2)
    slots = x[:, lay.head:lay.head + 6 * lay.slot].reshape(32, 6, lay.slot)
    own = (x[:, :lay.head], x[:, lay.head + 6 * lay.slot:])

    def rows(s: np.ndarray) -> np.ndarray:
        return np.concatenate([own[0], s.reshape(32, -1), own[1]], axis=1)

    permuted = rows(slots[:, rng.permutation(6)])
    padded = rows(np.concatenate([slots, np.zeros((32, 5, lay.slot), np.float32)], axis=1))
    for other in (permuted, padded):
        np.testing.assert_allclose(policy.predict(other)[0], action, atol=1e-6)
    valid = slots[..., list(lay.flags)].max(axis=-1) > 0
    r = int(np.flatnonzero((valid.sum(axis=1) > 0) & (valid.sum(axis=1) < 6))[0])
    # a row's valid slots alone: fewer slots, the same action
    kept = np.concatenate([own[0][r], slots[r][valid[r]].ravel(), own[1][r]])[None]
    np.testing.assert_allclose(policy.predict(kept)[0], action[r:r + 1], atol=1e-6)
    # the spaces: the slot bounds repeated for any K
    assert policy.space_for(lay.head + 31 * lay.slot + lay.tail).shape == (
        lay.head + 31 * lay.slot + lay.tail,)
    assert policy.space_for(7).shape == policy.observation_space.shape  # no K gives 7


# ------------------------------------------------------------------------------- model files
@pytest.mark.parametrize("critic", ["local", "central"])
def test_a_saved_deepsets_policy_loads_and_acts_the_same(tmp_path: Path, critic: str) -> None:
    net, params = _net("mean", central=critic == "central")
    f = LAYOUT.head + 6 * LAYOUT.slot + LAYOUT.tail
    save_policy(tmp_path / "m.npz", params, -np.ones(f), np.ones(f), 80, (9,), net, critic)
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["policy"] == "deepsets" and meta["critic"] == critic
    assert meta["set_layout"] == {"head": 26, "slot": 15, "tail": 10, "flags": [0, 11]}
    policy = load_policy(tmp_path / "m.npz")
    assert policy.net == net and policy.num_timesteps == 80
    x = _observations(8, 3)  # another K than the saved bounds' 6
    np.testing.assert_array_equal(policy.predict(x)[0],
                                  np.clip(net.apply(np, params, "pi", x), -1, 1))


@pytest.mark.parametrize(("change", "entry"), [
    ({"width": 125}, "space_low"),
    ({"policy": "transformer"}, "policy"),
    ({"critic": "global"}, "critic"),
    ({"set_arch": {"phi": [], "rho": [7], "pool": "mean"}}, "set_arch.phi"),
    ({"set_arch": {"phi": [8, 6], "rho": [7], "pool": "max"}}, "set_arch.pool"),
    ({"set_layout": {"head": 26, "slot": 15, "tail": 10, "flags": [15]}}, "set_layout.flags"),
    ({"set_layout": {"head": 26, "slot": 15, "tail": 10, "flags": [[0]]}}, "set_layout.flags"),
    ({"set_layout": {"head": -1, "slot": 15, "tail": 10, "flags": [0]}}, "set_layout.head"),
    ({"set_layout": {"head": 26, "slot": 14, "tail": 10, "flags": [0]}}, "phi_pi0_w"),
    ({"set_layout": {"head": 28, "slot": 15, "tail": 9, "flags": [0]}}, "rho_pi0_w"),
])
def test_a_damaged_deepsets_model_names_the_entry(tmp_path: Path, change: dict,
                                                  entry: str) -> None:
    net, params = _net()
    f = change.pop("width", LAYOUT.head + 6 * LAYOUT.slot + LAYOUT.tail)
    save_policy(tmp_path / "m.npz", params, -np.ones(f), np.ones(f), 0, (9,), net)
    meta = json.loads((tmp_path / "m.json").read_text())
    (tmp_path / "m.json").write_text(json.dumps({**meta, **change}))
    with pytest.raises(ArtifactError, match=f": {re.escape(entry)}: got"):
        load_policy(tmp_path / "m.npz")


# ------------------------------------------------------------------------------- the whole path
@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny deepsets run (one iteration of 2 copies of 8 vehicles, 6 slots)."""
    run_dir = tmp_path_factory.mktemp("deepsets") / "run"
    cfg = load_train_config(SETS_CONFIG)
    env = {"config": "formation_3d", "overrides": dict(cfg.env.overrides, max_cycles=40)}
    cfg = tiny_jax(cfg, run_dir, 80, env, copies=2, n_steps=5, batch_size=40, every=80,
                   episodes=2, after=0.1, set_arch={"phi": [8], "rho": [8], "pool": "mean"})
    train_jax(with_overrides(cfg, residual={"action_repeat": 4}))
    return run_dir / "model.npz"


def test_a_deepsets_run_saves_a_policy_for_any_number_of_slots(trained: Path) -> None:
    policy = load_policy(trained)
    assert policy.any_slots and policy.net is not None
    assert policy.net.layout == LAYOUT and policy.observation_space.shape == (126,)
    assert load_train_config(trained.parent / "config.yaml").algorithm.policy == "deepsets"
    rows = (trained.parent / "eval.csv").read_text().splitlines()
    assert len(rows) == 2  # the header and the evaluation at 80 timesteps


def test_the_model_runs_on_fleets_of_other_sizes(trained: Path, tmp_path: Path) -> None:
    task = shortened(get_task("Fleet16-v0"), episodes=2, horizon=10)
    for spec in (str(trained), f"{trained}+cbf"):
        row = run_task(task, builder(spec))
        assert "skipped" not in row and np.isfinite(row["mean_formation_error"]), spec
    # eval_residual on another fleet: 12 vehicles, 9 slots, behind the filter too
    out = tmp_path / "eval.json"
    assert load_script("eval_residual").main([
        "--model", str(trained), "--set", "env.overrides.n_vehicles=12", "--set",
        "env.overrides.observation={max_neighbors: 9}", "--episodes", "32", "--safety-filter",
        "--json", str(out)]) == 0
    summary = json.loads(out.read_text())[str(trained)]
    assert {"baseline", "residual", "baseline+cbf", "residual+cbf"} <= set(summary)
    script = load_script("eval_fleet_sizes")
    out = tmp_path / "sizes.json"
    assert script.main(["--model", str(trained), "--sizes", "16", "32", "--episodes", "2",
                        "--horizon", "10", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["law"] == "smdo_apf" and sorted(doc["results"]) == ["N=16", "N=32"]
    assert doc["fleets"]["N=32"]["overrides"]["n_vehicles"] == 32
    assert doc["fleets"]["N=32"]["overrides"]["graph"]["radius"] == pytest.approx(0.6 / 2**0.5)
    for rows in doc["results"].values():
        assert sorted(rows) == ["law", "law+cbf", "model", "model+cbf"]
        assert all("skipped" not in r for r in rows.values())


def test_an_mlp_model_is_skipped_on_another_fleet_size(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    cfg = with_overrides(load_train_config(SETS_CONFIG), algorithm={"policy": "mlp",
                                                                    "set_arch": {}})
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(as_dict(cfg)))
    f = LAYOUT.head + 6 * LAYOUT.slot + LAYOUT.tail
    rng = np.random.default_rng(0)
    params = {"pi0_w": rng.normal(size=(f, 4)), "pi0_b": np.zeros(4), "pi1_w": np.zeros((4, 5)),
              "pi1_b": np.zeros(5), "vf0_w": np.zeros((f, 4)), "vf0_b": np.zeros(4),
              "vf1_w": np.zeros((4, 1)), "vf1_b": np.zeros(1), "log_std": np.zeros(5)}
    space = learner_spaces(cfg, cfg.run_scenario())[0]
    save_policy(tmp_path / "model.npz", params, space.low, space.high, 0, (4,))
    row = run_task(shortened(get_task("Fleet16-v0"), episodes=2, horizon=10),
                   builder(str(tmp_path / "model.npz")))
    assert "spaces differ" in row["skipped"]
    one_line_error(capsys, load_script("eval_fleet_sizes").main,
                   ["--model", str(tmp_path / "model.zip")], "--model", "model.npz")

