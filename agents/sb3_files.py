"""Stable-Baselines3 model files read and written safely, without importing SB3.

An SB3 model is a zip ("data" JSON + ``*.pth`` weights); its normalization statistics are an
``.npz`` next to it. This module reads and checks both without executing anything from them;
SB3 itself is imported only to build a model (:func:`algorithm_class`), so the run-folder
code (:mod:`uuv_marl.agents.runs`) checks a checkpoint without the training stack.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from uuv_marl.errors import ArtifactError, ConfigError
from uuv_marl.io import check_archive, load_npz

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

    from uuv_marl.agents.config import TrainConfig

# What executes code when loaded (docs/SECURITY.md):
#   * SB3's own ``load``: the zip's "data" JSON holds cloudpickled entries (policy_class,
#     observation/action spaces, schedules, buffers) that ``json_to_data`` unpickles unless a
#     ``custom_objects`` entry replaces them; the .pth members are read by ``torch.load(...,
#     weights_only=True)`` (tensors only).
#   * pickle files (the old ``*_vecnormalize.pkl``).
# :func:`load_sb3` therefore reads the "data" JSON itself and passes a replacement for EVERY
# serialized entry, so SB3 unpickles nothing: the classes, spaces and schedules come from our
# config, and the two spaces stored in the file are read with an allow-list unpickler that can
# only build Boxes and numpy arrays (used to tell a model of another config apart).

MAX_DATA_JSON = 16 * 2**20

_SAFE_GLOBALS = {
    ("gymnasium.spaces.box", "Box"),
    ("numpy", "dtype"), ("numpy", "ndarray"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("builtins", "slice"),
}


class _SpaceUnpickler(pickle.Unpickler):
    """Builds only what a Box needs; any other global (os.system, eval, ...) is refused."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _SAFE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused global {module}.{name}")


def stored_space(data: dict[str, Any], key: str) -> gym.spaces.Box | None:
    """The Box stored under ``key`` in a model's data JSON, or None if it is not a plain Box
    (never executes anything but Box/numpy constructors)."""
    item = data.get(key)
    if not isinstance(item, dict) or not isinstance(item.get(":serialized:"), str):
        return None
    try:
        space = _SpaceUnpickler(io.BytesIO(base64.b64decode(item[":serialized:"]))).load()
    except Exception:  # refused or malformed: unknown, the weight shapes still get checked
        return None
    return space if isinstance(space, gym.spaces.Box) else None


def read_model_data(path: Path) -> dict[str, Any]:
    """The "data" JSON of an SB3 zip, checked for size and integrity (ArtifactError)."""
    check_archive(path, "an SB3 model .zip")  # sizes from the directory: no zip bomb
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()  # CRC of every member: a truncated copy fails here
            if bad is not None:
                raise ArtifactError(str(path), f"corrupt member {bad}", "an intact SB3 .zip")
            names = archive.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ArtifactError(str(path), sorted(names)[:8],
                                    "an SB3 model .zip (with data and policy.pth)")
            raw = archive.read("data")
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
        if isinstance(err, ArtifactError):
            raise
        raise ArtifactError(str(path), "<unreadable>",
                            f"an intact SB3 model .zip ({type(err).__name__}: {err}); the file "
                            "is truncated or not a model") from None
    if len(raw) > MAX_DATA_JSON:
        raise ArtifactError(str(path), "data", f"a data member of at most {MAX_DATA_JSON} bytes")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ArtifactError(str(path), "data", f"valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise ArtifactError(str(path), "data", "a JSON object")
    return data


# ------------------------------------------------------------------------------- data entries
# SB3's ``load`` applies every entry of the data JSON to the model (``__dict__.update``): a
# crafted zip could set ``batch_size: 0`` (an endless loop), ``n_steps: 1e8`` (a rollout
# buffer of 155 GiB) or replace a method (``predict: 1``). The plain (not pickled) entries are
# therefore checked against an allow-list with ranges, and the rest is refused.
_BIG = 2**63 - 1


def _int_in(low: int, high: int, null: bool = False) -> Any:
    def ok(v: Any) -> bool:
        return (v is None and null) or (isinstance(v, int) and not isinstance(v, bool)
                                        and low <= v <= high)
    return ok, f"an integer in [{low}, {high}]" + (" or null" if null else "")


def _flag(v: Any) -> bool:
    return isinstance(v, bool)


def _unset(v: Any) -> bool:  # entries SB3 pickles once set (buffers, last observations)
    return v is None or v == []


def _progress(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and -1e9 <= v <= 1.0


def _time(v: Any) -> bool:  # 0.0 before the first learn(), then time.time_ns()
    return isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= _BIG


def _entropy(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= 1e6


#: plain data entries that are not hyperparameters: (check, what is allowed)
DATA_ENTRIES: dict[str, tuple[Any, str]] = {
    "verbose": _int_in(0, 2), "seed": _int_in(0, 2**64 - 1, null=True),
    "start_time": (_time, "a time >= 0 (ns)"), "n_envs": _int_in(1, 2**22),
    **dict.fromkeys(("num_timesteps", "_total_timesteps", "_num_timesteps_at_start",
                     "_episode_num", "_n_updates"), _int_in(0, 10**15)),
    "_stats_window_size": _int_in(1, 10**6),
    "_current_progress_remaining": (_progress, "a number <= 1"),
    "tensorboard_log": (lambda v: v is None or (isinstance(v, str) and len(v) < 4096),
                        "a path or null"),
    "policy_kwargs": (lambda v: isinstance(v, dict), "a mapping (replaced by the config's)"),
    **dict.fromkeys(("rollout_buffer_kwargs", "replay_buffer_kwargs"),
                    (lambda v: v == {}, "{} (no buffer options are set by this project)")),
    **dict.fromkeys(("optimize_memory_usage", "use_sde_at_warmup"), (_flag, "true or false")),
    "target_entropy": (_entropy, "a number in [-1e6, 1e6]"),
    **dict.fromkeys(("_last_obs", "_last_episode_starts", "_last_original_obs",
                     "ep_info_buffer", "ep_success_buffer", "action_noise", "batch_norm_stats",
                     "batch_norm_stats_target"), (_unset, "null (or pickled: replaced)")),
}


def check_model_data(path: Path, data: dict[str, Any]) -> None:
    """Refuse (ArtifactError naming the file and the key) a plain data entry that is not
    in :data:`DATA_ENTRIES` or the documented hyperparameters, or out of its range."""
    from uuv_marl.agents.hyperparameters import HYPERPARAMETERS, check_hyperparameter

    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            continue  # replaced through custom_objects: never unpickled
        where = f"{path}: data.{key}"
        if key in HYPERPARAMETERS or key == "ent_coef":
            try:
                check_hyperparameter(key, value)
            except ConfigError as err:
                raise ArtifactError(where, value, err.allowed) from None
        elif key in DATA_ENTRIES:
            ok, allowed = DATA_ENTRIES[key]
            if not ok(value):
                raise ArtifactError(where, value, allowed)
        else:
            raise ArtifactError(where, value, "an entry SB3 saves for PPO or SAC (an unknown "
                                "key would be set on the model: it could replace a method)")


def load_sb3(cls: Any, path: str | Path, known: dict[str, Any], **kwargs: Any) -> Any:
    """``cls.load(path, custom_objects=...)`` with nothing in the file unpickled.

    ``known``: our replacements (policy_class, spaces, clip_range, ...); every other
    serialized entry is replaced by None, which SB3 rebuilds in ``_setup_model`` /
    ``_setup_learn`` (schedules, buffers, episode-info deques, last observations). Returns
    (model, data JSON). Errors (truncated, corrupt, another network shape) are ArtifactError
    naming the file.
    """
    path = Path(path)
    data = read_model_data(path)
    check_model_data(path, data)
    custom = {key: known.get(key) for key, item in data.items()
              if isinstance(item, dict) and ":serialized:" in item}
    custom.update({k: v for k, v in known.items() if k in data})
    try:
        model = cls.load(path, custom_objects=custom, **kwargs)
    except RuntimeError as err:  # load_state_dict: the network does not fit these spaces
        raise ArtifactError(str(path), "policy weights",
                            "a network of this config's shape; the model was trained with "
                            f"another config (scenario, augment or variant): "
                            f"{str(err).splitlines()[0][:200]}") from None
    except (KeyError, ValueError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError) as err:
        raise ArtifactError(str(path), "<unloadable>",
                            f"an intact SB3 model ({type(err).__name__}: {str(err)[:200]})"
                            ) from None
    return model, data


# ------------------------------------------------------------------------------- VecNormalize
NORMALIZER_SUFFIX = "_vecnormalize.npz"


def normalizer_path(model_path: Path) -> Path:
    """The VecNormalize statistics of ``model_path``: ``X.zip`` -> ``X_vecnormalize.npz``."""
    return model_path.with_name(model_path.stem + NORMALIZER_SUFFIX)


def normalizer_bytes(env: Any) -> bytes:
    """The return statistics of a VecNormalize as .npz bytes (plain float arrays, no pickle)."""
    buf = io.BytesIO()
    rms = env.ret_rms
    np.savez(buf, ret_mean=np.asarray(rms.mean, dtype=np.float64),
             ret_var=np.asarray(rms.var, dtype=np.float64),
             ret_count=np.asarray(rms.count, dtype=np.float64),
             returns=np.asarray(env.returns, dtype=np.float64))
    return buf.getvalue()


def load_normalizer(env: Any, path: Path) -> None:
    """Restore the return statistics from ``path`` (.npz, ``allow_pickle=False``).

    ArtifactError names the file when it is truncated, not .npz, holds objects or non-finite
    numbers, or does not fit ``env``.
    """
    what = "an intact .npz of VecNormalize statistics (ret_mean, ret_var, ret_count, returns)"
    npz = load_npz(path, what)
    try:
        mean, var, count, returns = (np.asarray(npz[k], dtype=np.float64)
                                     for k in ("ret_mean", "ret_var", "ret_count", "returns"))
    except (KeyError, ValueError, TypeError) as err:
        raise ArtifactError(str(path), f"<{type(err).__name__}: {str(err)[:200]}>", what
                            ) from None
    ok = (mean.shape == np.shape(env.ret_rms.mean) and var.shape == np.shape(env.ret_rms.var)
          and count.shape == () and returns.shape == np.shape(env.returns)
          and all(np.isfinite(a).all() for a in (mean, var, count, returns))
          and (var >= 0).all() and count > 0)
    if not ok:
        raise ArtifactError(str(path), f"shapes {mean.shape}, {returns.shape}",
                            "finite statistics of this run's VecNormalize (ret_var >= 0, "
                            f"count > 0, returns of shape {np.shape(env.returns)})")
    env.ret_rms.mean, env.ret_rms.var, env.ret_rms.count = mean, var, float(count)
    env.returns = returns


# ------------------------------------------------------------------------------- the model
def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The SB3 class of ``algorithm.name`` (imports SB3)."""
    from stable_baselines3 import PPO, SAC

    classes: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
    return classes[name]


def policy_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """The SB3 ``policy_kwargs`` of ``cfg``: its network (and PPO's initial log-std)."""
    a = cfg.algorithm
    kwargs: dict[str, Any] = {"net_arch": list(a.net_arch)}
    if a.name == "ppo":
        kwargs["log_std_init"] = a.log_std_init
    return kwargs


def known_objects(cfg: TrainConfig, obs_space: Any, act_space: Any) -> dict[str, Any]:
    """What :func:`load_sb3` puts in place of the zip's pickled entries, and of the plain
    entries that size the model (network, copies, n_steps, batch_size): rebuilt from the
    config, so a crafted zip can neither run code through them nor allocate at will."""
    cls = algorithm_class(cfg.algorithm.name)
    known: dict[str, Any] = {"policy_class": cls.policy_aliases["MlpPolicy"],
                             "observation_space": obs_space, "action_space": act_space,
                             "policy_kwargs": policy_kwargs(cfg),
                             "n_envs": cfg.algorithm.copies * cfg.run_scenario().n_vehicles}
    # the sizes that allocate (the rollout buffer) come from the config, not the file
    hp = cfg.algorithm.hyperparameters
    known.update({k: hp[k] for k in ("n_steps", "batch_size") if k in hp})
    if cfg.algorithm.name == "ppo":  # a float: PPO._setup_model turns it into a schedule
        known["clip_range"] = float(cfg.algorithm.hyperparameters.get("clip_range", 0.2))
    return known
