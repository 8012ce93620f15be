"""The JAX trainer's policy on disk and in numpy: ``model.npz`` + ``model.json``, no pickle.

``model.npz`` holds the flat float32 parameter arrays of :func:`uuv_marl.agents.jax_ppo.init_params`
(``pi0_w`` (F', H), ``pi0_b`` (H,), ..., ``vf…``, ``log_std`` (D,)) and the learner's
observation bounds (``space_low``, ``space_high`` (F',)); ``model.json`` says what it is
(``format``, ``version``, ``timesteps``, ``net_arch``). Both are read with
``allow_pickle=False`` / ``json``: loading runs no code from the file.

A ``policy: deepsets`` model (:mod:`uuv_marl.agents.set_policy`) holds that network's arrays
instead (``phi_pi0_w``, ..., ``rho_pi…``, the critic's: ``phi_vf…`` / ``rho_vf…`` of the
local critic, ``vf…`` of the central one) and model.json says so: ``policy: deepsets``,
``critic``, ``set_arch`` (``phi``, ``rho``, ``pool``) and ``set_layout`` (``head``, ``slot``,
``tail``: the entries of the vehicle's own part, of one slot and of the augmented tail;
``flags``: the offsets in a slot of its validity flags). The number of slots is not part of
the model: the bounds saved are those of the K slots it was trained with, and
:meth:`NumpyPolicy.space_for` repeats the slot's bounds for any other K.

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

from uuv_marl.agents.config import (
    CRITICS,
    MAX_LAYERS,
    MAX_WIDTH,
    POLICIES,
    POOLS,
    SetArchSection,
)
from uuv_marl.agents.jax_ppo import OBS_CLIP, mlp
from uuv_marl.agents.set_policy import SetLayout, SetNet
from uuv_marl.errors import ArtifactError
from uuv_marl.io import atomic_write_bytes, atomic_write_text, load_npz, read_json_file

FORMAT, VERSION = "uuv_marl.jax_ppo", 1


class NumpyPolicy:
    """Deterministic residual policy from saved parameters (module docstring).

    Attributes: ``observation_space``, ``action_space`` (one vehicle's Box), ``params``,
    ``net`` (the deepsets network; None: the MLP of ``pi…``).
    """

    def __init__(self, params: Mapping[str, np.ndarray], low: np.ndarray, high: np.ndarray,
                 timesteps: int = 0, net: SetNet | None = None) -> None:
        self.params = {k: np.asarray(v, dtype=np.float32) for k, v in params.items()}
        self.net = net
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
        if "obs_mean" in self.params:  # trained with normalize_observation
            x = np.clip((x - self.params["obs_mean"]) / self.params["obs_std"],
                        -OBS_CLIP, OBS_CLIP).astype(np.float32)
        mean = (mlp(np, self.params, "pi", x) if self.net is None
                else self.net.apply(np, self.params, "pi", x))
        return np.clip(mean, -1.0, 1.0), None

    @property
    def any_slots(self) -> bool:
        """Whether this policy reads any number of neighbour slots (a deepsets policy)."""
        return self.net is not None

    def space_for(self, width: int) -> spaces.Box:
        """The observation space this policy reads in rows of ``width`` entries: a deepsets
        policy's with its slot bounds repeated for the slots of that width; otherwise (an
        MLP, a width no number of slots gives, a model trained without slots) its own."""
        own = self.observation_space
        lay = None if self.net is None else self.net.layout
        k = None if lay is None else lay.slots(width)
        if lay is None or k is None or lay.slots(own.shape[0]) == 0:
            return own

        def tiled(bound: np.ndarray) -> np.ndarray:
            slot = bound[lay.head:lay.head + lay.slot]
            return np.concatenate([bound[:lay.head], np.tile(slot, k),
                                   bound[bound.shape[0] - lay.tail:]])

        return spaces.Box(tiled(own.low), tiled(own.high), dtype=np.float32)


def save_policy(path: Path, params: Mapping[str, Any], low: np.ndarray, high: np.ndarray,
                timesteps: int, net_arch: tuple[int, ...], net: SetNet | None = None,
                critic: str = "local") -> None:
    """Write ``path`` (.npz) and its ``.json`` sidecar atomically; ``net``: a deepsets
    policy's network (its sizes and layout go to the sidecar, with ``critic``)."""
    arrays: dict[str, Any] = {k: np.asarray(v, dtype=np.float32) for k, v in params.items()}
    arrays.update(space_low=np.asarray(low, np.float32), space_high=np.asarray(high, np.float32))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
    meta: dict[str, Any] = {"format": FORMAT, "version": VERSION, "timesteps": int(timesteps),
                            "net_arch": list(net_arch)}
    if net is not None:
        meta.update(policy="deepsets", critic=critic, **net.meta())
    if "obs_mean" in arrays:
        meta["normalize_observation"] = True
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1))


#: the widest hidden layer and the deepest network a saved policy may have
MAX_DEPTH = MAX_LAYERS
#: the largest part (head, slot, tail) of a saved deepsets policy's layout
MAX_PART = 10**6


def _count(value: Any, low: int, high: int) -> bool:
    """``value`` is an int (not a bool) in [low, high]."""
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _widths(arch: Any, least: int) -> bool:
    """``arch`` is a list of ``least`` to :data:`MAX_DEPTH` layer widths in [1, MAX_WIDTH]."""
    return (isinstance(arch, list) and least <= len(arch) <= MAX_DEPTH
            and all(_count(h, 1, MAX_WIDTH) for h in arch))


def _meta_problem(meta: Any) -> tuple[str, Any, str] | None:
    """(key, value, what is allowed) of what is wrong with model.json, or None."""
    if not isinstance(meta, dict) or meta.get("format") != FORMAT \
            or meta.get("version") != VERSION:
        return "format", str(meta)[:80], f'{{"format": "{FORMAT}", "version": {VERSION}, ...}}'
    steps = meta.get("timesteps", 0)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        return "timesteps", steps, "a whole number >= 0"
    arch = meta.get("net_arch")
    if not _widths(arch, 0):
        return "net_arch", arch, f"a list of at most {MAX_DEPTH} layer widths in [1, {MAX_WIDTH}]"
    policy = meta.get("policy", "mlp")
    if policy not in POLICIES:
        return "policy", policy, f"one of {list(POLICIES)} (absent: mlp)"
    if meta.get("normalize_observation", False) is not True and "normalize_observation" in meta:
        return ("normalize_observation", meta["normalize_observation"],
                "true (the model carries obs_mean and obs_std) or absent")
    return _set_meta_problem(meta) if policy == "deepsets" else None


def _set_meta_problem(meta: dict[str, Any]) -> tuple[str, Any, str] | None:
    """(key, value, what is allowed) of what is wrong with a deepsets model.json, or None."""
    if meta.get("critic") not in CRITICS:
        return "critic", meta.get("critic"), f"one of {list(CRITICS)}"
    arch = meta.get("set_arch")
    if not isinstance(arch, dict) or sorted(arch) != ["phi", "pool", "rho"]:
        return "set_arch", arch, "a mapping of phi, rho and pool"
    for name in ("phi", "rho"):
        if not _widths(arch[name], 1):
            return (f"set_arch.{name}", arch[name],
                    f"a list of 1 to {MAX_DEPTH} layer widths in [1, {MAX_WIDTH}]")
    if arch["pool"] not in POOLS:
        return "set_arch.pool", arch["pool"], f"one of {list(POOLS)}"
    lay = meta.get("set_layout")
    if not isinstance(lay, dict) or sorted(lay) != ["flags", "head", "slot", "tail"]:
        return "set_layout", lay, "a mapping of head, slot, tail and flags"
    for name, low in (("head", 0), ("slot", 1), ("tail", 0)):
        if not _count(lay[name], low, MAX_PART):
            return f"set_layout.{name}", lay[name], f"an integer in [{low}, {MAX_PART}]"
    flags = lay["flags"]
    if not (isinstance(flags, list) and all(_count(a, 0, lay["slot"] - 1) for a in flags)
            and 1 <= len(flags) == len(set(flags))):
        return ("set_layout.flags", flags,
                f"a list of distinct offsets in [0, {lay['slot'] - 1}] (set_layout.slot - 1)")
    return None


def _set_net(meta: dict[str, Any]) -> SetNet | None:
    """The deepsets network a checked model.json describes (None: an MLP)."""
    if meta.get("policy", "mlp") != "deepsets":
        return None
    arch, lay = meta["set_arch"], meta["set_layout"]
    return SetNet(SetLayout(lay["head"], lay["slot"], lay["tail"], tuple(lay["flags"])),
                  SetArchSection(tuple(arch["phi"]), tuple(arch["rho"]), arch["pool"]))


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


def expected_shapes(arrays: Mapping[str, np.ndarray], net_arch: list[int],
                    net: SetNet | None = None, critic: str = "local"
                    ) -> dict[str, tuple[int | None, ...]]:
    """{entry: shape} of a model.npz of ``net_arch``: the policy MLP F' -> hidden -> D (F'
    from ``space_low``, D from ``log_std``), the value MLP (its input and output free: the
    central critic), the bounds and ``log_std``. With ``net`` (deepsets): that network's
    actor and, per ``critic``, its local critic or the central critic's MLP."""
    f, d = (_length(arrays.get(name)) for name in ("space_low", "log_std"))
    shapes: dict[str, tuple[int | None, ...]] = {"space_low": (f,), "space_high": (f,),
                                                 "log_std": (d,)}
    if net is None:
        return {**shapes, **_layer_shapes("pi", [f, *net_arch, d]),
                **_layer_shapes("vf", [None, *net_arch, None])}
    nets = {**net.sizes("pi", d), **({} if critic == "central" else net.sizes("vf", 1))}
    for name, sizes in nets.items():
        shapes.update(_layer_shapes(name, list(sizes)))
    if critic == "central":
        shapes.update(_layer_shapes("vf", [None, *net_arch, None]))
    return shapes


def _array_problem(arrays: Mapping[str, np.ndarray], meta: dict[str, Any]
                   ) -> tuple[str, Any, str] | None:
    """(entry, value, what is allowed) of what is wrong with model.npz's arrays (for the
    checked ``meta`` of model.json), or None."""
    net_arch, net = meta["net_arch"], _set_net(meta)
    shapes = expected_shapes(arrays, net_arch, net, meta.get("critic", "local"))
    if meta.get("normalize_observation"):  # the running statistics of the observation
        f = _length(arrays.get("space_low"))
        shapes.update(obs_mean=(f,), obs_std=(f,))
    missing, extra = sorted(set(shapes) - set(arrays)), sorted(set(arrays) - set(shapes))
    what = (f"net_arch {net_arch}" if net is None
            else f"set_arch {meta['set_arch']}, critic {meta['critic']}")
    if missing or extra:
        return ((missing or extra)[0], "<missing>" if missing else "<extra>",
                f"exactly the entries {sorted(shapes)} ({what} of model.json)")
    for name, want in shapes.items():
        got = arrays[name]
        if got.dtype.kind != "f" or got.ndim != len(want) or any(
                w is not None and g != w for g, w in zip(got.shape, want, strict=True)):
            return name, f"{got.dtype} {got.shape}", f"float of shape {want} (None: any)"
        if not np.isfinite(got).all():
            return name, "<not finite>", "finite numbers"
    if "obs_std" in shapes and not (arrays["obs_std"] > 0).all():
        return "obs_std", "<not positive>", "standard deviations > 0"
    if not (arrays["space_low"] <= arrays["space_high"]).all() or arrays["space_low"].size == 0:
        return "space_low", "<above space_high>", "bounds with low <= high"
    if net is not None and net.layout.slots(arrays["space_low"].shape[0]) is None:
        lay = net.layout
        return ("space_low", f"{arrays['space_low'].shape[0]} entries",
                f"{lay.head} + K x {lay.slot} + {lay.tail} entries (set_layout of model.json)")
    return None


def load_policy(path: Path) -> NumpyPolicy:
    """Read a policy written by :func:`save_policy`, every entry checked before use:
    model.json's format, timesteps and net_arch (a deepsets model's critic, set_arch and
    set_layout); model.npz's archive limits and array headers
    (:func:`uuv_marl.io.load_npz`), then exactly the entries of that net_arch, their shapes
    and finite values. ArtifactError names the file and the entry."""
    meta_path = path.with_suffix(".json")
    meta = read_json_file(meta_path, "the JSON written next to a JAX-trained model")
    problem = _meta_problem(meta)
    if problem:
        key, value, allowed = problem
        raise ArtifactError(f"{meta_path}: {key}", value, allowed)
    arrays = load_npz(path, "an .npz of the JAX trainer's parameters")
    problem = _array_problem(arrays, meta)
    if problem:
        key, value, allowed = problem
        raise ArtifactError(f"{path}: {key}", value, allowed)
    low, high = arrays.pop("space_low"), arrays.pop("space_high")
    return NumpyPolicy(arrays, low, high, meta.get("timesteps", 0), _set_net(meta))
