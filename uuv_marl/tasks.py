"""Named, versioned benchmark tasks: a scenario, a held-out seed set, a horizon and the metrics
that rank it (the suite behind ``scripts/benchmark.py`` and docs/LEADERBOARD.md).

A :class:`Task` is data: a bundled config name plus overrides (validated through
:func:`uuv_marl.config.load_config` when it is registered), the episode count and horizon
(steps), the randomization every episode gets (Gaussian initial-position noise of
``init_noise`` m and an extra per-vehicle Gauss-Markov current of stationary std
``current_sigma`` m/s², correlation time 10 s: the randomization of ``eval_baseline.py
--episodes``), the held-out seed set (episode ``i`` is seeded with
``held_out_seeds(seed, episodes)[i]``, 32-bit words of ``SeedSequence(seed)``, all >= 2**16:
disjoint from the small integer seeds training copies use,
``uuv_marl.agents.config.EvalSection``), and ``rank``: the leaderboard metrics (:data:`METRICS`)
that order policies on it.

Every registered task also gets Gymnasium and PettingZoo ids (``uuv_marl/<Name>-v<version>``)
that build its scenario, randomization included::

    gymnasium.make("uuv_marl/PaperFormation3D-v0")                 # centralized view
    pettingzoo.make("parallel", "uuv_marl/Fleet16-v0")            # one agent per vehicle
    env.reset(seed=get_task("Fleet16-v0").seeds()[i])              # the suite's episode i

Keyword overrides go on top of the task's scenario (``pettingzoo.make("parallel", id,
dt=0.02)``), except of what the task itself fixes (:func:`fixed_fields`: its horizon, the
keys of its ``overrides``, its randomization) and of ``task=`` another task: those would
build another scenario under the id, and are a ConfigError naming the id and the key.

``register_task(Task(...))`` adds one (a user's task is scored by ``scripts/benchmark.py
--tasks <Name>-v0`` like the built-in ones once the module that registers it is imported,
``--plugin``); ``get_task`` finds one by ``Name-vK``, ``uuv_marl/Name-vK`` or ``Name`` (its
latest version); ``make_task(name, episodes=2, horizon=50)`` is a reduced copy, not
registered (``shortened(task, episodes, horizon)``: the scripts' ``--episodes`` /
``--horizon``); ``task_ids()`` lists them.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uuv_marl.config import Config, load_config, to_dict
from uuv_marl.errors import ConfigError, require

#: leaderboard metric key -> (header, unit, better: "min" | "max"); the columns of
#: ``scripts/benchmark.py``, and what a task's ``rank`` may name
METRICS: dict[str, tuple[str, str, str]] = {
    "mean_formation_error": ("formation error", "m", "min"),
    "settling_time": ("settling (median)", "s", "min"),
    "safety_rate": ("safety rate", "", "max"),
    "events_per_1000": ("collisions / 1k ep.", "", "min"),
    "min_distance_p5": ("d_min p5", "m", "max"),
    "control_effort": ("effort ∫‖τ‖²", "m²/s³", "min"),
    "tv_rate": ("chattering TV(τ)/s", "m/s³", "min"),
    "terminated": ("ended early", "", "min"),
}
#: the obstacle figures (``uuv_marl.metrics.obstacle_summary``), in the rows of a task with
#: obstacles only; a task with obstacles may rank by them
OBSTACLE_METRICS: dict[str, tuple[str, str, str]] = {
    "obstacle_safety_rate": ("obstacle safety rate", "", "max"),
    "obstacle_events_per_1000": ("obstacle hits / 1k ep.", "", "min"),
    "min_obstacle_distance_p5": ("d_obst p5", "m", "max"),
}
#: what a task's ``rank`` may name
RANKABLE: dict[str, tuple[str, str, str]] = METRICS | OBSTACLE_METRICS
#: held-out seeds are at least this: training copies use small integer seeds
MIN_HELD_OUT_SEED = 2**16
_NAME = re.compile(r"[A-Z][A-Za-z0-9]*")
_ID = re.compile(r"(?:uuv_marl/)?([A-Z][A-Za-z0-9]*)(?:-v(\d+))?")


def held_out_seeds(seed: int, episodes: int) -> list[int]:
    """The per-episode seeds of an evaluation: the first ``episodes`` 32-bit words of
    ``SeedSequence(seed)`` (``uuv_marl.baselines.evaluation.episode_seeds``)."""
    state = np.random.SeedSequence(seed).generate_state(episodes)
    return [int(s) for s in state]


def randomize(cfg: Config, init_noise: float, current_sigma: float) -> Config:
    """``cfg`` with Gaussian initial-position noise of at least ``init_noise`` m and, if
    ``current_sigma`` > 0, an extra per-vehicle Gauss-Markov current (stationary std
    ``current_sigma`` m/s², correlation time 10 s) after its disturbance terms."""
    data = to_dict(cfg)
    terms = list(data["disturbance"])
    if current_sigma > 0:
        terms.append({"kind": "gauss_markov", "sigma": current_sigma, "tau_c": 10.0,
                      "per_vehicle": True})
    initial = dict(data["initial"], noise=max(cfg.initial.noise, init_noise))
    return load_config(data, disturbance=terms, initial=initial)


@dataclass(frozen=True)
class EvalSettings:
    """What an evaluation scores and how: ``episodes`` copies seeded with
    :func:`held_out_seeds` of ``seed``, randomized (:func:`randomize`: ``init_noise`` m,
    ``current_sigma`` m/s^2) when there are several (``uuv_marl.baselines.evaluation.scenario``) and
    always in a task.

    band: settling band on the fleet-mean formation error (m); after: start of the
    estimation-error window (s), after the observers' transient.
    """

    episodes: int = 1
    seed: int = 0
    init_noise: float = 1.0
    current_sigma: float = 0.1
    band: float = 1.0
    after: float = 5.0

    def __post_init__(self) -> None:
        require(self.episodes >= 1, "episodes", self.episodes, "an integer >= 1")
        require(self.seed >= 0, "seed", self.seed, "an integer >= 0")
        # finite first: a NaN fails every comparison below, inf would pass them
        for name in ("init_noise", "current_sigma", "band", "after"):
            value = getattr(self, name)
            require(math.isfinite(value), name, value, "a finite number")
        require(self.band > 0, "band", self.band, "> 0 (m)")
        require(self.after >= 0, "after", self.after, ">= 0 (s)")
        require(self.init_noise >= 0, "init_noise", self.init_noise, ">= 0 (m)")
        require(self.current_sigma >= 0, "current_sigma", self.current_sigma, ">= 0 (m/s^2)")


@dataclass(frozen=True)
class Task:
    """One benchmark task (see the module docstring).

    Args:
        name: CamelCase identifier; the id is ``uuv_marl/<name>-v<version>``.
        version: bumped whenever anything that changes the scores changes.
        config: bundled config name or YAML path.
        doc: what the task is and what makes it hard.
        overrides: keyword overrides of ``config`` (:func:`uuv_marl.config.load_config`).
        horizon: episode length in steps (the config's ``max_cycles``).
        settings: the held-out episodes (``episodes``, run as one batch, seeded from
            ``seed``), the randomization (``init_noise`` m, ``current_sigma`` m/s²), the
            settling ``band`` (m) and the estimation window's start ``after`` (s).
        rank: (metric, ...) from :data:`METRICS` (and :data:`OBSTACLE_METRICS` for a task
            with obstacles), compared in order (ties go to the next).
    """

    name: str
    version: int
    config: str
    doc: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    horizon: int = 3000
    settings: EvalSettings = EvalSettings(episodes=32)
    rank: tuple[str, ...] = ("safety_rate", "mean_formation_error")

    def __post_init__(self) -> None:
        require(isinstance(self.name, str) and _NAME.fullmatch(self.name) is not None,
                "task.name", self.name, "a CamelCase identifier ([A-Z][A-Za-z0-9]*)")
        for key, low in (("version", 0), ("horizon", 1)):
            value = getattr(self, key)
            require(isinstance(value, int) and not isinstance(value, bool) and value >= low,
                    f"task.{key}", value, f"an integer >= {low}")
        require(isinstance(self.settings, EvalSettings), "task.settings", self.settings,
                "an EvalSettings")
        require(isinstance(self.doc, str) and self.doc.strip() != "", "task.doc", self.doc,
                "a non-empty description of what makes the task hard")
        require(isinstance(self.overrides, Mapping) and "max_cycles" not in self.overrides,
                "task.overrides", self.overrides,
                "a mapping of config overrides without max_cycles (the horizon sets it)")
        require(isinstance(self.rank, tuple) and len(self.rank) > 0
                and all(m in RANKABLE for m in self.rank), "task.rank", self.rank,
                f"a non-empty tuple of metrics from {sorted(RANKABLE)}")

    @property
    def episodes(self) -> int:
        """The held-out episodes scored (``settings.episodes``)."""
        return self.settings.episodes

    @property
    def id(self) -> str:
        """The versioned id, ``uuv_marl/<name>-v<version>``."""
        return f"uuv_marl/{self.name}-v{self.version}"

    @property
    def short_id(self) -> str:
        """``<name>-v<version>``."""
        return f"{self.name}-v{self.version}"

    def base(self) -> Config:
        """The task's config with its overrides and horizon, before randomization."""
        return load_config(self.config, **{**dict(self.overrides), "max_cycles": self.horizon})

    def scenario(self, **overrides: Any) -> Config:
        """The validated config every episode runs (randomization included); ``overrides``
        on top of the task's."""
        cfg = randomize(self.base(), self.settings.init_noise, self.settings.current_sigma)
        return load_config(cfg, **overrides) if overrides else cfg

    def seeds(self) -> list[int]:
        """The held-out per-episode seeds (episode ``i`` is a single run seeded with
        ``[seeds()[i]]``: ``env.reset(seed=seeds()[i])`` replays it)."""
        return held_out_seeds(self.settings.seed, self.settings.episodes)


#: the registry: short id (``Name-vK``) -> Task
TASKS: dict[str, Task] = {}


def _check(task: Task) -> None:
    """What needs the scenario: it loads, ``after`` lies inside the episode, the held-out
    seeds are large."""
    cfg = task.scenario()
    if not cfg.obstacles.enabled:
        require(not set(task.rank) & set(OBSTACLE_METRICS), "task.rank", task.rank,
                f"metrics from {sorted(METRICS)}: the scenario has no obstacles")
    seconds = task.horizon * cfg.dt
    after = task.settings.after
    require(after < seconds, "after", after, f"a time (s) before the end of the {seconds:g} s "
            "episode")
    low = min(task.seeds())
    require(low >= MIN_HELD_OUT_SEED, "seed", task.settings.seed,
            f"a base seed whose held-out words are all >= {MIN_HELD_OUT_SEED} (this one "
            f"gives {low}, a seed training copies may use)")


def register_task(task: Task) -> Task:
    """Register ``task`` (its scenario is loaded once now: a bad override is a ConfigError
    here) and its Gymnasium / PettingZoo ids. Re-registering an equal task is a no-op; a
    different task under a taken id is a ValueError (bump ``version``)."""
    if not isinstance(task, Task):
        raise TypeError(f"task: got {task!r}; allowed: a uuv_marl.tasks.Task")
    old = TASKS.get(task.short_id)
    if old is not None:
        if old == task:
            return old
        raise ValueError(f"task {task.id!r} is already registered with other settings; "
                         "bump its version")
    _check(task)
    TASKS[task.short_id] = task
    _register_ids(task)
    return task


def _register_ids(task: Task) -> None:
    import gymnasium
    import pettingzoo

    # registered_as: a task= given to make() replaces "task" only, so the entry point can
    # tell that the id and the task it was asked for differ (_id_scenario)
    kwargs = {"task": task.short_id, "registered_as": task.short_id}
    if task.id not in gymnasium.registry:
        gymnasium.register(task.id, entry_point="uuv_marl.tasks:gym_env", kwargs=kwargs)
    for kind, registry, entry in (("parallel", pettingzoo.parallel_registry, "parallel_env"),
                                  ("aec", pettingzoo.aec_registry, "aec_env")):
        if task.id not in registry:
            pettingzoo.register(kind, task.id, f"uuv_marl.tasks:{entry}",
                                kwargs=kwargs)


def task_ids() -> list[str]:
    """The registered tasks' short ids (``Name-vK``), in registration order."""
    return list(TASKS)


def get_task(name: str) -> Task:
    """The registered task ``Name-vK``, ``uuv_marl/Name-vK`` or ``Name`` (latest version);
    ConfigError naming ``task`` otherwise."""
    match = _ID.fullmatch(name) if isinstance(name, str) else None
    if match is not None:
        base, version = match.groups()
        if version is not None and f"{base}-v{int(version)}" in TASKS:
            return TASKS[f"{base}-v{int(version)}"]
        if version is None:
            found = [t for t in TASKS.values() if t.name == base]
            if found:
                return max(found, key=lambda t: t.version)
    raise ConfigError("task", name, f"one of {task_ids()} (or a name without -vK: the "
                      "latest version)")


def make_task(name: str | Task, **changes: Any) -> Task:
    """A copy of a task with ``changes`` of its fields or of its settings' (e.g.
    ``episodes=2, horizon=50, after=0.1`` for a quick run), validated, not registered;
    ConfigError naming an unknown field."""
    task = name if isinstance(name, Task) else get_task(name)
    own = {f.name for f in dataclasses.fields(Task)}
    evaluation = {f.name for f in dataclasses.fields(EvalSettings)}
    for key in changes:
        require(key in own | evaluation, "task field", key, f"one of {sorted(own | evaluation)}")
    mine = {k: v for k, v in changes.items() if k in own}
    theirs = {k: v for k, v in changes.items() if k in evaluation}
    if theirs:
        mine["settings"] = dataclasses.replace(mine.get("settings", task.settings), **theirs)
    out = dataclasses.replace(task, **mine)
    _check(out)
    return out


def shortened(task: Task, episodes: int | None = None, horizon: int | None = None) -> Task:
    """``task`` with another ``episodes`` count or ``horizon`` (steps; the estimation window
    then starts at most half-way through), a quick, non-standard run (:func:`make_task`);
    ``task`` itself when neither is given."""
    if episodes is None and horizon is None:
        return task
    changes: dict[str, Any] = {} if episodes is None else {"episodes": episodes}
    if horizon is not None:
        half = 0.5 * horizon * task.scenario().dt
        changes.update(horizon=horizon, after=min(task.settings.after, half))
    return make_task(task, **changes)


# ---------------------------------------------------------------------- env entry points
def fixed_fields(task: Task) -> tuple[str, ...]:
    """The config fields (dotted) that ``task`` itself sets, which an override under its id
    would contradict: ``max_cycles`` (its horizon), the top-level keys of its ``overrides``,
    and what its randomization sets (``initial.noise``; ``disturbance`` with a current)."""
    fixed = ["max_cycles", *task.overrides]
    if task.settings.init_noise > 0:
        fixed.append("initial.noise")
    if task.settings.current_sigma > 0:
        fixed.append("disturbance")
    return tuple(dict.fromkeys(fixed))


def _id_scenario(task: str, registered_as: str | None, overrides: Mapping[str, Any]
                 ) -> Config:
    """The scenario an env id builds: ``task``'s with ``overrides`` on top; ConfigError when
    ``task`` is not the id's own task (``make(id, task=...)``) or an override sets a field
    the task fixes (:func:`fixed_fields`), naming the id and the key."""
    t = get_task(task)
    if registered_as is not None and get_task(registered_as) is not t:
        own = get_task(registered_as)
        raise ConfigError("task", task, f"{own.short_id}, the task the id {own.id} names "
                          f"(build {t.short_id} by its own id, {t.id})")
    fixed = fixed_fields(t)
    for key, value in overrides.items():
        inner = [f for f in fixed if f.startswith(f"{key}.") and isinstance(value, Mapping)
                 and f.split(".", 1)[1] in value]
        if key in fixed or inner:
            field_name = key if key in fixed else inner[0]
            raise ConfigError(field_name, value, f"no override under {t.id}: the task fixes "
                              f"{', '.join(fixed)}; another scenario is another task "
                              "(make_task, register_task) or uuv_marl/Formation-v0 with "
                              "config= and overrides")
    return t.scenario(**overrides)


def parallel_env(task: str, render_mode: str | None = None, registered_as: str | None = None,
                 **overrides: Any) -> Any:
    """The PettingZoo parallel env of a task's scenario (``overrides`` on top, except of the
    fields the task fixes: :func:`fixed_fields`; ``registered_as``: the id's own task, set by
    the registration)."""
    from uuv_marl.envs.formation_v0 import FormationParallelEnv

    return FormationParallelEnv(_id_scenario(task, registered_as, overrides),
                                render_mode=render_mode)


def aec_env(task: str, render_mode: str | None = None, registered_as: str | None = None,
            **overrides: Any) -> Any:
    """The PettingZoo AEC env of a task's scenario (as :func:`parallel_env`)."""
    from pettingzoo.utils import parallel_to_aec

    return parallel_to_aec(parallel_env(task, render_mode, registered_as, **overrides))


def gym_env(task: str, render_mode: str | None = None, registered_as: str | None = None,
            **overrides: Any) -> Any:
    """The centralized Gymnasium env of a task's scenario (as :func:`parallel_env`)."""
    from uuv_marl.wrappers import CentralizedFormationEnv

    return CentralizedFormationEnv(_id_scenario(task, registered_as, overrides),
                                   render_mode=render_mode)


# ---------------------------------------------------------------------- the built-in tasks
def _gauss_markov(sigma: float) -> list[dict[str, Any]]:
    return [{"kind": "paper"}, {"kind": "gauss_markov", "sigma": sigma, "tau_c": 10.0,
                                "per_vehicle": True}]


def _two_kinds(n: int, strong: float, weak: float, weak_vehicles: tuple[int, ...]
               ) -> list[list[float]]:
    """A per-vehicle ``tau_max`` (N rows of D = 5): ``weak`` for ``weak_vehicles``, else
    ``strong``, on every channel."""
    return [[weak if i in weak_vehicles else strong] * 5 for i in range(n)]


#: HeterogeneousFleet's limits: vehicles 1 and 3 saturate at 1.6 m/s², 0 and 2 at 4 m/s²
_WEAK_PAIR = _two_kinds(4, 4.0, 1.6, (1, 3))
_HETEROGENEOUS_DOC = (
    "The paper's 3-D run with two kinds of vehicle: 0 and 2 saturate at 4 m/s² per channel, 1 "
    "and 3 at 40 % of that, 1.6 m/s² (one informed vehicle of each kind); PaperFormation3D's "
    "held-out episodes. Each controller knows its own limits, none its neighbours': the "
    "consensus law asks the same response of every vehicle, the weak ones saturate on it for "
    "longer and, coupled through the graph, the fleet settles nearer the weak kind's pace than"
    " the strong kind's (docs/examples/fleet_twins.py registers both homogeneous twins); the "
    "APF's push is clipped at 1.6 m/s² on the weak vehicles, so pairs come closer than in a "
    "fleet of the strong kind. A policy that knows who is weak can plan around it; the paper's"
    " law cannot.")

#: the BlueROV2 Heavy with a 4.5 kg payload (overrides of its ``VehicleParams``): 18 kg, the
#: volume scaled with the mass (the same weight-to-buoyancy ratio), inertias x 4/3,
#: quadratic damping x 1.3, the same thrusters
_PAYLOAD = {"mass": 18.0, "volume": 0.0134 * 18.0 / 13.5, "i_yy": 0.31, "i_zz": 0.49,
            "quadratic_damping": [183.3, 282.1, 247.0, 0.611, 1.95]}

def _swarm(n: int, radius: float) -> dict[str, Any]:
    """The overrides of a swarm task (formation_3d): ``n`` vehicles on a 1 m grid, a random
    geometric graph of ``radius`` (unit square, seed 0) with every vehicle receiving the
    leader, links only within 10 m, 20 slots within a 1 m sensing radius on the cell list
    (12 vehicles per cell)."""
    return {"n_vehicles": n, "formation": {"offsets": "square", "scale": 1.0},
            "initial": {"positions": "random", "spread": 0.15, "min_separation": 0.0},
            "graph": {"adjacency": "random_geometric", "radius": radius, "seed": 0,
                      "leader_access": "all"},
            "communication": {"neighbours": {"range": 10.0}},
            "observation": {"max_neighbors": 20, "sensing_radius": 1.0, "cell_capacity": 12,
                            "relative_velocity": True}}


_SWARM_DOC = (
    "{n} UUVs on a {side}x{side} grid of 1 m spacing (configs/formation_3d.yaml's helix "
    "leader), each starting within 0.15 m of its slot (0.7 m from its neighbours: no "
    "contact at the start), on a fixed random geometric graph (preset random_geometric, "
    "radius {radius}, seed 0: mean degree {degree}) whose links exist only while their two "
    "ends are within 10 m (range-limited: the graph is unrelated to the grid, so many links "
    "are cut and the consensus runs on what is left), every vehicle receiving the leader. A "
    "per-vehicle current of std 3 m/s², beyond the SMDO's gain, pushes neighbours 1 m apart "
    "into each other's 0.8 m safety radius and into contact: the APF and the safety filter "
    "act in a crowd, each vehicle seeing its linked vehicles and the others within 1 m in 20 "
    "slots. Runs on the cell list (observation.cell_capacity: O(N·K) per step; the rows' "
    "cell_overflow says it stayed exact); d_min is capped at the 1 m sensing radius. "
    "{episodes} episodes of {seconds} s: fewer and shorter than the 4-vehicle tasks' (scored "
    "on a 2-core machine), analytical rows only (not in the learned grid).")

_LAWNMOWER = {"kind": "lawnmower", "start": [0.0, 0.0, 0.0], "speed": 1.0, "amplitude": 6.0,
              "period": 12.0}

BUILTIN: tuple[Task, ...] = (
    Task("PaperFormation3D", 0, "paper_3d", settings=EvalSettings(episodes=64, seed=1401), doc=(
        "The paper's 3-D run (configs/paper_3d.yaml: 4 UUVs, the helix leader, the paper's "
        "graph with 2 informed vehicles, the paper's disturbance), randomized. Hard only in "
        "the transient: the start is 10 m from the slots, pairs cross at 4-6 s (without the "
        "APF they collide), and the law has no leader-acceleration term (a 0.48 m floor).")),
    Task("PaperFormation2D", 0, "paper_2d", settings=EvalSettings(episodes=64, seed=1402), doc=(
        "The paper's scenario in the plane (configs/paper_2d.yaml: x, y, psi; the helix's "
        "circle). The same difficulties as PaperFormation3D.")),
    Task("ChallengeCurrent", 0, "challenge_current", horizon=2000,
         settings=EvalSettings(episodes=64, seed=1403), doc=(
              "configs/challenge_current.yaml: a lawnmower leader (|g_l| = 1.64 m/s², which "
              "the law ignores), tau_max = 4 m/s² (saturates at the turns) and a Gauss-Markov "
              "current of std 1.0 m/s² that exceeds the SMDO gain K = 1.1 about 27 % of the "
              "time. The task the shipped residual was trained for.")),
    Task("ChallengeCurrentStrong", 0, "challenge_current", horizon=2000, settings=EvalSettings(
             episodes=64, seed=1404), overrides={"disturbance": _gauss_markov(1.5)}, doc=(
             "ChallengeCurrent with the current's std raised to 1.5 m/s²: beyond the SMDO "
             "gain about half of the time, and current + g_l + the law exceed tau_max = 4 "
             "often enough that some vehicles are swept off and never recover (the error "
             "spread over episodes is as large as its mean).")),
    Task("CurrentBeyondGain", 0, "paper_3d", settings=EvalSettings(episodes=64, seed=1405),
         overrides={"disturbance": _gauss_markov(3.0)}, doc=(
             "The paper's 3-D run with a per-vehicle Gauss-Markov current of std 3 m/s² "
             "(correlation 10 s), nearly three times the SMDO's switching gain K = 1.1, and "
             "no saturation (tau_max 60): the sliding mode loses its guarantee most of the "
             "time. Separates the observers: the linear NDO has no gain to exceed.")),
    Task("Saturation", 0, "paper_3d", settings=EvalSettings(episodes=64, seed=1406),
         overrides={"tau_max": 1.5}, doc=(
              "The paper's 3-D run with tau_max = 1.5 m/s² per channel, a twentieth of the "
              "law's 30 m/s² peak: the transient is saturated for seconds, vehicles cannot "
              "brake in time and the bounded APF, clipped like everything else, no longer "
              "prevents every contact.")),
    Task("ManoeuvringLeader", 0, "paper_3d", settings=EvalSettings(episodes=64, seed=1407),
         overrides={"leader": _LAWNMOWER}, doc=(
             "The paper's 3-D run behind a lawnmower leader (1 m/s along x, +-6 m sweeps of "
             "period 12 s: |g_l| = 1.64 m/s² all the time). The paper's law has no "
             "leader-acceleration term and only 2 of 4 vehicles receive the leader, so every "
             "vehicle lags its moving slot by about g_l / c1 and nothing settles into the "
             "1 m band; an observer does not help (g_l is not a disturbance).")),
    Task("Fleet16", 0, "formation_3d", settings=EvalSettings(episodes=32, seed=1408),
         overrides={"n_vehicles": 16, "formation": {"offsets": "square", "scale": 1.5},
                    "graph": {"adjacency": "random_geometric", "radius": 0.6, "seed": 0,
                              "leader_access": "first"}}, doc=(
             "16 UUVs in a 4x4 grid (1.5 m spacing) from random starts 8 m around their "
             "slots, on a fixed random geometric graph (preset random_geometric, radius 0.6, "
             "seed 0) where only vehicle 0 receives the leader: the leader's state must "
             "travel several hops, so the fleet is still far from formation after 30 s, and "
             "16 crossing vehicles make contacts frequent without collision avoidance.")),
    Task("NonlinearBlueROV2", 0, "nonlinear_3d", settings=EvalSettings(episodes=32, seed=1409),
         doc=(
             "configs/nonlinear_3d.yaml: the 5-DOF nonlinear BlueROV2 Heavy behind a feedback "
             "linearization through a nominal model with +-20 % parameter error, an unknown "
             "current acting through the relative velocity and thruster limits: what the observer "
             "must cancel is everything the linearization gets wrong. The unperturbed run "
             "(eval_baseline.py --config nonlinear_3d) keeps the pitch inside its +-1.2 rad "
             "envelope with an observer, but only just: the task's 1 m start noise and small "
             "current push about half of the episodes out of it even with one (the episode ends, "
             "its error held), every one without.")),
    Task("MessageLoss30", 0, "comm_loss30", settings=EvalSettings(episodes=64, seed=1410),
         doc=(
             "configs/comm_loss30.yaml: the paper's 3-D run where every neighbour message and "
             "the leader's broadcast is lost with probability 0.3 (independent, Bernoulli); "
             "receivers act on the newest message they got (zero-order hold). At dt = 0.01 s a "
             "held message is on average dt p / (1 - p) = 4.3 ms old, so this is the mild "
             "case: it measures how gracefully a policy uses stale neighbour states.")),
    Task("BurstyLoss", 0, "comm_bursty", settings=EvalSettings(episodes=64, seed=1411), doc=(
        "configs/comm_bursty.yaml: Gilbert-Elliott loss on every link (good -> bad 0.05, "
        "bad -> good 0.2 per step, everything lost in the bad state): 20 % stationary loss in "
        "bursts of 5 steps on average, the acoustic channel's fading. Longer holds than "
        "MessageLoss30 at a lower loss rate.")),
    Task("MessageDelay", 0, "comm_delay", settings=EvalSettings(episodes=64, seed=1412), doc=(
        "configs/comm_delay.yaml: every neighbour message and the leader's broadcast arrives "
        "0.5 s (50 steps) late. The paper's law compares its own present state with "
        "neighbours' and the leader's states of 0.5 s ago while the fleet moves at about "
        "2 m/s, and has no delay compensation: it never settles (final error about 11x the "
        "undelayed run's).")),
    Task("NoisyNavigation", 0, "noisy_nav", settings=EvalSettings(episodes=64, seed=1413),
         doc=(
             "configs/noisy_nav.yaml: every vehicle measures its own position with a USBL-like "
             "fix (0.1 m noise, 0.05 m bias per episode, a fix every 10 steps held in between), "
             "its velocity with a DVL-like sensor (0.02 m/s noise, 0.01 m/s bias) and the others "
             "with noisy relative sensing; controllers and observers consume the measurements, "
             "the scores use the truth. The velocity noise enters every disturbance estimate.")),
    Task("Fleet16RangeLimited", 0, "formation_3d", settings=EvalSettings(episodes=32, seed=1414),
         overrides={"n_vehicles": 16, "formation": {"offsets": "square", "scale": 1.5},
                    "graph": {"adjacency": "complete", "leader_access": "first"},
                    "communication": {"neighbours": {"range": 4.0,
                                                     "loss": {"kind": "bernoulli",
                                                              "rate": 0.3}}}}, doc=(
             "Fleet16's 4x4 grid (1.5 m spacing), but a link exists only while two vehicles "
             "are within 4 m of each other (a time-varying graph; infos report lambda2) and "
             "each neighbour message is lost with probability 0.3; only vehicle 0 receives "
             "the leader. From random starts 8 m around the slots the graph starts "
             "fragmented: the leader's state reaches only the vehicles connected to vehicle "
             "0, and a fragment that never meets them has nothing to follow.")),
    Task("ObstacleField", 0, "obstacle_field", settings=EvalSettings(episodes=64, seed=1415),
         rank=("obstacle_safety_rate", "safety_rate", "mean_formation_error"), doc=(
             "configs/obstacle_field.yaml: the paper's fleet behind a leader on a straight "
             "line (1 m/s along x) through six spheres (radius 0.4-0.8 m) redrawn at every "
             "reset in a 24 m x 5 m x 3 m box around the line. The leader's line stays 0.3 m "
             "clear, the followers' slots 0.6 m to either side do not: the consensus law "
             "steers them straight into the spheres, the APF's obstacle term pushes them "
             "around at the price of formation error while they pass, and every vehicle "
             "sees only the 3 nearest obstacles within 0.8 m of their surfaces, so the "
             "push starts late (0.5 m from a surface). Ranked by obstacle contacts first.")),
    # the heterogeneous tasks replay the held-out episodes of their homogeneous twins
    # (PaperFormation3D, NonlinearBlueROV2): the same starts and currents, paired
    Task("HeterogeneousFleet", 0, "paper_3d", settings=EvalSettings(episodes=64, seed=1401),
         overrides={"tau_max": _WEAK_PAIR}, doc=_HETEROGENEOUS_DOC),
    Task("HeterogeneousFleet", 1, "paper_3d", settings=EvalSettings(episodes=64, seed=1401),
         overrides={"tau_max": _WEAK_PAIR, "observation": {"sensing_radius": 3.0}}, doc=(
             _HETEROGENEOUS_DOC + " Version 1 sizes the sensing range to the safety "
             "filter's braking assumption: the slots see every vehicle within 3.0 m (v0: "
             "within r_s = 0.8 m). At the weak vehicles' braking (the filter's a_v = 0.8 "
             "m/s², 1.6 m/s² for a pair) a pair entering 3.0 m can still stop before the "
             "safe distance if it closes at <= 2.74 m/s, and the fastest entry of the "
             "filtered law on these episodes is 2.65 m/s (scripts/filter_audit.py); at "
             "0.8 m the bound is 0.69 m/s, below the law's own entries. The APF still acts "
             "within r_s.")),
    Task("HeterogeneousBlueROV2", 0, "nonlinear_3d",
         settings=EvalSettings(episodes=32, seed=1409),
         overrides={"plant": {"vehicles": [{}, _PAYLOAD, {}, _PAYLOAD]}}, doc=(
             "NonlinearBlueROV2's held-out episodes with two kinds of vehicle: 1 and 3 carry a "
             "4.5 kg payload (18 kg, the displaced volume scaled to keep the trim, inertias "
             "x 4/3, quadratic damping x 1.3) on the same thrusters: 18 % less acceleration "
             "authority in surge and sway (12 % in heave) and more drag. Every vehicle "
             "linearizes through its own nominal model (the same +-20 % error factors). The "
             "heavy vehicles lag and the fleet settles later, and without collision "
             "avoidance pairs meet more often; the heavier, more damped vehicles leave the "
             "pitch envelope less often, so fewer episodes end early than in "
             "NonlinearBlueROV2.")),
    Task("Swarm256", 0, "formation_3d", horizon=500,
         settings=EvalSettings(episodes=4, seed=1416, init_noise=0.0, current_sigma=3.0,
                               after=2.0),
         overrides=_swarm(256, 0.1), doc=_SWARM_DOC.format(
             n=256, side=16, radius=0.1, degree=7.2, episodes=4, seconds=5)),
    Task("Swarm1024", 0, "formation_3d", horizon=300,
         settings=EvalSettings(episodes=2, seed=1417, init_noise=0.0, current_sigma=3.0,
                               after=1.0),
         overrides=_swarm(1024, 0.055), doc=_SWARM_DOC.format(
             n=1024, side=32, radius=0.055, degree=9.2, episodes=2, seconds=3)),
)

#: the swarm tasks (analytical rows only: never in the learned grid, configs/grid.yaml)
SWARM_TASKS = ("Swarm256-v0", "Swarm1024-v0")

for _task in BUILTIN:
    register_task(_task)
