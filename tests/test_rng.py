"""The counter-based random streams (uuv_marl/core/rng.py): backends agree, normals are normal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uuv_marl.core import backend, rng

KEYS = np.array([0, 1, -7, 2**62 + 12345, -(2**63)], dtype=np.int64)


def _namespaces() -> list:
    out = []
    for name in ("numpy", "jax", "torch"):
        try:
            out.append(backend.namespace(name))
        except ImportError:
            pass
    return out


def test_cos_2pi_matches_libm() -> None:
    """The JAX polynomial against numpy's cos(2πu), on random u and at the octant edges: within
    2e-15 (libm's own error there: rounding 2πu costs up to ~1e-15 near u = 1), exact at the
    quarters, where the reduction makes the polynomial the more accurate of the two."""
    jnp = pytest.importorskip("jax.numpy")
    edges = np.arange(0, 8) / 8.0
    u = np.concatenate([np.random.default_rng(0).random(200_000), edges,
                        np.nextafter(edges, 1.0), np.nextafter(edges[1:], 0.0)])
    with backend.x64(jnp):
        got = np.asarray(rng.cos_2pi(jnp, jnp.asarray(u)))
        quarters = np.asarray(rng.cos_2pi(jnp, jnp.asarray([0.0, 0.25, 0.5, 0.75])))
    np.testing.assert_allclose(got, np.cos(2.0 * math.pi * u), rtol=0, atol=2e-15)
    np.testing.assert_array_equal(quarters, [1.0, 0.0, -1.0, 0.0])
    assert np.abs(got).max() <= 1.0


@pytest.mark.parametrize("xp", _namespaces(), ids=lambda xp: xp.__name__.split(".")[0])
def test_backends_draw_the_numpy_stream(xp) -> None:
    """Uniforms bit for bit on every backend; normals to within a few ulp (the cosine)."""
    counters = np.array([[3, 3, 3, 3, 3], [90, 91, 92, 93, 94]], dtype=np.int64)
    with backend.x64(xp):
        keys = backend.asarray(xp, KEYS, xp.int64, None)
        u = backend.to_numpy(rng.uniform(xp, keys, backend.asarray(xp, counters[1], xp.int64,
                                                                      None), (4, 3)))
        z = backend.to_numpy(rng.normals(xp, keys, backend.asarray(xp, counters, xp.int64,
                                                                      None), (6, 2)))
    np.testing.assert_array_equal(u, rng.uniform(np, KEYS, counters[1], (4, 3)))
    np.testing.assert_allclose(z, rng.normals(np, KEYS, counters, (6, 2)), rtol=0, atol=1e-14)


@pytest.mark.parametrize("xp", _namespaces(), ids=lambda xp: xp.__name__.split(".")[0])
def test_sparse_draws_are_the_dense_draws_elements(xp) -> None:
    """uniform_at / normal_at at any indices (broadcast against the keys) are exactly the
    elements of uniform / normal of the same key and counter, on each backend."""
    shape, counter = (5, 7, 3), np.array([4, 4, 9, 4, 2**40], dtype=np.int64)
    index = np.random.default_rng(0).integers(0, 105, size=(6, 2, len(KEYS)))
    with backend.x64(xp):
        keys, c = (backend.asarray(xp, a, xp.int64, None) for a in (KEYS, counter))
        at = backend.asarray(xp, index, xp.int64, None)
        dense = [backend.to_numpy(xp.reshape(f(xp, keys, c, shape), (-1, len(KEYS))))
                 for f in (rng.uniform, rng.normal)]
        sparse = [backend.to_numpy(f(xp, keys, c, at)) for f in (rng.uniform_at, rng.normal_at)]
    copies = np.broadcast_to(np.arange(len(KEYS)), index.shape)
    for d, sp in zip(dense, sparse, strict=True):
        np.testing.assert_array_equal(sp, d[index, copies])


@pytest.mark.parametrize("xp", _namespaces(), ids=lambda xp: xp.__name__.split(".")[0])
def test_normals_have_the_normal_moments(xp) -> None:
    """2^20 draws: mean 0, variance 1, skewness 0, kurtosis 3 within 5 standard errors, and
    the tail mass beyond 3 sigma (0.26998 %)."""
    n_keys, shape = 1024, (32, 32)
    keys_np = np.arange(n_keys, dtype=np.int64) * 7919 + 11
    with backend.x64(xp):
        keys = backend.asarray(xp, keys_np, xp.int64, None)
        z = backend.to_numpy(rng.normal(xp, keys, 5, shape)).ravel()
    n = z.size
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * math.sqrt(2.0 / n)
    assert abs(np.mean(z ** 3)) < 5 * math.sqrt(15.0 / n)
    assert abs(np.mean(z ** 4) - 3.0) < 5 * math.sqrt(96.0 / n)
    tail, p = np.mean(np.abs(z) > 3.0), 0.0026998
    assert abs(tail - p) < 5 * math.sqrt(p * (1 - p) / n)


def test_jax_stream_repeats_bit_for_bit() -> None:
    jnp = pytest.importorskip("jax.numpy")
    import jax

    counters = np.array([[7] * 5, [8] * 5], dtype=np.int64)
    with backend.x64(jnp):
        f = jax.jit(lambda k, c: rng.normals(jnp, k, c, (3, 3)))
        a = np.asarray(f(jnp.asarray(KEYS), jnp.asarray(counters)))
        b = np.asarray(f(jnp.asarray(KEYS), jnp.asarray(counters)))
    np.testing.assert_array_equal(a, b)
