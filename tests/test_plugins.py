"""Components are plug-ins: the worked example of docs/ARCHITECTURE.md, run and checked."""

from __future__ import annotations

import importlib.util
import pathlib
import pickle
from dataclasses import dataclass

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.config import ConfigError
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.core.disturbances import Term
from uuv_marl.fleet import Fleet
from uuv_marl.plugins import register_disturbance, register_leader

EXAMPLE = pathlib.Path(__file__).parents[1] / "docs" / "examples" / "ramp_disturbance.py"


def _load_example():
    spec = importlib.util.spec_from_file_location("ramp_disturbance", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    import sys
    sys.modules["ramp_disturbance"] = module  # importable by name: configs must pickle
    spec.loader.exec_module(module)
    return module


RAMP = _load_example()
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
