"""Disturbance terms ω acting on v̇ = τ + ω (paper Eq. 4): one class per kind, any backend.

The disturbance is the sum of its configured terms; a term is fleet-wide (one realization,
shape (1, D, B) batch-last) or per vehicle ((N, D, B)). Each kind is a class registered in
``TERMS`` under its config ``kind``, built from its frozen config dataclass, with

    reset(xp, ekey, j, n, d, dtype)          -> its random state for new episodes (or None)
    value(xp, state, t)                      -> ω(t) at times t (B,), (1 or N, D, B)
    nodes(xp, state, t, dt, ekey, step, j)   -> (ω at the 3 Gauss nodes, state advanced by dt)

``ekey`` (B,) int64 is the episode key of each copy, ``j`` the term's index among the terms of
its kind (its stream of counter-based draws, :mod:`uuv_marl.core.rng`; at most 16 random
terms of a kind), ``step`` (B,) the step counter.

Kinds: ``paper`` (Section 4.1's formula), ``gauss_markov`` (an Ornstein-Uhlenbeck current
advanced with its exact transition, so its stationary law N(m, σ²) and autocorrelation
e^{-|Δ|/τ_c} do not depend on dt; sampled exactly at the nodes), ``waves`` (Σ_k a_k sin(2π t /
T_k + φ_k), phases drawn at reset), ``constant``, ``none``.

Integration over a step: 3-point Gauss-Legendre quadrature of the node values gives ∫ω and
∫(h - s) ω(t + s) ds (exact for ω polynomial of degree 4 over the step, O(h^7) for smooth ω):
far more accurate than substeps for three evaluations a step, with the control held exactly.

A kind is one place: its frozen config dataclass (the YAML schema of a ``disturbance`` term,
with ``kind``; optionally ``validate(cfg, path)``, then all of its checks, the ranges
included: :func:`uuv_marl.ranges.fields_in_range`), its
:class:`Term` subclass and one line ``register_disturbance(Schema, TermClass, ranges=...)``,
here for the built-ins, in a plug-in file for the others
(:func:`uuv_marl.plugins.register_disturbance` is this function).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Union

import array_api_compat
import numpy as np

from uuv_marl import schema
from uuv_marl.core import rng
from uuv_marl.errors import require
from uuv_marl.ranges import ACCEL, TIME, Range, Vector, check_vector, fields_in_range

if TYPE_CHECKING:
    from uuv_marl.config import Config


# --------------------------------------------------------------------------------------------
# The schemas of a ``disturbance`` term (tagged union on ``kind``); the disturbance is the sum
# of its terms
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperDisturbance:
    """Section 4.1's formula, the same for every vehicle, times ``scale``.

    In 2-D the channels (x, y, psi) take the paper's channels 1, 2 and 5.
    """

    kind: str = "paper"
    scale: float = 1.0


@dataclass(frozen=True)
class GaussMarkovDisturbance:
    """First-order Gauss-Markov (Ornstein-Uhlenbeck) current, exact discretization.

    dω = -(ω - mean)/tau_c dt + sigma*sqrt(2/tau_c) dW: stationary std ``sigma``, correlation
    time ``tau_c``; started from the stationary law at reset. ``per_vehicle`` gives each vehicle
    its own realization; otherwise one fleet-wide current.
    """

    kind: str = "gauss_markov"
    mean: Vector = 0.0  # m/s^2, scalar or one per channel
    sigma: Vector = 0.2  # m/s^2
    tau_c: float = 10.0  # s
    per_vehicle: bool = False

    def validate(self, cfg: Config, path: str) -> None:
        require(self.tau_c > 0, f"{path}.tau_c", self.tau_c, "a correlation time > 0 (s)")
        check_vector(self.sigma, cfg.n_dof, f"{path}.sigma", positive=False)
        check_vector(self.mean, cfg.n_dof, f"{path}.mean", positive=False)
        sig = self.sigma if isinstance(self.sigma, tuple) else (self.sigma,)
        require(min(sig) >= 0, f"{path}.sigma", self.sigma, "standard deviations >= 0")
        fields_in_range(self, path)


@dataclass(frozen=True)
class WavesDisturbance:
    """Sum of sinusoids with random phases drawn at reset: Σ_k a_k sin(2π t / T_k + φ_k).

    ``amplitude`` is per component (scalar: the same for all components) and applies to every
    channel; phases are independent per channel (and per vehicle if ``per_vehicle``).
    """

    kind: str = "waves"
    amplitude: Vector = 0.3  # m/s^2
    periods: tuple[float, ...] = (6.0, 9.0, 14.0)  # s
    per_vehicle: bool = False

    def validate(self, cfg: Config, path: str) -> None:
        require(len(self.periods) >= 1 and min(self.periods) > 0, f"{path}.periods",
                self.periods, "a non-empty list of periods > 0 (s)")
        amp = self.amplitude
        if isinstance(amp, tuple):
            require(len(amp) == len(self.periods), f"{path}.amplitude", amp,
                    f"a number or one per period ({len(self.periods)})")
        fields_in_range(self, path)


@dataclass(frozen=True)
class ConstantDisturbance:
    """A constant ω (a steady current force), scalar or one value per channel."""

    kind: str = "constant"
    value: Vector = 0.5

    def validate(self, cfg: Config, path: str) -> None:
        check_vector(self.value, cfg.n_dof, f"{path}.value", positive=False)
        fields_in_range(self, path)


@dataclass(frozen=True)
class NoDisturbance:
    """ω = 0."""

    kind: str = "none"


DisturbanceTerm = Union[  # the built-ins
    PaperDisturbance, GaussMarkovDisturbance, WavesDisturbance, ConstantDisturbance, NoDisturbance
]
#: disturbance kind -> its schema (built-ins and registered plug-ins)
DISTURBANCE_KINDS: dict[str, type] = schema.tagged_union(DisturbanceTerm)
MAGNITUDE: Range = (-ACCEL, ACCEL, "m/s^2", False)  # a mean, an amplitude, a value

# 3-point Gauss-Legendre rule on [0, 1]
GL_NODES = (0.5 - math.sqrt(15) / 10, 0.5, 0.5 + math.sqrt(15) / 10)
GL_WEIGHTS = (5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0)
DRAWS_PER_STEP = 64  # counter space per step: 16 per transition (to each node, to the end)
RESET_COUNTER = -(1 << 40)  # reset draws live in a counter range no step reaches

#: disturbance kind -> its Term class
TERMS: dict[str, type] = {}


def channels(value: Any, d: int) -> np.ndarray:
    """A scalar or per-channel config value as a (D,) float64 vector."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (d,)).copy()


def _col(xp: Any, vec: np.ndarray, like: Any) -> Any:
    """(D,) host vector as a (D, 1) array of ``like``'s dtype and device."""
    return xp.asarray(vec[:, None], dtype=like.dtype, device=array_api_compat.device(like))


def paper_formula(xp: Any, t: Any, dim: int) -> Any:
    """Section 4.1's disturbance at times t (B,) s -> (D, B) m/s^2 (2-D: channels 1, 2, 5)."""
    a = 0.2 * t
    s2 = xp.sin(a) ** 2
    ca, c1 = xp.cos(a), xp.cos(1 + a)
    last = xp.sin(2 + a) ** 2 * ca
    if dim == 3:
        return xp.stack([s2 * c1, s2 * xp.cos(2 + a), s2 * c1, xp.sin(1 + a) ** 2 * ca, last])
    return xp.stack([s2 * c1, s2 * xp.cos(2 + a), last])


def ou_transition(x: Any, delta: Any, mean: Any, sigma: Any, tau_c: float, xi: Any) -> Any:
    """Exact Ornstein-Uhlenbeck transition over ``delta`` seconds with standard normals ``xi``."""
    rho: Any = np.exp(-np.asarray(delta, dtype=np.float64) / tau_c)  # host constants: delta
    gain: Any = np.sqrt(1.0 - rho * rho)  # is a Python float inside the simulator
    if rho.ndim == 0:
        rho, gain = float(rho), float(gain)
    return mean + (x - mean) * rho + sigma * gain * xi


class Term:
    """A deterministic term without random state (the base of every kind)."""

    random = False

    def __init__(self, cfg: Any, n: int, dim: int) -> None:
        self.cfg, self.n, self.dim, self.d = cfg, n, dim, 5 if dim == 3 else 3

    def reset(self, xp: Any, ekey: Any, j: int, dtype: Any) -> Any:
        return None

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        raise NotImplementedError

    def nodes(self, xp: Any, state: Any, t: Any, dt: float, ekey: Any, step: Any,
              j: int) -> tuple[list[Any], Any]:
        return [self.value(xp, state, t + c * dt) for c in GL_NODES], state


def register_disturbance(config_cls: type, term_cls: type,
                         ranges: Mapping[str, Range] | None = None) -> str:
    """Register a disturbance kind: its config dataclass and its core class (a subclass of
    :class:`Term`), with the range of every number field. Returns the kind name."""
    if not (isinstance(term_cls, type) and issubclass(term_cls, Term)):
        raise TypeError(f"term_cls: got {term_cls!r}; allowed: a subclass of "
                        "uuv_marl.core.disturbances.Term")
    return schema.register_kind("disturbance", config_cls, DISTURBANCE_KINDS, TERMS,
                                term_cls, ranges)


class Paper(Term):
    """Section 4.1's formula times ``scale``, the same for every vehicle."""

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return self.cfg.scale * paper_formula(xp, t, self.dim)[None]

    def nodes(self, xp: Any, state: Any, t: Any, dt: float, ekey: Any, step: Any,
              j: int) -> tuple[list[Any], Any]:
        # the three nodes in one evaluation of the formula: (D, 3, B)
        f = self.cfg.scale * paper_formula(xp, xp.stack([t + c * dt for c in GL_NODES]),
                                           self.dim)
        return [f[None, :, k] for k in range(3)], state


register_disturbance(PaperDisturbance, Paper, ranges={"scale": (-ACCEL, ACCEL, "", False)})


class Constant(Term):
    """A fixed vector (a steady current force)."""

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return xp.broadcast_to(_col(xp, channels(self.cfg.value, self.d), t),
                               (1, self.d, t.shape[0]))


register_disturbance(ConstantDisturbance, Constant, ranges={"value": MAGNITUDE})


class Zero(Term):
    """ω = 0."""

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return xp.zeros((1, self.d, t.shape[0]), dtype=t.dtype, device=array_api_compat.device(t))


register_disturbance(NoDisturbance, Zero)


class Waves(Term):
    """Σ_k a_k sin(2π t / T_k + φ_k) on every channel; phases (N', K, D, B) drawn at reset."""

    random = True

    def reset(self, xp: Any, ekey: Any, j: int, dtype: Any) -> Any:
        nv = self.n if self.cfg.per_vehicle else 1
        k = len(self.cfg.periods)
        return (2 * math.pi) * rng.uniform(xp, ekey, RESET_COUNTER + 8 + 16 * j, (nv, k, self.d),
                                           dtype)

    def __init__(self, cfg: Any, n: int, dim: int) -> None:
        super().__init__(cfg, n, dim)
        k = len(cfg.periods)
        amp = np.broadcast_to(np.asarray(cfg.amplitude, dtype=np.float64), (k,))
        # Python floats: no host array work inside a traced (jit/compile) step
        self.parts = [(float(a), 2 * math.pi / float(p)) for a, p in zip(amp, cfg.periods,
                                                                         strict=True)]

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        out = 0.0
        for i, (amp, freq) in enumerate(self.parts):
            out = out + amp * xp.sin(freq * t + state[:, i])
        return out


register_disturbance(WavesDisturbance, Waves, ranges={
    "amplitude": MAGNITUDE, "periods": (0.0, TIME, "s", True)})


class GaussMarkov(Term):
    """An Ornstein-Uhlenbeck current x (N', D, B), exact transitions, stationary at reset."""

    random = True

    def _moments(self, like: Any, xp: Any) -> tuple[Any, Any]:
        return (_col(xp, channels(self.cfg.mean, self.d), like),
                _col(xp, channels(self.cfg.sigma, self.d), like))

    def reset(self, xp: Any, ekey: Any, j: int, dtype: Any) -> Any:
        nv = self.n if self.cfg.per_vehicle else 1
        xi = rng.normal(xp, ekey, RESET_COUNTER + 16 * j, (nv, self.d), dtype)
        mean, sigma = self._moments(xi, xp)
        return mean + sigma * xi

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return state

    def nodes(self, xp: Any, state: Any, t: Any, dt: float, ekey: Any, step: Any,
              j: int) -> tuple[list[Any], Any]:
        mean, sigma = self._moments(state, xp)
        base = step * DRAWS_PER_STEP
        # the four sub-step draws (counters base + 16 k + j) in one pass: (4, N', D, B)
        counters = xp.stack([xp.broadcast_to(base + (16 * k + j), ekey.shape) for k in range(4)])
        xi = rng.normals(xp, ekey, counters, tuple(state.shape[:-1]), state.dtype)
        prev, cur, values = 0.0, state, []
        for k, c in enumerate((*GL_NODES, 1.0)):
            cur = ou_transition(cur, (c - prev) * dt, mean, sigma, self.cfg.tau_c, xi[k])
            prev = c
            values.append(cur)
        return values[:3], cur


register_disturbance(GaussMarkovDisturbance, GaussMarkov, ranges={
    "mean": MAGNITUDE, "sigma": (0.0, ACCEL, "m/s^2", False), "tau_c": (0.0, TIME, "s", True)})


def build_terms(cfg: Any) -> list[Term]:
    """The disturbance terms of a Config, in config order."""
    return [TERMS[term.kind](term, cfg.n_vehicles, cfg.dim) for term in cfg.disturbance]


def streams(cfg: Any) -> list[int]:
    """Each term's stream j: its index among the terms of its kind (so adding a term of
    another kind leaves a term's draws unchanged)."""
    seen: dict[str, int] = {}
    out = []
    for term in cfg.disturbance:
        out.append(seen.get(term.kind, 0))
        seen[term.kind] = out[-1] + 1
    return out


def quadrature(nodes: list[Any], dt: float) -> tuple[Any, Any]:
    """From ω at the 3 Gauss nodes, (∫ω ds, ∫(dt - s) ω ds) over the step."""
    w, c = GL_WEIGHTS, GL_NODES
    dv = dt * (w[0] * nodes[0] + w[1] * nodes[1] + w[2] * nodes[2])
    dp = (dt * dt) * (w[0] * (1 - c[0]) * nodes[0] + w[1] * (1 - c[1]) * nodes[1]
                      + w[2] * (1 - c[2]) * nodes[2])
    return dv, dp
