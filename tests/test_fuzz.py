"""A short seeded fuzz of every view (issue 24): configs drawn from the documented ranges
(:data:`uuv_marl.ranges.RANGES`), actions of every dtype, shape and value, and calls in
random order (reset, step, close, step after close). Each call either gives finite
observations and rewards or raises a clear error: ConfigError / ValueError / TypeError /
RuntimeError whose message names what was wrong. Any other exception, or a NaN / inf in an
output, fails. Seeded, so a failure replays.

The numpy views (PettingZoo, Gymnasium, the vector env and its Gymnasium-contract view) get
random calls on 40 drawn configs. The views that compile (torch, TorchRL, the JAX vector
env, the jitted functional env) get one drawn config and every kind of action once, in
random order: their cost is compiling (JAX compiles each eager operation of the first
reset once per shape, so the JAX vector env runs one copy, the functional env's shapes,
and the functional env then reuses those programs). About 20 s on a loaded 2-core machine,
most of it JAX compiling."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.config import Config
from uuv_marl.errors import ConfigError
from uuv_marl.ranges import RANGES

#: a complex action cast to real drops its imaginary part silently: a failure here
pytestmark = pytest.mark.filterwarnings("error::numpy.exceptions.ComplexWarning")
CLEAR = (ConfigError, ValueError, TypeError, RuntimeError)
#: a clear message names the field, the call or the input it refuses
NAMES = ("action", "()", ": got", "allowed", "seed", "options")
TOP_LEVEL = ("dt", "tau_max", "collision_radius", "safety_radius")
SEED = 2024


# ------------------------------------------------------------------------ configs
def _draw(rng: np.random.Generator, key: str) -> float:
    """A number in the documented range of ``key``: an end, or log-uniform inside."""
    lo, hi, _, lo_open = RANGES[key]
    low = max(lo, hi * 1e-6) if lo_open or lo <= 0 else lo
    pick = rng.integers(4)
    if pick == 0:
        return hi
    if pick == 1:
        return low
    return float(math.exp(rng.uniform(math.log(low), math.log(hi))))


def draw_config(rng: np.random.Generator) -> Config | ConfigError:
    """A small scenario with every top-level number drawn from its range (or the
    ConfigError a cross-field rule gives, which must name a field)."""
    base = str(rng.choice(["formation_2d", "formation_3d", "paper_2d"]))
    overrides: dict[str, Any] = {"max_cycles": int(rng.integers(1, 5))}
    if base != "paper_2d":
        overrides["n_vehicles"] = int(rng.integers(1, 5))
    for key in TOP_LEVEL:
        if rng.random() < 0.5:
            overrides[key] = _draw(rng, key)
    try:
        return load_config(base, **overrides)
    except ConfigError as err:
        return err


# ------------------------------------------------------------------------ actions
def _action_kinds(rng: np.random.Generator, shape: tuple[int, ...]) -> list[Callable[[], Any]]:
    """Every kind of action for ``shape``: real in range, out of range, every dtype, NaN /
    inf, the wrong shape, or not numbers at all."""
    values = rng.uniform(-2.0, 2.0, shape)
    return [
        lambda: values,
        lambda: values.astype(np.float32),
        lambda: values.astype(np.float16),
        lambda: np.rint(values).astype(np.int64),
        lambda: np.rint(values).astype(np.int8),
        lambda: np.abs(np.rint(values)).astype(np.uint8),
        lambda: values > 0,
        lambda: values + 1j,
        lambda: np.where(values > 1, np.nan, values),
        lambda: np.where(values < -1, -np.inf, values),
        lambda: np.full(shape, 1e308),
        lambda: values.reshape(-1)[:-1] if values.size > 1 else np.zeros(3),
        lambda: values[..., None],
        lambda: np.full(shape, "x"),
        lambda: np.full(shape, None, dtype=object),
        lambda: values.tolist(),
        lambda: None,
    ]


#: how many kinds of action :func:`draw_action` draws from
KINDS = len(_action_kinds(np.random.default_rng(0), (1,)))


def draw_action(rng: np.random.Generator, shape: tuple[int, ...], kind: int | None = None
                ) -> Any:
    """An action for ``shape`` of kind ``kind`` (an index of :func:`_action_kinds`), or of a
    random kind."""
    kinds = _action_kinds(rng, shape)
    return kinds[int(rng.integers(len(kinds))) if kind is None else kind]()


# ------------------------------------------------------------------------ views
class View:
    """One view behind the same calls: ``reset``, ``step(action array)``, ``close``."""

    shape: tuple[int, ...]

    def reset(self, seed: int) -> Any:
        raise NotImplementedError

    def step(self, action: Any) -> tuple[Any, Any]:
        raise NotImplementedError

    def close(self) -> None:
        self.env.close()


class Parallel(View):
    def __init__(self, cfg: Config) -> None:
        from uuv_marl.envs.formation_v0 import FormationParallelEnv
        self.env = FormationParallelEnv(cfg)
        self.shape = (cfg.n_vehicles, cfg.n_dof)

    def reset(self, seed: int) -> Any:
        obs, _ = self.env.reset(seed=seed)
        return list(obs.values())

    def step(self, action: Any) -> tuple[Any, Any]:
        per_agent = action if not hasattr(action, "__len__") or len(action) != self.shape[0] \
            else {a: action[i] for i, a in enumerate(self.env.possible_agents)}
        obs, rew, *_ = self.env.step(per_agent)
        return list(obs.values()), list(rew.values())


class Centralized(View):
    def __init__(self, cfg: Config) -> None:
        from uuv_marl.wrappers import CentralizedFormationEnv
        self.env = CentralizedFormationEnv(cfg)
        self.shape = (cfg.n_vehicles * cfg.n_dof,)

    def reset(self, seed: int) -> Any:
        return self.env.reset(seed=seed)[0]

    def step(self, action: Any) -> tuple[Any, Any]:
        obs, rew, *_ = self.env.step(action)
        return obs, rew


class Vector(View):
    def __init__(self, cfg: Config, backend: str, copies: int = 2) -> None:
        from uuv_marl.vector import FormationVectorEnv
        self.env = FormationVectorEnv(cfg, num_envs=copies, backend=backend)
        self.shape = (copies, cfg.n_vehicles, cfg.n_dof)
        self.convert = _converter(backend)

    def reset(self, seed: int) -> Any:
        return self.env.reset(seed=seed)[0]

    def step(self, action: Any) -> tuple[Any, Any]:
        obs, rew, *_ = self.env.step(self.convert(action))
        return obs, rew


class Joint(View):
    """The Gymnasium-contract vector view (team reward)."""

    def __init__(self, cfg: Config) -> None:
        from uuv_marl.vector import JointVectorEnv
        self.env = JointVectorEnv(cfg, num_envs=2)
        self.shape = (2, cfg.n_vehicles, cfg.n_dof)

    def reset(self, seed: int) -> Any:
        return self.env.reset(seed=seed)[0]

    def step(self, action: Any) -> tuple[Any, Any]:
        obs, rew, *_ = self.env.step(action)
        return obs, rew


class TorchRL(View):
    def __init__(self, cfg: Config) -> None:
        from uuv_marl.agents.torchrl_env import FormationTorchRLEnv
        self.env = FormationTorchRLEnv(cfg, num_envs=2, seed=0)
        self.shape = (2, cfg.n_vehicles, cfg.n_dof)
        self.td: Any = None

    def reset(self, seed: int) -> Any:
        self.td = self.env.reset()
        return self.td["agents", "observation"]

    def step(self, action: Any) -> tuple[Any, Any]:
        if self.td is None:
            self.td = self.env.reset()  # TorchRL steps a tensordict that reset made
        action = _converter("torch")(action)
        if getattr(action, "shape", None) != self.shape:
            # TensorDict itself refuses it in set(), before the env sees it
            raise ValueError("action: not a tensor of the action spec's shape")
        td = self.td.clone()
        td.set(("agents", "action"), action)
        out = self.env.step(td)["next"]
        return out["agents", "observation"], out["agents", "reward"]


class Functional(View):
    """The functional env under ``jax.jit`` (one compiled step for the numeric actions)."""

    def __init__(self, cfg: Config) -> None:
        import jax

        from uuv_marl.functional import FunctionalEnv
        self.env = FunctionalEnv(cfg)
        self.shape = (cfg.n_vehicles, cfg.n_dof)
        self.jit_step = jax.jit(self.env.step)
        self.state: Any = None

    def reset(self, seed: int) -> Any:
        import jax
        obs, state = self.env.reset(jax.random.key(seed))
        # committed to the device as the jitted step's outputs are: else the step's first
        # call (on the eager reset's uncommitted arrays) compiles a program of its own
        self.state = jax.device_put(state, jax.devices()[0])
        return obs

    def step(self, action: Any) -> tuple[Any, Any]:
        if self.state is None:
            raise RuntimeError("step() before reset() (the functional env has no state)")
        # a user's jitted program takes arrays: a list of numbers becomes one first
        arr = _converter("jax")(np.asarray(action) if isinstance(action, list) else action)
        numeric = getattr(arr, "dtype", None) is not None and arr.dtype.kind in "fiu"
        if numeric:  # a user's jitted program sees one dtype (each new one would compile)
            arr = arr.astype("float32")
        step = self.jit_step if numeric else self.env.step  # eager: refuses the rest
        obs, self.state, reward, _, info = step(None, self.state, arr)
        assert int(info["nonfinite_actions"]) >= 0
        return obs, reward

    def close(self) -> None:
        pass


def _converter(backend: str) -> Callable[[Any], Any]:
    """numpy -> the backend's array where it converts; anything else as it is."""
    if backend == "numpy":
        return lambda a: a
    if backend == "jax":
        import jax.numpy as jnp
        as_array: Callable[[Any], Any] = jnp.asarray
    else:
        import torch
        as_array = torch.as_tensor

    def convert(a: Any) -> Any:
        if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiubc":
            return a
        return as_array(a)
    return convert


# ------------------------------------------------------------------------ the check
def _finite(*arrays: Any) -> None:
    for x in arrays:
        host = np.asarray([np.asarray(_host(v), dtype=np.float64) for v in x]) \
            if isinstance(x, list) else np.asarray(_host(x), dtype=np.float64)
        assert np.isfinite(host).all(), host


def _host(x: Any) -> Any:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else x


def _clear(err: BaseException, call: str) -> None:
    assert isinstance(err, CLEAR), (call, type(err), err)
    text = str(err)
    assert 0 < len(text) < 2000 and any(n in text for n in NAMES), (call, text)


def _call(view: View, rng: np.random.Generator, call: str, kind: int | None = None) -> None:
    """One call on ``view``: a finite result or a clear error."""
    try:
        if call == "reset":
            _finite(view.reset(int(rng.integers(0, 2**31))))
        elif call == "step":
            _finite(*view.step(draw_action(rng, view.shape, kind)))
        else:
            view.close()
    except AssertionError:
        raise
    except Exception as err:  # noqa: BLE001 - classified by _clear
        _clear(err, call)


def exercise(view: View, rng: np.random.Generator, calls: int) -> None:
    """``calls`` random calls on ``view`` with random actions; each a finite result or a
    clear error."""
    for _ in range(calls):
        _call(view, rng, str(rng.choice(["reset", "step", "close"], p=[.2, .75, .05])))


def exercise_every_kind(view: View, rng: np.random.Generator) -> None:
    """Every kind of action once on ``view`` (the views that compile: each kind costs its
    first call, so each is drawn once rather than by chance), in random order: a step
    before any reset, a reset, the kinds with more resets among them, then close and a
    step and a reset after it."""
    _call(view, rng, "step", int(rng.integers(KINDS)))
    _call(view, rng, "reset")
    for kind in rng.permutation(KINDS):
        if rng.random() < 0.2:
            _call(view, rng, "reset")
        _call(view, rng, "step", int(kind))
    for call in ("close", "step", "reset"):
        _call(view, rng, call)


def test_numpy_views_fuzzed_over_drawn_configs() -> None:
    rng = np.random.default_rng(SEED)
    built = 0
    for _ in range(40):
        cfg = draw_config(rng)
        if isinstance(cfg, ConfigError):
            assert cfg.field.split(".")[0] in RANGES or "." in cfg.field or cfg.field in (
                "n_vehicles", "initial.positions"), cfg
            continue
        built += 1
        for make in (Parallel, Centralized, lambda c: Vector(c, "numpy"), Joint):
            exercise(make(cfg), rng, 15)
    assert built >= 20  # the draws reach the views, not only the config errors


def _one_config() -> Config:
    """One drawn config that loads, for the compiled views (each compiles once)."""
    rng = np.random.default_rng(SEED + 1)
    while isinstance(cfg := draw_config(rng), ConfigError):
        pass
    return cfg


@pytest.mark.parametrize("view", ["torch", "torchrl", "jax", "functional"])
def test_compiled_and_torch_views_fuzzed(view: str) -> None:
    pytest.importorskip("torchrl" if view == "torchrl" else view.replace("functional", "jax"))
    cfg = _one_config()
    rng = np.random.default_rng(SEED + 2)
    if view == "functional":
        import jax
        old = jax.config.jax_enable_x64
        jax.config.update("jax_enable_x64", True)
        try:
            exercise_every_kind(Functional(cfg), rng)
        finally:
            jax.config.update("jax_enable_x64", old)
        return
    # jax: one copy, the functional view's shapes, so that its eager reset reuses the
    # operations compiled here (each eager JAX operation compiles once per shape)
    made = TorchRL(cfg) if view == "torchrl" else Vector(cfg, view, 1 if view == "jax" else 2)
    exercise_every_kind(made, rng)
