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
from uuv_marl.io import atomic_write_bytes, atomic_write_text, load_npz, read_json_file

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


#: the widest hidden layer and the deepest network a saved policy may have
MAX_WIDTH, MAX_DEPTH = 4096, 16


def _meta_problem(meta: Any) -> tuple[str, Any, str] | None:
    """(key, value, what is allowed) of what is wrong with model.json, or None."""
    if not isinstance(meta, dict) or meta.get("format") != FORMAT \
            or meta.get("version") != VERSION:
        return "format", str(meta)[:80], f'{{"format": "{FORMAT}", "version": {VERSION}, ...}}'
    steps = meta.get("timesteps", 0)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        return "timesteps", steps, "a whole number >= 0"
    arch = meta.get("net_arch")
    if not (isinstance(arch, list) and len(arch) <= MAX_DEPTH and all(
            isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= MAX_WIDTH
            for h in arch)):
        return "net_arch", arch, f"a list of at most {MAX_DEPTH} layer widths in [1, {MAX_WIDTH}]"
    return None


def _layer_shapes(net: str, sizes: list[int | None]) -> dict[str, tuple[int | None, ...]]:
    """{name: shape} of the MLP ``net`` through ``sizes`` (None: any size)."""
    shapes: dict[str, tuple[int | None, ...]] = {}
    for i in range(len(sizes) - 1):
        shapes[f"{net}{i}_w"] = (sizes[i], sizes[i + 1])
        shapes[f"{net}{i}_b"] = (sizes[i + 1],)
    return shapes


def _length(array: np.ndarray | None) -> int:
    """The length of a 1-D array (0 for anything else)."""
    return array.shape[0] if isinstance(array, np.ndarray) and array.ndim == 1 else 0


def expected_shapes(arrays: Mapping[str, np.ndarray], net_arch: list[int]
                    ) -> dict[str, tuple[int | None, ...]]:
    """{entry: shape} of a model.npz of ``net_arch``: the policy MLP F' -> hidden -> D (F'
    from ``space_low``, D from ``log_std``), the value MLP (its input and output free: the
    central critic), the bounds and ``log_std``."""
    f, d = (_length(arrays.get(name)) for name in ("space_low", "log_std"))
    return {"space_low": (f,), "space_high": (f,), "log_std": (d,),
            **_layer_shapes("pi", [f, *net_arch, d]),
            **_layer_shapes("vf", [None, *net_arch, None])}


def _array_problem(arrays: Mapping[str, np.ndarray], net_arch: list[int]
                   ) -> tuple[str, Any, str] | None:
    """(entry, value, what is allowed) of what is wrong with model.npz's arrays, or None."""
    shapes = expected_shapes(arrays, net_arch)
    missing, extra = sorted(set(shapes) - set(arrays)), sorted(set(arrays) - set(shapes))
    if missing or extra:
        return ((missing or extra)[0], "<missing>" if missing else "<extra>",
                f"exactly the entries {sorted(shapes)} (net_arch {net_arch} of model.json)")
    for name, want in shapes.items():
        got = arrays[name]
        if got.dtype.kind != "f" or got.ndim != len(want) or any(
                w is not None and g != w for g, w in zip(got.shape, want, strict=True)):
            return name, f"{got.dtype} {got.shape}", f"float of shape {want} (None: any)"
        if not np.isfinite(got).all():
            return name, "<not finite>", "finite numbers"
    if not (arrays["space_low"] <= arrays["space_high"]).all() or arrays["space_low"].size == 0:
        return "space_low", "<above space_high>", "bounds with low <= high"
    return None


def load_policy(path: Path) -> NumpyPolicy:
    """Read a policy written by :func:`save_policy`, every entry checked before use:
    model.json's format, timesteps and net_arch; model.npz's archive limits and array headers
    (:func:`uuv_marl.io.load_npz`), then exactly the entries of that net_arch, their shapes
    and finite values. ArtifactError names the file and the entry."""
    meta_path = path.with_suffix(".json")
    meta = read_json_file(meta_path, "the JSON written next to a JAX-trained model")
    problem = _meta_problem(meta)
    if problem:
        key, value, allowed = problem
        raise ArtifactError(f"{meta_path}: {key}", value, allowed)
    arrays = load_npz(path, "an .npz of the JAX trainer's parameters")
    problem = _array_problem(arrays, meta["net_arch"])
    if problem:
        key, value, allowed = problem
        raise ArtifactError(f"{path}: {key}", value, allowed)
    low, high = arrays.pop("space_low"), arrays.pop("space_high")
    return NumpyPolicy(arrays, low, high, meta.get("timesteps", 0))
