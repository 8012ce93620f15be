"""Disturbance observers for the feedback-linearized plant ``v_dot = tau + omega``, any backend.

Plant and timing (fixed step ``dt`` seconds, zero-order hold on ``tau``)::

    v_{k+1} = v_k + dt * tau_k + integral_{t_k}^{t_k + dt} omega(s) ds

At control step ``k`` the controller knows the measured velocity ``v_k`` and ``tau_{k-1}``, the
control actually applied over the previous step (zeros at reset). Every observer here follows::

    state_0 = init(v_0)                                  # state_0.used == state_0.reported == 0
    state_k, used_k, reported_k = step(state_{k-1}, v_k, tau_{k-1}, dt, params)   # k >= 1

``used_k`` is what the formation law subtracts (paper Eq 23: ``tau = ... - v_s``), ``reported_k``
is the estimate of ``omega`` to log and compare. Arrays have any shape ``(..., D)``, typically
``(B, N, D)`` float64; velocities in m/s (rad/s), ``tau``/``omega``/estimates in m/s^2
(rad/s^2). Gains are scalars or per-channel vectors of length ``D`` (broadcast over the last
axis). ``params.init(v)`` / ``params.step(state, v, tau_prev, dt)`` are the same functions bound
to their parameters, so a controller can hold any of the three observers uniformly.

Backends. The functions are written once against the Python array API standard
(``array_api_compat``): ``v`` and ``tau_prev`` may be numpy, JAX or torch (CPU/CUDA) arrays of
one namespace, and the state and outputs are arrays of that namespace, dtype and device
(float32 stays float32; lists and integer arrays become float64). The gains are converted to
the input's dtype inside the step. Nothing branches on data: ``dt`` and the parameters are
static Python values, so a step traces under ``jax.jit`` / ``torch.compile``. The states are
frozen dataclasses (``dataclasses.replace`` works on them) and are registered as JAX pytrees
(:func:`register_jax_pytrees`, called on import when JAX is already loaded and by every
``*_init`` that receives a JAX array), so they can be carried through ``jax.jit`` and
``lax.scan``. The parameter classes compare and hash by value, so they can be static arguments.

Observers:

* :class:`SMDOParams` — the paper's sliding-mode disturbance observer (Eqs 13-16).
* :class:`NDOParams` — the classic nonlinear disturbance observer (Chen et al. 2000). The paper's
  comparison "ANDO" (ref. [34]) is not written out, so this is what is implemented, under its
  real name (docs/PAPER.md §2).
* :class:`SuperTwistingParams` — a super-twisting (second-order sliding-mode) velocity observer:
  finite-time and chattering-free, an option beyond the paper (docs/PAPER.md §5).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Union

import array_api_compat
import numpy as np
from numpy.typing import NDArray

from uuv_marl.core.backend import array_namespace
from uuv_marl.errors import ConfigError, require

FloatArray = NDArray[np.float64]
# An array of any array-API namespace (numpy, jax.numpy, torch).
Array = Any
SIGN_MODES: tuple[str, ...] = ("sign", "sat")


# ----------------------------------------------------------------------------- helpers


def _is_array(x: object) -> bool:
    return array_api_compat.is_array_api_obj(x) and not isinstance(x, np.generic)


def _namespace(*xs: object) -> Any:
    """The array namespace of the arrays among ``xs`` (numpy's when there are none)."""
    if all(isinstance(x, np.ndarray) for x in xs):  # the common case, decided cheaply
        return np
    arrays = [x for x in xs if _is_array(x)]
    if not arrays:
        return array_namespace(np.zeros(0))
    return array_namespace(*arrays)


def _float(xp: Any, x: Array) -> Array:
    """``x`` as a floating array of namespace ``xp`` (float arrays keep their dtype)."""
    if isinstance(x, np.ndarray) and x.dtype.kind == "f":
        return x
    if not _is_array(x):
        return xp.asarray(np.asarray(x, dtype=np.float64))
    if xp.isdtype(x.dtype, "real floating"):
        return x
    return xp.astype(x, xp.float64)


def _const(xp: Any, value: Any, like: Array) -> Array:
    """A host constant (gain, 0-D or (D,)) as an array of ``like``'s namespace, dtype, device."""
    if isinstance(like, np.ndarray):  # numpy: the gain as it is (float64), no conversion
        return value if like.dtype == np.float64 else np.asarray(value, dtype=like.dtype)
    host = np.asarray(value, dtype=np.float64)
    if not array_api_compat.is_numpy_namespace(xp):
        host = host.copy()  # the gains are read-only; torch warns when wrapping such memory
    return xp.asarray(host, dtype=like.dtype, device=array_api_compat.device(like))


def _copy(xp: Any, x: Array) -> Array:
    return xp.asarray(x, copy=True)


def sig(e: Array, a: float) -> Array:
    """Signed power ``sig(e)^a = sign(e) |e|^a``, elementwise, any shape and namespace.

    docs/PAPER.md §6: the paper's ``e_o^{m/n}`` for odd ``m, n`` means this; a plain float power
    ``e**(m/n)`` is NaN for ``e < 0``.
    """
    xp = _namespace(e)
    e = _float(xp, e)
    return xp.sign(e) * xp.abs(e) ** a


def _gain(name: str, value: Any, *, strict: bool) -> Array:
    """Normalise a scalar or per-channel gain to a read-only float64 array (0-D or 1-D).

    ``strict`` requires every entry > 0, otherwise >= 0. Raises ConfigError naming ``name``.
    """
    allowed = f"a finite number {'>' if strict else '>='} 0 or a 1-D sequence of them"
    if isinstance(value, bool | np.bool_):
        raise ConfigError(name, value, allowed)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(name, value, allowed) from None
    ok = arr.ndim <= 1 and arr.size >= 1 and bool(np.all(np.isfinite(arr)))
    ok = ok and bool(np.all(arr > 0.0) if strict else np.all(arr >= 0.0))
    require(ok, name, value, allowed)
    arr.setflags(write=False)
    return arr


def _positive_scalar(name: str, value: Any, unit: str) -> float:
    """A finite scalar > 0 (e.g. a time constant) or ConfigError naming ``name``."""
    ok = not isinstance(value, bool | np.bool_) and isinstance(value, numbers.Real)
    ok = ok and math.isfinite(float(value)) and float(value) > 0.0
    require(ok, name, value, f"a finite number > 0 ({unit})")
    return float(value)


def _check_dt(dt: float) -> float:
    return _positive_scalar("dt", dt, "seconds")


def _check_channels(gains: dict[str, FloatArray], v: Array) -> None:
    """Per-channel gains must have length 1 or ``D = v.shape[-1]``."""
    require(v.ndim >= 1, "v", f"shape {tuple(v.shape)}", "an array of shape (..., D)")
    d = v.shape[-1]
    for name, g in gains.items():
        require(
            g.ndim == 0 or g.shape[0] in (1, d),
            name,
            f"length {g.shape[0] if g.ndim else 1}",
            f"a scalar or a vector of length D = {d}",
        )


def _zeros(xp: Any, v: Array) -> Array:
    return xp.zeros_like(v)


def _gains_key(obj: Any) -> tuple[Any, ...]:
    """Value key of a params dataclass: gains as (shape, values) tuples, other fields as is."""
    key: list[Any] = [type(obj).__name__]
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, np.ndarray):
            value = (value.shape, tuple(value.ravel().tolist()))
        key.append((f.name, value))
    return tuple(key)


class _ValueParams:
    """Mixin: equality and hash by value (gain arrays compared by shape and entries), so a
    params object is a valid static argument of ``jax.jit``."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return _gains_key(self) == _gains_key(other)

    def __hash__(self) -> int:
        return hash(_gains_key(self))


# ----------------------------------------------------------------------------- SMDO


@dataclass(frozen=True, eq=False)
class SMDOState:
    """SMDO state after a step. All fields ``(..., D)``, the namespace and dtype of ``v``.

    Attributes:
        z: auxiliary variable ``z_k`` (m/s), Eq 14.
        e_o: auxiliary error ``e_o = z_k - v_k`` (m/s), Eq 13.
        v_s: switching term ``v_s(e_o)`` (m/s^2), Eq 16 — the law's estimate (Eq 22).
        estimate: ``v_s`` low-pass filtered (m/s^2) — the equivalent control, the reported one.
    """

    z: FloatArray
    e_o: FloatArray
    v_s: FloatArray
    estimate: FloatArray

    @property
    def used(self) -> Array:
        """What the law subtracts: ``v_s`` as written in the paper."""
        return self.v_s

    @property
    def reported(self) -> Array:
        """The estimate to report: the filtered equivalent control."""
        return self.estimate


@dataclass(frozen=True, eq=False)
class SMDOParams(_ValueParams):
    """Sliding-mode disturbance observer (paper Eqs 13-16).

    ``e_o = z - v``, ``z_dot = tau + v_s``,
    ``v_s = -lambda1 e_o - lambda2 sig(e_o)^{m/n} - K sgn(e_o)``, so ``e_o_dot = v_s - omega``:
    on the sliding surface ``e_o = 0`` the switching term equals ``omega`` (Eq 22), and the law's
    ``- v_s`` cancels the disturbance.

    Attributes:
        lambda1: linear gain (1/s), >= 0, scalar or length-D (paper: 1). 0 removes the term.
        lambda2: fractional-power gain, >= 0, scalar or length-D (paper: 1).
        K: switching gain (m/s^2), > 0, scalar or length-D; needs ``K > sup|omega|`` (paper: 1.1).
        m, n: odd positive integers, ``m < n`` (paper: 3, 5).
        filter_tau: time constant ``T_f`` (s) of the first-order filter giving the reported
            equivalent control; exact discretisation ``alpha = 1 - exp(-dt/T_f)``.
        sign: ``"sign"`` (the paper) or ``"sat"``: ``sgn(e)`` replaced by ``sat(e/phi)``, a
            boundary-layer, chattering-free variant beyond the paper.
        boundary_layer: ``phi`` (m/s) for ``sign="sat"``. Discrete stability of the layer needs
            ``dt (lambda1 + K/phi) < 2`` (checked at each step); ``phi >= 2 dt K`` gives a
            non-oscillating approach. Inside the layer ``e_o`` settles near ``-phi omega / K``.
    """

    lambda1: Any = 1.0
    lambda2: Any = 1.0
    K: Any = 1.1
    m: int = 3
    n: int = 5
    filter_tau: float = 0.1
    sign: str = "sign"
    boundary_layer: float = 0.05
    name: str = field(default="smdo", init=False)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Normalise gains to arrays and raise ConfigError naming the first invalid field."""
        object.__setattr__(self, "lambda1", _gain("lambda1", self.lambda1, strict=False))
        object.__setattr__(self, "lambda2", _gain("lambda2", self.lambda2, strict=False))
        object.__setattr__(self, "K", _gain("K", self.K, strict=True))
        for fname in ("m", "n"):
            val = getattr(self, fname)
            is_int = isinstance(val, numbers.Integral) and not isinstance(val, bool | np.bool_)
            require(
                is_int and int(val) > 0 and int(val) % 2 == 1,
                fname,
                val,
                "an odd positive integer (m < n)",
            )
        require(
            int(self.m) < int(self.n),
            "m",
            self.m,
            f"an odd positive integer less than n = {self.n}",
        )
        _positive_scalar("filter_tau", self.filter_tau, "seconds")
        require(self.sign in SIGN_MODES, "sign", self.sign, f"one of {SIGN_MODES}")
        _positive_scalar("boundary_layer", self.boundary_layer, "m/s")

    def switching(self, e_o: Array) -> Array:
        """``v_s(e_o)`` (m/s^2), Eq 16 (or its boundary-layer variant for ``sign="sat"``).

        ``e_o`` ``(..., D)`` m/s, any namespace; the result has its namespace and dtype.
        """
        xp = _namespace(e_o)
        e_o = _float(xp, e_o)
        if self.sign == "sign":
            s = xp.sign(e_o)
        else:
            s = xp.clip(e_o / self.boundary_layer, min=-1.0, max=1.0)
        lambda1, lambda2, k = (_const(xp, g, e_o) for g in (self.lambda1, self.lambda2, self.K))
        return -lambda1 * e_o - lambda2 * sig(e_o, self.m / self.n) - k * s

    def check_dt(self, dt: float) -> None:
        """Raise ConfigError if ``dt`` (s) is not > 0 or, for ``sign="sat"``, the boundary layer
        is too thin for it (``dt (lambda1 + K/phi) < 2`` is needed). Host-side, no arrays."""
        dt = _check_dt(dt)
        if self.sign == "sat":
            loop_gain = dt * float(np.max(self.lambda1 + self.K / self.boundary_layer))
            require(
                loop_gain < 2.0,
                "boundary_layer",
                self.boundary_layer,
                f"phi with dt*(lambda1 + K/phi) < 2 for dt = {dt!r} (got {loop_gain!r})",
            )

    def init(self, v: Array) -> SMDOState:
        """See :func:`smdo_init`."""
        return smdo_init(v, self)

    def step(
        self, state: SMDOState, v: Array, tau_prev: Array, dt: float
    ) -> tuple[SMDOState, Array, Array]:
        """See :func:`smdo_step`."""
        return smdo_step(state, v, tau_prev, dt, self)


def smdo_init(v: Array, params: SMDOParams | None = None) -> SMDOState:
    """Initial SMDO state at reset: ``z_0 = v_0``, so ``e_o = 0`` and ``v_s = 0``.

    Args:
        v: ``(..., D)`` initial velocity (m/s), any namespace (see the module docstring).
        params: optional; when given, per-channel gain lengths are checked against ``D``.

    Returns:
        the state, every field ``(..., D)`` in ``v``'s namespace, dtype and device; ``z`` is a
        copy of ``v``.
    """
    xp = _namespace(v)
    v = _float(xp, v)
    _register_if_jax(xp)
    if params is not None:
        _check_channels({"lambda1": params.lambda1, "lambda2": params.lambda2, "K": params.K}, v)
    return SMDOState(z=_copy(xp, v), e_o=_zeros(xp, v), v_s=_zeros(xp, v),
                     estimate=_zeros(xp, v))


def smdo_step(
    state: SMDOState, v: Array, tau_prev: Array, dt: float, params: SMDOParams
) -> tuple[SMDOState, FloatArray, FloatArray]:
    """One SMDO step: forward Euler on ``z`` (Eq 14), then Eqs 13 and 16 at the new sample.

    ``z_k = z_{k-1} + dt (tau_{k-1} + v_s,{k-1})``, ``e_o,k = z_k - v_k``, ``v_s,k = v_s(e_o,k)``,
    ``estimate_k = estimate_{k-1} + alpha (v_s,k - estimate_{k-1})``, ``alpha = 1-exp(-dt/T_f)``.

    Forward Euler is the natural sampled form: with the plant above it gives exactly
    ``e_o,{k+1} = e_o,k + dt v_s,k - integral omega``, the discrete sliding dynamics. With
    ``sign="sign"`` ``e_o`` then stays in the quasi-sliding band ``|e_o| <= dt (K + sup|omega|)``
    and ``v_s`` switches by about ``2K`` between steps whatever ``dt`` (docs/PAPER.md §5), which
    is why the reported estimate is the filtered one.

    Args:
        state: the state returned at step ``k-1`` (or by :func:`smdo_init`).
        v: ``(..., D)`` measured velocity ``v_k`` (m/s).
        tau_prev: ``(..., D)`` control applied over the previous step (m/s^2), same namespace.
        dt: step (s), > 0, a Python number (static under ``jax.jit``).
        params: :class:`SMDOParams`.

    Returns:
        ``(state_k, v_s,k, estimate_k)``; the last two ``(..., D)`` in m/s^2, the namespace and
        dtype of ``v``.
    """
    params.check_dt(dt)
    dt = float(dt)
    xp = _namespace(v, tau_prev)
    v, tau_prev = _float(xp, v), _float(xp, tau_prev)
    z = state.z + dt * (tau_prev + state.v_s)
    e_o = z - v
    v_s = params.switching(e_o)
    alpha = -math.expm1(-dt / params.filter_tau)
    estimate = state.estimate + alpha * (v_s - state.estimate)
    return SMDOState(z=z, e_o=e_o, v_s=v_s, estimate=estimate), v_s, estimate


# ----------------------------------------------------------------------------- NDO


@dataclass(frozen=True, eq=False)
class NDOState:
    """NDO state after a step. Fields ``(..., D)``, the namespace and dtype of ``v``.

    Attributes:
        v_prev: the last measured velocity ``v_k`` (m/s), needed for the next increment.
        omega_hat: the estimate ``omega_hat_k`` (m/s^2); ``z = omega_hat - lam v`` in Chen's form.
    """

    v_prev: FloatArray
    omega_hat: FloatArray

    @property
    def used(self) -> Array:
        return self.omega_hat

    @property
    def reported(self) -> Array:
        return self.omega_hat


@dataclass(frozen=True, eq=False)
class NDOParams(_ValueParams):
    """Classic nonlinear disturbance observer (Chen, Ballance, Gawthrop, O'Reilly 2000).

    Continuous form: ``omega_hat = z + lam v``, ``z_dot = -lam z - lam (lam v + tau)``, hence
    ``omega_hat_dot = lam (omega - omega_hat)`` and the error obeys ``e_dot = -lam e + omega_dot``:
    exponential convergence, lag ``~ |omega_dot| / lam`` for a drifting disturbance.

    Attributes:
        lam: observer bandwidth (1/s), > 0, scalar or length-D. Default 5 (time constant 0.2 s).
    """

    lam: Any = 5.0
    name: str = field(default="ndo", init=False)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Normalise ``lam`` to an array and raise ConfigError naming it when invalid."""
        object.__setattr__(self, "lam", _gain("lam", self.lam, strict=True))

    def init(self, v: Array) -> NDOState:
        """See :func:`ndo_init`."""
        return ndo_init(v, self)

    def check_dt(self, dt: float) -> None:
        """Raise ConfigError if ``dt`` (s) is not > 0. Host-side, no arrays."""
        _check_dt(dt)

    def step(
        self, state: NDOState, v: Array, tau_prev: Array, dt: float
    ) -> tuple[NDOState, Array, Array]:
        """See :func:`ndo_step`."""
        return ndo_step(state, v, tau_prev, dt, self)


def ndo_init(v: Array, params: NDOParams | None = None) -> NDOState:
    """Initial NDO state: ``omega_hat_0 = 0`` (i.e. ``z_0 = -lam v_0``), ``v_prev = v_0``.

    ``v`` ``(..., D)`` m/s, any namespace; the fields have its namespace, dtype and device.
    """
    xp = _namespace(v)
    v = _float(xp, v)
    _register_if_jax(xp)
    if params is not None:
        _check_channels({"lam": params.lam}, v)
    return NDOState(v_prev=_copy(xp, v), omega_hat=_zeros(xp, v))


def ndo_step(
    state: NDOState, v: Array, tau_prev: Array, dt: float, params: NDOParams
) -> tuple[NDOState, FloatArray, FloatArray]:
    """One NDO step, the exact sampled form of ``omega_hat_dot = lam (omega - omega_hat)``.

    ``omega_bar = (v_k - v_{k-1}) / dt - tau_{k-1}`` is the measured mean disturbance over the
    last step (exact for the ZOH plant). Treating ``omega`` as constant over the step, the exact
    solution of the observer ODE is::

        omega_hat_k = a omega_hat_{k-1} + (1 - a) omega_bar,   a = exp(-lam dt)

    so for a constant ``omega`` the samples equal the continuous ``omega (1 - exp(-lam t_k))``
    exactly. (Forward Euler on Chen's ``z`` gives the same recursion with ``1 - a`` replaced by
    ``lam dt``; the exponential keeps it exact and stable for any ``lam dt``.)

    ``a`` and ``1 - a`` are computed on the host in float64 and cast to ``v``'s dtype.

    Args/Returns as :func:`smdo_step`; both returned estimates are ``omega_hat_k`` (m/s^2).
    """
    dt = _check_dt(dt)
    xp = _namespace(v, tau_prev)
    v, tau_prev = _float(xp, v), _float(xp, tau_prev)
    omega_bar = (v - state.v_prev) / dt - tau_prev
    a_host = np.exp(-params.lam * dt)
    a, one_minus_a = _const(xp, a_host, v), _const(xp, 1.0 - a_host, v)
    omega_hat = a * state.omega_hat + one_minus_a * omega_bar
    return NDOState(v_prev=_copy(xp, v), omega_hat=omega_hat), omega_hat, omega_hat


# ----------------------------------------------------------------------------- super-twisting


@dataclass(frozen=True, eq=False)
class STOState:
    """Super-twisting observer state after a step. Fields ``(..., D)``, ``v``'s namespace/dtype.

    Attributes:
        v_hat: velocity estimate ``v_hat_k`` (m/s).
        e: ``e_k = v_hat_k - v_k`` (m/s).
        w: disturbance estimate ``w_k`` (m/s^2), continuous in time (integral of a sign).
    """

    v_hat: FloatArray
    e: FloatArray
    w: FloatArray

    @property
    def used(self) -> Array:
        return self.w

    @property
    def reported(self) -> Array:
        return self.w


@dataclass(frozen=True, eq=False)
class SuperTwistingParams(_ValueParams):
    """Super-twisting velocity observer (Levant's second-order sliding mode).

    ``e = v_hat - v``, ``v_hat_dot = tau + w - k1 sig(e)^{1/2}``, ``w_dot = -k2 sgn(e)``; with
    ``s = w - omega`` the error system is ``e_dot = -k1 sig(e)^{1/2} + s``,
    ``s_dot = -k2 sgn(e) - omega_dot``, which reaches ``e = s = 0`` in finite time when
    ``|omega_dot| <= L`` and the gains follow the standard rule ``k1 = 1.5 sqrt(L)``,
    ``k2 = 1.1 L`` (see :meth:`from_bound`). ``w`` is the integral of a sign, so it does not
    chatter: only ``e`` switches, with amplitude ``O(dt^2)``.

    Attributes:
        k1, k2: gains > 0 (k1 in (m/s)^{1/2}/s, k2 in m/s^3), scalar or length-D. Defaults
            ``1.5, 1.1`` are the rule for ``L = 1`` m/s^3, a margin over the paper
            disturbance (``|omega_dot| <= 0.23``) so the initial estimate error converges fast.
    """

    k1: Any = 1.5
    k2: Any = 1.1
    name: str = field(default="super_twisting", init=False)

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def from_bound(cls, lipschitz: float) -> SuperTwistingParams:
        """Gains from a bound ``L >= |omega_dot|`` (m/s^3): ``k1 = 1.5 sqrt(L)``, ``k2 = 1.1 L``."""
        lip = _positive_scalar("lipschitz", lipschitz, "m/s^3, a bound on |d omega/dt|")
        return cls(k1=1.5 * math.sqrt(lip), k2=1.1 * lip)

    def validate(self) -> None:
        """Normalise gains to arrays and raise ConfigError naming the first invalid one."""
        object.__setattr__(self, "k1", _gain("k1", self.k1, strict=True))
        object.__setattr__(self, "k2", _gain("k2", self.k2, strict=True))

    def init(self, v: Array) -> STOState:
        """See :func:`sto_init`."""
        return sto_init(v, self)

    def check_dt(self, dt: float) -> None:
        """Raise ConfigError if ``dt`` (s) is not > 0. Host-side, no arrays."""
        _check_dt(dt)

    def step(
        self, state: STOState, v: Array, tau_prev: Array, dt: float
    ) -> tuple[STOState, Array, Array]:
        """See :func:`sto_step`."""
        return sto_step(state, v, tau_prev, dt, self)


def sto_init(v: Array, params: SuperTwistingParams | None = None) -> STOState:
    """Initial state: ``v_hat_0 = v_0`` (so ``e_0 = 0``) and ``w_0 = 0``.

    ``v`` ``(..., D)`` m/s, any namespace; the fields have its namespace, dtype and device.
    """
    xp = _namespace(v)
    v = _float(xp, v)
    _register_if_jax(xp)
    if params is not None:
        _check_channels({"k1": params.k1, "k2": params.k2}, v)
    return STOState(v_hat=_copy(xp, v), e=_zeros(xp, v), w=_zeros(xp, v))


def sto_step(
    state: STOState, v: Array, tau_prev: Array, dt: float, params: SuperTwistingParams
) -> tuple[STOState, FloatArray, FloatArray]:
    """One super-twisting step (explicit Euler, ``w`` updated with the newest error).

    ``v_hat_k = v_hat_{k-1} + dt (tau_{k-1} + w_{k-1} - k1 sig(e_{k-1})^{1/2})``,
    ``e_k = v_hat_k - v_k``, ``w_k = w_{k-1} - dt k2 sgn(e_k)``. Using ``e_k`` (not ``e_{k-1}``)
    in the ``w`` update removes one step of delay from the estimate at no cost.

    Args/Returns as :func:`smdo_step`; both returned estimates are ``w_k`` (m/s^2).
    """
    dt = _check_dt(dt)
    xp = _namespace(v, tau_prev)
    v, tau_prev = _float(xp, v), _float(xp, tau_prev)
    k1, k2 = _const(xp, params.k1, v), _const(xp, params.k2, v)
    v_hat = state.v_hat + dt * (tau_prev + state.w - k1 * sig(state.e, 0.5))
    e = v_hat - v
    w = state.w - dt * k2 * xp.sign(e)
    return STOState(v_hat=v_hat, e=e, w=w), w, w


ObserverParams = Union[SMDOParams, NDOParams, SuperTwistingParams]  # the built-ins' types
ObserverState = Union[SMDOState, NDOState, STOState]


def restart(state: ObserverState, init: ObserverState, fresh: Array) -> ObserverState:
    """``init`` where ``fresh``, ``state`` elsewhere, field by field (``xp.where``).

    Args:
        state, init: two states of the same class, fields ``(B, ..., D)``.
        fresh: ``(B,)`` bool (or any leading shape of the fields): the copies that restart;
            a numpy or list mask is moved to the states' namespace and device.
    """
    names = [f.name for f in dataclasses.fields(init)]
    first = getattr(init, names[0])
    xp = _namespace(first)
    if not (_is_array(fresh) and array_namespace(fresh) is xp):
        fresh = xp.asarray(np.asarray(fresh, dtype=bool), device=array_api_compat.device(first))
    mask = xp.reshape(fresh, tuple(fresh.shape) + (1,) * (first.ndim - fresh.ndim))
    return type(init)(**{n: xp.where(mask, getattr(init, n), getattr(state, n)) for n in names})


_JAX_REGISTERED: list[type] = []


def register_jax_pytrees(*classes: type) -> None:
    """Register the observer state dataclasses (and any given dataclasses) as JAX pytrees.

    Idempotent; needs JAX. Called on import when JAX is already imported and by every
    ``*_init`` that receives a JAX array, so states built by the init functions can always be
    passed through ``jax.jit`` and ``lax.scan``; call it yourself before jitting a function
    whose argument is a state you built by hand.
    """
    import jax

    for cls in (*STATE_CLASSES, *classes):
        if cls in _JAX_REGISTERED:
            continue
        names = [f.name for f in dataclasses.fields(cls)]
        jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])
        _JAX_REGISTERED.append(cls)


def _register_if_jax(xp: Any) -> None:
    if array_api_compat.is_jax_namespace(xp):
        register_jax_pytrees()


# ----------------------------------------------------------------------------- the registry
#: observer name (its ``controller.<name>`` config section) -> its parameters class
OBSERVERS: dict[str, type] = {}
#: every observer state class, registered as JAX pytrees (filled by register_observer)
STATE_CLASSES: list[type] = []
#: variant name -> (observer name or None, APF on): the table of
#: :mod:`uuv_marl.baselines.controllers`, plus registered ones
VARIANTS: dict[str, tuple[str | None, bool]] = {}


def register_observer(name: str, params_cls: type, state_cls: type,
                      variants: Mapping[str, bool] | None = None) -> None:
    """Register a disturbance observer: one file, then one YAML line (``controller.<name>``).

    The route of the built-in observers too (the three lines below).

    Args:
        name: the observer's name, also its config section ``controller.<name>`` (the keys
            of that mapping are ``params_cls``'s fields, checked strictly).
        params_cls: a frozen dataclass whose ``__init__`` validates its fields (raising
            :class:`uuv_marl.errors.ConfigError` naming one) and which provides
            ``init(v) -> state``, ``step(state, v, tau_prev, dt) -> (state, used, reported)``
            (see :mod:`uuv_marl.baselines.observers`) and ``check_dt(dt)``; compared and hashed by
            value (``eq=False`` plus :class:`uuv_marl.baselines.observers._ValueParams`, or plain
            scalar fields), so it can be a static argument of ``jax.jit``.
        state_cls: its state, a frozen dataclass of arrays (B, N, D) with ``used`` and
            ``reported`` properties; registered as a JAX pytree.
        variants: variant name -> APF on; default ``{name + "_apf": True, name: False}``.

    Worked example: docs/examples/eso_observer.py (tests/test_plugins.py).
    """
    if not (isinstance(name, str) and name.isidentifier()):
        raise ValueError(f"name: got {name!r}; allowed: a Python identifier")
    if OBSERVERS.get(name, params_cls) is not params_cls:
        raise ValueError(f"observer {name!r} is already registered "
                         f"({OBSERVERS[name].__name__})")
    for attr in ("init", "step", "check_dt"):
        if not callable(getattr(params_cls, attr, None)):
            raise TypeError(f"params_cls {params_cls.__name__}: needs a method {attr}")
    for attr in ("used", "reported"):
        if not hasattr(state_cls, attr):
            raise TypeError(f"state_cls {state_cls.__name__}: needs a property {attr}")
    named = dict(variants) if variants is not None else {f"{name}_apf": True, name: False}
    for variant in named:
        if VARIANTS.get(variant, (name,))[0] != name:
            raise ValueError(f"variant {variant!r} is already registered: {VARIANTS[variant]}")
    OBSERVERS[name] = params_cls
    STATE_CLASSES.append(state_cls)
    for variant, use_apf in named.items():
        VARIANTS[variant] = (name, bool(use_apf))
    if "jax" in sys.modules:
        register_jax_pytrees()


register_observer("smdo", SMDOParams, SMDOState, {"smdo_apf": True, "smdo": False})
register_observer("ndo", NDOParams, NDOState, {"ndo_apf": True})
register_observer("sto", SuperTwistingParams, STOState, {"sto_apf": True})
VARIANTS.update(apf=(None, True), none=(None, False))  # the variants without an observer

if "jax" in sys.modules:
    register_jax_pytrees()

__all__ = [
    "NDOParams",
    "NDOState",
    "OBSERVERS",
    "STATE_CLASSES",
    "VARIANTS",
    "ObserverParams",
    "ObserverState",
    "SMDOParams",
    "SMDOState",
    "STOState",
    "SuperTwistingParams",
    "ndo_init",
    "ndo_step",
    "register_jax_pytrees",
    "register_observer",
    "restart",
    "sig",
    "smdo_init",
    "smdo_step",
    "sto_init",
    "sto_step",
]
