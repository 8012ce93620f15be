"""The JAX trainer's policy on disk and in numpy: ``model.npz`` + ``model.json``, no pickle.

``model.npz`` holds the flat float32 parameter arrays of :func:`uuv_marl.agents.jax_ppo.init_params`
(``pi0_w`` (F', H), ``pi0_b`` (H,), ..., ``vf…``, ``log_std`` (D,)) and the learner's
observation bounds (``space_low``, ``space_high`` (F',)); ``model.json`` says what it is
(``format``, ``version``, ``timesteps``, ``net_arch``). Both are read with
``allow_pickle=False`` / ``json``: loading runs no code from the file.

:class:`NumpyPolicy` is the deterministic policy (the mean action, clipped to [-1, 1]) as a
small numpy MLP with SB3's ``predict`` signature, so
:func:`uuv_marl.agents.evaluate.residual_policy`, the held-out evaluation and
``scripts/eval_residual.py`` use it like an SB3 model.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from uuv_marl.agents.jax_ppo import mlp
from uuv_marl.errors import ArtifactError
from uuv_marl.io import atomic_write_bytes, atomic_write_text

FORMAT, VERSION = "uuv_marl.jax_ppo", 1


class NumpyPolicy:
    """Deterministic residual policy from saved parameters (module docstring).

    Attributes: ``observation_space``, ``action_space`` (one vehicle's Box), ``params``.
    """

    def __init__(self, params: Mapping[str, np.ndarray], low: np.ndarray, high: np.ndarray,
                 timesteps: int = 0) -> None:
        self.params = {k: np.asarray(v, dtype=np.float32) for k, v in params.items()}
        d = self.params["log_std"].shape[0]
        self.observation_space = spaces.Box(np.asarray(low, np.float32),
                                            np.asarray(high, np.float32), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (d,), dtype=np.float32)
        self.num_timesteps = int(timesteps)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Mean actions (M, D) in [-1, 1] of observation rows (M, F') (SB3's signature; only
        deterministic actions)."""
        if not deterministic:
            raise ValueError("deterministic: got False; allowed: True (the saved JAX policy "
                             "acts with its mean)")
        x = np.asarray(obs, dtype=np.float32)
        return np.clip(mlp(np, self.params, "pi", x), -1.0, 1.0), None


def save_policy(path: Path, params: Mapping[str, Any], low: np.ndarray, high: np.ndarray,
                timesteps: int, net_arch: tuple[int, ...]) -> None:
    """Write ``path`` (.npz) and its ``.json`` sidecar atomically."""
    arrays: dict[str, Any] = {k: np.asarray(v, dtype=np.float32) for k, v in params.items()}
    arrays.update(space_low=np.asarray(low, np.float32), space_high=np.asarray(high, np.float32))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_text(path.with_suffix(".json"), json.dumps(
        {"format": FORMAT, "version": VERSION, "timesteps": int(timesteps),
         "net_arch": list(net_arch)}, indent=1))


def load_policy(path: Path) -> NumpyPolicy:
    """Read a policy written by :func:`save_policy`; ArtifactError names a damaged or foreign
    file."""
    meta_path = path.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        ok = meta.get("format") == FORMAT and meta.get("version") == VERSION
    except (OSError, ValueError, AttributeError) as err:
        raise ArtifactError(str(meta_path), "<unreadable>",
                            f"the JSON written next to a JAX-trained model ({err})") from None
    if not ok:
        raise ArtifactError(str(meta_path), str(meta)[:80],
                            f'{{"format": "{FORMAT}", "version": {VERSION}, ...}}')
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        low, high = arrays.pop("space_low"), arrays.pop("space_high")
        if "log_std" not in arrays or "pi0_w" not in arrays:
            raise KeyError("log_std / pi0_w")
    except (OSError, ValueError, KeyError) as err:
        raise ArtifactError(str(path), "<unreadable>",
                            f"an .npz of the JAX trainer's parameters ({err})") from None
    return NumpyPolicy(arrays, low, high, int(meta.get("timesteps", 0)))
