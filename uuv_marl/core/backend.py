"""Array backends: the namespace a core function computes with, and the few things the array
API standard does not cover (loops that must compile, 64-bit integers on JAX, host copies).

The core (:mod:`uuv_marl.core`) is written once against the Python array API standard through
``array_api_compat``; a backend is just the namespace the arrays belong to:

    =========  ======================================  =======================================
    name       namespace                               notes
    =========  ======================================  =======================================
    numpy      numpy (>= 2: the standard's functions)  the default; no extra dependency
    jax        jax.numpy                               extra ``jax``; jit/vmap/scan-able;
                                                       64-bit integers (the counter-based noise)
                                                       need ``jax.enable_x64`` (see :func:`x64`)
    torch      array_api_compat.torch                  extra ``rl``; CPU or CUDA tensors
    =========  ======================================  =======================================
"""

from __future__ import annotations

import contextlib
import types
from collections.abc import Callable, Iterator
from typing import Any

import array_api_compat
import numpy as np

BACKENDS = ("numpy", "jax", "torch")


def namespace(name: str) -> Any:
    """The array namespace of backend ``name`` (one of ``BACKENDS``)."""
    if name == "numpy":
        # numpy >= 2 implements the standard in its main namespace; the compat wrapper's
        # per-call overhead dominated the B = 1 step
        return np
    if name == "jax":
        try:
            import jax.numpy as jnp
        except ImportError as err:  # pragma: no cover - depends on the install
            raise ImportError("backend 'jax' needs JAX: pip install 'uuv-marl[jax]'") from err
        return jnp
    if name == "torch":
        try:
            import array_api_compat.torch as xtorch
        except ImportError as err:  # pragma: no cover - depends on the install
            raise ImportError("backend 'torch' needs torch: pip install 'uuv-marl[rl]'") from err
        return xtorch
    raise ValueError(f"backend: got {name!r}; allowed: one of {BACKENDS}")


def array_namespace(*arrays: Any) -> Any:
    """The namespace of ``arrays``: numpy itself for numpy arrays and scalars (numpy >= 2 has
    the standard's functions; the compat wrapper's per-call cost dominated small batches),
    else ``array_api_compat.array_namespace``."""
    if all(isinstance(x, (np.ndarray, np.generic, int, float, bool)) or x is None
           for x in arrays):
        return np
    return array_api_compat.array_namespace(*(x for x in arrays if x is not None))


def torch_compile_namespace() -> Any:
    """``array_api_compat.torch`` with ``minimum``, ``maximum``, ``clip``, ``where`` and the
    logical functions as native torch ops, which ``torch.compile`` traces without a graph break
    (the compat versions turn a Python scalar into a tensor through ``torch.result_type``,
    which Dynamo cannot trace: 29 graph breaks on the paper scenario). Same values for the
    floating inputs the core passes; its ``__name__`` is the compat module's, so the backend
    checks see torch.
    """

    import torch

    xp = namespace("torch")

    def tensor(x: Any) -> bool:
        return isinstance(x, torch.Tensor)

    def minimum(a: Any, b: Any) -> Any:
        if tensor(a) and tensor(b):
            return torch.minimum(a, b)
        return torch.clamp(a, max=b) if tensor(a) else torch.clamp(b, max=a)

    def maximum(a: Any, b: Any) -> Any:
        if tensor(a) and tensor(b):
            return torch.maximum(a, b)
        return torch.clamp(a, min=b) if tensor(a) else torch.clamp(b, min=a)

    def clip(x: Any, min: Any = None, max: Any = None) -> Any:  # noqa: A002 - array API names
        return torch.clamp(x, min, max)

    ns = types.SimpleNamespace(**{k: getattr(xp, k) for k in dir(xp) if not k.startswith("__")})
    ns.minimum, ns.maximum, ns.clip, ns.where = minimum, maximum, clip, torch.where
    ns.logical_and, ns.logical_or = torch.logical_and, torch.logical_or
    ns.logical_not = torch.logical_not
    ns.__name__ = xp.__name__
    return ns


def name_of(xp: Any) -> str:
    """The backend name of namespace ``xp`` (including the torch.compile-friendly copy of
    the torch namespace, :func:`torch_compile_namespace`, by its ``__name__``)."""
    if isinstance(xp, types.SimpleNamespace):
        xp = {"array_api_compat.torch": "torch"}.get(getattr(xp, "__name__", ""), xp)
        if xp == "torch":
            return "torch"
    if array_api_compat.is_jax_namespace(xp):
        return "jax"
    if array_api_compat.is_torch_namespace(xp):
        return "torch"
    if array_api_compat.is_numpy_namespace(xp):
        return "numpy"
    raise ValueError(f"namespace {xp!r} is not one of the supported backends {BACKENDS}")


def is_jax(xp: Any) -> bool:
    return array_api_compat.is_jax_namespace(xp)


@contextlib.contextmanager
def x64(xp: Any) -> Iterator[None]:
    """Enable 64-bit types while tracing/running JAX code (no-op for numpy and torch).

    The simulator's state holds int64 counters and, by default, float64 values; JAX makes them
    32-bit unless x64 is on. Scoped, so a user's own JAX code keeps its defaults.
    """
    if is_jax(xp):
        import jax
        with jax.enable_x64(True):
            yield
    else:
        yield


def while_loop(xp: Any, cond: Callable[[Any], Any], body: Callable[[Any], Any], init: Any) -> Any:
    """``while cond(val): val = body(val)``, compiled by ``jax.lax.while_loop`` on JAX.

    ``cond`` returns a 0-d boolean array. On numpy/torch it is an ordinary Python loop.
    """
    if is_jax(xp):
        import jax
        return jax.lax.while_loop(cond, body, init)
    val = init
    while bool(cond(val)):
        val = body(val)
    return val


def commit(xp: Any, tree: Any, device: Any = None) -> Any:
    """JAX: put every array of ``tree`` on ``device`` (default: the first device), committed,
    as a jitted program's outputs are. A jitted step fed its own outputs then finds one
    compiled program: arrays made from host data are uncommitted, and feeding both kinds
    compiled the step twice (measured: the second call as slow as the first). Other
    backends: ``tree`` unchanged."""
    if not is_jax(xp):
        return tree
    import jax
    return jax.device_put(tree, jax.devices()[0] if device is None else device)


def shard_copies(tree: Any, batch: int, axis: int = -1) -> Any:
    """Spread the copies of every array in ``tree`` over all local JAX devices.

    ``axis``: the copies' axis of the arrays (-1 for the core's batch-last state, 0 for
    batch-first ones); scalars stay replicated. On a CPU, ``XLA_FLAGS=
    --xla_force_host_platform_device_count=<cores>`` (set before JAX is imported) makes one
    device per core, so one jitted step uses every core.
    """
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.devices()
    if batch % len(devices):
        raise ValueError(f"num_envs: got {batch}; allowed when sharding: a multiple of the "
                         f"{len(devices)} JAX devices")
    mesh = Mesh(np.array(devices), ("copies",))

    def put(x: Any) -> Any:
        if getattr(x, "ndim", 0) == 0:
            return x
        spec: list[str | None] = [None] * x.ndim
        spec[axis] = "copies"
        return jax.device_put(x, NamedSharding(mesh, PartitionSpec(*spec)))

    return jax.tree_util.tree_map(put, tree)


def zero_nonfinite(xp: Any, x: Any) -> Any:
    """``x`` with its NaN and inf entries replaced by 0 (the compiled views' neutral action).

    On JAX a ``lax.cond`` on "all finite" returns ``x`` itself on the finite branch: a plain
    ``where`` in the program changed XLA's fusion of the ops after it and moved float64
    results by an ulp; behind the conditional they compile as before, bit for bit. Under
    ``vmap`` the conditional becomes a select (the same values)."""
    def clean(a: Any) -> Any:
        return xp.where(xp.isfinite(a), a, xp.zeros_like(a))

    if not is_jax(xp):
        return clean(x)
    import jax
    return jax.lax.cond(xp.all(xp.isfinite(x)), lambda a: a, clean, x)


def asarray(xp: Any, x: Any, dtype: Any = None, device: Any = None) -> Any:
    """``xp.asarray`` with an optional device (ignored by numpy)."""
    if device is None:
        return xp.asarray(x, dtype=dtype)
    return xp.asarray(x, dtype=dtype, device=device)


def to_numpy(x: Any) -> np.ndarray:
    """A host numpy array of any backend's array (a view where the backend allows)."""
    if isinstance(x, np.ndarray):
        return x
    if hasattr(x, "detach"):  # torch
        return x.detach().cpu().numpy()
    return np.asarray(x)



def check_real_action(action: Any) -> None:
    """ValueError when ``action`` (numpy, JAX or torch; a tracer too) is boolean or complex
    (a boolean array would act as 0/1 and a complex one lose its imaginary part, silently)
    or an array of a dtype that holds no numbers (strings, objects). The dtype only, so free
    under jit; lists, strings and ragged input fail where the caller casts them."""
    dtype = getattr(action, "dtype", None)
    typed = dtype is not None  # an array; plain values are left to the caller's cast
    if dtype is None:
        try:
            dtype = np.asarray(action).dtype
        except (TypeError, ValueError):
            return  # ragged or odd input: the caller's cast names it
    name = str(dtype)
    # numpy's kinds (JAX arrays have numpy dtypes): strings, bytes, objects, dates are no
    # numbers, and their casts fail with messages that name no action
    if "bool" in name or "complex" in name or (typed and getattr(dtype, "kind", "f")
                                               not in "fiu"):
        raise ValueError(f"action: got dtype {name}; allowed: real numbers (a float or integer "
                         "dtype) in [-1, 1]")



def cond(xp: Any, pred: Any, true: Callable[[Any], Any], false: Callable[[Any], Any],
         operand: Any) -> Any:
    """``true(operand)`` where the scalar bool ``pred`` holds, else ``false(operand)``: a
    ``lax.cond`` on JAX (one branch runs), a Python branch elsewhere (a host sync)."""
    if is_jax(xp):
        import jax
        return jax.lax.cond(pred, true, false, operand)
    return true(operand) if bool(pred) else false(operand)


def scatter(xp: Any, size: int, index: Any, values: Any, fill: Any) -> Any:
    """A new 1-D array of ``size`` entries, ``fill`` everywhere except ``out[index] =
    values`` (index, values 1-D of one length, the indices all distinct: the result does not
    depend on an order of writes). The one write the array API standard lacks: a fancy
    assignment on numpy, ``index_put`` on torch, ``.at[].set`` on JAX (compiles)."""
    dev = array_api_compat.device(values)
    out = xp.full((size,), fill, dtype=values.dtype, device=dev)
    if is_jax(xp):
        return out.at[index].set(values, unique_indices=True)
    if xp is np:
        out[index] = values
        return out
    return out.index_put((index,), values)


def rows_last(xp: Any, x: Any) -> Any:
    """A new array (never a view: :func:`kth_smallest` may partition it in place): x (N, M,
    B) as (N, B, M), contiguous, the rows x[i, :, b] along the last axis, where the
    selections of :func:`kth_smallest` and the scans over a row run fastest (numpy measured
    several times faster partitioning a contiguous last axis than a strided one, the copy
    included)."""
    if xp is np:
        return np.array(x.transpose(0, 2, 1), order="C")
    x = xp.permute_dims(x, (0, 2, 1))
    return x.contiguous() if hasattr(x, "contiguous") else x  # JAX: a value, never aliased


def kth_smallest(xp: Any, x: Any, k: int, overwrite: bool = False) -> Any:
    """The ``k``-th smallest value (1-based, 1 <= k <= M) of every row of x (..., M) along its
    last axis: (...,), by a partial selection (``np.partition``, ``torch.kthvalue``), O(M)
    per row; numpy and torch (eager) only. The value only (no index), so ties do not matter.
    ``overwrite``: numpy may partition ``x`` itself (no copy; x is scrambled)."""
    if xp is np:
        if overwrite:
            x.partition(k - 1, axis=-1)
            return x[..., k - 1]
        return np.partition(x, k - 1, axis=-1)[..., k - 1]
    import torch
    return torch.kthvalue(x, k, dim=-1).values


def row_nonzero(xp: Any, mask: Any, k: int) -> Any:
    """(N, B, K) int64: the indices along the last axis of the True entries of every row of
    ``mask`` (N, B, M), ascending; every row must hold exactly ``k`` of them. One flat
    ``nonzero`` (one index array, not three); numpy and torch (eager) only."""
    n, b, m = mask.shape
    j = xp.nonzero(xp.reshape(mask, (-1,)))[0]
    return xp.reshape(xp.astype(j % m, xp.int64), (n, b, k))
