"""Evaluate a trained residual against the pure baseline on the same held-out seeds.

Both run through :func:`uuv_marl.baselines.evaluation.score_policy` on one batch of
``eval.episodes`` copies of the randomized scenario
(:meth:`uuv_marl.agents.config.TrainConfig.run_scenario`, the same as
``scripts/eval_baseline.py --episodes``) with the same per-copy seeds, so copy i of the
residual and copy i of the baseline see the same initial state and the same currents, and the
scores are the baseline evaluation's.

``mean_formation_error`` = IAE(e_p) / episode duration (m), the headline number.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uuv_marl.agents.config import TrainConfig, reference_variant
from uuv_marl.agents.sb3_files import (
    algorithm_class,
    known_objects,
    load_sb3,
    read_model_data,
    stored_space,
)
from uuv_marl.baselines.controllers import FILTER_SUFFIX, FormationController, ZeroPolicy
from uuv_marl.baselines.evaluation import EvalSettings, score_policy
from uuv_marl.config import Config, load_config
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet
from uuv_marl.residual import ResidualCore, ResidualPolicy, learner_view, unfiltered

#: what --model accepts (error messages)
MODEL_FILES = "an existing model file: SB3 .zip or the JAX trainer's .npz"


def score(cfg: Config, policy: Any, settings: EvalSettings) -> dict[str, np.ndarray]:
    """Per-copy scores (B,) of ``policy`` on ``cfg``:
    :func:`uuv_marl.baselines.evaluation.score_policy`."""
    return score_policy(cfg, policy, settings)[0]


def check_space(name: str, theirs: Any, mine: Any, source: str) -> None:
    """Raise ConfigError when a model's ``name`` space differs from the env's (another config)."""
    same = (theirs.shape == mine.shape and np.array_equal(theirs.low, mine.low)
            and np.array_equal(theirs.high, mine.high))
    if not same:
        raise ConfigError(
            f"{source} {name} space", f"shape {theirs.shape}",
            f"the {name} space of this config, shape {mine.shape} with the same bounds; "
            "the model was trained with another config (scenario, augment or variant)")


def check_spaces(model: Any, obs_space: Any, act_space: Any, source: str) -> None:
    """Raise ConfigError when a model's spaces differ from the env's (another config). A
    model that reads any number of neighbour slots (a deepsets policy: ``space_for``) is
    compared with the env's space with as many slots as the env has."""
    space_for = getattr(model, "space_for", None)
    theirs = model.observation_space if space_for is None else space_for(obs_space.shape[0])
    check_space("observation", theirs, obs_space, source)
    check_space("action", model.action_space, act_space, source)


def base_controller(cfg: TrainConfig, run_cfg: Config) -> Any:
    """The controller under the learner on ``run_cfg``: the law of ``residual.variant``, or
    the zero policy for a run from scratch (``residual.variant: null``)."""
    if cfg.residual.variant is None:
        return ZeroPolicy(run_cfg.n_dof)
    return FormationController(run_cfg, cfg.residual.variant)


def reference_controller(cfg: TrainConfig, run_cfg: Config, suffix: str = ""
                         ) -> FormationController:
    """The law the run is compared against (:func:`uuv_marl.agents.config.reference_variant`, plus
    ``suffix``, e.g. the safety filter's)."""
    return FormationController(run_cfg, reference_variant(cfg) + suffix)


def residual_policy(cfg: TrainConfig, model: Any, run_cfg: Config,
                    safety: bool = False) -> ResidualPolicy:
    """The trained residual on top of a fresh baseline controller, deterministic actions;
    ``safety``: the safety filter after the residual (``run_cfg`` then observes relative
    velocities, perhaps over a larger sensing radius); the learner reads ``run_cfg`` as the
    observation it was trained on (:meth:`TrainConfig.run_scenario`; a model that reads
    any number of slots, a deepsets policy: the layout of ``run_cfg`` without the filter's
    sensing, whose head, slot and tail the model's spaces were checked against)."""
    d = run_cfg.n_dof

    def residual_fn(obs: np.ndarray) -> np.ndarray:
        b, n = obs.shape[:2]
        act, _ = model.predict(obs.reshape(b * n, -1), deterministic=True)
        return act.reshape(b, n, d)

    r = cfg.residual
    filt = None
    if safety:
        from uuv_marl.baselines.safety import SafetyFilter
        filt = SafetyFilter(run_cfg)
    trained = unfiltered(run_cfg) if getattr(model, "any_slots", False) \
        else cfg.run_scenario()
    view, low, high = learner_view(run_cfg, trained=trained)
    return ResidualPolicy(base_controller(cfg, run_cfg), residual_fn, r.alpha,
                          r.augment, r.action_repeat, low, high, d,
                          run_cfg.observation.velocity_bound, learner_view=view, safety=filt)


def learner_spaces(cfg: TrainConfig, run_cfg: Config) -> tuple[Any, Any]:
    """(observation, action) spaces of one learner for this config."""
    fleet = Fleet(run_cfg, 1)
    core = ResidualCore.for_fleet(fleet, base_controller(cfg, run_cfg), cfg.residual.alpha,
                                  cfg.residual.augment)
    from gymnasium import spaces

    return core.space(), spaces.Box(-1.0, 1.0, (run_cfg.n_dof,), dtype=np.float32)


def load_model(path: str | Path, cfg: TrainConfig) -> Any:
    """Load a trained model and check it fits ``cfg`` (ConfigError otherwise): an SB3 .zip,
    or the JAX trainer's .npz (:mod:`uuv_marl.agents.jax_policy`, checked against the
    config's spaces).

    Nothing in the zip is unpickled (:func:`uuv_marl.agents.sb3_files.load_sb3`): the policy
    class, spaces and schedules come from ``cfg``; the stored spaces are compared with the config's
    through an allow-list reader, and the weights (tensors only) must have this config's shape.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("--model", str(path), MODEL_FILES)
    obs_space, act_space = learner_spaces(cfg, cfg.run_scenario())
    if path.suffix == ".npz":  # the JAX trainer's policy: flat arrays + JSON, no pickle
        from uuv_marl.agents.jax_policy import load_policy

        policy = load_policy(path)
        check_spaces(policy, obs_space, act_space, f"model {path.name}")
        return policy
    data = read_model_data(path)
    for name, mine in (("observation", obs_space), ("action", act_space)):
        theirs = stored_space(data, f"{name}_space")
        if theirs is not None:  # unreadable by the allow-list: the weight shapes still count
            check_space(name, theirs, mine, f"model {path.name}")
    model, _ = load_sb3(algorithm_class(cfg.algorithm.name), path,
                        known_objects(cfg, obs_space, act_space), device="cpu")
    return model


def compare(cfg: TrainConfig, model: Any, settings: EvalSettings | None = None,
            safety: bool = False, sensing_radius: float | None = None
            ) -> dict[str, dict[str, np.ndarray]]:
    """Scores of the baseline and the residual on the same held-out copies; with
    ``safety`` also of both behind the safety filter (``baseline+cbf``, ``residual+cbf``,
    with the filter's scores: :func:`uuv_marl.baselines.evaluation.score_policy`), whose vehicles
    sense the others within ``sensing_radius`` (m; None: the training config's
    :meth:`~uuv_marl.agents.config.TrainConfig.filter_radius`) for the filter."""
    settings = settings or cfg.settings()
    if sensing_radius is None:
        sensing_radius = cfg.filter_radius()
    run_cfg = cfg.run_scenario()
    out = {
        "baseline": score(run_cfg, reference_controller(cfg, run_cfg), settings),
        "residual": score(run_cfg, residual_policy(cfg, model, run_cfg), settings),
    }
    if safety:
        safe_cfg = load_config(run_cfg, observation={"relative_velocity": True,
                                                     "sensing_radius": sensing_radius})
        out["baseline+cbf"] = score(safe_cfg, reference_controller(cfg, safe_cfg,
                                                                   FILTER_SUFFIX), settings)
        policy = residual_policy(cfg, model, safe_cfg, safety=True)
        out["residual+cbf"] = score(safe_cfg, policy, settings)
    return out


def _central(entry: dict[str, Any]) -> float:
    """A summary entry's number: its ``mean`` (per-copy scores) or ``value`` (a scalar)."""
    return float(entry["mean"] if "mean" in entry else entry["value"])


def differences(summary: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Residual minus baseline, per score, with the relative change."""
    lines = []
    base, res = summary["baseline"], summary["residual"]
    for key in res:
        if key not in base or key == "wall_time":
            continue
        b, r = (_central(d[key]) for d in (base, res))
        rel = f"{100 * (r - b) / abs(b):+.1f}%" if np.isfinite(b) and b != 0 else "—"
        lines.append(f"  {key:24s} baseline {b:10.4f}  residual {r:10.4f}  "
                     f"diff {r - b:+10.4f}  ({rel})")
    return "\n".join(lines)
