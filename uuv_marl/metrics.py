"""One definition of every score: used by the env infos and by the evaluation scripts.

Every function here is pure and batched (no Python loop over vehicles, copies or time).

Shapes (see ``docs/ARCHITECTURE.md``): ``N`` vehicles, ``D`` degrees of freedom, ``S`` spatial
dimensions (the first ``S`` of the ``D``; ``D = 5 -> S = 3``, ``D = 3 -> S = 2``). ``...`` is any
leading batch shape, e.g. ``(B,)`` copies. Time series carry a *leading* time axis ``T``: sample
``k`` is taken at ``t_k = t0 + k * dt`` and, as in a sampled simulation, stands for the interval
``[t_k, t_k + dt)``; so a series of ``T`` samples covers a duration of ``T * dt``.

Units: positions m (angles rad), velocities m/s (rad/s), control ``tau`` and disturbance ``omega``
m/s^2 (rad/s^2; the feedback-linearized plant has unit mass), times s. Mixed linear/angular
components are combined by the plain Euclidean norm, as the paper does for ``e_p`` and ``e_v``.

Definitions chosen:

- Integrals (``iae``, ``control_effort``) use the left rectangle rule ``sum_k f(t_k) * dt``: it is
  exactly what a zero-order-hold sampled simulation accumulates. Its error on a smooth ``f`` is
  ``O(dt)``: about ``dt / 2 * (f(t_0) - f(t_end))``.
- Fleet scores are *means* over vehicles (not sums), so they are comparable across ``N``.
- ``settling_time`` is ``inf`` when the signal is outside the band at the last sample.
- Collisions: vehicles ``i != j`` are in contact when ``||d_ij|| <= 2 r_c`` (paper, Sec. 2),
  ``d_ij`` over the spatial components only. A *collision event* is a pair ``i < j`` entering
  contact (a rising edge); a pair that stays in contact counts once per contact.
- Obstacles: vehicle ``i`` is in contact with obstacle ``o`` when the signed distance from its
  centre to the obstacle's surface is ``<= r_c``; an *obstacle event* is a vehicle-obstacle
  pair entering contact, counted apart from the vehicle-vehicle events.

Invalid input raises :class:`uuv_marl.errors.ConfigError` (a ``ValueError``) naming the argument,
the value or shape it got, and what is allowed.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuv_marl.errors import ConfigError

__all__ = [
    "SERIES_LAYOUT",
    "SUMMARY_KEYS",
    "colliding_pairs",
    "collision_events",
    "collisions_per_vehicle",
    "control_effort",
    "estimation_error",
    "final_value",
    "fleet_formation_error",
    "fleet_velocity_error",
    "formation_error",
    "iae",
    "in_collision",
    "min_pairwise_distance",
    "obstacle_events",
    "obstacle_summary",
    "pairwise_distances",
    "settling_time",
    "spatial_dims",
    "summarize",
    "total_variation_rate",
    "velocity_error",
]

#: Spatial dimensions implied by the number of degrees of freedom (ARCHITECTURE.md).
_SPATIAL_OF_DOF: dict[int, int] = {5: 3, 3: 2}


# --------------------------------------------------------------------------- validation helpers


def _array(x: ArrayLike, name: str, min_ndim: int, layout: str) -> NDArray[np.float64]:
    """``x`` as a float64 array with at least ``min_ndim`` axes, else ConfigError naming it."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < min_ndim:
        raise ConfigError(f"{name} shape", a.shape, f"an array of shape {layout}")
    return a


def _positive(x: float, name: str) -> float:
    """``x`` as a finite float > 0, else ConfigError naming it."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ConfigError(name, x, "a finite number > 0") from None
    if not (np.isfinite(v) and v > 0.0):
        raise ConfigError(name, x, "a finite number > 0")
    return v


def _finite(x: float, name: str) -> float:
    """``x`` as a finite float, else ConfigError naming it."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ConfigError(name, x, "a finite number") from None
    if not np.isfinite(v):
        raise ConfigError(name, x, "a finite number")
    return v


def _same_shape(a: NDArray, b: NDArray, name_a: str, name_b: str) -> None:
    if a.shape != b.shape:
        raise ConfigError(
            f"{name_a} / {name_b} shapes", (a.shape, b.shape), "two arrays of the same shape"
        )


def _square_last2(a: NDArray, name: str) -> None:
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ConfigError(f"{name} shape", a.shape, "an array of shape (..., N, N)")


def spatial_dims(n_dof: int, n_spatial: int | None = None) -> int:
    """Number ``S`` of spatial components among ``n_dof`` (``D``) degrees of freedom.

    ``n_spatial`` given explicitly wins (``1 <= n_spatial <= D``); otherwise ``D = 5 -> 3``
    (x, y, z, theta, psi) and ``D = 3 -> 2`` (x, y, psi), and any other ``D`` raises.
    """
    if n_spatial is not None:
        if not (isinstance(n_spatial, (int, np.integer)) and 1 <= n_spatial <= n_dof):
            raise ConfigError("n_spatial", n_spatial, f"an int in [1, D = {n_dof}]")
        return int(n_spatial)
    if n_dof not in _SPATIAL_OF_DOF:
        raise ConfigError(
            "n_spatial", None, f"an explicit int: D = {n_dof} is neither 5 (3-D) nor 3 (2-D)"
        )
    return _SPATIAL_OF_DOF[n_dof]


# --------------------------------------------------------------------------- tracking errors


def _vehicle_norm(
    e: ArrayLike, name: str, spatial_only: bool, n_spatial: int | None
) -> NDArray[np.float64]:
    a = _array(e, name, 2, "(..., N, D)")
    if spatial_only:
        a = a[..., : spatial_dims(a.shape[-1], n_spatial)]
    return np.sqrt(np.einsum("...d,...d->...", a, a))


def formation_error(
    e_p: ArrayLike, spatial_only: bool = False, n_spatial: int | None = None
) -> NDArray[np.float64]:
    """Per-vehicle formation (position) error ``||e_p_i||``.

    Args:
        e_p: ``(..., N, D)`` position errors ``e_pi = p_i - p_l - eps_i`` (paper eq. 6), m / rad.
        spatial_only: use only the first ``S`` (spatial) components instead of all ``D``.
        n_spatial: ``S``; inferred from ``D`` (5 -> 3, 3 -> 2) when None.

    Returns:
        ``(..., N)`` Euclidean norms (m; mixed m/rad when angles are included).
    """
    return _vehicle_norm(e_p, "e_p", spatial_only, n_spatial)


def fleet_formation_error(
    e_p: ArrayLike, spatial_only: bool = False, n_spatial: int | None = None
) -> NDArray[np.float64]:
    """Fleet formation error: the *mean* over vehicles of :func:`formation_error`.

    A mean, not a sum, so the score is comparable across fleet sizes ``N``.

    Args:
        e_p: ``(..., N, D)`` position errors, m / rad.
        spatial_only, n_spatial: as in :func:`formation_error`.

    Returns:
        ``(...)`` mean per-vehicle error norm.
    """
    return formation_error(e_p, spatial_only, n_spatial).mean(axis=-1)


def velocity_error(
    e_v: ArrayLike, spatial_only: bool = False, n_spatial: int | None = None
) -> NDArray[np.float64]:
    """Per-vehicle velocity error ``||e_v_i||`` from ``(..., N, D)`` errors ``v_i - v_l``.

    Returns ``(..., N)`` norms in m/s (mixed m/s, rad/s when angular rates are included).
    ``spatial_only`` and ``n_spatial`` as in :func:`formation_error`.
    """
    return _vehicle_norm(e_v, "e_v", spatial_only, n_spatial)


def fleet_velocity_error(
    e_v: ArrayLike, spatial_only: bool = False, n_spatial: int | None = None
) -> NDArray[np.float64]:
    """Mean over vehicles of :func:`velocity_error`: ``(..., N, D) -> (...)``, m/s."""
    return velocity_error(e_v, spatial_only, n_spatial).mean(axis=-1)


# --------------------------------------------------------------------------- distances, collisions


def pairwise_distances(p_spatial: ArrayLike) -> NDArray[np.float64]:
    """All inter-vehicle distances ``||p_i - p_j||``.

    Args:
        p_spatial: ``(..., N, S)`` spatial positions, m (slice ``p[..., :S]`` first).

    Returns:
        ``(..., N, N)`` symmetric distances in m with an exactly zero diagonal.
    """
    p = _array(p_spatial, "p_spatial", 2, "(..., N, S)")
    diff = p[..., :, None, :] - p[..., None, :, :]
    return np.linalg.norm(diff, axis=-1)


def min_pairwise_distance(p_spatial: ArrayLike) -> NDArray[np.float64]:
    """Smallest distance over the pairs ``i < j``: ``(..., N, S) -> (...)``, m.

    ``inf`` when ``N = 1`` (there is no pair).
    """
    dist = pairwise_distances(p_spatial)
    n = dist.shape[-1]
    if n < 2:
        return np.full(dist.shape[:-2], np.inf)
    iu, ju = np.triu_indices(n, k=1)
    return dist[..., iu, ju].min(axis=-1)


@functools.lru_cache(maxsize=64)
def _upper(n: int) -> NDArray[np.bool_]:
    mask = np.triu(np.ones((n, n), dtype=bool), k=1)
    mask.setflags(write=False)
    return mask


@functools.lru_cache(maxsize=64)
def _off_diagonal(n: int) -> NDArray[np.bool_]:
    mask = ~np.eye(n, dtype=bool)
    mask.setflags(write=False)
    return mask


def in_collision(dist: ArrayLike, r_c: float) -> NDArray[np.bool_]:
    """Contact matrix: ``dist_ij <= 2 r_c`` for ``i != j`` (paper's collision condition).

    Args:
        dist: ``(..., N, N)`` distances from :func:`pairwise_distances`, m.
        r_c: collision radius, m (> 0).

    Returns:
        ``(..., N, N)`` bool, symmetric, False on the diagonal.
    """
    d = np.asarray(dist, dtype=np.float64)
    _square_last2(d, "dist")
    rc = _positive(r_c, "r_c")
    return (d <= 2.0 * rc) & _off_diagonal(d.shape[-1])


def collisions_per_vehicle(dist: ArrayLike, r_c: float) -> NDArray[np.int64]:
    """Number of other vehicles each vehicle is in contact with: ``(..., N, N) -> (..., N)`` int."""
    return in_collision(dist, r_c).sum(axis=-1, dtype=np.int64)


def colliding_pairs(contact: ArrayLike) -> NDArray[np.int64]:
    """Number of pairs ``i < j`` in contact: ``(..., N, N)`` bool -> ``(...)`` int."""
    c = np.asarray(contact, dtype=bool)
    _square_last2(c, "contact")
    return (c & _upper(c.shape[-1])).sum(axis=(-2, -1), dtype=np.int64)


def collision_events(
    prev_in_collision: ArrayLike, now_in_collision: ArrayLike
) -> NDArray[np.int64]:
    """Number of pairs ``i < j`` *entering* contact between two steps (rising edges).

    A pair that stays in contact is counted once per contact (at its start); a pair that
    separates and touches again counts again. Only the upper triangle is read, so each pair
    is counted once.

    Args:
        prev_in_collision: ``(..., N, N)`` bool contact matrix at the previous step.
        now_in_collision: ``(..., N, N)`` bool contact matrix now (same shape).

    Returns:
        ``(...)`` int64 counts.
    """
    prev = np.asarray(prev_in_collision, dtype=bool)
    now = np.asarray(now_in_collision, dtype=bool)
    _square_last2(prev, "prev_in_collision")
    _square_last2(now, "now_in_collision")
    _same_shape(prev, now, "prev_in_collision", "now_in_collision")
    return colliding_pairs(now & ~prev)


# --------------------------------------------------------------------------- time-series scores


def iae(err_series: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Integral of the absolute error, left rectangle rule: ``sum_k |e_k| * dt``.

    Args:
        err_series: ``(T, ...)`` samples ``e(t0 + k dt)``, any unit ``u``.
        dt: sample period, s (> 0).

    Returns:
        ``(...)`` integral over ``[t0, t0 + T dt)``, unit ``u * s``. Against the exact integral
        of a smooth signal the error is about ``dt / 2 * (|e_0| - |e_{T-1}|)``.
    """
    e = _array(err_series, "err_series", 1, "(T, ...)")
    h = _positive(dt, "dt")
    return np.abs(e).sum(axis=0) * h


def settling_time(
    err_series: ArrayLike, dt: float, band: float, t0: float = 0.0
) -> NDArray[np.float64]:
    """First sample time after which ``|e|`` stays ``<= band`` until the end of the series.

    Args:
        err_series: ``(T, ...)`` samples ``e(t0 + k dt)``; typically a non-negative norm
            (:func:`fleet_formation_error`); the absolute value is compared to ``band``.
            NaN counts as outside the band.
        dt: sample period, s (> 0).
        band: tolerance band, same unit as ``e`` (> 0).
        t0: time of sample 0, s.

    Returns:
        ``(...)`` seconds: ``t0 + k dt`` for the smallest ``k`` with ``|e_j| <= band`` for all
        ``j >= k``; ``t0`` if always inside; ``inf`` if the last sample is outside (never settles).
    """
    e = _array(err_series, "err_series", 1, "(T, ...)")
    h = _positive(dt, "dt")
    b = _positive(band, "band")
    start = _finite(t0, "t0")
    n_t = e.shape[0]
    if n_t == 0:
        raise ConfigError("err_series shape", e.shape, "(T, ...) with T >= 1")
    outside = ~(np.abs(e) <= b)
    # index of the last sample outside the band, -1 when none
    last_out = np.where(outside.any(axis=0), n_t - 1 - np.argmax(outside[::-1], axis=0), -1)
    k = last_out + 1
    return np.where(k >= n_t, np.inf, start + k * h)


def final_value(err_series: ArrayLike, window_steps: int) -> NDArray[np.float64]:
    """Mean of the last ``window_steps`` samples (steady-state value): ``(T, ...) -> (...)``.

    ``1 <= window_steps <= T``; unit of the series.
    """
    e = _array(err_series, "err_series", 1, "(T, ...)")
    n_t = e.shape[0]
    if not (isinstance(window_steps, (int, np.integer)) and 1 <= window_steps <= n_t):
        raise ConfigError("window_steps", window_steps, f"an int in [1, T = {n_t}]")
    return e[n_t - int(window_steps) :].mean(axis=0)


def control_effort(tau_series: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Control energy ``int ||tau_i||^2 dt`` per vehicle (left rectangle), *mean* over vehicles.

    Args:
        tau_series: ``(T, ..., N, D)`` controls, m/s^2.
        dt: sample period, s (> 0).

    Returns:
        ``(...)`` mean over the ``N`` vehicles of ``sum_k ||tau_ik||^2 dt``, (m/s^2)^2 s = m^2/s^3.
    """
    tau = _array(tau_series, "tau_series", 3, "(T, ..., N, D)")
    h = _positive(dt, "dt")
    return (np.square(tau).sum(axis=-1).sum(axis=0) * h).mean(axis=-1)


def total_variation_rate(tau_series: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Chattering measure: ``sum_k ||tau_{k+1} - tau_k||_1 / (T dt)`` per vehicle, mean over them.

    Args:
        tau_series: ``(T, ..., N, D)`` controls, m/s^2.
        dt: sample period, s (> 0).

    Returns:
        ``(...)`` total variation (L1 over the ``D`` components) per unit of the series duration
        ``T dt``, averaged over the ``N`` vehicles; m/s^2 per s. 0 for ``T = 1``.
    """
    tau = _array(tau_series, "tau_series", 3, "(T, ..., N, D)")
    h = _positive(dt, "dt")
    n_t = tau.shape[0]
    if n_t == 0:
        raise ConfigError("tau_series shape", tau.shape, "(T, ..., N, D) with T >= 1")
    tv = np.abs(np.diff(tau, axis=0)).sum(axis=(0, -1))
    return (tv / (n_t * h)).mean(axis=-1)


def estimation_error(
    omega_hat_series: ArrayLike,
    omega_series: ArrayLike,
    dt: float,
    after: float = 0.0,
    t0: float = 0.0,
) -> NDArray[np.float64]:
    """RMS disturbance-estimation error ``sqrt(mean ||omega_hat - omega||^2)`` after ``after``.

    The mean runs over the samples with ``t_k = t0 + k dt >= after`` and over the vehicles.

    Args:
        omega_hat_series: ``(T, ..., N, D)`` estimates, m/s^2.
        omega_series: ``(T, ..., N, D)`` true disturbances, m/s^2 (same shape).
        dt: sample period, s (> 0).
        after: start of the scored window, s (skips the observer's transient).
        t0: time of sample 0, s.

    Returns:
        ``(...)`` RMS error norm, m/s^2. Raises if no sample lies at or after ``after``.
    """
    w_hat = _array(omega_hat_series, "omega_hat_series", 3, "(T, ..., N, D)")
    w = _array(omega_series, "omega_series", 3, "(T, ..., N, D)")
    _same_shape(w_hat, w, "omega_hat_series", "omega_series")
    h = _positive(dt, "dt")
    start = _finite(t0, "t0")
    t_after = _finite(after, "after")
    times = start + h * np.arange(w.shape[0])
    keep = times >= t_after - 1e-9 * h  # tolerate rounding of t0 + k dt
    if not keep.any():
        raise ConfigError(
            "after", after, f"a time <= the last sample time {times[-1] if times.size else start}"
        )
    sq = np.square(w_hat[keep] - w[keep]).sum(axis=-1)  # (T', ..., N)
    return np.sqrt(sq.mean(axis=(0, -1)))


# --------------------------------------------------------------------------- safe-RL figures
#: the fleet-level safety figures of :func:`safety_summary`, in table order
SAFETY_KEYS: tuple[str, ...] = ("safety_rate", "events_per_1000", "min_distance_p1",
                                "min_distance_p5", "min_distance_p50")


def safety_summary(collision_events: ArrayLike, min_distance: ArrayLike) -> dict[str, float]:
    """Safe-RL figures of E episodes from their per-episode scores (:func:`summarize`).

    Args:
        collision_events: (E,) pairs entering contact in each episode.
        min_distance: (E,) each episode's smallest pair distance, m.

    Returns:
        ``safety_rate`` the fraction of episodes without a collision event; ``events_per_1000``
        collision events per 1,000 episodes; ``min_distance_p1`` / ``_p5`` / ``_p50`` the
        1st, 5th and 50th percentiles over episodes of the smallest pair distance (m, linear
        interpolation between order statistics, numpy's default; with E < 100 the p1 is the
        interpolated minimum region, say so when quoting it).
    """
    events = np.asarray(collision_events, dtype=np.float64).reshape(-1)
    dmin = np.asarray(min_distance, dtype=np.float64).reshape(-1)
    if events.size == 0 or events.shape != dmin.shape:
        raise ConfigError("collision_events / min_distance shapes", (events.shape, dmin.shape),
                          "two non-empty (E,) arrays of the same episodes")
    p1, p5, p50 = np.percentile(dmin, [1.0, 5.0, 50.0])
    return {"safety_rate": float((events == 0).mean()),
            "events_per_1000": float(1000.0 * events.mean()),
            "min_distance_p1": float(p1), "min_distance_p5": float(p5),
            "min_distance_p50": float(p50)}


def obstacle_events(obstacle_distance: ArrayLike, r_c: float) -> NDArray[np.int64]:
    """Vehicle-obstacle pairs entering contact (signed distance ``<= r_c``), summed over time.

    Args:
        obstacle_distance: ``(T, B, N, O)`` signed distances from each vehicle to each
            obstacle's surface, m (negative inside).
        r_c: collision radius, m (> 0).

    Returns:
        ``(B,)`` int: rising edges over the T samples; a pair in contact at sample 0 counts
        as one event.
    """
    sd = np.asarray(obstacle_distance, dtype=np.float64)
    if sd.ndim != 4:
        raise ConfigError("obstacle_distance shape", sd.shape, "(T, B, N, O)")
    contact = sd <= _positive(r_c, "r_c")
    prev = np.concatenate([np.zeros_like(contact[:1]), contact[:-1]], axis=0)
    return (contact & ~prev).sum(axis=(0, 2, 3), dtype=np.int64)


#: the obstacle figures of :func:`obstacle_summary`, in table order
OBSTACLE_KEYS: tuple[str, ...] = ("obstacle_safety_rate", "obstacle_events_per_1000",
                                  "min_obstacle_distance_p5")


def obstacle_summary(obstacle_events: ArrayLike,
                     min_obstacle_distance: ArrayLike) -> dict[str, float]:
    """:func:`safety_summary` of the obstacle contacts: ``obstacle_safety_rate`` the fraction
    of episodes without an obstacle event, ``obstacle_events_per_1000`` obstacle events per
    1,000 episodes, ``min_obstacle_distance_p5`` the 5th percentile over episodes of the
    smallest signed distance to an obstacle surface (m)."""
    fig = safety_summary(obstacle_events, min_obstacle_distance)
    return {"obstacle_safety_rate": fig["safety_rate"],
            "obstacle_events_per_1000": fig["events_per_1000"],
            "min_obstacle_distance_p5": fig["min_distance_p5"]}


# --------------------------------------------------------------------------- rollout summary

#: The keys :func:`summarize` accepts in its ``series`` dict, with their layouts.
SERIES_LAYOUT: dict[str, str] = {
    "e_p": "(T, B, N, D) position errors",
    "e_v": "(T, B, N, D) velocity errors",
    "tau": "(T, B, N, D) controls",
    "p": "(T, B, N, D) positions (the first S components are used for distances)",
    "omega_hat": "(T, B, N, D) disturbance estimates",
    "omega": "(T, B, N, D) true disturbances",
    "obstacle_distance": "(T, B, N, O) signed distances to the obstacle surfaces (m)",
}

#: Every score :func:`summarize` returns from the series of a scenario without obstacles,
#: each ``(B,)``.
SUMMARY_KEYS: tuple[str, ...] = (
    "iae_formation",
    "final_formation_error",
    "settling_time",
    "iae_velocity",
    "final_velocity_error",
    "control_effort",
    "tv_rate",
    "min_distance",
    "collision_events",
    "estimation_rms",
)
#: The scores :func:`summarize` adds from an ``obstacle_distance`` series, each ``(B,)``.
OBSTACLE_SUMMARY_KEYS: tuple[str, ...] = ("min_obstacle_distance", "obstacle_events")


def summarize(
    series: Mapping[str, ArrayLike],
    dt: float,
    *,
    band: float | None = None,
    r_c: float | None = None,
    window_steps: int | None = None,
    after: float = 0.0,
    t0: float = 0.0,
    n_spatial: int | None = None,
) -> dict[str, NDArray]:
    """Per-copy scores of a batched rollout: the one call an evaluation script needs.

    Args:
        series: time series from a rollout of ``B`` copies, any subset of the keys of
            :data:`SERIES_LAYOUT`, all ``(T, B, N, D)`` with the same ``T`` and ``B``. Sample ``k``
            is the state at ``t0 + k dt`` and the control applied over ``[t_k, t_k + dt)``.
        dt: sample period, s (> 0).
        band: settling band on the fleet formation error, m; ``settling_time`` only if given.
        r_c: collision radius, m; ``collision_events`` (with ``p``) only if given.
        window_steps: samples averaged by the ``final_*`` scores; default ``max(1, T // 10)``.
        after: start time of the ``estimation_rms`` window, s.
        t0: time of sample 0, s.
        n_spatial: ``S``; inferred from ``D`` when None.

    Returns:
        A dict of ``(B,)`` arrays; a score is present when its inputs are:

        - from ``e_p`` (all ``D`` components, fleet mean over vehicles): ``iae_formation``
          (m s, :func:`iae`), ``final_formation_error`` (m, :func:`final_value`),
          ``settling_time`` (s, :func:`settling_time`, needs ``band``);
        - from ``e_v``: ``iae_velocity`` (m), ``final_velocity_error`` (m/s);
        - from ``tau``: ``control_effort`` (m^2/s^3), ``tv_rate`` (m/s^3);
        - from ``p``: ``min_distance`` (m, smallest pair distance over the whole rollout) and,
          with ``r_c``, ``collision_events`` (int: rising edges summed over the rollout; a pair
          already in contact at sample 0 counts as one event);
        - from ``omega_hat`` and ``omega``: ``estimation_rms`` (m/s^2, :func:`estimation_error`);
        - from ``obstacle_distance``: ``min_obstacle_distance`` (m, smallest signed distance
          to an obstacle surface over the rollout) and, with ``r_c``, ``obstacle_events``
          (:func:`obstacle_events`).
    """
    unknown = sorted(set(series) - set(SERIES_LAYOUT))
    if unknown:
        raise ConfigError("series keys", unknown, f"a subset of {sorted(SERIES_LAYOUT)}")
    if not series:
        raise ConfigError("series", {}, f"a non-empty dict with keys from {sorted(SERIES_LAYOUT)}")
    h = _positive(dt, "dt")
    arrays: dict[str, NDArray[np.float64]] = {}
    lead: tuple[int, int] | None = None
    obstacles: NDArray[np.float64] | None = None
    for key, value in series.items():
        a = np.asarray(value, dtype=np.float64)
        if a.ndim != 4:
            raise ConfigError(f"series[{key!r}] shape", a.shape, SERIES_LAYOUT[key])
        if key == "obstacle_distance":  # its last axis is O, not D: checked below
            obstacles = a
            continue
        if lead is None:
            lead = (a.shape[0], a.shape[1])
        elif a.shape[:2] != lead:
            raise ConfigError(
                f"series[{key!r}] shape", a.shape, f"(T, B) = {lead} like the other series"
            )
        arrays[key] = a
    first = arrays[next(iter(arrays))] if arrays else obstacles
    assert first is not None  # series is not empty
    n_t, n_b = first.shape[:2]
    if n_t == 0:
        raise ConfigError("series T", 0, "T >= 1 samples")
    win = max(1, n_t // 10) if window_steps is None else window_steps

    out: dict[str, NDArray] = {}
    if "e_p" in arrays:
        fe = fleet_formation_error(arrays["e_p"])  # (T, B)
        out["iae_formation"] = iae(fe, h)
        out["final_formation_error"] = final_value(fe, win)
        if band is not None:
            out["settling_time"] = settling_time(fe, h, band, t0)
    if "e_v" in arrays:
        fv = fleet_velocity_error(arrays["e_v"])
        out["iae_velocity"] = iae(fv, h)
        out["final_velocity_error"] = final_value(fv, win)
    if "tau" in arrays:
        out["control_effort"] = control_effort(arrays["tau"], h)
        out["tv_rate"] = total_variation_rate(arrays["tau"], h)
    if "p" in arrays:
        p = arrays["p"]
        p_s = p[..., : spatial_dims(p.shape[-1], n_spatial)]
        dist = pairwise_distances(p_s)  # (T, B, N, N)
        n = dist.shape[-1]
        if n < 2:
            out["min_distance"] = np.full(n_b, np.inf)
        else:
            iu, ju = np.triu_indices(n, k=1)
            out["min_distance"] = dist[..., iu, ju].min(axis=(0, -1))
        if r_c is not None:
            contact = in_collision(dist, r_c)
            prev = np.concatenate([np.zeros_like(contact[:1]), contact[:-1]], axis=0)
            out["collision_events"] = collision_events(prev, contact).sum(axis=0)
    if ("omega_hat" in arrays) != ("omega" in arrays):
        raise ConfigError(
            "series keys", sorted(arrays), "'omega_hat' and 'omega' together or neither"
        )
    if "omega" in arrays:
        out["estimation_rms"] = estimation_error(arrays["omega_hat"], arrays["omega"], h, after, t0)
    if obstacles is not None:
        if lead is not None and obstacles.shape[:2] != lead:
            raise ConfigError("series['obstacle_distance'] shape", obstacles.shape,
                              f"(T, B) = {lead} like the other series")
        out["min_obstacle_distance"] = obstacles.min(axis=(0, 2, 3))
        if r_c is not None:
            out["obstacle_events"] = obstacle_events(obstacles, r_c)
    return out
