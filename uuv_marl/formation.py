"""Formation geometry and communication graph: offsets ε_i, adjacency A, Laplacian L, access θ.

The checks here are the paper's Assumption 3 (at least one vehicle informed of the leader, the
undirected graph connected) plus the shape rules (A square, symmetric, 0/1, zero diagonal; one
offset per vehicle). Every failure raises ConfigError naming the field. Graph and offset
presets are registries (:data:`GRAPHS`, :data:`OFFSETS`; ``uuv_marl.plugins.register_graph``
/ ``register_offsets`` add one): a preset is a function, and its result is checked like an
explicit matrix.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from uuv_marl.errors import ConfigError, require

if TYPE_CHECKING:
    from uuv_marl.config import Config

PAPER_ADJACENCY = np.array(
    [[0, 0, 1, 1], [0, 0, 0, 1], [1, 0, 0, 1], [1, 1, 1, 0]], dtype=np.float64
)
PAPER_LEADER_ACCESS = np.array([0, 0, 1, 1], dtype=np.float64)
GRAPH_PRESETS = ("paper", "ring", "complete", "star", "line", "random_geometric")  # built in
ACCESS_PRESETS = ("paper", "first", "all")
OFFSET_PRESETS = ("square", "diamond", "line", "wedge", "ring")  # built in


@dataclass(frozen=True)
class Formation:
    """The resolved formation: arrays used by the simulator (read-only by convention).

    adjacency (N, N) float64 0/1; laplacian (N, N); leader_access θ (N,) float64 0/1;
    offsets ε (N, D) float64 metres (angle columns zero unless given).
    """

    adjacency: np.ndarray
    laplacian: np.ndarray
    leader_access: np.ndarray
    offsets: np.ndarray


def laplacian(adjacency: np.ndarray) -> np.ndarray:
    """L = B - A with B the degree matrix (paper, Section 2.2)."""
    return np.diag(adjacency.sum(axis=1)) - adjacency


def largest_degree(adjacency: np.ndarray) -> int:
    """The most links any vehicle has in ``adjacency`` (N, N), at least 1."""
    return max(1, int(adjacency.sum(axis=1).max()))


def is_connected(adjacency: np.ndarray) -> bool:
    """True when the undirected graph is connected (breadth-first search from node 0)."""
    n = adjacency.shape[0]
    seen = np.zeros(n, dtype=bool)
    seen[0] = True
    frontier = seen.copy()
    while frontier.any():
        reached = (adjacency[frontier] > 0).any(axis=0) & ~seen
        seen |= reached
        frontier = reached
    return bool(seen.all())


# ------------------------------------------------------------------ graph presets
def _paper_graph(n: int, radius: float, seed: int) -> np.ndarray:
    require(n == 4, "graph.adjacency", "paper", f"the paper graph has 4 vehicles, not {n}")
    return PAPER_ADJACENCY.copy()


def _complete(n: int, radius: float, seed: int) -> np.ndarray:
    return 1.0 - np.eye(n)


def _chain(n: int, closed: bool) -> np.ndarray:
    a = np.zeros((n, n))
    idx = np.arange(n)
    if n > 1:
        a[idx[:-1], idx[1:]] = 1.0
        if closed and n > 2:
            a[n - 1, 0] = 1.0
    return np.maximum(a, a.T)


def _star(n: int, radius: float, seed: int) -> np.ndarray:
    a = np.zeros((n, n))
    a[0, 1:] = 1.0
    return np.maximum(a, a.T)


def _random_geometric(n: int, radius: float, seed: int) -> np.ndarray:
    require(radius > 0, "graph.radius", radius, "> 0 (unit-square distance)")
    # Below half the connectivity threshold sqrt(ln n / (π n)) of random geometric graphs a
    # connected draw is hopeless for large n: refuse now instead of 1000 slow redraws.
    threshold = math.sqrt(math.log(n) / (math.pi * n)) if n > 1 else 0.0
    require(n < 8 or radius >= 0.5 * threshold, "graph.radius", radius,
            f"a radius >= {0.5 * threshold:.3g} for {n} random points (half the "
            f"connectivity threshold sqrt(ln N / (pi N)) = {threshold:.3g})")
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        q = rng.uniform(size=(n, 2))
        dist = np.linalg.norm(q[:, None] - q[None], axis=-1)
        a = ((dist <= radius) & ~np.eye(n, dtype=bool)).astype(np.float64)
        if is_connected(a):
            return a
    raise ConfigError("graph.radius", radius,
                      f"a radius large enough to connect {n} random points (1000 draws failed)")


#: graph preset name -> ``(n, radius, seed) -> (n, n)`` 0/1 symmetric adjacency; a preset
#: validates its own arguments (ConfigError naming graph.*); :func:`build` checks the result
GRAPHS: dict[str, Callable[[int, float, int], np.ndarray]] = {
    "paper": _paper_graph,
    "ring": lambda n, radius, seed: _chain(n, closed=True),
    "complete": _complete,
    "star": _star,
    "line": lambda n, radius, seed: _chain(n, closed=False),
    "random_geometric": _random_geometric,
}


def graph_preset(name: str, n: int, radius: float = 0.6, seed: int = 0) -> np.ndarray:
    """Adjacency (n, n) of a named graph (:data:`GRAPHS`); a fresh copy of a cached result
    (a preset is a pure function of its arguments: the random geometric graph's redraws
    until connected cost a second at N = 1024, and every load of a config builds it)."""
    if name not in GRAPHS:
        raise ConfigError("graph.adjacency", name,
                          f"an (N, N) 0/1 list or one of {sorted(GRAPHS)}")
    make = GRAPHS[name]
    key = (make, n, radius, seed)  # the function too: a preset replaced is not the cached one
    if key not in _PRESET_CACHE:
        _PRESET_CACHE[key] = np.asarray(make(n, radius, seed), dtype=np.float64)
        _PRESET_CACHE[key].setflags(write=False)
    return _PRESET_CACHE[key].copy()


#: graph_preset's results by (preset function, n, radius, seed)
_PRESET_CACHE: dict[tuple[Callable[[int, float, int], np.ndarray], int, float, int],
                    np.ndarray] = {}


# ------------------------------------------------------------------ offset presets
def _ring(n: int) -> np.ndarray:
    if n == 1:
        return np.zeros((1, 2))
    ang = 2 * np.pi * np.arange(n) / n
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _line(n: int) -> np.ndarray:
    k = np.arange(n, dtype=np.float64)
    return np.stack([np.zeros(n), k - (n - 1) / 2], axis=1)


def _wedge(n: int) -> np.ndarray:  # a V behind the leader: vehicle 0 at the tip
    k = np.arange(n, dtype=np.float64)
    rank = np.ceil(k / 2)
    side = np.where(k % 2 == 1, 1.0, -1.0)
    return np.stack([-rank, side * rank], axis=1)


def _grid(n: int, rotate: bool) -> np.ndarray:
    k = np.arange(n, dtype=np.float64)
    cols = int(np.ceil(np.sqrt(n)))
    grid = np.stack([k % cols, k // cols], axis=1)
    grid = grid - grid.mean(axis=0)
    if rotate:
        c = s = np.sqrt(0.5)
        grid = grid @ np.array([[c, s], [-s, c]])
    return grid


#: offset preset name -> ``n -> (n, 2)`` unit-scale horizontal offsets centred on the leader
OFFSETS: dict[str, Callable[[int], np.ndarray]] = {
    "square": lambda n: _grid(n, rotate=False),
    "diamond": lambda n: _grid(n, rotate=True),
    "line": _line,
    "wedge": _wedge,
    "ring": _ring,
}


def offset_preset(name: str, n: int) -> np.ndarray:
    """Unit-scale horizontal offsets (n, 2) of a named shape (:data:`OFFSETS`)."""
    if name not in OFFSETS:
        raise ConfigError("formation.offsets", name,
                          f"an explicit list or one of {sorted(OFFSETS)}")
    out = np.asarray(OFFSETS[name](n), dtype=np.float64)
    require(out.shape == (n, 2) and bool(np.isfinite(out).all()), "formation.offsets", name,
            f"a preset that gives ({n}, 2) finite offsets (got shape {out.shape})")
    return out


def _matrix(value: object, field: str, rows: int, cols: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    ok = arr.ndim == 2 and arr.shape[0] == rows and arr.shape[1] in cols
    widths = " or ".join(map(str, cols))
    require(ok, field, value, f"a list of {rows} rows (one per vehicle) of {widths} numbers")
    require(bool(np.isfinite(arr).all()), field, value, "finite numbers")
    return arr


def build(cfg: Config) -> Formation:
    """Resolve and validate graph, leader access and offsets for ``cfg``."""
    n, d, s = cfg.n_vehicles, cfg.n_dof, cfg.n_spatial
    g = cfg.graph
    if isinstance(g.adjacency, str):  # a preset's result is checked like a given matrix
        adj = _matrix(graph_preset(g.adjacency, n, g.radius, g.seed), "graph.adjacency", n,
                      (n,))
    else:
        adj = _matrix(g.adjacency, "graph.adjacency", n, (n,))
    explicit = not isinstance(g.adjacency, str)
    checks = ((bool(np.isin(adj, (0.0, 1.0)).all()), "entries a_ij in {0, 1}", explicit),
              (bool((np.diag(adj) == 0).all()), "a zero diagonal (a_ii = 0)", explicit),
              (bool((adj == adj.T).all()), "a symmetric matrix (undirected graph, a_ij = a_ji)",
               explicit),
              (is_connected(adj), "a connected graph (Assumption 3)", False))
    for ok, allowed, as_given in checks:
        if not ok:  # the matrix as lists only for the message (1M entries at N = 1024)
            raise ConfigError("graph.adjacency", g.adjacency if as_given else to_list(adj),
                              allowed)

    if isinstance(g.leader_access, str):
        require(g.leader_access in ACCESS_PRESETS, "graph.leader_access", g.leader_access,
                f"a list of {n} 0/1 flags or one of {ACCESS_PRESETS}")
        if g.leader_access == "paper":
            require(n == 4, "graph.leader_access", "paper", f"the paper has 4 vehicles, not {n}")
            theta = PAPER_LEADER_ACCESS.copy()
        elif g.leader_access == "first":
            theta = (np.arange(n) == 0).astype(np.float64)
        else:
            theta = np.ones(n)
    else:
        theta = np.asarray(g.leader_access, dtype=np.float64)
        require(theta.shape == (n,), "graph.leader_access", g.leader_access,
                f"a list of {n} flags (one per vehicle)")
        require(bool(np.isin(theta, (0.0, 1.0)).all()), "graph.leader_access", g.leader_access,
                "flags θ_i in {0, 1}")
    require(bool(theta.any()), "graph.leader_access", to_list(theta),
            "at least one vehicle with θ_i = 1 (Assumption 3)")

    f = cfg.formation
    require(f.scale > 0, "formation.scale", f.scale, "> 0")
    offsets = np.zeros((n, d))
    if isinstance(f.offsets, str):
        offsets[:, :2] = offset_preset(f.offsets, n)
    else:
        given = _matrix(f.offsets, "formation.offsets", n, tuple(sorted({2, s, d})))
        offsets[:, : given.shape[1]] = given
    offsets *= f.scale
    return Formation(adj, laplacian(adj), theta, offsets)


def to_list(arr: np.ndarray) -> list:
    """Plain nested lists (readable in error messages)."""
    return np.asarray(arr).tolist()
