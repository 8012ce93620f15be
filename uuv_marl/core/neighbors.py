"""Neighbour search: a fixed number K of neighbours per vehicle, batched, any backend.

The simulator's observation slots hold, with a cap K < N - 1, the K other vehicles that come
first in the order (key, index), key_ij = d_ij - priority_ij (linked vehicles first, then the
nearest; ties by the lower index). The reference picks them with a stable argsort of every
row, O(N² log N) per copy, and gathers their geometry from the all-pairs tensor d_ij (N, N,
S, B). :func:`search` gives the same K vehicles, in the same order, with

1. the pair distances only, (N, N, B) (:func:`pair_distances`, no (N, N, S, B) tensor);
2. numpy and torch: the K-th smallest key of every row (a partial selection:
   ``np.partition``, ``torch.kthvalue``; :func:`uuv_marl.core.backend.kth_smallest`), O(N)
   per row, on the rows made contiguous (:func:`uuv_marl.core.backend.rows_last`); the
   exact K-subset: every key up to that threshold, or, where ties at it make more than K,
   every key below it plus the lowest-index ties (a cumulative sum), so ties resolve as the
   stable sort resolves them; its indices in index order (one ``nonzero``: K per row), then
   a stable sort of those K keys, O(K log K);
3. JAX (compiled): K passes of argmin, each picked entry then set to +inf (argmin returns
   the first index among equal keys: the stable order directly), O(N K) per row with no
   data-dependent size; XLA's CPU sort and ``lax.top_k`` measured 4x and 3x slower;
4. the K indices, static in shape under ``jax.jit``;
5. the slot geometry gathered for the K slots only: d_ij = p_i - p_j (N, K, S, B), the same
   subtraction the all-pairs tensor does, so the same bits.

Shapes are static (K fixed; ``valid`` marks the slots beyond ``radius``), so it jits. The
distances stay all-pairs (N² scalars per copy): the selection of the nearest K vehicles
beyond any radius (the slots' documented order) needs every distance; a cell list would
only pay for a radius-limited query (the issue's later part). :func:`search_reference` is the
stable-argsort reference the tests compare with.

Shapes: batch-last, N vehicles, S spatial axes, B copies; positions (N, D, B) m with the
spatial components first.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from uuv_marl.core import backend


class Neighbours(NamedTuple):
    """K neighbours of each vehicle, batch-last: index (N, K, B) int64 the vehicle j in each
    slot (ordered by (key, j)); valid (N, K, B) bool d_ij <= radius (all True without a
    radius); rel (N, K, S, B) d_ij = p_i - p_j m; dist (N, K, B) ‖d_ij‖ m."""

    index: Any
    valid: Any
    rel: Any
    dist: Any


def pair_differences(xp: Any, p: Any, s: int) -> Any:
    """All-pairs d_ij = p_i - p_j (N, N, S, B) m of positions p (N, D, B) (the reference)."""
    return p[:, None, :s] - p[None, :, :s]


def pair_distances(xp: Any, p: Any, s: int) -> Any:
    """All-pairs ‖p_i - p_j‖ (N, N, B) m of positions p (N, D, B), without the (N, N, S, B)
    differences: the squares are summed axis by axis in index order, as ``xp.sum`` over the
    S axis of :func:`pair_differences` adds them on numpy (bit for bit there)."""
    square: Any = None
    for a in range(s):
        d = p[:, None, a] - p[None, :, a]
        square = d * d if square is None else square + d * d
    return xp.sqrt(square)


def smallest(xp: Any, key: Any, k: int) -> Any:
    """Indices (N, K, B) int64 of the ``k`` smallest entries of every row ``key[i, :, b]``
    (key (N, M, B), k <= M), ascending by (key, index): what ``argsort(key, axis=1,
    stable=True)[:, :k]`` gives, in O(M + k log k) per row. Keys must not be NaN."""
    n, m, b = key.shape
    if k >= m:
        return xp.argsort(key, axis=1, stable=True)
    if k == 0:
        return xp.zeros((n, 0, b), dtype=xp.int64, device=_device(key))
    if backend.is_jax(xp):
        return _argmins(xp, key, k)
    # the k-th smallest key of each row, selected on a contiguous copy of the rows
    t = backend.kth_smallest(xp, backend.rows_last(xp, key), k, overwrite=True)[:, None]
    take = key <= t  # (N, M, B)
    if bool(xp.any(xp.sum(take, axis=1) > k)):  # ties at t: the lowest indices among them
        below = key < t  # complete the k (what a stable sort picks)
        tied = xp.astype(key == t, xp.int64)
        short = k - xp.sum(below, axis=1, keepdims=True, dtype=xp.int64)
        take = xp.logical_or(below, xp.logical_and(
            tied > 0, xp.cumulative_sum(tied, axis=1) <= short))
    j = xp.permute_dims(backend.row_nonzero(xp, backend.rows_last(xp, take), k), (0, 2, 1))
    order = xp.argsort(xp.take_along_axis(key, j, axis=1), axis=1, stable=True)
    return xp.take_along_axis(j, order, axis=1)


def _argmins(xp: Any, key: Any, k: int) -> Any:
    """:func:`smallest` as ``k`` passes of argmin over the rows, each taken row entry then
    set to +inf: argmin returns the first index among equal keys, so the order is the stable
    sort's directly; no data-dependent branch or size (the compiled path)."""
    rows = xp.permute_dims(key, (0, 2, 1))  # (N, B, M)
    col = xp.arange(rows.shape[-1], dtype=xp.int64, device=_device(key))
    picked = []
    for _ in range(k):
        j = xp.argmin(rows, axis=-1)
        picked.append(j)
        rows = xp.where(col == j[..., None], xp.inf, rows)
    return xp.astype(xp.stack(picked, axis=1), xp.int64)


def gather(xp: Any, x: Any, index: Any) -> Any:
    """x (N, F, B) at the slots' vehicles: (N, K, F, B), x[index[i, k, b], :, b]."""
    n, kk, b = index.shape
    idx = xp.reshape(index, (n * kk, 1, b))
    return xp.reshape(xp.take_along_axis(x, idx, axis=0), (n, kk, x.shape[1], b))


def slot_geometry(xp: Any, p: Any, dist: Any, index: Any, s: int,
                  radius: float | None = None) -> Neighbours:
    """The :class:`Neighbours` of slots ``index`` (N, K, B): d_ij from the positions p (N, D,
    B), ‖d_ij‖ from the all-pairs distances ``dist`` (N, N, B) (the same bits as gathering
    both from the all-pairs tensors)."""
    rel = p[:, None, :s] - gather(xp, p[:, :s], index)
    d = xp.take_along_axis(dist, index, axis=1)
    return Neighbours(index, _within(xp, d, radius), rel, d)


def _within(xp: Any, d: Any, radius: float | None) -> Any:
    """d <= radius (all True without a radius)."""
    if radius is None:
        return xp.ones(d.shape, dtype=xp.bool, device=_device(d))
    return d <= radius


def _device(x: Any) -> Any:
    import array_api_compat
    return array_api_compat.device(x)


def priority(linked: Any = None, n: int | None = None) -> np.ndarray:
    """The (N, N, 1) float64 priority of :func:`ordering_key` on the host: 1e12 (m) where
    ``linked`` (N, N) is set (those pairs first), +inf on the diagonal (never a vehicle's own
    slot while K <= N - 1); ``linked`` None: ``n`` vehicles by distance only."""
    if linked is None:
        linked = np.zeros((int(n or 0),) * 2)
    base = 1e12 * np.asarray(linked, dtype=np.float64)
    return np.where(np.eye(base.shape[0], dtype=bool), -np.inf, base)[:, :, None]


def ordering_key(xp: Any, dist: Any, prio: Any) -> Any:
    """(N, N, B) ordering keys of :func:`smallest`: d_ij - prio_ij, with ``prio`` (N, N, 1
    or B) from :func:`priority` (on the device): one subtraction, the diagonal +inf."""
    return dist - prio


def _prio(xp: Any, prio: Any, like: Any) -> Any:
    """``prio``, or the distance-only priority on the device of ``like`` (N, N, B)."""
    if prio is not None:
        return prio
    return xp.asarray(priority(n=like.shape[0]), dtype=like.dtype, device=_device(like))


def search(xp: Any, p: Any, k: int, s: int, radius: float | None = None,
           prio: Any = None, dist: Any = None) -> Neighbours:
    """The ``k`` neighbours of every vehicle (see the module docstring).

    Args:
        xp: the array namespace (numpy, JAX, torch).
        p: positions (N, D, B) m, spatial components first.
        k: slots per vehicle (static); more than the N - 1 others gives N - 1 slots.
        s: spatial dimensions S.
        radius: m; ``valid`` marks the slots within it (None: every slot valid).
        prio: (N, N, 1 or B) m subtracted from d_ij before ordering, its diagonal -inf
            (:func:`priority` on the device: e.g. linked vehicles first); None: by
            distance only.
        dist: the all-pairs distances (N, N, B) if already computed
            (:func:`pair_distances`).

    Returns:
        :class:`Neighbours`, ordered by (d_ij - priority_ij, j), never j = i.
    """
    dist = pair_distances(xp, p, s) if dist is None else dist
    index = smallest(xp, ordering_key(xp, dist, _prio(xp, prio, dist)),
                     min(k, p.shape[0] - 1))
    return slot_geometry(xp, p, dist, index, s, radius)


def search_reference(xp: Any, p: Any, k: int, s: int, radius: float | None = None,
                     prio: Any = None) -> Neighbours:
    """:func:`search` by brute force (all-pairs differences, a stable argsort of every row):
    the reference of the tests."""
    rel = pair_differences(xp, p, s)
    dist = xp.sqrt(xp.sum(rel * rel, axis=2))
    index = xp.argsort(ordering_key(xp, dist, _prio(xp, prio, dist)), axis=1,
                       stable=True)[:, :min(k, p.shape[0] - 1)]
    n, kk, b = index.shape
    flat = xp.reshape(xp.arange(n, dtype=xp.int64, device=_device(index))[:, None, None] * n
                      + index, (n * kk, 1, b))
    rel_k = xp.reshape(xp.take_along_axis(xp.reshape(rel, (n * n, s, b)), flat, axis=0),
                       (n, kk, s, b))
    d = xp.take_along_axis(dist, index, axis=1)
    return Neighbours(index, _within(xp, d, radius), rel_k, d)


# ------------------------------------------------------------------------ the cell list
#: the cells' edge is 2 (1 + CELL_MARGIN) radii: a vehicle's 2^S stencil then covers every
#: point within the radius with a margin far above the rounding of p / h
CELL_MARGIN = 2.0**-20


class Cells(NamedTuple):
    """The cell list's candidates of each vehicle, batch-last (see :func:`cell_candidates`):
    index (N, M, B) int64 the candidate vehicles j ascending, ``n`` (= N) in the empty
    entries; dist (N, M, B) ‖p_i - p_j‖ m, +inf in the empty entries and at j = i;
    overflow (B,) int64 the vehicles of each copy left out of a full cell (0: the
    candidates hold every vehicle within the radius, exactly)."""

    index: Any
    dist: Any
    overflow: Any


def cell_grid(n: int, s: int) -> int:
    """The hashed grid's cells per axis G for ``n`` vehicles in ``s`` dimensions: G^S >= 8 N
    (so a sparse fleet's vehicles rarely share a hashed cell by aliasing), at least 2 (the
    stencil's two cells per axis stay distinct)."""
    g = 2
    while g**s < 8 * n:
        g += 1
    return g


def cell_candidates(xp: Any, p: Any, s: int, radius: float, capacity: int,
                    grid: int | None = None) -> Cells:
    """Every vehicle's candidates within ``radius``: a uniform grid of cells (a cell list),
    O(N (log N + 2^S C)) per copy, static shapes (it jits).

    Cells have an edge h = 2 radius (1 + :data:`CELL_MARGIN`); a vehicle's stencil is its own
    cell and, on every axis, the neighbouring cell on the side of the cell's half it lies in
    (2^S cells: every point within ``radius`` lies in one of them). Cell coordinates wrap
    modulo ``grid`` per axis (a hashed grid of G^S cells per copy: the region is unbounded;
    vehicles of far-apart cells that share a hashed cell are candidates at their true
    distance, so they cost capacity, never correctness). The cells are filled as jax-md's
    ``partition.cell_list`` fills them: one sort of the (copy, cell) keys, then the k-th
    vehicle of the sorted order in slot k mod C of its cell (distinct while a cell holds at
    most C); a vehicle whose slot is taken (the (C + 1)-th and later of a cell in index
    order) is left out and counted in ``overflow``, never silently: the results are exact
    where ``overflow`` is 0.

    Args:
        xp: the array namespace (numpy, JAX, torch).
        p: positions (N, D, B) m, spatial components first.
        s: spatial dimensions S.
        radius: the search radius m (> 0).
        capacity: C, the vehicles a cell holds (static).
        grid: G, cells per axis of the hashed grid (None: :func:`cell_grid`).

    Returns:
        :class:`Cells` with M = 2^S C candidates per vehicle.
    """
    n, _, b = p.shape
    g = cell_grid(n, s) if grid is None else grid
    dev = _device(p)
    h = 2.0 * radius * (1.0 + CELL_MARGIN)
    x = p[:, :s] / h  # (N, S, B) in cell units
    q = xp.floor(x)
    qi = xp.astype(q, xp.int64)
    side = 2 * xp.astype(x - q >= 0.5, xp.int64) - 1  # (N, S, B) the other cell, per axis
    cells = g**s
    copy = xp.arange(b, dtype=xp.int64, device=dev)[None, :] * cells  # (1, B)
    axis = [(qi[:, a] % g, (qi[:, a] + side[:, a]) % g) for a in range(s)]  # (N, B) each

    def hashed(corner: int) -> Any:  # (N, B) the (copy, cell) key of q + corner's sides
        key: Any = None
        for a in range(s):
            c = axis[a][(corner >> a) & 1]
            key = c if key is None else key * g + c
        return key + copy

    own = hashed(0)  # (N, B) the (copy, cell) key of each vehicle
    flat = xp.reshape(own, (-1,))  # entry f = i B + b
    order = xp.argsort(flat, stable=True)  # within a cell: ascending i
    key = xp.take(flat, order)
    slot = xp.arange(n * b, dtype=xp.int64, device=dev) % capacity
    full = n * b > capacity
    dropped = (xp.concat([xp.zeros((capacity,), dtype=xp.bool, device=dev),
                          key[capacity:] == key[:-capacity]]) if full else
               xp.zeros((n * b,), dtype=xp.bool, device=dev))
    dump = b * cells * capacity  # the one entry the left-out vehicles are written to
    where = xp.where(dropped, dump + xp.arange(n * b, dtype=xp.int64, device=dev),
                     key * capacity + slot)
    vehicle = order // b
    table = backend.scatter(xp, dump + n * b, where, vehicle, n)
    lost = backend.scatter(xp, n * b, order, xp.astype(dropped, xp.int64), 0)
    overflow = xp.sum(xp.reshape(lost, (n, b)), axis=0)
    base = xp.stack([hashed(c) for c in range(2**s)], axis=1) * capacity  # (N, 2^S, B)
    within = xp.arange(capacity, dtype=xp.int64, device=dev)[None, None, :, None]
    entry = xp.reshape(base[:, :, None] + within, (-1,))
    index = xp.reshape(xp.take(table, entry), (n, 2**s * capacity, b))
    index = xp.sort(index, axis=1)  # ascending j: ties of the keys resolve by index
    return Cells(index, candidate_distances(xp, p, index, s), overflow)


def _flat_rows(xp: Any, index: Any) -> Any:
    """The flat entries j B + b (N M B,) of the rows ``index`` (N, M, B) in an (N, B) array
    (one ``take`` per gathered axis: faster than ``take_along_axis`` on numpy)."""
    b = index.shape[-1]
    return xp.reshape(index * b + xp.arange(b, dtype=xp.int64, device=_device(index)), (-1,))


def differences(xp: Any, p: Any, index: Any, s: int) -> list[Any]:
    """d_ij = p_i - p_j per spatial axis, S arrays (N, M, B) m, at the vehicles ``index``
    (N, M, B) (every entry < N): the subtraction of :func:`pair_differences` (its bits)."""
    flat = _flat_rows(xp, index)
    return [p[:, None, a] - xp.reshape(xp.take(xp.reshape(p[:, a], (-1,)), flat),
                                       index.shape) for a in range(s)]


def candidate_distances(xp: Any, p: Any, index: Any, s: int) -> Any:
    """‖p_i - p_j‖ (N, M, B) at the candidates ``index`` (N, M, B) (``n`` marks empty
    entries: +inf there and at j = i), the squares summed axis by axis as
    :func:`pair_distances` sums them (the same bits)."""
    n = p.shape[0]
    empty = xp.logical_or(index >= n, index == xp.arange(n, dtype=xp.int64,
                                                         device=_device(p))[:, None, None])
    square: Any = None
    for d in differences(xp, p, xp.where(index >= n, 0, index), s):
        square = d * d if square is None else square + d * d
    return xp.where(empty, xp.inf, xp.sqrt(square))


def cell_search(xp: Any, p: Any, cells: Cells, k: int, s: int, radius: float,
                linked: Any, linked_valid: Any, adjacency: Any) -> Neighbours:
    """The ``k`` slots of every vehicle from the cell list: its linked vehicles (at any
    distance, first) and the others within ``radius``, ordered by (d_ij - priority_ij, j)
    as :func:`search` orders them (priority 1e12 m for a link); a slot with nobody left is
    empty: index i itself, valid False, dist +inf, d_ij 0. Where :func:`search` with the
    same priority fills a slot with a vehicle beyond ``radius`` that is not linked, this one
    leaves it empty; every other slot is the same vehicle with the same bits.

    Args:
        xp, p, s: as :func:`search`.
        cells: :func:`cell_candidates` of ``p`` within ``radius``.
        k: slots per vehicle (static, <= L + M).
        radius: m, the cell list's radius.
        linked: (N, L) int64 each vehicle's linked vehicles ascending (padded with any index).
        linked_valid: (N, L) bool the real entries of ``linked``.
        adjacency: (N (N + 1)) bool the links a_ij flat at i (N + 1) + j, False at j = N.

    Returns:
        :class:`Neighbours`.
    """
    n, _, b = p.shape
    dev = _device(p)
    lk = xp.broadcast_to(linked[:, :, None], (*linked.shape, b))
    lk_dist = xp.where(linked_valid[:, :, None],
                       candidate_distances(xp, p, lk, s), xp.inf)
    me = xp.arange(n, dtype=xp.int64, device=dev)[:, None, None]
    is_link = xp.take(adjacency, xp.reshape(me * (n + 1) + cells.index, (-1,)))
    is_link = xp.reshape(is_link, cells.index.shape)
    near = xp.logical_and(cells.dist <= radius, xp.logical_not(is_link))
    index = xp.concat([lk, cells.index], axis=1)
    dist = xp.concat([lk_dist, cells.dist], axis=1)
    # nobody (an unlinked vehicle out of range, an empty entry): distinct keys above every
    # real one (|d| < 1e8 m: the position ranges), so no tie at the K-th key costs a pass
    m = index.shape[1]
    nobody = EMPTY_KEY + xp.astype(xp.arange(m, dtype=xp.int64, device=dev),
                                   dist.dtype)[None, :, None]
    key = xp.concat([lk_dist - 1e12, cells.dist], axis=1)
    key = xp.where(xp.concat([linked_valid[:, :, None] + xp.zeros_like(lk_dist, dtype=xp.bool),
                              near], axis=1), key, nobody)
    pick = smallest(xp, key, k)  # ascending: the vehicles found first
    j = xp.take_along_axis(index, pick, axis=1)
    found = xp.take_along_axis(key, pick, axis=1) < EMPTY_KEY
    j = xp.where(found, j, me)
    d = xp.where(found, xp.take_along_axis(dist, pick, axis=1), xp.inf)
    rel = xp.stack(differences(xp, p, j, s), axis=2)
    return Neighbours(j, d <= radius, rel, d)


#: the ordering key of "nobody" in :func:`cell_search` (plus the entry's position: distinct)
EMPTY_KEY = 1e15


__all__ = ["CELL_MARGIN", "EMPTY_KEY", "Cells", "Neighbours", "candidate_distances",
           "cell_candidates", "cell_grid", "cell_search", "differences", "gather",
           "ordering_key", "pair_differences", "pair_distances", "priority", "search",
           "search_reference", "slot_geometry", "smallest"]
