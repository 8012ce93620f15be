"""A native batched TorchRL env on the torch backend of the simulator core (like ``VmasEnv``).

``FormationTorchRLEnv`` runs B copies of the fleet as torch tensors on one device (CPU or
CUDA) through the pure functions of :class:`uuv_marl.core.Sim`; no process per copy, no numpy
round trip. TorchRL conventions, as in ``torchrl.envs.libs.vmas.VmasEnv``:

    batch_size [B]; one group "agents" = uuv_0 .. uuv_{N-1}
    ("agents", "observation")     [B, N, F]  Bounded by the env's Box (sim.obs_low/obs_high)
    ("agents", "action")          [B, N, D]  Bounded(-1, 1); clipped, τ = τ_max ⊙ a; NaN or
                                             inf refused (ValueError naming agent and copy)
    ("agents", "reward")          [B, N, 1]
    ("agents", "info", key)       [B, N, 1]  every key of Sim.info_keys (INFO_KEYS, + COMM_INFO_KEYS
                                             with communication), at reset too
    done, terminated, truncated   [B, 1]     bool (all vehicles of a copy end together)
    "state"                       [B, S]     only with ``state=True``: the global state of
                                             the PettingZoo env's ``state()`` (S = 3ND + 2D,
                                             :mod:`uuv_marl.agents.global_state`), for centralized
                                             critics (BenchMARL's MAPPO reads it)

The core is batch-last ((N, ·, B), :mod:`uuv_marl.core.sim`); the transposes to TorchRL's
[B, N, ·] happen here, once per output. The step does not autoreset: TorchRL resets ended
copies itself through ``_reset`` with a ``"_reset"`` mask [B, 1] (``step_and_maybe_reset``,
collectors), which calls ``Sim.reset(state, mask)`` and touches only the masked copies. A
copy's episode ends with ``truncated`` at ``max_cycles`` (or ``terminated``), as in every view;
a ``step`` before that copy is reset is refused (RuntimeError), instead of integrating past
the end.

Seeding: ``seed=s`` (constructor or ``set_seed``) gives copy i the key of
``SeedSequence(s).spawn(B)[i]``, exactly as ``uuv_marl.fleet.Fleet.reset(seed=s)`` and the
vector env do, so the float64 env reproduces the numpy path (tests/test_torchrl_native.py).
The first reset after seeding starts episode 0 of every copy; each later reset of a copy
starts its next episode. ``seed=None``: fresh entropy.

dtype: float32 (the default, TorchRL's usual) or float64 (state, observations, rewards and
infos alike). ``compile_step=True`` wraps the non-resetting step in ``torch.compile`` (the
first step compiles; ``compile_seconds`` holds how long it took). Note: TorchRL's own
``compile=`` constructor keyword, consumed by EnvBase, compiles the whole
``step_and_maybe_reset`` instead.

Compilation and array_api_compat: through ``array_api_compat.torch`` the step has 29 graph
breaks — its two-argument wrappers (``minimum``, ``maximum``, ``where``, ...) turn a Python
scalar into a tensor via ``torch.result_type``, which returns a dtype that Dynamo cannot trace,
and its ``clip`` calls ``array_namespace`` — so the compiled step is no faster than eager. With
``compile_step=True`` the Sim is therefore built on :func:`compile_namespace`: the same
namespace with those few functions replaced by the native torch ops (one graph, no break).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data.tensor_specs import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.common import EnvBase

from uuv_marl.agents.global_state import global_state
from uuv_marl.config import Config, load_config
from uuv_marl.core import Sim, State, initial_keys, namespace
from uuv_marl.core.backend import check_real_action, torch_compile_namespace
from uuv_marl.fleet import Fleet, SeedLike, check_finite_action, seed_sequences

__all__ = ["FormationTorchRLEnv"]

XP = namespace("torch")
DTYPES = (torch.float32, torch.float64)


def compile_namespace() -> Any:
    """The torch namespace ``torch.compile`` traces without graph breaks
    (:func:`uuv_marl.core.backend.torch_compile_namespace`)."""
    return torch_compile_namespace()


def _map_state(fn: Callable[[torch.Tensor], torch.Tensor], state: State) -> State:
    """Apply ``fn`` to every tensor of a State (the ``dist`` tuple may hold None; the other
    features' states are in the ``extra`` dict)."""
    def one(x: Any) -> Any:
        if x is None:
            return None
        if isinstance(x, tuple):
            return tuple(one(y) for y in x)
        if isinstance(x, dict):
            return {k: one(y) for k, y in x.items()}
        return fn(x)
    return State(*(one(f) for f in state))


class FormationTorchRLEnv(EnvBase):
    """B copies of a uuv-marl fleet as one batched TorchRL env (see the module docstring).

    Args:
        config: a bundled config name, a path, a mapping or a Config (``load_config``).
        num_envs: number of copies B >= 1 (the env's batch_size is [B]).
        device: torch device of every tensor ("cpu", "cuda", ...).
        dtype: torch.float32 (default) or torch.float64.
        seed: int >= 0, a list of B ints, or None (fresh entropy); see :meth:`set_seed`.
        compile_step: wrap the step function in ``torch.compile`` (off by default).
        group: the name of the agents' group (default "agents", as VmasEnv).
        state: also output the global state ``"state"`` [B, S] (off by default).
        **overrides: config overrides (``load_config(config, **overrides)``).
    """

    def __init__(self, config: str | Path | Mapping[str, Any] | Config = "paper_3d",
                 num_envs: int = 1, device: Any = "cpu", dtype: torch.dtype = torch.float32,
                 seed: SeedLike = None, compile_step: bool = False, group: str = "agents",
                 state: bool = False, **overrides: Any) -> None:
        if (not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool)
                or num_envs < 1):
            raise ValueError(f"num_envs: got {num_envs!r}; allowed: an integer >= 1")
        if dtype not in DTYPES:
            raise ValueError(f"dtype: got {dtype!r}; allowed: torch.float32 or torch.float64")
        cfg = load_config(config, **overrides)
        super().__init__(device=torch.device(device), batch_size=torch.Size([int(num_envs)]),
                         allow_done_after_reset=True)
        self.cfg, self.num_envs, self.dtype, self.group = cfg, int(num_envs), dtype, group
        self.compile_step, self.with_state = bool(compile_step), bool(state)
        self._xp = compile_namespace() if self.compile_step else XP
        self.sim = Sim(cfg, self._xp, dtype=dtype, device=self.device)
        self.n_agents, self.n_dof = cfg.n_vehicles, cfg.n_dof
        self.agent_names = [f"uuv_{i}" for i in range(self.n_agents)]
        self.group_map = {group: list(self.agent_names)}
        self.compile_seconds: float | None = None
        self._step_fn: Callable[..., Any] = self._core_step
        if self.compile_step:
            self._step_fn = torch.compile(self._core_step, dynamic=False)
        self._make_specs()
        self._keys: torch.Tensor | None = None
        self._state: State | None = None
        self._ended = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        self._set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The Box bounds (N, F) in the env dtype.

        sim.obs_low/obs_high are float32; a float64 observation clipped at a float64 bound
        can exceed its float32 rounding by half an ulp, so for float64 the nonzero bounds are
        widened outward by one float32 ulp.
        """
        low, high = self.sim.obs_low, self.sim.obs_high
        if self.dtype == torch.float64:
            low = np.where(low != 0, np.nextafter(low, np.float32(-np.inf)), low)
            high = np.where(high != 0, np.nextafter(high, np.float32(np.inf)), high)
        shape = (self.n_agents, low.shape[0])
        conv = lambda x: torch.as_tensor(  # noqa: E731
            np.broadcast_to(x.astype(np.float64), shape).copy(), dtype=self.dtype,
            device=self.device)
        return conv(low), conv(high)

    def _make_specs(self) -> None:
        n, d, f = self.n_agents, self.n_dof, self.sim.obs_low.shape[0]
        dev, g = self.device, self.group
        low, high = self._bounds()
        info = Composite({k: Unbounded(shape=(n, 1), dtype=self.dtype, device=dev)
                          for k in self.sim.info_keys}, shape=(n,), device=dev)
        observations: dict[str, Any] = {g: Composite({
            "observation": Bounded(low=low, high=high, shape=(n, f), dtype=self.dtype,
                                   device=dev),
            "info": info}, shape=(n,), device=dev)}
        if self.with_state:
            low_s, high_s = (torch.as_tensor(x, device=dev)
                             for x in Fleet(self.cfg, 1).state_bounds())
            observations["state"] = Bounded(low=low_s, high=high_s, shape=low_s.shape,
                                            dtype=torch.float32, device=dev)
        self.full_observation_spec_unbatched = Composite(observations, device=dev)
        self.full_action_spec_unbatched = Composite({g: Composite({
            "action": Bounded(low=-1.0, high=1.0, shape=(n, d), dtype=self.dtype, device=dev),
        }, shape=(n,), device=dev)}, device=dev)
        self.full_reward_spec_unbatched = Composite({g: Composite({
            "reward": Unbounded(shape=(n, 1), dtype=self.dtype, device=dev),
        }, shape=(n,), device=dev)}, device=dev)
        self.full_done_spec_unbatched = Composite({
            k: Categorical(n=2, shape=(1,), dtype=torch.bool, device=dev)
            for k in ("done", "terminated", "truncated")}, device=dev)

    # ------------------------------------------------------------------ state
    @property
    def sim_state(self) -> State | None:
        """The core's batch-last State of the B copies (None before the first reset)."""
        return self._state

    def _set_seed(self, seed: SeedLike) -> None:
        """Key copy i from ``SeedSequence(seed).spawn(B)[i]`` (a list: one seed per copy);
        the next reset starts episode 0 of every copy."""
        keys = initial_keys(seed_sequences(seed, self.num_envs))
        self._keys = torch.as_tensor(keys, dtype=torch.int64, device=self.device)
        self._state = None

    # ------------------------------------------------------------------ core calls
    def _default_device(self) -> Any:
        """Off the CPU, make ``self.device`` the default of factory calls: the core's
        ``rng._bits`` calls ``xp.arange`` without a device, which would put a CPU tensor into
        CUDA arithmetic. On the CPU nothing (the context also trips Dynamo's numpy tracing)."""
        if self.device.type == "cpu":
            return contextlib.nullcontext()
        return torch.device(self.device)

    def _core_step(self, state: State, action: torch.Tensor) -> tuple[Any, ...]:
        """One non-resetting step of the core on normalized actions (N, D, B)
        (:meth:`uuv_marl.core.Sim.transition`)."""
        tr = self.sim.transition(state, action)
        return tr.state, tr.obs, tr.reward, tr.terminated, tr.truncated, tr.terms

    def _output(self, obs: torch.Tensor, terms: dict[str, torch.Tensor],
                terminated: torch.Tensor, truncated: torch.Tensor,
                reward: torch.Tensor | None = None) -> TensorDictBase:
        """Core outputs (N, ·, B) -> a TensorDict [B] in TorchRL's [B, N, ·] layout."""
        b, n = self.num_envs, self.n_agents
        agents = {
            "observation": obs.permute(2, 0, 1).contiguous(),
            "info": TensorDict({k: terms[k].T.unsqueeze(-1).contiguous()
                                for k in self.sim.info_keys},
                               batch_size=(b, n), device=self.device),
        }
        if reward is not None:
            agents["reward"] = reward.T.unsqueeze(-1).contiguous()
        terminated, truncated = terminated.reshape(b, 1), truncated.reshape(b, 1)
        out = {
            self.group: TensorDict(agents, batch_size=(b, n), device=self.device),
            "done": torch.logical_or(terminated, truncated),
            "terminated": terminated, "truncated": truncated,
        }
        if self.with_state:
            assert self._state is not None
            out["state"] = global_state(self.sim, self._state)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        sim = self.sim
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs).to(self.device)
        with self._default_device():
            if self._state is None:
                self._state = sim.init(self._keys)
                self._ended = torch.zeros_like(self._ended)
            else:
                if mask is None:
                    mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
                self._state = sim.reset(self._state, mask)
                self._ended = torch.logical_and(self._ended, torch.logical_not(mask))
            first = sim.outputs(self._state)
        return self._output(first.obs, first.terms, first.terminated, first.truncated)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._state is None:
            raise RuntimeError("FormationTorchRLEnv.step before reset(): call env.reset() first")
        action = tensordict.get((self.group, "action"), None)
        if not isinstance(action, torch.Tensor):  # missing, or non-tensor data td.set() kept
            raise TypeError(f"action: got {type(action).__name__} at ({self.group!r}, "
                            f"'action'); allowed: a real tensor {list(self.batch_size)} + "
                            f"[{self.n_agents}, {self.n_dof}] in [-1, 1]")
        check_real_action(action)
        action = action.to(device=self.device, dtype=self.dtype)
        self._check_step(action)
        action = action.permute(1, 2, 0).contiguous()
        start = time.perf_counter() if self.compile_step and self.compile_seconds is None \
            else None
        with self._default_device():
            state, obs, reward, terminated, truncated, terms = self._step_fn(self._state, action)
        if start is not None:
            if self.device.type == "cuda":
                torch.cuda.synchronize(self.device)
            self.compile_seconds = time.perf_counter() - start
        self._state = state
        self._ended = torch.logical_or(terminated, truncated)
        return self._output(obs, terms, terminated, truncated, reward)

    def _check_step(self, action: torch.Tensor) -> None:
        """Refuse, as the eager views do, a step of a copy that ended (its episode reached
        ``max_cycles`` or terminated: TorchRL resets it through ``_reset``, e.g. in
        ``step_and_maybe_reset``) and a NaN or inf action [B, N, D] (this view is eager
        torch, so it can look at the action instead of neutralizing it)."""
        if bool(self._ended.any()):
            copies = torch.nonzero(self._ended).flatten().tolist()
            raise RuntimeError(
                f"step() on copies {copies[:8]}{' ...' if len(copies) > 8 else ''} whose "
                "episode ended (done at max_cycles or terminated); reset them first: "
                "env.reset(td) with a '_reset' mask, or env.step_and_maybe_reset(td)")
        check_finite_action(XP, action, self.agent_names)

    def to(self, device: Any) -> FormationTorchRLEnv:
        """Move the env (its Sim constants, state and keys) to ``device``."""
        device = torch.device(device)
        if device == self.device:
            return self
        self.sim = Sim(self.cfg, self._xp, dtype=self.dtype, device=device)
        if self._state is not None:
            self._state = _map_state(lambda x: x.to(device), self._state)
        if self._keys is not None:
            self._keys = self._keys.to(device)
        self._ended = self._ended.to(device)
        return super().to(device)  # type: ignore[return-value]

    def __repr__(self) -> str:
        return (f"{self.__class__.__name__}(num_envs={self.num_envs}, n_agents={self.n_agents},"
                f" batch_size={self.batch_size}, device={self.device}, dtype={self.dtype})")
