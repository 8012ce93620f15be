"""The benchmark task registry (uuv_marl.tasks): the built-in tasks, their held-out seeds,
their Gymnasium / PettingZoo ids, user registration and the errors on bad input."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
import pytest

from uuv_marl import tasks
from uuv_marl.baselines.evaluation import EvalSettings, episode_seeds, scenario
from uuv_marl.config import load_config, to_dict
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet
from uuv_marl.tasks import (
    MIN_HELD_OUT_SEED,
    TASKS,
    Task,
    fixed_fields,
    get_task,
    make_task,
    register_task,
    task_ids,
)

BUILTIN = [t.short_id for t in tasks.BUILTIN]


def test_builtin_tasks_are_registered_with_their_scenarios() -> None:
    assert task_ids()[:len(BUILTIN)] == BUILTIN
    assert len(set(BUILTIN)) == len(BUILTIN) >= 9
    for name in BUILTIN:
        t = get_task(name)
        cfg = t.scenario()
        assert cfg.max_cycles == t.horizon
        assert len(t.doc) > 80  # says what makes it hard
        # the randomization: at least init_noise of start noise, the extra current last
        assert cfg.initial.noise >= t.settings.init_noise
        last = to_dict(cfg)["disturbance"][-1]
        assert last["kind"] == "gauss_markov" and last["sigma"] == t.settings.current_sigma
    assert get_task("Fleet16-v0").scenario().n_vehicles == 16
    assert get_task("NonlinearBlueROV2-v0").scenario().plant.kind == "nonlinear_5dof"
    assert np.all(np.asarray(get_task("Saturation-v0").scenario().tau_max) == 1.5)


def test_task_randomization_is_the_evaluations() -> None:
    # the same config eval_baseline.py --episodes builds (one piece: tasks.randomize)
    t = get_task("PaperFormation3D-v0")
    by_eval = scenario(load_config("paper_3d"), EvalSettings(episodes=2))
    assert to_dict(t.scenario()) == to_dict(by_eval)


def test_held_out_seeds_are_the_evaluations_and_disjoint_from_training() -> None:
    for name in BUILTIN:
        t = get_task(name)
        seeds = t.seeds()
        assert seeds == episode_seeds(t.settings) == t.seeds()  # deterministic
        assert len(set(seeds)) == t.episodes
        # training copies are seeded with small integers (uuv_marl.agents.config.EvalSection)
        assert min(seeds) >= MIN_HELD_OUT_SEED


def test_lookup_by_id_short_id_and_latest_name() -> None:
    t = get_task("Saturation-v0")
    assert get_task("uuv_marl/Saturation-v0") is t and get_task("Saturation") is t
    assert t.id == "uuv_marl/Saturation-v0"
    for bad in ("Saturation-v9", "saturation", "Nope", "", "uuv_marl/Saturation-vx"):
        with pytest.raises(ConfigError, match="^task: got"):
            get_task(bad)


def test_make_task_is_a_validated_unregistered_copy() -> None:
    small = make_task("PaperFormation2D", episodes=2, horizon=50, after=0.1)
    assert (small.episodes, small.horizon) == (2, 50)
    assert small.scenario().max_cycles == 50
    assert TASKS["PaperFormation2D-v0"].episodes == 64  # the registered one unchanged
    with pytest.raises(ConfigError, match="task field: got 'epsiodes'"):
        make_task("PaperFormation2D", epsiodes=2)
    with pytest.raises(ConfigError, match="^after: got 5.0"):
        make_task("PaperFormation2D", horizon=50)  # 0.5 s episode, estimation after 5 s


@pytest.mark.parametrize("field, value, match", [
    ("name", "lowercase", "task.name"), ("version", -1, "task.version"),
    ("horizon", 0, "task.horizon"), ("settings", {"episodes": 2}, "task.settings"),
    ("rank", ("speed",), "task.rank"), ("doc", " ", "task.doc"),
    ("overrides", {"max_cycles": 10}, "task.overrides"),
])
def test_bad_task_fields_are_named(field: str, value: object, match: str) -> None:
    kwargs = {"name": "Bad", "version": 0, "config": "paper_2d", "doc": "d", field: value}
    with pytest.raises(ConfigError, match=f"^{match}: got"):
        Task(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("field, value", [("episodes", 0), ("seed", -1),
                                          ("init_noise", float("nan")), ("band", 0.0)])
def test_bad_settings_are_named(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"^{field}: got"):
        make_task("PaperFormation2D", **{field: value})


def test_bad_override_is_refused_at_registration() -> None:
    with pytest.raises(ConfigError, match="tau_max"):
        register_task(Task("BadOverride", 0, "paper_2d", doc="d", overrides={"tau_max": -1.0}))
    assert "BadOverride-v0" not in TASKS


@pytest.fixture
def user_task() -> Iterator[Task]:
    t = Task("UserRing8", 0, "formation_2d", doc="8 vehicles on a ring, a user's task",
             overrides={"n_vehicles": 8}, horizon=200,
             settings=EvalSettings(episodes=4, seed=77, after=1.0))
    yield t
    TASKS.pop(t.short_id, None)
    gymnasium.registry.pop(t.id, None)
    pettingzoo.parallel_registry.pop(t.id, None)
    pettingzoo.aec_registry.pop(t.id, None)


def test_user_registration_and_version_guard(user_task: Task) -> None:
    assert register_task(user_task) is user_task
    assert register_task(Task(**{**user_task.__dict__})) is user_task  # equal: a no-op
    assert get_task("UserRing8") is user_task
    env = gymnasium.make(user_task.id)
    assert env.unwrapped.cfg.n_vehicles == 8
    with pytest.raises(ValueError, match="bump its version"):
        register_task(make_task(user_task, episodes=5))
    with pytest.raises(TypeError):
        register_task("UserRing8")  # type: ignore[arg-type]


@pytest.mark.parametrize("name", BUILTIN)
def test_ids_build_each_tasks_scenario(name: str) -> None:
    t = get_task(name)
    want = to_dict(t.scenario())
    gym_env = gymnasium.make(t.id)
    assert to_dict(gym_env.unwrapped.cfg) == want
    gym_env.close()
    par = pettingzoo.make("parallel", t.id)
    assert to_dict(par.cfg) == want
    aec = pettingzoo.make("aec", t.id)
    assert to_dict(aec.unwrapped.cfg) == want
    # overrides on top of the task's, as for Formation-v0
    assert pettingzoo.make("parallel", t.id, dt=0.02).cfg.dt == 0.02


def test_reset_with_a_held_out_seed_replays_that_episode() -> None:
    t = get_task("ChallengeCurrent-v0")
    batch = Fleet(t.scenario(), 3)
    batch.reset(seed=t.seeds()[:3])
    env = pettingzoo.make("parallel", t.id)
    env.reset(seed=t.seeds()[2])
    assert np.array_equal(env.fleet.p[0], batch.p[2])
    gym_env = gymnasium.make(t.id)
    obs, _ = gym_env.reset(seed=t.seeds()[2])
    assert np.array_equal(gym_env.unwrapped._par.fleet.p[0], batch.p[2])


@pytest.mark.parametrize("make", [
    lambda id_, **kw: gymnasium.make(id_, **kw),
    lambda id_, **kw: pettingzoo.make("parallel", id_, **kw),
    lambda id_, **kw: pettingzoo.make("aec", id_, **kw),
])
def test_an_id_refuses_another_tasks_name_and_the_fields_its_task_fixes(make: Any) -> None:
    sat = get_task("Saturation-v0")
    with pytest.raises(ConfigError, match=r"task: got 'Fleet16-v0'; allowed: Saturation-v0, "
                                          r"the task the id uuv_marl/Saturation-v0 names"):
        make(sat.id, task="Fleet16-v0")
    for key, value in (("tau_max", 10.0), ("max_cycles", 5), ("disturbance", [])):
        with pytest.raises(ConfigError, match=rf"^{key}: got .*no override under "
                                              r"uuv_marl/Saturation-v0: the task fixes"):
            make(sat.id, **{key: value})
    with pytest.raises(ConfigError, match=r"^initial.noise: got .*uuv_marl/Saturation-v0"):
        make(sat.id, initial={"noise": 0.0})
    fleet = get_task("Fleet16-v0")
    for key in ("n_vehicles", "formation"):
        with pytest.raises(ConfigError, match=rf"^{key}: .*under uuv_marl/Fleet16-v0"):
            make(fleet.id, **{key: fleet.overrides[key]})
    assert make(sat.id, dt=0.02).unwrapped.cfg.dt == 0.02  # what the task leaves open


def test_fixed_fields_list_the_tasks_own_settings() -> None:
    assert fixed_fields(get_task("Saturation-v0")) == ("max_cycles", "tau_max", "initial.noise",
                                                       "disturbance")


def test_heterogeneous_fleet_v1_sizes_the_sensing_range_to_the_filters_braking() -> None:
    """v1 is v0 (same scenario, same held-out episodes) but for the slots' sensing range,
    which lets a pair of the weak kind enter closing faster than the law's fastest entry on
    these episodes (2.65 m/s, docs/results/filter_audit) and still stop; v0's r_s does not."""
    from uuv_marl.baselines.filter_audit import entry_speed
    from uuv_marl.baselines.safety import safety_params

    v0, v1 = get_task("HeterogeneousFleet-v0"), get_task("HeterogeneousFleet-v1")
    assert get_task("HeterogeneousFleet") is v1  # the latest version
    old, new = to_dict(v0.scenario()), to_dict(v1.scenario())
    assert old["observation"].pop("sensing_radius") is None
    assert new["observation"].pop("sensing_radius") == 3.0
    assert old == new and v0.seeds() == v1.seeds() and v0.horizon == v1.horizon
    cfg = v1.scenario()
    params = safety_params(cfg.controller.get("safety"))
    r_s = cfg.safety_radius
    assert entry_speed(params, cfg, r_s) < 1.0 < 2.7 < entry_speed(params, cfg, 3.0)
