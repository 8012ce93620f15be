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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import array_api_compat
import numpy as np

from uuv_marl.core import rng

# 3-point Gauss-Legendre rule on [0, 1]
GL_NODES = (0.5 - math.sqrt(15) / 10, 0.5, 0.5 + math.sqrt(15) / 10)
GL_WEIGHTS = (5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0)
DRAWS_PER_STEP = 64  # counter space per step: 16 per transition (to each node, to the end)
RESET_COUNTER = -(1 << 40)  # reset draws live in a counter range no step reaches

TERMS: dict[str, type] = {}


def register(kind: str) -> Callable[[type], type]:
    """Register a disturbance class under ``kind`` (the config's ``kind`` value)."""
    def deco(cls: type) -> type:
        TERMS[kind] = cls
        return cls
    return deco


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


@register("paper")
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


@register("constant")
class Constant(Term):
    """A fixed vector (a steady current force)."""

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return xp.broadcast_to(_col(xp, channels(self.cfg.value, self.d), t),
                               (1, self.d, t.shape[0]))


@register("none")
class Zero(Term):
    """ω = 0."""

    def value(self, xp: Any, state: Any, t: Any) -> Any:
        return xp.zeros((1, self.d, t.shape[0]), dtype=t.dtype, device=array_api_compat.device(t))


@register("waves")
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


@register("gauss_markov")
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
