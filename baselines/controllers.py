"""Analytical baseline policies behind one batched interface.

Every policy here (and any learned one) follows the same protocol::

    policy.reset(batch, seed=None, mask=None)      # at episode start (mask: only some copies)
    action = policy.act(obs)                        # (B, N, obs_dim) -> (B, N, D) in [-1, 1]

Each vehicle's action is computed from its own observation row only. The observers are fed the
control that was actually applied (the observation's ``last_control``, after any residual and
saturation), so they stay consistent when something else modifies the action.

Variants (``VARIANTS``):

    =========  ============================  =========================
    name       observer (estimate v̂ in (23))  collision avoidance
    =========  ============================  =========================
    smdo_apf   SMDO, Eqs. (13)-(16)           APF, Eq. (10) — the paper
    smdo       SMDO                           none
    ndo_apf    classic NDO (Chen et al.)      APF
    sto_apf    super-twisting observer        APF
    apf        none (v̂ = 0)                   APF
    none       none                           none (consensus only)
    =========  ============================  =========================

Pure functional form, for compiled closed loops (numpy, JAX under ``jax.jit``, torch)::

    params = controller_params(cfg, variant)          # frozen, hashable: static for jax.jit
    state = init_state(params, obs)                   # obs (B, N, obs_dim), any namespace
    state, action, estimate = act(params, state, obs, fresh)   # fresh (B,) bool or None

``fresh[b]`` marks a copy that just reset: its observer restarts from ``init`` at this
observation (as :class:`FormationController` does after ``reset(mask=...)``); pass all True at
the first step after :func:`init_state`. :class:`FormationController` is a thin stateful
wrapper around these functions.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Union, cast

import array_api_compat
import numpy as np

from uuv_marl.baselines import safety
from uuv_marl.baselines.law import (
    APF,
    Gains,
    avoidance,
    check_apf,
    consensus,
    feedforward,
    normalize,
    obstacle_avoidance,
    vehicle_limits,
)
from uuv_marl.baselines.observers import (  # the observer registry: one line per observer
    OBSERVERS,
    VARIANTS,
    NDOState,
    ObserverParams,
    SMDOState,
    STOState,
    register_jax_pytrees,
    restart,
)
from uuv_marl.baselines.observers import register_observer as register_observer
from uuv_marl.baselines.safety import SafetyParams, safety_params
from uuv_marl.config import Config, from_mapping, strict_params
from uuv_marl.core.backend import array_namespace
from uuv_marl.errors import ConfigError, require
from uuv_marl.obs import ObsLayout, ObsParts

Array = Any  # an array of any array-API namespace (numpy, jax.numpy, torch)


@dataclass(frozen=True)
class ControllerConfig:
    """The ``controller`` section of a scenario config (strict: unknown keys are errors).

    ``feedforward``: add θ_i g_l (the leader's acceleration, known to informed vehicles) to the
    law — an option beyond the paper, off in the paper configs (docs/PAPER.md §4).
    ``safety``: the safety filter's settings (:class:`uuv_marl.baselines.safety.SafetyParams`), used
    by the ``<variant>+cbf`` variants. ``observers``: the sections of the registered
    observers (``smdo``, ``ndo``, ``sto``, …), each a mapping of that observer's parameters.
    """

    gains: Gains = field(default_factory=Gains)
    apf: APF = field(default_factory=APF)
    feedforward: bool = False
    safety: Mapping[str, Any] = field(default_factory=dict)
    observers: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def observer(self, name: str) -> Any:
        """The validated parameters of observer ``name`` (ConfigError names a bad field)."""
        return strict_params(OBSERVERS[name], dict(self.observers.get(name, {})),
                             f"controller.{name}")


def controller_config(cfg: Config) -> ControllerConfig:
    """Parse and validate ``cfg.controller`` (every observer section is checked)."""
    data = dict(cfg.controller)
    sections = {name: data.pop(name) for name in list(data) if name in OBSERVERS}
    fixed = [f.name for f in dataclasses.fields(ControllerConfig) if f.name != "observers"]
    for key in data:
        require(key in fixed, f"controller.{key}", data[key],
                f"a known key: one of {fixed + sorted(OBSERVERS)}")
    for name, section in sections.items():
        require(isinstance(section, Mapping), f"controller.{name}", section,
                f"a mapping of {OBSERVERS[name].__name__} fields")
    cc = from_mapping(ControllerConfig, data, "controller")
    cc = dataclasses.replace(cc, observers=sections)
    try:
        check_apf(cc.apf, cfg.collision_radius, cfg.safety_radius)
    except ConfigError as err:
        raise ConfigError(f"controller.apf.{err.field}", err.value, err.allowed) from None
    if cfg.obstacles.enabled:
        r_o = cc.apf.obstacle_influence(cfg.collision_radius, cfg.safety_radius)
        seen = cfg.obstacles.sensing(cfg.observation, cfg.safety_radius)
        require(r_o <= seen, "controller.apf.obstacle_radius", cc.apf.obstacle_radius,
                f"null or a radius (m) within the obstacle sensing range {seen} m (r_o = "
                f"{r_o} m; obstacles.sensing_radius raises the range)")
    for name in OBSERVERS:
        cc.observer(name)
    safety_params(cc.safety)
    return cc


#: the suffix that puts the safety filter (uuv_marl.baselines.safety) after a variant's law
FILTER_SUFFIX = "+cbf"


def variant_names() -> list[str]:
    """Every variant name: the registered ones, and each with the safety filter."""
    return sorted(VARIANTS) + sorted(v + FILTER_SUFFIX for v in VARIANTS)


def split_variant(variant: str) -> tuple[str, bool]:
    """(law variant, filter on) of a variant name; ConfigError naming ``variant``."""
    base = variant[:-len(FILTER_SUFFIX)] if variant.endswith(FILTER_SUFFIX) else variant
    require(base in VARIANTS, "variant", variant, f"one of {variant_names()}")
    return base, base != variant


# ----------------------------------------------------------------------------- pure API


@dataclass(frozen=True)
class NoObserverState:
    """The (empty) controller state of the variants without an observer."""


ControllerState = Union[SMDOState, NDOState, STOState, NoObserverState]


@dataclass(frozen=True)
class ControllerParams:
    """Everything the pure controller needs: host scalars, strings and frozen value objects.

    Compares and hashes by value, so it can be a static argument of ``jax.jit``
    (``jax.jit(act, static_argnums=0)``) or be closed over.

    Attributes:
        variant: one of ``VARIANTS``.
        layout: the observation layout (D, S, K).
        observer: the observer's parameters, None for ``apf`` and ``none``.
        use_apf: add the APF repulsion (Eq. 10).
        feedforward: add θ_i g_l.
        gains, apf: the law's gains and the APF parameters.
        collision_radius, safety_radius: r_c, r_s (m).
        dt: control step (s).
        tau_max: the saturation (m/s^2): (D,) per channel when every vehicle has the same,
            else (N, D), vehicle i's own limits in row i (a heterogeneous fleet,
            :func:`vehicle_limits`). Each vehicle knows its own limits as it knows ``dt``:
            a constant of its controller, not an observation (the observation layout stays
            that of a homogeneous fleet). The rows match axis -2 of the (B, N, obs_dim)
            observations: the law's :func:`~uuv_marl.baselines.law.normalize` and the safety filter
            broadcast them over the copies.
        safety: the safety filter's parameters (``<variant>+cbf``), None without it.
        n_spatial: S, the channels the filter acts on.
        obstacle_radius: r_o (m), the APF's obstacle influence radius; 0: no obstacle
            term (a scenario without obstacles).
    """

    variant: str
    layout: ObsLayout
    observer: ObserverParams | None
    use_apf: bool
    feedforward: bool
    gains: Gains
    apf: APF
    collision_radius: float
    safety_radius: float
    dt: float
    tau_max: tuple[float, ...] | tuple[tuple[float, ...], ...]
    safety: SafetyParams | None = None
    n_spatial: int = 3
    obstacle_radius: float = 0.0


def controller_params(cfg: Config, variant: str = "smdo_apf",
                      layout: ObsLayout | None = None) -> ControllerParams:
    """The validated :class:`ControllerParams` of ``variant`` for scenario ``cfg``.

    ``layout`` defaults to the one ``Fleet(cfg)`` produces. Raises ConfigError naming a bad
    field (``variant`` or ``controller.<section>.<key>``).
    """
    base, filtered = split_variant(variant)
    cc = controller_config(cfg)
    observer, use_apf = VARIANTS[base]
    layout = layout or ObsLayout.of(cfg)
    if filtered and not layout.rel_velocity:
        raise ConfigError("observation.relative_velocity", False,
                          f"true for variant {variant!r}: the safety filter needs the relative "
                          "velocities of the vehicles within r_s")
    return ControllerParams(
        variant=variant, layout=layout,
        observer=None if observer is None else cc.observer(observer),
        use_apf=use_apf, feedforward=bool(cc.feedforward), gains=cc.gains, apf=cc.apf,
        collision_radius=float(cfg.collision_radius), safety_radius=float(cfg.safety_radius),
        dt=float(cfg.dt), tau_max=vehicle_limits(cfg),
        safety=safety_params(cc.safety) if filtered else None, n_spatial=cfg.n_spatial,
        obstacle_radius=(cc.apf.obstacle_influence(cfg.collision_radius, cfg.safety_radius)
                         if layout.obstacles else 0.0))


def init_state(params: ControllerParams, obs: Array) -> ControllerState:
    """The controller state at reset: the observer's ``init`` at the observed velocities.

    Args:
        params: from :func:`controller_params`.
        obs: (B, N, obs_dim) observations (any namespace and floating dtype; the state takes
            the dtype and device of ``obs``).

    Returns:
        the observer's state, fields (B, N, D), or :class:`NoObserverState`.
    """
    if array_api_compat.is_jax_array(obs):
        register_jax_pytrees(NoObserverState)
    if params.observer is None:
        return NoObserverState()
    return params.observer.init(params.layout.split(obs).own_velocity)


def command(params: ControllerParams, state: ControllerState, obs: Array,
            fresh: Array | None = None) -> tuple[ControllerState, Array, Array]:
    """One step of the law (23) with the observer: the command before saturation.

    Args:
        params: from :func:`controller_params` (static).
        state: the state from :func:`init_state` or the previous call.
        obs: (B, N, obs_dim) observations; each vehicle reads only its own row.
        fresh: (B,) bool, copies that just reset (their observer restarts from ``init`` at
            ``obs``), or None for none of them (same result as all False, one ``where`` less).

    Returns:
        ``(state, tau, estimate)``: ``tau`` (B, N, D) m/s^2 the commanded control,
        ``estimate`` (B, N, D) m/s^2 the observer's reported disturbance estimate (zeros for the
        variants without one). Namespace, dtype and device of ``obs``.
    """
    parts = params.layout.split(obs)
    v = parts.own_velocity
    tau = consensus(parts, params.gains)
    if params.observer is None:
        xp = array_namespace(obs)
        reported = xp.zeros_like(v)
    else:
        # the state is the one this observer made (init_state pairs them)
        state, used, reported = params.observer.step(cast(Any, state), v, parts.last_control,
                                                     params.dt)
        if fresh is not None:  # copies that just reset restart from init(v)
            state = restart(state, params.observer.init(v), fresh)
            used, reported = state.used, state.reported
        tau = tau - used
    if params.use_apf:
        tau = tau + avoidance(parts, params.apf, params.collision_radius,
                              params.safety_radius, params.layout.n_dof)
        if params.obstacle_radius:
            tau = tau + obstacle_avoidance(parts, params.apf, params.collision_radius,
                                           params.obstacle_radius, params.layout.n_dof)
    if params.feedforward:
        tau = tau + feedforward(parts)
    if params.safety is not None:  # within ±τ_max from here on
        tau = safety_stage(params, parts, tau, reported).tau
    return state, tau, reported


def safety_stage(params: ControllerParams, parts: ObsParts, tau: Array, estimate: Array
                 ) -> safety.Filtered:
    """The safety filter after the law (``<variant>+cbf``): :func:`uuv_marl.baselines.safety.apply`
    with the scenario's radii and τ_max."""
    assert params.safety is not None
    return safety.apply(params.safety, parts, tau, estimate, params.collision_radius,
                        params.tau_max, params.n_spatial)


def act(params: ControllerParams, state: ControllerState, obs: Array,
        fresh: Array | None = None) -> tuple[ControllerState, Array, Array]:
    """:func:`command`, then the normalized action clip(τ / τ_max, -1, 1).

    Returns:
        ``(state, action, estimate)``: ``action`` (B, N, D) in [-1, 1], ``estimate`` as in
        :func:`command`. Arguments as :func:`command`.
    """
    state, tau, estimate = command(params, state, obs, fresh)
    return state, normalize(tau, params.tau_max), estimate


# ----------------------------------------------------------------------------- stateful class


class FormationController:
    """The paper's law (23)+(24) with a choice of observer, batched over (B, N).

    Args:
        cfg: the scenario config (dt, radii, τ_max and the ``controller`` section).
        variant: one of ``VARIANTS``.
        layout: the observation layout (default: the one ``Fleet(cfg)`` produces).

    Attributes after ``act``: ``tau`` the commanded control (B, N, D) m/s^2 before
    saturation, ``estimate`` the observer's reported disturbance estimate (B, N, D), None for
    the variants without an observer.
    """

    def __init__(self, cfg: Config, variant: str = "smdo_apf",
                 layout: ObsLayout | None = None) -> None:
        self.pure = controller_params(cfg, variant, layout)
        self.cfg, self.variant = cfg, variant
        self.params = controller_config(cfg)
        self.use_apf = self.pure.use_apf
        self.observer = self.pure.observer
        self.layout = self.pure.layout
        self.dt = cfg.dt
        self.tau_max = np.asarray(self.pure.tau_max, dtype=np.float64)
        self.state: Any = None
        self._fresh: np.ndarray | None = None
        self.tau: np.ndarray | None = None
        #: with the safety filter (``<variant>+cbf``): per copy (B,), summed over the calls,
        #: the vehicles it changed, ‖Δu‖ (m/s^2) and the infeasible vehicles
        self.filter_stats: dict[str, np.ndarray] | None = None
        #: with the safety filter: the last step's :class:`uuv_marl.baselines.safety.Filtered`
        self.filter_last: Any = None
        self._law = dataclasses.replace(self.pure, safety=None)
        self.estimate: np.ndarray | None = None

    def reset(self, batch: int, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """Start new episodes for all copies, or for those where ``mask`` (batch,) is True.

        The law is deterministic; ``seed`` is accepted for the common interface and unused.
        """
        if mask is None or self._fresh is None or self._fresh.shape[0] != batch:
            self._fresh = np.ones(batch, dtype=bool)
            self.state = None
            self.filter_stats = None
        else:
            self._fresh = self._fresh | np.asarray(mask, dtype=bool)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Normalized actions (B, N, D) in [-1, 1] from observations (B, N, obs_dim).

        Calls the pure :func:`command` on float64 numpy; the observer of a copy marked by
        ``reset`` restarts from ``init`` at this observation.
        """
        if self._fresh is None:
            raise RuntimeError("act() called before reset(batch)")
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 3 or obs.shape[0] != self._fresh.shape[0]:
            raise ValueError(f"obs: got shape {obs.shape}; allowed: ({self._fresh.shape[0]}, N, "
                             f"{self.layout.size}) (copies, vehicles, observation)")
        fresh: np.ndarray | None = self._fresh.copy() if self._fresh.any() else None
        if self.observer is None:
            state: ControllerState = NoObserverState()
        elif self.state is None:  # first step of all copies: the observer starts at init(v)
            state, fresh = init_state(self.pure, obs), np.ones_like(self._fresh)
        else:
            state = self.state
        state, tau, reported = command(self._law, state, obs, fresh)
        if self.pure.safety is not None:  # the pure command's last stage, with its counts
            tau = self._filter(obs, tau, reported)
        self._fresh[:] = False
        self.state = None if self.observer is None else state
        self.tau = tau
        self.estimate = None if self.observer is None else reported
        return normalize(tau, self.tau_max)

    def _filter(self, obs: np.ndarray, tau: np.ndarray, estimate: np.ndarray) -> np.ndarray:
        """The safety filter after the law (as in :func:`command`), counting what it did."""
        out = safety_stage(self.pure, self.pure.layout.split(obs), tau, estimate)
        self.filter_stats = safety.count(self.filter_stats, out)
        self.filter_last = out
        return out.tau


class StackedPolicy:
    """Several batched policies side by side: policy k drives copies [k·E, (k+1)·E).

    Lets one fleet run every variant at once (one simulator step for all of them). The batch
    passed to ``reset`` must be a multiple of the number of policies. ``estimate`` stacks the
    policies' estimates (zeros for those without one); ``seconds`` accumulates each policy's
    own ``act`` time.
    """

    def __init__(self, policies: Sequence[Any]) -> None:
        require(len(policies) >= 1, "policies", policies, "at least one policy")
        self.policies = list(policies)
        self.seconds = [0.0] * len(self.policies)
        self.block = 0
        self.estimate: np.ndarray | None = None

    def reset(self, batch: int, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        k = len(self.policies)
        require(batch % k == 0, "batch", batch, f"a multiple of the {k} stacked policies")
        self.block = e = batch // k
        for i, policy in enumerate(self.policies):
            policy.reset(e, seed=seed, mask=None if mask is None else mask[i * e:(i + 1) * e])

    def act(self, obs: np.ndarray) -> np.ndarray:
        e = self.block
        actions, estimates = [], []
        for i, policy in enumerate(self.policies):
            start = time.perf_counter()
            actions.append(policy.act(obs[i * e:(i + 1) * e]))
            self.seconds[i] += time.perf_counter() - start
            est = getattr(policy, "estimate", None)
            estimates.append(np.zeros_like(actions[-1]) if est is None else est)
        self.estimate = np.concatenate(estimates)
        return np.concatenate(actions)


class ZeroPolicy:
    """Zero action everywhere (a control for comparisons and tests)."""

    def __init__(self, n_dof: int) -> None:
        self.n_dof = n_dof

    def reset(self, batch: int, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(obs.shape[:-1] + (self.n_dof,))


class DictPolicy:
    """PettingZoo adapter: ``act({agent: obs}) -> {agent: action}`` for a B = 1 env.

    Args:
        policy: any batched policy (``reset(batch, ...)``, ``act((1, N, obs_dim))``).
        agents: the env's ``possible_agents`` (vehicle order).
    """

    def __init__(self, policy: Any, agents: Sequence[str]) -> None:
        self.policy, self.agents = policy, list(agents)

    def reset(self, seed: int | None = None) -> None:
        self.policy.reset(1, seed=seed)

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        missing = [a for a in self.agents if a not in obs]
        if missing:
            raise ValueError(f"obs: no observation for agent {missing[0]!r}")
        batch = np.stack([obs[a] for a in self.agents])[None]
        action = self.policy.act(batch)[0].astype(np.float32)
        return {a: action[i] for i, a in enumerate(self.agents)}


def make_policy(cfg: Config, variant: str = "smdo_apf") -> FormationController:
    """The baseline controller for ``cfg`` (see ``VARIANTS``)."""
    return FormationController(cfg, variant)
