"""Ray RLlib (new API stack) PPO from the training YAML: the residual env, one shared policy.

The same ``configs/residual_ppo.yaml`` that ``scripts/train_residual.py`` trains with
Stable-Baselines3 drives RLlib here, for runs that outgrow one machine
(``scripts/train_rllib.py``). Every vehicle is an RLlib agent and all of them map to one
RLModule (``SHARED``): parameter sharing, as in the SB3 adapter.

Environments (registered with Tune's registry by :func:`register_envs`, so env runners on
other nodes find them)
    ``FORMATION_ENV``: ``formation_v0.parallel_env(**env_config)`` through RLlib's
    ``ParallelPettingZooEnv``; ``RESIDUAL_ENV``: the residual env of the YAML,
    ``ResidualParallelEnv(formation_v0.parallel_env(run scenario), FormationController)``,
    ``env_config = {"train": as_dict(train_cfg)}``.

Hyperparameters: SB3 PPO → RLlib PPO
    The YAML's ``algorithm.hyperparameters`` are SB3 ``PPO`` arguments. They are first
    completed with SB3's defaults (so both libraries train the same PPO), then mapped:

    =======================  ===========================================================
    SB3 (YAML)               RLlib
    =======================  ===========================================================
    learning_rate            ``lr``
    n_steps                  ``train_batch_size_per_learner = n_steps × copies`` env steps
                             (× N vehicles = SB3's ``n_steps × copies × N`` samples);
                             ``rollout_fragment_length="auto"``
    batch_size               ``minibatch_size`` (agent steps per module, as SB3's samples)
    n_epochs                 ``num_epochs``
    gamma                    ``gamma``
    gae_lambda               ``lambda_``
    clip_range               ``clip_param``
    clip_range_vf            ``vf_clip_param`` (SB3's ``None``, no clipping: ``inf``)
    ent_coef                 ``entropy_coeff``
    vf_coef                  ``vf_loss_coeff``
    max_grad_norm            ``grad_clip`` with ``grad_clip_by="global_norm"``
    normalize_advantage      RLlib standardizes advantages per module (must be true)
    stats_window_size        ``metrics_num_episodes_for_smoothing``
    (SB3 has no KL term)     ``use_kl_loss=False``
    =======================  ===========================================================

    Other YAML keys: ``copies`` → ``num_envs_per_env_runner = ceil(copies / runners)``;
    ``net_arch`` → ``fcnet_hiddens`` (tanh, separate policy and value networks as SB3's
    MlpPolicy); ``seed`` → ``debugging(seed=...)``; ``total_timesteps`` (vehicle decisions)
    → iterations ``ceil(total / (n_steps × copies × N))``; ``max_wall_minutes`` stops the
    loop. Not mapped (RLlib has no equivalent; :func:`ppo_settings` lists them):
    ``log_std_init`` (RLlib's std starts near 1), ``normalize_reward`` (no built-in reward
    normalization), ``target_kl`` (SB3 stops epochs early; RLlib's ``kl_target`` is a
    penalty), ``use_sde``/``sde_sample_freq``, ``rollout_buffer_*``; the ``eval`` section
    (held-out scoring is SB3-model based, see ``scripts/eval_residual.py``).
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN
from ray.tune.registry import register_env

from uuv_marl.agents.config import TrainConfig, as_dict, train_config
from uuv_marl.agents.evaluate import base_controller
from uuv_marl.envs import formation_v0
from uuv_marl.errors import require
from uuv_marl.residual import ResidualParallelEnv

SHARED = "shared"
FORMATION_ENV = "uuv_marl_formation"
RESIDUAL_ENV = "uuv_marl_residual"

# SB3 name -> RLlib ``training()`` name, same meaning and units
_SAME = {"learning_rate": "lr", "batch_size": "minibatch_size", "n_epochs": "num_epochs",
         "gamma": "gamma", "gae_lambda": "lambda_", "clip_range": "clip_param",
         "ent_coef": "entropy_coeff", "vf_coef": "vf_loss_coeff", "max_grad_norm": "grad_clip"}
# SB3 arguments without an RLlib equivalent: ignored when at their SB3 default, else listed
_UNMAPPED = ("target_kl", "use_sde", "sde_sample_freq", "rollout_buffer_class",
             "rollout_buffer_kwargs")


# ------------------------------------------------------------------------------- environments
def formation_env(env_config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """``formation_v0.parallel_env(**env_config)`` for RLlib."""
    return ParallelPettingZooEnv(formation_v0.parallel_env(**dict(env_config)))


def residual_parallel_env(cfg: TrainConfig) -> ResidualParallelEnv:
    """The YAML's residual env as a PettingZoo ParallelEnv (B = 1), on the run scenario."""
    run_cfg, r = cfg.run_scenario(), cfg.residual
    return ResidualParallelEnv(formation_v0.parallel_env(run_cfg),
                               base_controller(cfg, run_cfg), alpha=r.alpha,
                               augment=r.augment, action_repeat=r.action_repeat)


def residual_env(env_config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """The residual env for RLlib; ``env_config["train"]`` is the YAML as a mapping."""
    return ParallelPettingZooEnv(residual_parallel_env(train_config(env_config["train"])))


def register_envs() -> None:
    """Register ``FORMATION_ENV`` and ``RESIDUAL_ENV`` with Tune's registry."""
    register_env(FORMATION_ENV, formation_env)
    register_env(RESIDUAL_ENV, residual_env)


def shared_policy(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    """Every vehicle acts with the one shared module."""
    return SHARED


# ------------------------------------------------------------------------------- PPO
@dataclass(frozen=True)
class PPOSettings:
    """The RLlib settings derived from the YAML (see the module docstring)."""

    training: dict[str, Any]
    num_envs_per_env_runner: int
    smoothing: int
    unmapped: tuple[str, ...]


def sb3_ppo_defaults() -> dict[str, Any]:
    """SB3 PPO's keyword defaults."""
    from stable_baselines3 import PPO

    return {k: p.default for k, p in inspect.signature(PPO.__init__).parameters.items()
            if p.default is not inspect.Parameter.empty}


def sb3_ppo_hyperparameters(cfg: TrainConfig) -> dict[str, Any]:
    """The YAML's SB3 PPO arguments completed with SB3's defaults."""
    return dict(sb3_ppo_defaults(), **dict(cfg.algorithm.hyperparameters))


def ppo_settings(cfg: TrainConfig, num_env_runners: int) -> PPOSettings:
    """Map the YAML's PPO to RLlib (ConfigError for what RLlib cannot do)."""
    a = cfg.algorithm
    require(a.name == "ppo", "algorithm.name", a.name, "ppo (RLlib runs the PPO config only)")
    require(a.policy == "mlp", "algorithm.policy", a.policy,
            "mlp with RLlib (fcnet_hiddens of net_arch; deepsets runs with trainer jax)")
    require(num_env_runners >= 0, "--num-env-runners", num_env_runners,
            "an integer >= 0 (0: sample in the driver)")
    hp = sb3_ppo_hyperparameters(cfg)
    require(hp["normalize_advantage"] is True, "algorithm.hyperparameters.normalize_advantage",
            hp["normalize_advantage"], "true (RLlib always standardizes advantages)")
    training = {rl: hp[sb3] for sb3, rl in _SAME.items()}
    training.update(train_batch_size_per_learner=int(hp["n_steps"]) * a.copies,
                    vf_clip_param=math.inf if hp["clip_range_vf"] is None
                    else float(hp["clip_range_vf"]),
                    grad_clip_by="global_norm", use_kl_loss=False)
    defaults = sb3_ppo_defaults()
    unmapped = [k for k in _UNMAPPED if hp[k] != defaults[k]]
    unmapped += ["log_std_init"] + (["normalize_reward"] if a.normalize_reward else [])
    return PPOSettings(training=training,
                       num_envs_per_env_runner=math.ceil(a.copies / max(num_env_runners, 1)),
                       smoothing=int(hp["stats_window_size"]), unmapped=tuple(unmapped))


def ppo_config(cfg: TrainConfig, num_env_runners: int = 2, env: str = RESIDUAL_ENV,
               env_config: Mapping[str, Any] | None = None) -> PPOConfig:
    """RLlib PPO for the YAML: ``env`` (default the residual env of ``cfg``), shared policy.

    ``env_config`` defaults to ``{"train": as_dict(cfg)}`` for ``RESIDUAL_ENV``.
    """
    s = ppo_settings(cfg, num_env_runners)
    if env_config is None:
        env_config = {"train": as_dict(cfg)} if env == RESIDUAL_ENV else {}
    model = DefaultModelConfig(fcnet_hiddens=list(cfg.algorithm.net_arch),
                               fcnet_activation="tanh", vf_share_layers=False)
    return (PPOConfig()
            .environment(env, env_config=dict(env_config))
            .env_runners(num_env_runners=num_env_runners,
                         num_envs_per_env_runner=s.num_envs_per_env_runner,
                         rollout_fragment_length="auto")
            .multi_agent(policies={SHARED}, policy_mapping_fn=shared_policy)
            .rl_module(model_config=model)
            .training(**s.training)
            .reporting(metrics_num_episodes_for_smoothing=s.smoothing)
            .debugging(seed=cfg.seed))


def iterations_for(cfg: TrainConfig, n_agents: int) -> int:
    """Training iterations covering ``algorithm.total_timesteps`` vehicle decisions."""
    per_iteration = ppo_settings(cfg, 1).training["train_batch_size_per_learner"] * n_agents
    return max(1, math.ceil(cfg.algorithm.total_timesteps / per_iteration))


def episode_return(result: Mapping[str, Any]) -> float:
    """Mean episode return (summed over the vehicles) of a ``train()`` result; NaN if none."""
    value = result.get(ENV_RUNNER_RESULTS, {}).get(EPISODE_RETURN_MEAN)
    return math.nan if value is None else float(value)


# ------------------------------------------------------------------------------- Ray
def init_ray(num_cpus: int | None = None) -> str:
    """Connect to ``RAY_ADDRESS`` if set (``address="auto"``), else start a local Ray.

    Reuses a Ray already initialized in this process. Returns where it runs.
    """
    if ray.is_initialized():
        return "existing"
    address = os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address="auto")
        return f"cluster {address}"
    ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
    return "local"
