"""Streaming scores: :func:`uuv_marl.metrics.summarize`, accumulated one sample at a time.

``summarize`` scores recorded series (T, B, N, D); at B = 6144 copies × 3001 samples those
series alone are several GB per key. :class:`Scorer` keeps running totals instead: O(B·N²)
memory whatever T, and every update is a pure array-API function, so it runs inside a compiled
closed loop (:func:`uuv_marl.baselines.compiled.score_variants`) on numpy, JAX or torch.

The scores and their definitions are ``summarize``'s (same sample convention: sample k is
the state at t0 + k dt and the control applied over [t_k, t_k + dt)); they agree with it to
rounding (summation order), tested in tests/test_streaming.py. Inputs are batch-last, as the
simulator core keeps them: (N, D, B) per-vehicle vectors, (N, N, B) pair distances and contacts.

A copy that terminated holds its values from the terminal sample on, as
:func:`uuv_marl.baselines.rollout.rollout` records them (``terminated`` of the sample just taken).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from uuv_marl.core.backend import to_numpy
from uuv_marl.errors import ConfigError


class Sample(NamedTuple):
    """One sample of every copy, batch-last: e_p, e_v, tau, omega, omega_hat (N, D, B); dist
    (N, N, B) m (spatial pair distances) and contact (N, N, B) bool (``dist <= 2 r_c``);
    obst_distance (N, O, B) m the signed distances to the obstacle surfaces (None without
    obstacles)."""

    e_p: Any
    e_v: Any
    tau: Any
    omega: Any
    omega_hat: Any
    dist: Any
    contact: Any
    obst_distance: Any = None


class Totals(NamedTuple):
    """Running totals of B copies (a JAX pytree): k the number of samples taken; sums (B,)
    of the fleet formation and velocity errors over all samples and over the final window;
    last_out (B,) the last sample outside the settling band (-1: none yet); effort, tv (N, B)
    sums of ‖τ‖² and ‖Δτ‖₁; min_d (B,); events (B,) pairs entering contact; est (B,) sum of
    ‖ω̂ − ω‖² over the vehicles and the scored samples; tau_peak (B,) max |τ|; stopped (B,)
    a terminal sample was taken; held: the sample every later one repeats once stopped;
    obst_min (B,) the smallest signed obstacle distance and obst_events (B,) vehicle-obstacle
    pairs entering contact (None without obstacles)."""

    k: Any
    iae_f: Any
    iae_v: Any
    tail_f: Any
    tail_v: Any
    last_out: Any
    effort: Any
    tv: Any
    min_d: Any
    events: Any
    est: Any
    tau_peak: Any
    stopped: Any
    held: Sample
    obst_min: Any = None
    obst_events: Any = None


class Scorer:
    """Streaming ``summarize`` for ``n_samples`` samples of period ``dt`` (see the module
    docstring). ``band``, ``r_c``, ``after``, ``t0`` and ``window_steps`` as in
    :func:`uuv_marl.metrics.summarize`; ``hold``: apply the termination hold (off for a
    scenario that cannot terminate, one ``where`` per input less per step)."""

    def __init__(self, xp: Any, n_vehicles: int, n_samples: int, dt: float, band: float,
                 r_c: float, after: float = 0.0, t0: float = 0.0,
                 window_steps: int | None = None, hold: bool = True, device: Any = None) -> None:
        if n_samples < 1:
            raise ConfigError("n_samples", n_samples, "an integer >= 1")
        self.xp, self.n_samples, self.dt, self.band = xp, n_samples, float(dt), float(band)
        self.r_c, self.t0, self.hold = float(r_c), float(t0), hold
        self.window = max(1, n_samples // 10) if window_steps is None else window_steps
        if not 1 <= self.window <= n_samples:
            raise ConfigError("window_steps", window_steps, f"an int in [1, T = {n_samples}]")
        # the first scored sample, computed as summarize computes its mask
        times = t0 + dt * np.arange(n_samples)
        keep = times >= after - 1e-9 * dt
        if not keep.any():
            raise ConfigError("after", after, f"a time <= the last sample time {times[-1]}")
        self.first_est = int(np.argmax(keep))
        self.n_est = int(keep.sum())
        self.n, self.device = n_vehicles, device
        self._upper = xp.asarray(np.triu(np.ones((n_vehicles, n_vehicles), dtype=bool), 1)
                                 [:, :, None], device=device)

    def init(self, like: Sample) -> Totals:
        """Zero totals for the copies of ``like`` (a sample with their shapes and dtype)."""
        xp = self.xp
        n, _, b = like.e_p.shape
        dev = self.device

        def zeros(shape: tuple[int, ...], dtype: Any = None) -> Any:
            return xp.zeros(shape, dtype=like.e_p.dtype if dtype is None else dtype, device=dev)

        return Totals(
            k=xp.asarray(0, dtype=xp.int64, device=dev), iae_f=zeros((b,)), iae_v=zeros((b,)),
            tail_f=zeros((b,)), tail_v=zeros((b,)),
            last_out=xp.full((b,), -1, dtype=xp.int64, device=dev),
            effort=zeros((n, b)), tv=zeros((n, b)),
            min_d=xp.full((b,), float("inf"), dtype=like.e_p.dtype, device=dev),
            events=zeros((b,), xp.int64), est=zeros((b,)), tau_peak=zeros((b,)),
            stopped=zeros((b,), xp.bool), held=like,
            obst_min=(None if like.obst_distance is None else
                      xp.full((b,), float("inf"), dtype=like.e_p.dtype, device=dev)),
            obst_events=None if like.obst_distance is None else zeros((b,), xp.int64))

    def update(self, acc: Totals, sample: Sample, terminated: Any = None) -> Totals:
        """Add one sample; ``terminated`` (B,) bool marks copies whose sample is terminal."""
        xp = self.xp
        if self.hold:
            sample = Sample(*(s if s is None else xp.where(acc.stopped, h, s) for h, s in
                              zip(acc.held, sample, strict=True)))
        k = acc.k
        first = k == 0
        fe = xp.mean(xp.sqrt(xp.sum(sample.e_p * sample.e_p, axis=1)), axis=0)  # (B,)
        fv = xp.mean(xp.sqrt(xp.sum(sample.e_v * sample.e_v, axis=1)), axis=0)
        tail = xp.astype(k >= self.n_samples - self.window, fe.dtype)
        out = xp.logical_or(xp.abs(fe) > self.band, xp.isnan(fe))
        dtau = xp.where(first, 0.0, xp.sum(xp.abs(sample.tau - acc.held.tau), axis=1))
        prev = xp.logical_and(acc.held.contact, xp.logical_not(first))
        entered = xp.logical_and(xp.logical_and(sample.contact, xp.logical_not(prev)),
                                 self._upper)
        pair_d = xp.where(self._upper, sample.dist, float("inf"))
        err = sample.omega_hat - sample.omega
        scored = xp.astype(k >= self.first_est, fe.dtype)
        stopped = acc.stopped if terminated is None else xp.logical_or(acc.stopped, terminated)
        obst_min, obst_events = acc.obst_min, acc.obst_events
        if sample.obst_distance is not None:  # the obstacle contacts (sd <= r_c), apart
            touch = sample.obst_distance <= self.r_c
            was = xp.logical_and(acc.held.obst_distance <= self.r_c, xp.logical_not(first))
            obst_events = obst_events + xp.sum(xp.logical_and(touch, xp.logical_not(was)),
                                               axis=(0, 1), dtype=xp.int64)
            obst_min = xp.minimum(obst_min, xp.min(sample.obst_distance, axis=(0, 1)))
        return Totals(
            k=k + 1, iae_f=acc.iae_f + fe, iae_v=acc.iae_v + fv,
            tail_f=acc.tail_f + tail * fe, tail_v=acc.tail_v + tail * fv,
            last_out=xp.where(out, k, acc.last_out),
            effort=acc.effort + xp.sum(sample.tau * sample.tau, axis=1),
            tv=acc.tv + dtau,
            min_d=xp.minimum(acc.min_d, xp.min(pair_d, axis=(0, 1))),
            events=acc.events + xp.sum(entered, axis=(0, 1), dtype=xp.int64),
            est=acc.est + scored * xp.sum(err * err, axis=(0, 1)),
            tau_peak=xp.maximum(acc.tau_peak, xp.max(xp.abs(sample.tau), axis=(0, 1))),
            stopped=stopped, held=sample, obst_min=obst_min, obst_events=obst_events)

    def result(self, acc: Totals, observer: bool = True) -> dict[str, np.ndarray]:
        """The (B,) scores of ``summarize`` (keys of :data:`uuv_marl.metrics.SUMMARY_KEYS`)
        after exactly ``n_samples`` updates, plus ``tau_peak`` (max |τ| over samples,
        vehicles and channels, m/s^2) and ``terminated`` (1.0 where a terminal sample was
        taken), and ``mean_formation_error`` (m: ``iae_formation`` over the episode's
        duration, (n_samples - 1)·dt; nan for a single sample); ``observer``: include
        ``estimation_rms``; with obstacles also ``min_obstacle_distance`` and
        ``obstacle_events``."""
        a = {k: to_numpy(v).astype(np.float64) for k, v in acc._asdict().items()
             if k != "held" and v is not None}
        if int(a["k"]) != self.n_samples:
            raise RuntimeError(f"result(): {int(a['k'])} samples taken; the scorer was built "
                               f"for n_samples = {self.n_samples}")
        h, n_t = self.dt, self.n_samples
        n = a["effort"].shape[0]
        last = a["last_out"]
        out = {
            "iae_formation": a["iae_f"] * h,
            "final_formation_error": a["tail_f"] / self.window,
            "settling_time": np.where(last >= n_t - 1, np.inf, self.t0 + h * (last + 1)),
            "iae_velocity": a["iae_v"] * h,
            "final_velocity_error": a["tail_v"] / self.window,
            "control_effort": a["effort"].mean(axis=0) * h,
            "tv_rate": a["tv"].mean(axis=0) / (n_t * h),
            "min_distance": a["min_d"] if n >= 2 else np.full(a["min_d"].shape, np.inf),
            "collision_events": a["events"].astype(np.int64),
            "tau_peak": a["tau_peak"],
            "terminated": a["stopped"],
        }
        out["mean_formation_error"] = out["iae_formation"] / ((n_t - 1) * h) if n_t > 1 \
            else np.full(out["iae_formation"].shape, np.nan)
        if observer:
            out["estimation_rms"] = np.sqrt(a["est"] / (self.n_est * n))
        if "obst_min" in a:
            out["min_obstacle_distance"] = a["obst_min"]
            out["obstacle_events"] = a["obst_events"].astype(np.int64)
        return out
