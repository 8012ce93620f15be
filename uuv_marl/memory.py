"""Memory: refuse a fleet that cannot fit before allocating it.

:func:`memory_estimate` is the peak bytes of ``copies`` batched copies of a config's fleet,
:func:`memory_limit` what this machine allows (``$UUV_MARL_MEMORY_LIMIT_GB`` or 80 % of the
RAM), :func:`check_memory` the ConfigError (field ``n_vehicles``) when one exceeds the other;
:func:`check_bytes` the same refusal for any other estimate (a video's frames,
:func:`uuv_marl.video.check_video_memory`).
"""

from __future__ import annotations

import functools
import math
import os
from typing import TYPE_CHECKING, Any

from uuv_marl.errors import ConfigError, require

if TYPE_CHECKING:
    from uuv_marl.config import Config

# Peak bytes of FormationVectorEnv(cfg, B): reset + steps, measured with tracemalloc
# (N = 200..1600, K = 4 and N - 1, B = 1, 2) and rounded up: a per-copy term in N·K (the
# neighbour slots of the observation and of the simulator's gathers), a per-copy term in N²
# (distances, contacts), a per-vehicle term, and a shared N² term (adjacency, Laplacian).
BYTES_PER_SLOT = 700
BYTES_PER_PAIR = 100
BYTES_PER_VEHICLE = 20_000
BYTES_PER_SHARED_PAIR = 60
MEMORY_ENV = "UUV_MARL_MEMORY_LIMIT_GB"


def memory_estimate(cfg: Config, copies: int = 1) -> float:
    """Estimated peak bytes of ``copies`` batched copies of ``cfg``'s fleet (sim + obs)."""
    n = float(cfg.n_vehicles)  # float: no integer overflow in the products, ever
    k = n - 1 if cfg.observation.max_neighbors is None else float(cfg.observation.max_neighbors)
    capacity = cfg.observation.cell_capacity
    # the pairs a vehicle's geometry and contacts span: all N, or the cell list's 2^S C candidates
    pairs = n if capacity is None else min(n, float(2**cfg.n_spatial * capacity))
    per_copy = BYTES_PER_SLOT * n * max(k, 1.0) + BYTES_PER_PAIR * n * pairs \
        + BYTES_PER_VEHICLE * n
    comm = cfg.communication
    if comm.enabled:  # held messages per link and the ring buffers of max delay + 1 steps
        d = float(cfg.n_dof)
        # links per receiver: N (dense), or the cell list's sparse channel: the links of
        # the graph's largest degree
        links = n if capacity is None else float(_largest_degree(cfg))
        for ch, senders, per, width in ((comm.neighbours, n, links, 2 * d),
                                        (comm.leader, 1.0, 1.0, 3 * d)):
            h = ch.max_delay + 1.0
            per_copy += 8.0 * (n * per * (width + 4) + h * senders * (width + n))
    if cfg.obstacles.enabled:  # per vehicle-obstacle pair: distance, normal, contact
        per_copy += 8.0 * n * cfg.obstacles.count * (cfg.n_spatial + 3)
    return copies * per_copy + BYTES_PER_SHARED_PAIR * n * n


def _largest_degree(cfg: Config) -> int:
    """The largest degree of ``cfg``'s graph, at least 1: of a preset as the Sim builds it
    (drawn once per preset, N, radius and seed: configs are loaded and checked often), of
    an explicit matrix from its rows (N when they are not numbers: the Sim's build then
    names the bad matrix)."""
    import numpy as np

    from uuv_marl.formation import largest_degree

    g = cfg.graph
    if isinstance(g.adjacency, str):
        return _preset_degree(g.adjacency, cfg.n_vehicles, g.radius, g.seed)
    try:
        return largest_degree(np.asarray(g.adjacency, dtype=np.float64))
    except (TypeError, ValueError):
        return cfg.n_vehicles


@functools.lru_cache(maxsize=32)
def _preset_degree(name: str, n: int, radius: float, seed: int) -> int:
    from uuv_marl.formation import graph_preset, largest_degree

    return largest_degree(graph_preset(name, n, radius, seed))


def memory_limit() -> float:
    """Bytes a config may need: ``$UUV_MARL_MEMORY_LIMIT_GB`` GiB, else 80 % of the RAM."""
    env = os.environ.get(MEMORY_ENV)
    if env:
        try:
            gb = float(env)
        except ValueError:
            gb = math.nan
        require(math.isfinite(gb) and gb > 0, MEMORY_ENV, env, "a number of GiB > 0")
        return gb * 2**30
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a 16 GiB machine
        total = 16 * 2**30
    return 0.8 * total


def check_memory(cfg: Config, copies: int = 1) -> None:
    """Raise ConfigError (field ``n_vehicles``) when the estimate exceeds :func:`memory_limit`.

    ``load_config`` checks one copy; batched users (vector env, training, evaluation) call it
    with their number of copies.
    """
    slots = cfg.observation.max_neighbors
    check_bytes(memory_estimate(cfg, copies), "n_vehicles", cfg.n_vehicles,
                f"a fleet that fits in memory: {copies} cop{'y' if copies == 1 else 'ies'} of "
                f"{cfg.n_vehicles} vehicles with {'N - 1' if slots is None else slots} "
                "neighbour slots", "lower n_vehicles or copies, set observation.max_neighbors")


def check_bytes(need: float, field: str, value: Any, what: str, remedies: str) -> None:
    """Raise ConfigError(field, value, ...) when ``need`` bytes exceed :func:`memory_limit`:
    ``what`` (the thing that must fit) needs about so many GiB, the limit, and the
    ``remedies`` (the options that shrink it) or raising ``$UUV_MARL_MEMORY_LIMIT_GB``."""
    limit = memory_limit()
    if need > limit:
        raise ConfigError(field, value, f"{what} need about {need / 2**30:.3g} GiB; the limit "
                          f"is {limit / 2**30:.3g} GiB ({remedies}, or raise ${MEMORY_ENV})")
