"""The training YAML's hyperparameters: their documented ranges and the one check, shared by
the YAML loader (:mod:`uuv_marl.agents.config`) and the reader of a model zip's data entries
(:mod:`uuv_marl.agents.sb3_files`), which must not import each other."""

from __future__ import annotations

import math
from typing import Any

from uuv_marl.errors import require

#: ``algorithm.hyperparameters.lr_schedule`` (trainer jax, uuv_marl.agents.jax_ppo.learning_rate):
#: the learning rate over the run's iterations, constant (default) or decaying to 0
LR_SCHEDULES = ("constant", "linear", "cosine")

#: SB3 hyperparameters whose values we can check at load time: (kind, low, high, low open)
#: with kind "int", "float", "bool", or "float|null"; SB3 itself checks little and fails
#: (or trains on NaN) long after the start otherwise
HYPERPARAMETERS: dict[str, tuple[str, float, float, bool]] = {
    "learning_rate": ("float", 0.0, 1.0, True),
    "n_steps": ("int", 1, 10**7, False),
    "batch_size": ("int", 1, 10**7, False),
    "n_epochs": ("int", 1, 10**4, False),
    "gamma": ("float", 0.0, 1.0, True),
    "gae_lambda": ("float", 0.0, 1.0, False),
    "clip_range": ("float", 0.0, 1e3, True),
    "clip_range_vf": ("float|null", 0.0, 1e3, True),
    "normalize_advantage": ("bool", 0, 0, False),
    "ent_coef": ("float", 0.0, 1e3, False),  # SAC's "auto" is a string: allowed below
    "vf_coef": ("float", 0.0, 1e3, False),
    "max_grad_norm": ("float", 0.0, 1e6, True),
    "use_sde": ("bool", 0, 0, False),
    "sde_sample_freq": ("int", -1, 10**7, False),
    "target_kl": ("float|null", 0.0, 1e3, True),
    "stats_window_size": ("int", 1, 10**6, False),
    "buffer_size": ("int", 1, 10**9, False),
    "learning_starts": ("int", 0, 10**9, False),
    "tau": ("float", 0.0, 1.0, True),
    "train_freq": ("int", 1, 10**7, False),
    "gradient_steps": ("int", -1, 10**6, False),
    "target_update_interval": ("int", 1, 10**7, False),
}


def check_hyperparameter(key: str, value: Any) -> None:
    """ConfigError naming ``algorithm.hyperparameters.<key>`` unless ``value`` is in its
    range (:data:`HYPERPARAMETERS`; ent_coef, lr_schedule and target_entropy by their
    words); the check of the training YAML and of a model zip's data entries."""
    field_name = f"algorithm.hyperparameters.{key}"
    if key == "ent_coef" and isinstance(value, str):
        ok = value == "auto" or (value.startswith("auto_") and _is_float(value[5:]))
        require(ok, field_name, value, "a number >= 0, 'auto' or 'auto_<initial value>' (SAC)")
        return
    if key == "lr_schedule":
        require(isinstance(value, str) and value in LR_SCHEDULES, field_name, value,
                f"one of {list(LR_SCHEDULES)} (the learning rate over the run's iterations)")
        return
    if key == "target_entropy" and isinstance(value, str):
        require(value == "auto", field_name, value, "'auto' or a finite number")
        return
    if key not in HYPERPARAMETERS:
        if isinstance(value, float):
            require(math.isfinite(value), field_name, value, "a finite number")
        return
    kind, lo, hi, lo_open = HYPERPARAMETERS[key]
    interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if kind == "bool":
        require(isinstance(value, bool), field_name, value, "true or false")
        return
    if kind == "float|null" and value is None:
        return
    if kind == "int":
        require(isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi,
                field_name, value, f"an integer in {interval}")
        if key == "gradient_steps":
            require(value != 0, field_name, value, "-1 or an integer >= 1")
        return
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi)
    require(ok, field_name, value, f"a finite number in {interval}"
            + (" or null" if kind == "float|null" else ""))


def _is_float(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False
