"""A new component is one file plus one registry line (docs/ARCHITECTURE.md, "Where a new
component goes"): a disturbance, a plant, an observer and a task, each written in one place
here and registered with one line through the route the built-ins take, then loaded from a
config and run. And the layering that makes it so: each built-in's schema lives with its
code, and the core and the ground-floor modules do not import :mod:`uuv_marl.config`."""

from __future__ import annotations

import ast
import dataclasses
import math
import pathlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
import pytest

from uuv_marl import config, ranges, schema, tasks
from uuv_marl.baselines import observers
from uuv_marl.core import Sim, backend, disturbances, initial_keys, leaders, namespace, plants
from uuv_marl.errors import ConfigError, require

ROOT = pathlib.Path(__file__).parents[1]


@pytest.fixture
def registries() -> Iterator[None]:
    """Every registry a registration writes, restored afterwards (kinds listed in error
    messages must not depend on the test order)."""
    tables: list[Any] = [disturbances.DISTURBANCE_KINDS, disturbances.TERMS,
                         plants.PLANT_KINDS, plants.PLANTS, ranges.RANGES, observers.OBSERVERS,
                         observers.VARIANTS, tasks.TASKS, gymnasium.registry,
                         pettingzoo.parallel_registry, pettingzoo.aec_registry]
    saved = [dict(t) for t in tables]
    states = list(observers.STATE_CLASSES)
    yield
    for table, old in zip(tables, saved, strict=True):
        table.clear()
        table.update(old)
    observers.STATE_CLASSES[:] = states


# ------------------------------------------------------------------ a disturbance: one file
@dataclass(frozen=True)
class AxisPush:
    """ω = ``push`` on channel ``axis`` only, the same for every vehicle."""

    kind: str = "axis_push"
    axis: int = 0
    push: float = 0.1  # m/s^2

    def validate(self, cfg: config.Config, path: str) -> None:  # its own checks, ranges too
        require(0 <= self.axis < cfg.n_dof, f"{path}.axis", self.axis,
                f"a channel in [0, {cfg.n_dof - 1}]")
        ranges.in_range(self.push, f"{path}.push")


class AxisPushTerm(disturbances.Term):
    def value(self, xp: Any, state: Any, t: Any) -> Any:
        onehot = np.zeros((1, self.d, 1))
        onehot[0, self.cfg.axis] = self.cfg.push
        return backend.asarray(xp, onehot, t.dtype) + 0.0 * t


def test_a_new_disturbance_is_one_file_and_one_line(registries: None) -> None:
    # the one line
    disturbances.register_disturbance(AxisPush, AxisPushTerm,
                                      ranges={"push": (-10.0, 10.0, "m/s^2", False)})
    cfg = config.load_config("formation_3d", n_vehicles=3, initial={"spread": 0.0},
                             disturbance=[{"kind": "axis_push", "axis": 2, "push": 0.5}])
    xp = namespace("numpy")
    sim = Sim(cfg, xp)
    state = sim.init(initial_keys(np.random.SeedSequence(0).spawn(2)))
    for _ in range(100):
        state = sim.step(state, np.zeros((3, 5, 2)))
    want = np.zeros((3, 5, 2))
    want[:, 2] = 0.5 * 100 * cfg.dt  # from rest: v = push t on the pushed channel only
    np.testing.assert_allclose(state.v, want, rtol=1e-12, atol=1e-15)
    # its own checks and its range, with the loader's messages
    with pytest.raises(ConfigError) as err:
        config.load_config("paper_2d", disturbance=[{"kind": "axis_push", "axis": 4}])
    assert (err.value.field, err.value.allowed) == ("disturbance[0].axis", "a channel in [0, 2]")
    with pytest.raises(ConfigError, match=r"disturbance\[0\]\.push.*\[-10, 10\] m/s\^2"):
        config.load_config("paper_3d", disturbance=[{"kind": "axis_push", "push": 11.0}])
    with pytest.raises(ConfigError, match=r"disturbance\[0\]\.speed"):
        config.load_config("paper_3d", disturbance=[{"kind": "axis_push", "speed": 1.0}])


# ------------------------------------------------------------------ a plant: one file
@dataclass(frozen=True)
class DraggedPlant:
    """The double integrator with linear drag: v̇ = τ + ω − ``drag`` v."""

    kind: str = "dragged"
    drag: float = 0.5  # 1/s


class Dragged(plants.Plant):
    lumped = True

    def step(self, xp: Any, state: Any, tau: Any, dv: Any, dp: Any) -> tuple[Any, ...]:
        g = math.exp(-self.plant.drag * self.dt)  # exact for τ held and ω = 0
        v = tau / self.plant.drag + (state.v - tau / self.plant.drag) * g + dv
        p = state.p + (tau / self.plant.drag) * self.dt \
            + (state.v - tau / self.plant.drag) * (1 - g) / self.plant.drag + dp
        return p, v, state.nu, state.out_of_envelope


def test_a_new_plant_is_one_file_and_one_line(registries: None) -> None:
    plants.register_plant(DraggedPlant, Dragged, ranges={"drag": (0.0, 100.0, "1/s", True)})
    cfg = config.load_config("formation_3d", n_vehicles=2, initial={"spread": 0.0},
                             disturbance=[{"kind": "none"}], plant={"kind": "dragged",
                                                                    "drag": 2.0})
    sim = Sim(cfg, namespace("numpy"))
    state = sim.init(initial_keys(np.random.SeedSequence(1).spawn(3)))
    tau = np.full((2, 5, 3), 1.0)
    for _ in range(300):
        state = sim.step(state, tau)
    t = 300 * cfg.dt  # from rest: v = τ/c (1 − e^(−c t))
    np.testing.assert_allclose(state.v, (1 - math.exp(-2.0 * t)) / 2.0, rtol=1e-12)
    with pytest.raises(ConfigError) as err:
        config.load_config("paper_3d", plant={"kind": "dragged", "drag": 0.0})
    assert err.value.field == "plant.drag"
    with pytest.raises(ConfigError) as err:  # a registered kind joins the list of known ones
        config.load_config("paper_3d", plant={"kind": "draged"})
    assert "dragged" in err.value.allowed


# ------------------------------------------------------------------ an observer: one file
@dataclass(frozen=True)
class DifferenceState:
    v_prev: Any
    w_hat: Any

    @property
    def used(self) -> Any:
        return self.w_hat

    @property
    def reported(self) -> Any:
        return self.w_hat


@dataclass(frozen=True)
class DifferenceParams:
    """ω̂ = (v_k − v_{k−1}) / dt − τ_{k−1}: exact for the double integrator under a constant
    ω (no filtering, ``scale`` times the difference)."""

    scale: float = 1.0

    def __post_init__(self) -> None:
        require(0 < self.scale <= 1, "scale", self.scale, "a number in (0, 1]")

    def check_dt(self, dt: float) -> None:
        require(dt > 0, "dt", dt, "> 0 (s)")

    def init(self, v: Any) -> DifferenceState:
        return DifferenceState(v_prev=v + 0.0, w_hat=v * 0.0)

    def step(self, state: DifferenceState, v: Any, tau_prev: Any, dt: float
             ) -> tuple[DifferenceState, Any, Any]:
        w = self.scale * ((v - state.v_prev) / dt - tau_prev)
        return DifferenceState(v_prev=v + 0.0, w_hat=w), w, w


def test_a_new_observer_is_one_file_and_one_line(registries: None) -> None:
    from uuv_marl.baselines.controllers import FormationController, controller_config
    from uuv_marl.fleet import Fleet

    observers.register_observer("difference", DifferenceParams, DifferenceState)
    push = (0.3, -0.2, 0.1, 0.0, 0.05)
    cfg = config.load_config("paper_3d", disturbance=[{"kind": "constant", "value": list(push)}],
                             controller={"difference": {"scale": 1.0}})
    assert controller_config(cfg).observer("difference") == DifferenceParams(1.0)
    fleet = Fleet(cfg, 2)
    policy = FormationController(cfg, "difference_apf")
    fleet.reset(seed=0)
    policy.reset(2)
    for _ in range(20):
        fleet.step(policy.act(fleet.observe()))
    policy.act(fleet.observe())
    assert policy.estimate is not None
    # exact but for the float32 observation: |v| ~ 10 m/s to 1e-6, divided by dt = 0.01 s
    np.testing.assert_allclose(policy.estimate, np.broadcast_to(push, (2, 4, 5)), atol=1e-3)
    with pytest.raises(ConfigError) as err:
        controller_config(config.load_config("paper_3d", controller={"difference": {"scale": 2}}))
    assert err.value.field == "controller.difference.scale"


# ------------------------------------------------------------------ a task: one Task(...)
def test_a_new_task_is_one_task_and_one_line(registries: None) -> None:
    task = tasks.Task("PushedPair", 0, "formation_2d", doc="two vehicles under a steady push",
                      overrides={"n_vehicles": 2, "disturbance": [{"kind": "constant",
                                                                   "value": 0.2}]},
                      horizon=100, settings=tasks.EvalSettings(episodes=2, seed=91, after=0.5))
    assert tasks.register_task(task) is task  # the one line
    env = pettingzoo.make("parallel", task.id)
    obs, _ = env.reset(seed=task.seeds()[0])
    assert env.cfg.n_vehicles == 2 and len(obs) == 2
    env.step({a: np.zeros(3, dtype=np.float32) for a in env.agents})
    assert tasks.get_task("PushedPair") is task


# ------------------------------------------------------------------ where the schemas live
@pytest.mark.parametrize("module, kinds, core, builtin", [
    (leaders, "LEADER_KINDS", leaders.LEADERS, {"helix", "circle", "line", "lawnmower"}),
    (disturbances, "DISTURBANCE_KINDS", disturbances.TERMS,
     {"paper", "gauss_markov", "waves", "constant", "none"}),
    (plants, "PLANT_KINDS", plants.PLANTS, {"double_integrator", "nonlinear_5dof"}),
])
def test_built_in_kinds_live_with_their_code(module: Any, kinds: str, core: dict[str, Any],
                                             builtin: set[str]) -> None:
    table = getattr(module, kinds)
    assert table is getattr(config, kinds)  # the config module re-exports the registry
    for kind in builtin:  # both halves in the component's module, under one kind
        assert table[kind].__module__ == module.__name__ == core[kind].__module__
        assert schema.kind_of(table[kind]) == kind and dataclasses.is_dataclass(table[kind])


def test_sections_live_with_their_code() -> None:
    from uuv_marl.core import comm, obstacles, sensing

    for module, names in ((comm, ("ChannelConfig", "CommunicationConfig", "GilbertElliottLoss",
                                  "UniformDelay", "LOSS_KINDS", "MAX_DELAY_STEPS")),
                          (sensing, ("SensingConfig", "PositionFixConfig", "MAX_FIX_INTERVAL")),
                          (obstacles, ("ObstaclesConfig", "ObstacleSpec", "RandomObstacles",
                                       "OBSTACLE_KINDS", "PATH_SAMPLES", "MAX_OBSTACLES"))):
        for name in names:  # the config module re-exports the very same objects
            assert getattr(config, name) is getattr(module, name)
    section_rows = {"communication", "sensing", "obstacles", "plant", "leader", "disturbance"}
    assert section_rows <= {k.split(".")[0] for k in ranges.RANGES}


GROUND = ["uuv_marl/ranges.py", "uuv_marl/schema.py", "uuv_marl/yaml_io.py",
          "uuv_marl/memory.py"]
CORE = ["uuv_marl/core/__init__.py", "uuv_marl/core/sim.py", "uuv_marl/core/backend.py",
        "uuv_marl/core/rng.py",
        "uuv_marl/core/leaders.py", "uuv_marl/core/disturbances.py", "uuv_marl/core/plants.py",
        "uuv_marl/core/comm.py", "uuv_marl/core/sensing.py", "uuv_marl/core/obstacles.py",
        "uuv_marl/core/features.py", "uuv_marl/core/rewards.py"]


def _runtime_imports(path: pathlib.Path) -> set[str]:
    """The modules a file imports when it is imported (TYPE_CHECKING blocks and imports
    inside functions excluded)."""
    found: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module == "uuv_marl":
            found.update(f"uuv_marl.{a.name}" for a in node.names)  # its submodules
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
    return found


@pytest.mark.parametrize("path", GROUND + CORE)
def test_the_core_and_the_ground_floor_do_not_import_the_config(path: str) -> None:
    imported = _runtime_imports(ROOT / path)
    assert "uuv_marl.config" not in imported, path
    if path in GROUND:  # the ground floor stands on nothing of the package but itself
        ours = {m for m in imported if m.startswith("uuv_marl")}
        assert ours <= {"uuv_marl.errors", "uuv_marl.ranges", "uuv_marl.schema"}, ours
