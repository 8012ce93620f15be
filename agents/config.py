"""The training YAML (``configs/residual_ppo.yaml``): strict dataclasses for every section.

One file holds the scenario, the residual, the algorithm, the seed, evaluation and logging, so
a run is reproduced from it alone (``scripts/train_residual.py`` writes the resolved copy into
the run folder). Loading is strict: a missing key, an unknown key or a wrong type raises
:class:`uuv_marl.errors.ConfigError` naming the dotted field (``algorithm.total_timesteps``).
Every field below is required unless it has a default.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import inspect
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uuv_marl.agents.hyperparameters import (  # noqa: F401 - re-exported
    HYPERPARAMETERS,
    LR_SCHEDULES,
    check_hyperparameter,
)
from uuv_marl.agents.sb3_files import algorithm_class
from uuv_marl.baselines.controllers import VARIANTS
from uuv_marl.baselines.evaluation import EvalSettings, scenario
from uuv_marl.config import (
    Config,
    check_memory,
    config_path,
    from_mapping,
    load_config,
    read_yaml,
    to_dict,
)
from uuv_marl.errors import ConfigError, require

ALGORITHMS = ("ppo", "sac")
TRAINERS = ("sb3", "jax")
#: ``algorithm.critic``: local (each vehicle's value from its own observation: IPPO with a
#: shared policy) or central (MAPPO: one critic on the global state, trainer jax)
CRITICS = ("local", "central")
#: ``algorithm.reward``: own (each vehicle learns from its own reward r_i) or team (every
#: vehicle from the fleet's mean reward, the objective the task scores; trainer jax)
REWARDS = ("own", "team")
#: ``algorithm.policy``: the network of the policy (and of the local critic): ``mlp`` (the
#: observation as one vector) or ``deepsets`` (a shared per-slot network pooled over the
#: neighbour slots, any number of them: :mod:`uuv_marl.agents.set_policy`; trainer jax)
POLICIES = ("mlp", "deepsets")
#: ``algorithm.set_arch.pool``: the masked mean of the slot features, or that mean and
#: their sum side by side
POOLS = ("mean", "mean_sum")
#: the deepest network and the widest layer a policy of trainer jax may have: the limits its
#: saved model.npz is read with (:mod:`uuv_marl.agents.jax_policy`)
MAX_LAYERS, MAX_WIDTH = 16, 4096
#: the analytical law a run from scratch (``residual.variant: null``) is compared against
#: (its baseline.json and the held-out "baseline")
REFERENCE_VARIANT = "smdo_apf"
#: the PPO hyperparameters trainer jax implements (uuv_marl.agents.jax_ppo.DEFAULTS, SB3's names)
JAX_HYPERPARAMETERS = ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma",
                       "gae_lambda", "clip_range", "normalize_advantage", "ent_coef", "vf_coef",
                       "max_grad_norm", "lr_schedule")


@dataclass(frozen=True)
class EnvSection:
    """The scenario: a bundled config name or YAML path, plus top-level/section overrides."""

    config: str
    overrides: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ResidualSection:
    """τ = sat(τ_base + α τ_max a) on top of the baseline ``variant`` (see uuv_marl.residual).

    ``safety_filter``: train (and evaluate) behind the safety filter (``uuv_marl.baselines.safety``,
    its settings in the scenario's ``controller.safety``): the learner's action is filtered
    before it is applied, and the vehicles sense each other within ``sensing_radius`` (m;
    None: the scenario's own sensing range, else r_s) for the filter. The learner reads the
    scenario without that extra sensing either way (:meth:`TrainConfig.run_scenario`: message
    ages and obstacle slots kept).

    ``variant: null``: learning from scratch, no law underneath — the base action is zero
    (``uuv_marl.baselines.controllers.ZeroPolicy``; the variant ``none`` is the consensus law, not
    zero), so the learner's action is the whole control τ = α τ_max ⊙ clip(a, -1, 1), with
    ``alpha`` in (0, 1] its authority (1: all of τ_max); ``augment`` must be false (there is
    no base action or estimate to append). Trainer jax only. The run's baseline is then the
    paper's law (:data:`REFERENCE_VARIANT`) on the same held-out copies.
    """

    alpha: float
    augment: bool
    action_repeat: int
    variant: str | None = "smdo_apf"
    safety_filter: bool = False
    sensing_radius: float | None = None


@dataclass(frozen=True)
class SetArchSection:
    """``algorithm.set_arch``: the sizes of a ``policy: deepsets`` network
    (:mod:`uuv_marl.agents.set_policy`).

    ``phi``: the hidden widths of the per-slot network (tanh after every layer: the last
    width is that of a slot's feature); ``rho``: the hidden widths of the network on the
    vehicle's own entries and the pooled slot features (tanh, then a linear output);
    ``pool``: ``mean`` (the mean of the features of the valid slots) or ``mean_sum`` (that
    mean and their sum side by side).
    """

    phi: tuple[int, ...] = (64,)
    rho: tuple[int, ...] = (64, 64)
    pool: str = "mean"


@dataclass(frozen=True)
class AlgorithmSection:
    """The SB3 algorithm: ``copies`` batched fleets (copies × N vehicles sub-environments).

    ``hyperparameters`` go to the SB3 constructor as keyword arguments (names checked against
    it); ``net_arch`` the hidden layers of policy and value networks; ``normalize_reward``
    wraps the env in SB3's VecNormalize (rewards only, observations untouched);
    ``max_wall_minutes`` stops training (then evaluates and saves) once exceeded.
    ``critic`` (trainer jax): ``local`` (default; each vehicle's value from its own
    observation — with the shared policy this is IPPO) or ``central`` (MAPPO: one value
    network on the global state of the PettingZoo env's ``state()``, one output per vehicle;
    :mod:`uuv_marl.agents.jax_ppo`). ``reward`` (trainer jax): ``own`` (default; vehicle i
    learns from its own r_i) or ``team`` (every vehicle from the fleet mean (1/N) Σ_j r_j: the
    fleet-mean error the tasks score, so that no vehicle gains by costing its neighbours).
    ``policy`` (trainer jax): ``mlp`` (default; ``net_arch``) or ``deepsets``: one network
    shared by the neighbour slots, pooled over them, then one on the vehicle's own entries
    and the pool (``set_arch``; :mod:`uuv_marl.agents.set_policy`), so the policy is
    invariant to the order of the slots and runs unchanged with any number of them (another
    fleet size or ``observation.max_neighbors``). The local critic has the same structure
    (its own weights); the central critic stays the MLP of ``net_arch`` on the global state.
    ``normalize_observation`` (trainer jax, policy mlp): the policy and local critic read the
    observation scaled by its running mean and variance, clipped to ±10 (VecNormalize's
    ``norm_obs``; saved with the model and applied at evaluation).
    """

    name: str
    total_timesteps: int
    copies: int
    hyperparameters: Mapping[str, Any] = field(default_factory=dict)
    net_arch: tuple[int, ...] = (64, 64)
    log_std_init: float = -1.0
    normalize_reward: bool = True
    max_wall_minutes: float | None = None  # stop early past this training wall time
    critic: str = "local"
    reward: str = "own"
    policy: str = "mlp"
    set_arch: SetArchSection = field(default_factory=SetArchSection)
    normalize_observation: bool = False


@dataclass(frozen=True)
class EvalSection:
    """Held-out evaluation, the same randomization as ``scripts/eval_baseline.py --episodes``.

    Training copies and evaluation copies use different seeds: evaluation copy i is seeded
    with the i-th word of SeedSequence(``seed``).generate_state (``uuv_marl.baselines.evaluation.
    episode_seeds``: 32-bit values), training copy b with the small integer training seed + b·N.
    ``every``: evaluate every so many timesteps (0: only at the end).
    """

    episodes: int
    seed: int
    every: int
    init_noise: float = 1.0
    current_sigma: float = 0.1
    band: float = 1.0
    after: float = 5.0  # s: estimation error scored after the observers' transient


@dataclass(frozen=True)
class LoggingSection:
    """Where the run goes: ``run_dir`` (TensorBoard under tb/, checkpoints, eval.csv)."""

    run_dir: str
    checkpoint_every: int
    tensorboard: bool = True
    progress_bar: bool = True


@dataclass(frozen=True)
class JaxSection:
    """Settings of ``trainer: jax`` (:mod:`uuv_marl.agents.jax_train`) beyond the algorithm section.

    ``dtype``: the floating type of physics and base controller in training (``float32``,
    the fast one, or ``float64``); the learner is float32 and the held-out evaluation runs the
    numpy float64 path either way. ``devices``: spread the copies over this many JAX devices
    (on a CPU: XLA host devices, one per core; ``scripts/train_residual.py`` sets
    ``XLA_FLAGS=--xla_force_host_platform_device_count`` for it); ``algorithm.copies`` must be
    a multiple of it. 1 (default): one device. ``stagger_starts``: spread the copies'
    episodes over the horizon (:class:`uuv_marl.agents.jax_env.ResidualJaxEnv`): copy b's
    first episode starts at step ⌊b T / B⌋ (rounded down to a decision) and every later one
    is whole, so each rollout holds every phase of an episode instead of one window of it
    (with fixed horizons and no termination the copies otherwise stay in step for the whole
    run).
    """

    dtype: str = "float32"
    devices: int = 1
    stagger_starts: bool = False


@dataclass(frozen=True)
class TrainConfig:
    """The whole training YAML (see the module docstring).

    ``trainer``: ``sb3`` (Stable-Baselines3 over the batched numpy env,
    :mod:`uuv_marl.agents.train`) or ``jax`` (PPO compiled end to end with the env on JAX,
    :mod:`uuv_marl.agents.jax_train`: the algorithm section's PPO hyperparameters mean the same,
    ``algorithm.copies`` is typically hundreds to thousands).
    """

    env: EnvSection
    residual: ResidualSection
    algorithm: AlgorithmSection
    eval: EvalSection
    logging: LoggingSection
    seed: int
    torch_threads: int = 1
    trainer: str = "sb3"
    jax: JaxSection = field(default_factory=JaxSection)

    def scenario(self) -> Config:
        """The base scenario config (before evaluation randomization)."""
        return load_config(self.env.config, **dict(self.env.overrides))

    def settings(self, episodes: int | None = None, seed: int | None = None) -> EvalSettings:
        """The evaluation settings (held-out seeds, randomization); ``episodes`` / ``seed``
        replace the config's ``eval.episodes`` / ``eval.seed`` when given."""
        return EvalSettings(episodes=self.eval.episodes if episodes is None else episodes,
                            seed=self.eval.seed if seed is None else seed,
                            init_noise=self.eval.init_noise,
                            current_sigma=self.eval.current_sigma, band=self.eval.band,
                            after=self.eval.after)

    def run_scenario(self) -> Config:
        """The randomized scenario trained and evaluated on (as eval_baseline --episodes), as
        the learner observes it: without relative velocities and without a sensing range
        beyond r_s (:func:`uuv_marl.residual.unfiltered`). Those are the safety filter's
        sensor, which the scorers strip from the learner's view too
        (:func:`uuv_marl.agents.policy_spec.model_builder`), so a task's own sensing range
        (HeterogeneousFleet-v1) reaches its filter, never its learner."""
        from uuv_marl.residual import unfiltered

        return unfiltered(scenario(self.scenario(), self.settings()))

    def env_scenario(self) -> Config:
        """The scenario the training env simulates: :meth:`run_scenario`, and with
        ``residual.safety_filter`` observing relative velocities within
        ``residual.sensing_radius`` (None: the scenario's own sensing range, else r_s) for
        the filter."""
        run_cfg = self.run_scenario()
        if not self.residual.safety_filter:
            return run_cfg
        return load_config(run_cfg, observation={"relative_velocity": True,
                                                 "sensing_radius": self.filter_radius()})

    def filter_radius(self) -> float | None:
        """The safety filter's sensing range (m): ``residual.sensing_radius``, else the
        scenario's own ``observation.sensing_radius``; None: r_s."""
        radius = self.residual.sensing_radius
        return self.scenario().observation.sensing_radius if radius is None else radius


def reference_variant(cfg: TrainConfig) -> str:
    """The law a run is measured against: ``residual.variant``, or the paper's law
    (:data:`REFERENCE_VARIANT`) for a run from scratch."""
    return REFERENCE_VARIANT if cfg.residual.variant is None else cfg.residual.variant


def _required(cls: type, data: Any, path: str) -> None:
    """Raise ConfigError for the first missing required field of ``cls`` (recursively)."""
    require(isinstance(data, Mapping), path, data, f"a mapping of {cls.__name__} fields")
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        required = (f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING)  # type: ignore[misc]
        if f.name not in data:
            require(not required, f"{path}.{f.name}", "<missing>",
                    f"a value ({_hint(hints[f.name])}); this key is required")
        elif dataclasses.is_dataclass(hints[f.name]):
            _required(hints[f.name], data[f.name], f"{path}.{f.name}")


def _hint(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


MAX_TRAIN_SEED = 2**32 - 1  # SB3 seeds numpy's legacy RandomState, which needs < 2**32


def _finite(value: float | None, field_name: str, lo: float, hi: float, unit: str,
            lo_open: bool = False) -> None:
    ok = (value is not None and math.isfinite(value)
          and (value > lo if lo_open else value >= lo) and value <= hi)
    require(ok, field_name, value, f"a finite number in {'(' if lo_open else '['}{lo:g}, "
            f"{hi:g}] {unit}".rstrip())


def validate(cfg: TrainConfig) -> None:
    """Value checks beyond types; ConfigError names the first bad field."""
    r, a, e, lg = cfg.residual, cfg.algorithm, cfg.eval, cfg.logging
    require(0 < r.alpha <= 2, "residual.alpha", r.alpha, "0 < alpha <= 2 (fraction of tau_max)")
    require(1 <= r.action_repeat <= 10**6, "residual.action_repeat", r.action_repeat,
            "an integer in [1, 1000000]")
    require(r.variant is None or r.variant in VARIANTS, "residual.variant", r.variant,
            f"one of {sorted(VARIANTS)}, or null (from scratch: a zero base)")
    if r.variant is None:
        require(r.alpha <= 1.0, "residual.alpha", r.alpha,
                "0 < alpha <= 1 with residual.variant null (from scratch the action is the "
                "whole control, alpha x tau_max x a)")
        require(not r.augment, "residual.augment", r.augment,
                "false with residual.variant null (no base action or estimate to append)")
        require(cfg.trainer == "jax", "residual.variant", None,
                "a variant with trainer sb3 (from scratch, null, runs with trainer jax)")
    require(r.safety_filter or r.sensing_radius is None, "residual.sensing_radius",
            r.sensing_radius, "null unless residual.safety_filter is true (the filter's range)")
    require(a.name in ALGORITHMS, "algorithm.name", a.name, f"one of {list(ALGORITHMS)}")
    require(a.critic in CRITICS, "algorithm.critic", a.critic, f"one of {list(CRITICS)}")
    require(a.critic == "local" or cfg.trainer == "jax", "algorithm.critic", a.critic,
            "local with trainer sb3 (the central critic runs with trainer jax)")
    require(a.reward in REWARDS, "algorithm.reward", a.reward, f"one of {list(REWARDS)}")
    require(not a.normalize_observation or (cfg.trainer == "jax" and a.policy == "mlp"),
            "algorithm.normalize_observation", a.normalize_observation,
            "false unless trainer jax with algorithm.policy mlp (a deepsets policy reads any "
            "number of slots; the statistics are per entry)")
    require(a.reward == "own" or cfg.trainer == "jax", "algorithm.reward", a.reward,
            "own with trainer sb3 (the team reward runs with trainer jax)")
    require(1 <= a.total_timesteps <= 10**12, "algorithm.total_timesteps", a.total_timesteps,
            "an integer in [1, 10**12]")
    if a.max_wall_minutes is not None:
        _finite(a.max_wall_minutes, "algorithm.max_wall_minutes", 0.0, 1e7,
                "minutes (or null)", lo_open=True)
    require(1 <= a.copies <= 10**5, "algorithm.copies", a.copies, "an integer in [1, 100000]")
    require(1 <= len(a.net_arch) <= 64 and all(1 <= h <= 65536 for h in a.net_arch),
            "algorithm.net_arch", a.net_arch, "a list of 1 to 64 layer widths in [1, 65536]")
    _finite(a.log_std_init, "algorithm.log_std_init", -20.0, 5.0, "(log of a std)")
    _validate_policy(cfg)
    require(cfg.trainer in TRAINERS, "trainer", cfg.trainer, f"one of {list(TRAINERS)}")
    require(not cfg.jax.stagger_starts or cfg.trainer == "jax", "jax.stagger_starts", True,
            "false with trainer sb3 (the staggered starts are the JAX trainer's)")
    if cfg.trainer == "jax":
        _validate_jax(cfg)
        allowed = sorted(JAX_HYPERPARAMETERS)
    else:  # the documented hyperparameters the algorithm takes; never SB3's internals
        # (rollout_buffer_class / _kwargs, replay_buffer_*, action_noise, ...)
        allowed = sorted(set(inspect.signature(algorithm_class(a.name)).parameters)
                         & (set(HYPERPARAMETERS) | {"target_entropy"}))
    require("lr_schedule" not in a.hyperparameters or cfg.trainer == "jax",
            "algorithm.hyperparameters.lr_schedule", a.hyperparameters.get("lr_schedule"),
            "no such key with trainer sb3 (lr_schedule is trainer jax's; SB3 takes a schedule "
            "function as learning_rate)")
    for key in a.hyperparameters:
        what = "a PPO hyperparameter of trainer jax" if cfg.trainer == "jax" else \
            f"a documented {a.name.upper()} hyperparameter (not an SB3 internal)"
        require(key in allowed, f"algorithm.hyperparameters.{key}", a.hyperparameters[key],
                f"{what}: one of {allowed}")
        check_hyperparameter(key, a.hyperparameters[key])
    require(1 <= e.episodes <= 10**6, "eval.episodes", e.episodes, "an integer in [1, 1000000]")
    require(0 <= e.seed <= 2**64 - 1, "eval.seed", e.seed, "an integer in [0, 2**64 - 1]")
    require(e.every >= 0, "eval.every", e.every, "an integer >= 0 (timesteps; 0: end only)")
    _finite(e.init_noise, "eval.init_noise", 0.0, 1e4, "m")
    _finite(e.current_sigma, "eval.current_sigma", 0.0, 1e4, "m/s^2")
    _finite(e.band, "eval.band", 0.0, 1e6, "m", lo_open=True)
    _finite(e.after, "eval.after", 0.0, 1e9, "s")
    require(bool(lg.run_dir.strip()) and "\x00" not in lg.run_dir, "logging.run_dir",
            lg.run_dir, "a non-empty folder path")
    require(lg.checkpoint_every >= 0, "logging.checkpoint_every", lg.checkpoint_every,
            "an integer >= 0 (timesteps; 0: none)")
    require(0 <= cfg.seed <= MAX_TRAIN_SEED, "seed", cfg.seed, "an integer in [0, 2**32 - 1]")
    require(1 <= cfg.torch_threads <= 1024, "torch_threads", cfg.torch_threads,
            "an integer in [1, 1024]")
    cfg.settings()
    scenario = cfg.scenario()  # the scenario loads and validates (ConfigError names its field)
    if r.safety_filter:
        try:
            cfg.env_scenario()
        except ConfigError as err:  # name the training key, not the scenario's
            field_name = ("residual.sensing_radius" if "sensing_radius" in err.field
                          else err.field)
            raise ConfigError(field_name, err.value, err.allowed) from None
    duration = scenario.max_cycles * scenario.dt
    require(e.after < duration, "eval.after", e.after,
            f"a time before the end of an episode, {duration:g} s (max_cycles x dt)")
    n_envs = a.copies * scenario.n_vehicles
    hp = a.hyperparameters
    if a.name == "ppo":  # SB3 asserts these deep inside the constructor
        n_steps = hp.get("n_steps", 2048)
        require(n_steps * n_envs > 1, "algorithm.hyperparameters.n_steps", n_steps,
                f"n_steps x copies x n_vehicles = n_steps x {n_envs} > 1")
        require(hp.get("batch_size", 64) > 1, "algorithm.hyperparameters.batch_size",
                hp.get("batch_size", 64), "an integer > 1 (PPO normalizes advantages)")
        if cfg.trainer == "jax":
            samples = n_steps * n_envs
            require(samples % hp.get("batch_size", 64) == 0,
                    "algorithm.hyperparameters.batch_size", hp.get("batch_size", 64),
                    f"a divisor of n_steps x copies x n_vehicles = {samples} (trainer jax "
                    "splits every rollout into equal minibatches)")
    check_memory(cfg.run_scenario(), max(a.copies, e.episodes))  # the biggest batch we run


def _validate_policy(cfg: TrainConfig) -> None:
    """``algorithm.policy`` and ``algorithm.set_arch``."""
    a = cfg.algorithm
    require(a.policy in POLICIES, "algorithm.policy", a.policy, f"one of {list(POLICIES)}")
    if a.policy == "mlp":
        require(a.set_arch == SetArchSection(), "algorithm.set_arch", to_dict(a.set_arch),
                "no set_arch with algorithm.policy mlp (it sizes a deepsets network)")
        return
    require(cfg.trainer == "jax", "algorithm.policy", a.policy,
            "mlp with trainer sb3 (deepsets runs with trainer jax)")
    for name in ("phi", "rho"):
        widths = getattr(a.set_arch, name)
        require(1 <= len(widths) <= MAX_LAYERS and all(1 <= h <= MAX_WIDTH for h in widths),
                f"algorithm.set_arch.{name}", list(widths),
                f"a list of 1 to {MAX_LAYERS} layer widths in [1, {MAX_WIDTH}]")
    require(a.set_arch.pool in POOLS, "algorithm.set_arch.pool", a.set_arch.pool,
            f"one of {list(POOLS)}")


def _validate_jax(cfg: TrainConfig) -> None:
    """What ``trainer: jax`` supports (PPO, no safety filter yet) and its own section."""
    require(cfg.algorithm.name == "ppo", "algorithm.name", cfg.algorithm.name,
            "ppo with trainer jax (SAC runs with trainer sb3)")
    require(not cfg.residual.safety_filter, "residual.safety_filter", True,
            "false with trainer jax (training behind the filter runs with trainer sb3)")
    require(cfg.jax.dtype in ("float32", "float64"), "jax.dtype", cfg.jax.dtype,
            "float32 or float64")
    require(1 <= cfg.jax.devices <= 4096, "jax.devices", cfg.jax.devices,
            "an integer in [1, 4096]")
    require(cfg.algorithm.copies % cfg.jax.devices == 0, "algorithm.copies",
            cfg.algorithm.copies, f"a multiple of jax.devices = {cfg.jax.devices}")


def train_config(data: Mapping[str, Any], **overrides: Any) -> TrainConfig:
    """Build and validate a TrainConfig from a mapping; ``overrides`` replace top-level keys."""
    data = dict(data, **overrides)
    _required(TrainConfig, data, "config")
    cfg = from_mapping(TrainConfig, data, "config")
    validate(cfg)
    return cfg


def bundled_train_configs() -> list[str]:
    """The names of the bundled training configs (``configs/*.yaml`` with an ``algorithm``
    section; installed, package data of ``uuv_marl.configs``)."""
    root = importlib.resources.files("uuv_marl.configs")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml")
                  and "algorithm" in (read_yaml(Path(str(p))) or {}))


def train_config_path(name: str | Path) -> Path:
    """A YAML path as it is, or a bundled training config by name (``residual_ppo_jax``), so
    ``uuv-marl train --config residual_ppo_jax`` works wherever the package is installed."""
    path = Path(name)
    if path.is_file():
        return path
    names = bundled_train_configs()
    if str(name) in names:
        return config_path(str(name))  # the scenario configs' own bundled lookup
    raise ConfigError("--config", str(name), f"an existing YAML file or a bundled training "
                                             f"config: {names}")


def load_train_config(path: str | Path, **overrides: Any) -> TrainConfig:
    """Read ``path`` (YAML, or a bundled name: :func:`train_config_path`) strictly; see
    :func:`train_config`."""
    return train_config(read_yaml(train_config_path(path)), **overrides)


#: (section, key) -> when it is left out of the YAML. These keys came after runs and grid
#: cells were made; a config that does not use them (a run's config.yaml, a grid cell's digest,
#: agents/grid.py) keeps the YAML it had: the deepsets keys with ``policy: mlp``, the others
#: at their defaults
OMITTED_WHEN: dict[tuple[str, str], Callable[[dict[str, Any]], bool]] = {
    ("algorithm", "policy"): lambda d: d["algorithm"]["policy"] == "mlp",
    ("algorithm", "set_arch"): lambda d: d["algorithm"]["policy"] == "mlp",
    ("algorithm", "normalize_observation"): lambda d: not d["algorithm"]["normalize_observation"],
    ("jax", "stagger_starts"): lambda d: not d["jax"]["stagger_starts"],
}


def as_dict(cfg: TrainConfig) -> dict[str, Any]:
    """The YAML-ready form: every default filled in, less the keys :data:`OMITTED_WHEN` leaves
    out."""
    data = to_dict(cfg)
    dropped = [k for k, when in OMITTED_WHEN.items() if k[0] in data and when(data)]
    for section, key in dropped:
        data[section].pop(key, None)
    return data


def with_overrides(cfg: TrainConfig, **sections: Mapping[str, Any] | int | str) -> TrainConfig:
    """A copy with section keys replaced, e.g. ``logging={"run_dir": ...}``, or top-level
    values (``seed=1``, ``trainer="jax"``); validated."""
    data = as_dict(cfg)
    for name, values in sections.items():
        if isinstance(values, Mapping):
            data[name] = dict(data[name], **values)
        else:
            data[name] = values
    return train_config(data)


def with_settings(cfg: TrainConfig, settings: list[str]) -> TrainConfig:
    """A copy with ``dotted.key=value`` settings applied (each value read as YAML by the
    config files' own strict reader, :func:`uuv_marl.yaml_io.parse_yaml`: ``1e-3`` is a
    float, ``010`` the int 10, ``yes`` a string; e.g. ``residual.safety_filter=false``,
    ``env.overrides.controller.feedforward=true``), then validated once. ConfigError names a
    malformed setting or a path that is not a mapping."""
    from uuv_marl.yaml_io import parse_yaml

    data = as_dict(cfg)
    for setting in settings:
        key, sep, text = setting.partition("=")
        path = key.strip().split(".")
        require(bool(sep) and all(path), "--set", setting, "dotted.key=value")
        try:
            value = parse_yaml(text, "--set")
        except ConfigError as err:
            raise ConfigError("--set", setting, f"a YAML value after '=' ({err.allowed})"
                              ) from None
        node = data
        for depth, name in enumerate(path[:-1]):
            child = node.get(name, {})
            require(isinstance(child, dict), "--set", setting,
                    f"a key under a mapping; {'.'.join(path[:depth + 1])} is not one")
            node[name] = dict(child)
            node = node[name]
        node[path[-1]] = value
    return train_config(data)
