"""Counter-based random numbers: pure functions of (key, counter, element index), any backend.

SplitMix64 (Steele, Lea & Flood 2014) written on int64 arrays: multiplication, addition and
xor wrap identically on int64 and uint64 (two's complement), and each logical right shift is an
arithmetic shift followed by a mask, so the bits equal the uint64 algorithm on every backend,
including torch, which has no uint64 arithmetic. Normals by Box-Muller from two 53-bit
uniforms (uniforms and bits are equal on every backend; the normals agree to 1e-14, since
JAX's cosine is :func:`cos_2pi`). Batch-last: a draw of trailing ``shape`` for keys (B,) is
``(*shape, B)``.

Because a number depends only on (key, counter, index), copy i of a batch draws exactly what a
single run with copy i's key draws (batch == singles bit for bit), and a compiled step needs no
generator state besides the counters.
"""

from __future__ import annotations

import math
from typing import Any

import array_api_compat
import numpy as np

# SplitMix64 constants as signed int64 (the same 64 bits as the usual unsigned literals)
_GOLDEN = 0x9E3779B97F4A7C15 - (1 << 64)
_M2 = 0xBF58476D1CE4E5B9 - (1 << 64)
_M3 = 0x94D049BB133111EB - (1 << 64)
_MASK = {k: (1 << (64 - k)) - 1 for k in (11, 27, 30, 31)}
_U64 = tuple(np.uint64(c) for c in (0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB,
                                      30, 27, 31))


def _srl(x: Any, k: int) -> Any:
    """Logical right shift of int64 bits by k (1 <= k < 64)."""
    return (x >> k) & _MASK[k]


def _splitmix64_numpy(x: np.ndarray) -> np.ndarray:
    """The same finalizer on numpy's native uint64 (fewer passes than the masked shifts)."""
    u = np.atleast_1d(x).view(np.uint64)  # 0-d scalars would warn on the wrapping ops
    u = u + _U64[0]
    u = (u ^ (u >> _U64[3])) * _U64[1]
    u = (u ^ (u >> _U64[4])) * _U64[2]
    return (u ^ (u >> _U64[5])).view(np.int64).reshape(x.shape)


def splitmix64(xp: Any, x: Any) -> Any:
    """The SplitMix64 finalizer of int64 array x (bits as uint64), int64 out."""
    if xp is np:
        return _splitmix64_numpy(np.asarray(x, dtype=np.int64))
    x = x + xp.asarray(_GOLDEN, dtype=xp.int64)
    x = (x ^ _srl(x, 30)) * xp.asarray(_M2, dtype=xp.int64)
    x = (x ^ _srl(x, 27)) * xp.asarray(_M3, dtype=xp.int64)
    return x ^ _srl(x, 31)


def _base(xp: Any, key: Any, counter: Any) -> Any:
    """The stream of (key, counter): the value every element's bits hash from (shape of the
    counter broadcast against the keys)."""
    return splitmix64(xp, key ^ splitmix64(xp, counter))


def _bits(xp: Any, key: Any, counter: Any, size: int, stride: int = 1) -> Any:
    """Bits of elements 0, stride, ..., stride (size - 1) for every counter: counter (B,),
    scalar or (K, B) -> (size, B) or (K, size, B). Element 2e + s is element e of stream s."""
    base = _base(xp, key, counter)  # (B,) or (K, B)
    idx = xp.arange(size, dtype=xp.int64, device=array_api_compat.device(key))[:, None] * stride
    return splitmix64(xp, base[..., None, :] + idx)


def _unit(xp: Any, bits: Any, dtype: Any) -> Any:
    """53-bit uniforms in [0, 1) from int64 bits."""
    return xp.astype(_srl(bits, 11), dtype) * (2.0 ** -53)


def uniform(xp: Any, key: Any, counter: Any, shape: tuple[int, ...], dtype: Any = None) -> Any:
    """Uniforms in [0, 1), ``(*shape, B)``, for int64 keys (B,) and counters (B,) or scalar."""
    dtype = xp.float64 if dtype is None else dtype
    size = math.prod(shape)
    u = _unit(xp, _bits(xp, key, counter, size, 2), dtype)
    return xp.reshape(u, tuple(shape) + (key.shape[0],))


def uniform_at(xp: Any, key: Any, counter: Any, index: Any, dtype: Any = None) -> Any:
    """The uniforms of :func:`uniform` at element ``index`` (int64, any shape broadcasting
    against (B,)): ``uniform(key, counter, shape)[e]`` for e = index (the same bits), without
    the other elements (a sparse draw: the links of the cell list's channel)."""
    dtype = xp.float64 if dtype is None else dtype
    return _unit(xp, splitmix64(xp, _base(xp, key, counter) + index * 2), dtype)


#: Taylor coefficients of cos and sin on |x| <= pi/4 (truncation below 1e-20)
_COS = tuple((-1) ** k / math.factorial(2 * k) for k in range(10))
_SIN = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(10))


def _horner(x2: Any, coefs: tuple[float, ...]) -> Any:
    acc = x2 * coefs[-1] + coefs[-2]
    for c in coefs[-3::-1]:
        acc = acc * x2 + c
    return acc


def cos_2pi(xp: Any, u: Any) -> Any:
    """cos(2πu) of float64 u in [0, 1).

    numpy and torch call their own cosine. On JAX, XLA's CPU float64 cosine is a scalar libm
    call per element, which made the Box-Muller cosine most of the cost of a challenge step
    (``scripts/profile_train.py``); there it is an octant reduction u = q/4 + r
    (exact, |r| <= 1/8) and Taylor polynomials of cos and sin on |2πr| <= π/4, which XLA
    vectorizes (4x faster there). It agrees with libm's cos(2πu) to 2e-15 (tests/test_rng.py;
    near the zeros the exact reduction makes it the more accurate one), so JAX normals agree
    with numpy's to about 1e-14, no longer bit for bit; a JAX run still repeats itself bit for
    bit.
    """
    if not array_api_compat.is_jax_namespace(xp):
        return xp.cos((2.0 * math.pi) * u)
    q = xp.round(u * 4.0)
    x = (2.0 * math.pi) * (u - q * 0.25)
    x2 = x * x
    c, s = _horner(x2, _COS), x * _horner(x2, _SIN)
    quadrant = xp.astype(q, xp.int64) % 4
    return xp.where(quadrant == 0, c, xp.where(quadrant == 1, -s,
                                               xp.where(quadrant == 2, -c, s)))


def normals(xp: Any, key: Any, counters: Any, shape: tuple[int, ...], dtype: Any = None) -> Any:
    """Standard normals ``(K, *shape, B)`` for K counters (K, B) at once: slice k equals
    ``normal(xp, key, counters[k], shape)`` bit for bit (one pass instead of K)."""
    dtype = xp.float64 if dtype is None else dtype
    size = math.prod(shape)
    bits = _bits(xp, key, counters, 2 * size)  # (K, 2 size, B): Box-Muller pairs interleaved
    k, b = bits.shape[0], key.shape[0]
    bits = xp.reshape(bits, (k, size, 2, b))
    z = _box_muller(xp, bits[:, :, 0, :], bits[:, :, 1, :])
    return xp.reshape(xp.astype(z, dtype), (k, *shape, b))


def _box_muller(xp: Any, bits1: Any, bits2: Any) -> Any:
    """float64 standard normals sqrt(-2 log u1) cos(2π u2) from two int64 bit arrays: u1 in
    (0, 1], u2 in [0, 1) (the one normal of each pair the streams use)."""
    u1 = 1.0 - _unit(xp, bits1, xp.float64)
    u2 = _unit(xp, bits2, xp.float64)
    return xp.sqrt(-2.0 * xp.log(u1)) * cos_2pi(xp, u2)


def normal_at(xp: Any, key: Any, counter: Any, index: Any, dtype: Any = None) -> Any:
    """The normals of :func:`normal` at element ``index`` (int64, any shape broadcasting
    against (B,)): ``normal(key, counter, shape)[e]`` for e = index (the same bits and the
    same arithmetic), without the other elements (a sparse draw: the cell list's slots)."""
    dtype = xp.float64 if dtype is None else dtype
    first = _base(xp, key, counter) + index * 2  # the pair's bits: elements 2e and 2e + 1
    z = _box_muller(xp, splitmix64(xp, first), splitmix64(xp, first + 1))
    return xp.astype(z, dtype)


def normal(xp: Any, key: Any, counter: Any, shape: tuple[int, ...], dtype: Any = None) -> Any:
    """Standard normals, ``(*shape, B)``, for int64 keys (B,) and counters (B,) or scalar."""
    counter = xp.broadcast_to(xp.asarray(counter, dtype=xp.int64,
                                         device=array_api_compat.device(key)), key.shape)
    return normals(xp, key, counter[None], shape, dtype)[0]
