"""Stable-Baselines3 ``VecEnv`` over the batched simulator: B copies × N vehicles.

Every vehicle of every copy is one SB3 sub-environment, all sharing one policy (parameter
sharing, each vehicle acting on its own observation). Sub-environment ``i = b·N + n`` is
vehicle ``n`` of copy ``b``.

Spaces
    ``observation_space`` / ``action_space``: one vehicle's Box (``single_*`` of the wrapped
    env), e.g. the residual env's learner observation and the residual ``Box(-1, 1, (D,))``.

Step
    ``rewards`` (B·N,) float32 per vehicle; ``dones`` (B·N,) = terminated | truncated of the
    vehicle's copy (all vehicles of a copy end together). The wrapped env autoresets ended
    copies in the same call (SB3 semantics), so the returned observation is the new
    episode's first. ``infos`` is a list of B·N dicts, empty except where a copy ended:
    ``terminal_observation`` (the vehicle's last observation), ``TimeLimit.truncated`` (True
    only when the episode was cut by ``max_cycles``, not terminated) and ``episode``
    ``{"r": return, "l": length, "t": seconds since start}`` for SB3's episode logging.

Seeds
    ``seed(s)`` (what ``model.set_random_seed`` calls) gives sub-env ``i`` seed ``s + i``
    (SB3's convention); the next ``reset()`` seeds copy ``b`` with the seed of its first
    vehicle, ``s + b·N``, so copies are independent and reproducible. Without seeds copies
    continue their own random streams.

Works with any env following :class:`uuv_marl.vector.FormationVectorEnv`'s array interface
(``reset(seed) -> (obs, infos)``, ``step(actions (B, N, D))``, ``single_*_space``), e.g.
:class:`uuv_marl.residual.ResidualVectorEnv`.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import time
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from uuv_marl.errors import ArtifactError


class BatchedVecEnv(VecEnv):
    """The SB3 view of a batched env (see the module docstring).

    Args:
        env: a batched env with ``num_envs`` copies of ``n_agents`` vehicles.
    """

    render_mode = None

    def __init__(self, env: Any) -> None:
        self.env = env
        self.copies, self.n_agents = env.num_envs, env.n_agents
        super().__init__(self.copies * self.n_agents, env.single_observation_space,
                         env.single_action_space)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    def _flat(self, x: np.ndarray) -> np.ndarray:
        return x.reshape((self.num_envs,) + x.shape[2:])

    def _copy_seeds(self) -> list[int] | None:
        seeds = self._seeds[:: self.n_agents]
        if all(s is None for s in seeds):
            return None
        if any(s is None for s in seeds):
            raise ValueError("seeds: got some None and some integers; allowed: all or none")
        return [int(s) for s in seeds]  # type: ignore[arg-type]

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=self._copy_seeds())
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return self._flat(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.copies, self.n_agents, -1)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rewards, terminated, truncated, infos = self.env.step(self._actions)
        self._actions = None
        rew = self._flat(rewards).astype(np.float32)
        done_copy = terminated | truncated
        dones = np.repeat(done_copy, self.n_agents)
        self._returns += rew
        self._lengths += 1
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done_copy.any():
            final = self._flat(infos["final_observation"])
            trunc = np.repeat(truncated & ~terminated, self.n_agents)
            elapsed = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones):
                out[i] = {"terminal_observation": final[i],
                          "TimeLimit.truncated": bool(trunc[i]),
                          "episode": {"r": float(self._returns[i]), "l": int(self._lengths[i]),
                                      "t": elapsed}}
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
        return self._flat(obs), rew, dones, out

    def close(self) -> None:
        self.env.close()

    # ---------------------------------------------------------------- attribute access
    def _count(self, indices: VecEnvIndices) -> int:
        idx = self._get_indices(indices)
        return len(list(idx)) if isinstance(idx, Iterable) else 1

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute, once per requested sub-environment."""
        value = getattr(self, attr_name) if attr_name == "render_mode" else \
            getattr(self.env, attr_name)
        return [value] * self._count(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> Sequence[bool]:
        return [False] * self._count(indices)


# =============================================================================================
# Loading and saving artifacts safely
# =============================================================================================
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

MAX_ZIP_MEMBER = 256 * 2**20  # bytes: a model of this project is ~1 MB; refuse zip bombs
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
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            big = [i.filename for i in infos if i.file_size > MAX_ZIP_MEMBER]
            if big:
                raise ArtifactError(str(path), f"member {big[0]}",
                                    f"an SB3 model whose members are at most {MAX_ZIP_MEMBER} "
                                    "bytes uncompressed")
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
    try:
        with np.load(path, allow_pickle=False) as npz:
            mean, var, count = (np.asarray(npz[k], dtype=np.float64)
                                for k in ("ret_mean", "ret_var", "ret_count"))
            returns = np.asarray(npz["returns"], dtype=np.float64)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise ArtifactError(str(path), "<unreadable>",
                            "an intact .npz of VecNormalize statistics (ret_mean, ret_var, "
                            f"ret_count, returns): {type(err).__name__}: {str(err)[:200]}"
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
