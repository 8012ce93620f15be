"""Components are plug-ins: the worked example of docs/ARCHITECTURE.md, run and checked."""

from __future__ import annotations

import importlib.util
import pathlib
import pickle
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.config import ConfigError
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.core.disturbances import Term
from uuv_marl.fleet import Fleet
from uuv_marl.plugins import load_plugin, register_disturbance, register_leader

EXAMPLE = pathlib.Path(__file__).parents[1] / "docs" / "examples" / "ramp_disturbance.py"


RAMP = load_plugin(str(EXAMPLE))  # importable by name afterwards: configs must pickle
RATE, T = 0.05, 2.0


def _ramp_config(**over):
    return load_config("formation_3d", n_vehicles=3, initial={"spread": 0.0},
                       disturbance=[{"kind": "ramp", "rate": RATE}], **over)


@pytest.mark.parametrize("name", ["numpy", "jax", "torch"])
def test_new_disturbance_is_one_file_and_one_yaml_line(name):
    """With τ = 0 from rest: v(T) = rate T²/2, p(T) - p(0) = rate T³/6 (exact quadrature)."""
    pytest.importorskip(name)
    cfg = _ramp_config(dt=0.01)
    xp = namespace(name)
    with backend.x64(xp):
        sim = Sim(cfg, xp)
        state = sim.init(initial_keys(np.random.SeedSequence(0).spawn(2)))
        p0 = backend.to_numpy(state.p).copy()
        zero = xp.zeros((3, 5, 2), dtype=xp.float64)
        for _ in range(round(T / cfg.dt)):
            state = sim.step(state, zero)
        v, p = backend.to_numpy(state.v), backend.to_numpy(state.p)
    np.testing.assert_allclose(v, RATE * T**2 / 2, rtol=1e-12)
    np.testing.assert_allclose(p - p0, RATE * T**3 / 6, rtol=1e-9, atol=1e-12)


def test_plugin_config_is_strict_validated_and_picklable():
    with pytest.raises(ConfigError, match=r"disturbance\[0\]\.slope"):
        load_config("paper_3d", disturbance=[{"kind": "ramp", "slope": 1.0}])
    with pytest.raises(ConfigError, match=r"disturbance\[0\]\.rate.*\[-100, 100\]"):
        load_config("paper_3d", disturbance=[{"kind": "ramp", "rate": 1e6}])
    fleet = Fleet(_ramp_config(), 2)
    fleet.reset(seed=0)
    fleet.step(np.zeros((2, 3, 5)))
    copy = pickle.loads(pickle.dumps(fleet))
    np.testing.assert_array_equal(copy.observe(), fleet.observe())


def test_registration_refuses_what_it_cannot_check():
    @dataclass(frozen=True)
    class NoRange:
        kind: str = "no_range"
        gain: float = 1.0

    class Impl(Term):
        def value(self, xp, state, t):
            return self.cfg.gain * xp.zeros((1, self.d, t.shape[0]), dtype=t.dtype)

    with pytest.raises(ValueError, match="no documented range for disturbance.gain"):
        register_disturbance(NoRange, Impl)
    with pytest.raises(TypeError, match="subclass"):
        register_disturbance(NoRange, object)

    @dataclass(frozen=True)
    class Clone:  # another class under the example's kind name
        kind: str = "ramp"
        rate: float = 0.0

    with pytest.raises(ValueError, match="already registered"):
        register_disturbance(Clone, Impl)
    with pytest.raises(TypeError, match="dataclass"):
        register_leader(type("Bad", (), {}), lambda c: None)

    @dataclass(frozen=True)
    class NoKind:
        rate: float = 0.0

    with pytest.raises(TypeError, match="kind: str"):
        register_leader(NoKind, lambda c: None)


@dataclass(frozen=True)
class HoverLeader:
    """A leader holding one point (a test plug-in with no time-dependent term)."""

    kind: str = "hover"
    point: tuple[float, ...] = (1.0, 2.0, 3.0)


def _hover_model(cfg):
    from uuv_marl.core.leaders import LeaderModel

    const = np.zeros(15)
    const[:3] = cfg.point
    return LeaderModel(const, ())


register_leader(HoverLeader, _hover_model, ranges={"point": (-1e3, 1e3, "m", False)})


def test_new_leader_kind_runs_on_the_core():
    cfg = load_config("formation_3d", n_vehicles=3, leader={"kind": "hover", "point": [4, 5, 6]})
    fleet = Fleet(cfg, 2)
    fleet.reset(seed=0)
    fleet.step(np.zeros((2, 3, 5)))
    np.testing.assert_array_equal(fleet.leader_p, [[4, 5, 6, 0, 0]] * 2)
    np.testing.assert_array_equal(fleet.leader_v, 0.0)


# ------------------------------------------------------------------ a new observer
ESO = load_plugin(str(EXAMPLE.parent / "eso_observer.py"))


def test_load_plugin_refuses_what_it_cannot_load(tmp_path):
    assert load_plugin(str(EXAMPLE)) is RAMP  # loading twice is loading once
    with pytest.raises(ValueError, match="existing .py file"):
        load_plugin(str(tmp_path / "missing.py"))
    with pytest.raises(ValueError, match="importable module"):
        load_plugin("no_such_module_here")
    clash = tmp_path / "json.py"
    clash.write_text("")
    with pytest.raises(ValueError, match="already taken"):
        load_plugin(str(clash))


def test_new_observer_matches_its_closed_form_error_recursion():
    """Double integrator under a constant ω: the error x - x̂ follows M^k e_0 exactly."""
    dt, c, wo = 0.01, np.array([0.7, -0.3, 1.1]), 15.0
    params = ESO.ESOParams(bandwidth=wo)
    l1, l2 = params.gains(dt)
    m = (np.eye(2) - np.array([[l1], [l2]]) @ np.array([[1.0, 0.0]])) @ np.array([[1, dt],
                                                                                  [0, 1]])
    assert np.allclose(np.linalg.eigvals(m), np.exp(-wo * dt))  # the double pole
    rng = np.random.default_rng(0)
    v = rng.standard_normal((2, 4, 3))
    state = params.init(v)
    for k in range(1, 200):
        tau = rng.uniform(-1, 1, v.shape)
        v = v + dt * (tau + c)  # exact for a constant ω
        state, used, reported = params.step(state, v, tau, dt)
        err = np.linalg.matrix_power(m, k) @ np.array([0.0, 1.0])  # e_0 = (0, c) per channel
        np.testing.assert_allclose(reported, np.broadcast_to(c * (1 - err[1]), v.shape),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(used, reported)


def test_new_observer_is_one_file_and_one_yaml_line():
    from uuv_marl.baselines.controllers import VARIANTS
    from uuv_marl.baselines.evaluation import EvalSettings, evaluate, evaluate_streamed

    assert VARIANTS["eso_apf"] == ("eso", True) and VARIANTS["eso"] == ("eso", False)
    cfg = load_config("paper_3d", max_cycles=600, controller={"eso": {"bandwidth": 20.0}})
    settings = EvalSettings(episodes=2, seed=1, after=2.0)
    ref, _ = evaluate(cfg, ["eso_apf", "smdo_apf", "apf"], settings)
    # it estimates the paper's disturbance (|ω| <= 1), and the law tracks with it as with the
    # SMDO and better than without an observer
    eso, smdo = ref["eso_apf"], ref["smdo_apf"]
    assert np.all(eso["estimation_rms"] < 0.05)
    assert np.all(eso["final_formation_error"] < ref["apf"]["final_formation_error"])
    np.testing.assert_allclose(eso["final_formation_error"], smdo["final_formation_error"],
                               rtol=0.05)
    backends = ["numpy"] + [b for b in ("jax", "torch") if importlib.util.find_spec(b)]
    for name in backends:  # the pure controller path: JAX pytree registration included
        got, _ = evaluate_streamed(cfg, ["eso_apf"], settings, backend=name, traces=False)
        for key in ("iae_formation", "estimation_rms", "min_distance"):
            np.testing.assert_allclose(got["eso_apf"][key], ref["eso_apf"][key], rtol=1e-9)


@pytest.mark.parametrize("section, field", [
    ({"eso": {"bw": 3.0}}, "controller.eso.bw"),
    ({"eso": {"bandwidth": -1.0}}, "controller.eso.bandwidth"),
    ({"eso": 3.0}, "controller.eso"),
    ({"esoo": {}}, "controller.esoo"),
])
def test_new_observer_config_is_strict(section, field):
    from uuv_marl.baselines.controllers import controller_config

    with pytest.raises(ConfigError) as err:
        controller_config(load_config("paper_3d", controller=section))
    assert err.value.field == field


def test_observer_registration_refuses_clashes():
    from uuv_marl.baselines.controllers import register_observer

    with pytest.raises(ValueError, match="already registered"):
        register_observer("smdo", ESO.ESOParams, ESO.ESOState)
    with pytest.raises(ValueError, match="variant 'apf'"):
        register_observer("eso2", ESO.ESOParams, ESO.ESOState, variants={"apf": True})
    with pytest.raises(TypeError, match="needs a method init"):
        register_observer("eso3", int, ESO.ESOState)


# ------------------------------------------------------------------ a new vehicle (plant)
LAG = load_plugin(str(EXAMPLE.parent / "thruster_lag.py"))


@pytest.mark.parametrize("name", ["numpy", "jax", "torch"])
def test_new_plant_is_one_file_and_one_yaml_line(name):
    """From rest under a constant τ, no disturbance: v(t) = τ (t − T (1 − e^(−t/T))) and
    p(t) − p(0) = τ (t²/2 − T t + T² (1 − e^(−t/T))), exact at every step."""
    pytest.importorskip(name)
    lag, dt = 0.3, 0.01
    cfg = load_config("formation_3d", n_vehicles=3, initial={"spread": 0.0}, dt=dt,
                      disturbance=[{"kind": "none"}],
                      plant={"kind": "thruster_lag", "time_constant": lag})
    xp = namespace(name)
    tau = np.array([1.0, -2.0, 0.5, 0.1, 0.0])[None, :, None] * np.ones((3, 1, 2))
    with backend.x64(xp):
        sim = Sim(cfg, xp)
        state = sim.init(initial_keys(np.random.SeedSequence(0).spawn(2)))
        p0 = backend.to_numpy(state.p).copy()
        u = backend.asarray(xp, tau, xp.float64)
        for k in range(1, 151):
            state = sim.step(state, u)
            if k % 50 == 0:
                t, e = k * dt, 1 - np.exp(-k * dt / lag)
                np.testing.assert_allclose(backend.to_numpy(state.v), tau * (t - lag * e),
                                           rtol=1e-10, atol=1e-13)
                np.testing.assert_allclose(backend.to_numpy(state.p) - p0,
                                           tau * (t * t / 2 - lag * t + lag * lag * e),
                                           rtol=1e-9, atol=1e-13)


def test_new_plant_config_is_strict_and_the_law_absorbs_the_lag():
    from uuv_marl.baselines.evaluation import EvalSettings, evaluate

    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", plant={"kind": "thruster_lag", "time_constant": -1.0})
    assert err.value.field == "plant.time_constant"
    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", plant={"kind": "thruster_lag", "model_error": 0.1})
    assert err.value.field == "plant.model_error"  # a 5-DOF key means nothing here
    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", plant={"substeps": 4})  # nor under the double integrator
    assert err.value.field == "plant.substeps"
    cfg = load_config("paper_3d", max_cycles=1000,
                      plant={"kind": "thruster_lag", "time_constant": 0.1})
    scores, _ = evaluate(cfg, ["smdo_apf", "apf"], EvalSettings(episodes=2, seed=0, after=2.0))
    # the SMDO lumps the lag with ω: the law with it tracks better than without an observer
    assert np.all(scores["smdo_apf"]["final_formation_error"]
                  < scores["apf"]["final_formation_error"])
    assert np.all(np.isfinite(scores["smdo_apf"]["estimation_rms"]))


def test_plant_registration_refuses_non_plants():
    with pytest.raises(TypeError, match="subclass of uuv_marl.core.plants.Plant"):
        from uuv_marl.plugins import register_plant
        register_plant(LAG.ThrusterLagPlant, int)


# ------------------------------------------------------------------ graph / offset presets
def test_graph_and_offset_presets_are_plug_ins():
    from uuv_marl.formation import build
    from uuv_marl.plugins import register_graph, register_offsets

    def wheel(n, radius, seed):  # a hub (vehicle 0) linked to a ring of the others
        a = np.zeros((n, n))
        a[0, 1:] = 1.0
        ring = np.arange(1, n)
        a[ring, np.roll(ring, 1)] = 1.0
        return np.maximum(a, a.T)

    register_graph("wheel", wheel)
    register_offsets("column", lambda n: np.stack([-np.arange(n, dtype=float), np.zeros(n)], 1))
    cfg = load_config("formation_2d", n_vehicles=5,
                      graph={"adjacency": "wheel", "leader_access": "first"},
                      formation={"offsets": "column", "scale": 2.0})
    f = build(cfg)
    np.testing.assert_array_equal(f.adjacency, wheel(5, 0.0, 0))
    np.testing.assert_array_equal(f.offsets[:, 0], -2.0 * np.arange(5))
    register_graph("one_way", lambda n, radius, seed: np.triu(np.ones((n, n)), 1))
    with pytest.raises(ConfigError, match="symmetric"):  # a preset is checked like a matrix
        load_config("formation_2d", graph={"adjacency": "one_way"})
    with pytest.raises(ValueError, match="already registered"):
        register_graph("ring", wheel)
    with pytest.raises(ConfigError) as err:
        load_config("formation_2d", formation={"offsets": "spiral"})
    assert err.value.field == "formation.offsets" and "column" in err.value.allowed


@pytest.mark.parametrize("code, raised", [
    ("def broken(:\n", "SyntaxError"),
    ("raise RuntimeError('the plug-in failed')\n", "RuntimeError: the plug-in failed"),
    ("import no_such_dependency_here\n", "ModuleNotFoundError"),
])
def test_a_plugin_that_raises_is_a_config_error_naming_it(tmp_path, code, raised):
    bad = tmp_path / f"bad_plugin_{abs(hash(code))}.py"
    bad.write_text(code)
    with pytest.raises(ConfigError, match=raised) as err:
        load_plugin(str(bad))
    assert err.value.field == "--plugin" and err.value.value == str(bad)
    assert bad.stem not in sys.modules  # a failed import leaves nothing behind


def test_script_plugin_failures_are_one_line_and_exit_2(tmp_path, capsys):
    from uuv_marl.scripts import eval_baseline

    taken = tmp_path / "ramp_again.py"  # registers a disturbance kind that exists already
    taken.write_text(EXAMPLE.read_text())
    for spec in (str(tmp_path / "missing.py"), "no_such_module_here", str(taken)):
        assert eval_baseline.main(["--plugin", spec, "--no-figures"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --plugin: got"), err


def test_memoryless_feedback_is_the_law_clipped_to_the_learners_authority():
    """docs/examples/memoryless_feedback.py: the consensus law (variant none) with the given
    gains, its action clipped to 4 m/s² of tau_max, runnable as a benchmark.py factory."""
    from uuv_marl.agents.policy_spec import builder
    from uuv_marl.baselines.controllers import make_policy
    from uuv_marl.examples import memoryless_feedback as mf
    from uuv_marl.tasks import make_task

    cfg = load_config("paper_3d", max_cycles=40)
    policy = mf.gains_4_4(cfg)
    law = make_policy(load_config(cfg, controller={"gains": {"c1": 4.0, "c2": 4.0}}), "none")
    fleet, alpha = Fleet(cfg, 3), mf.AUTHORITY / 60.0
    fleet.reset(seed=[1, 2, 3])
    policy.reset(3)
    law.reset(3)
    for _ in range(20):
        obs = fleet.observe(np.float64)
        a, raw = policy.act(obs), law.act(obs)
        np.testing.assert_array_equal(a, np.clip(raw, -alpha, alpha))
        fleet.step(a)
    assert np.abs(raw).max() > alpha  # the clip binds on the paper's 20-30 m start
    run_cfg, built = builder("uuv_marl.examples.memoryless_feedback:gains_1_2")(
        make_task("PaperFormation3D", episodes=2, horizon=1000).scenario())
    assert built.alpha == pytest.approx(alpha)  # the factory's Clipped, behind the checks
