"""The gymnax-style functional view (uuv_marl.functional): vmap/scan over one-copy functions
equals the batched core, autoreset included; clear errors."""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from uuv_marl.core import Sim  # noqa: E402
from uuv_marl.functional import FunctionalEnv  # noqa: E402


@pytest.fixture()
def x64():
    old = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", old)


def test_vmap_scan_equals_the_batched_core_through_autoresets(x64):
    env = FunctionalEnv("challenge_current", dtype="float64", max_cycles=20)
    keys = jax.random.split(jax.random.key(0), 6)
    obs0, state = jax.jit(jax.vmap(env.reset))(keys)
    assert obs0.shape == (6, env.n_agents, env.obs_size)
    acts = jax.random.uniform(jax.random.key(1), (45, 6, env.n_agents, env.n_dof),
                              minval=-1.0, maxval=1.0, dtype=jnp.float64)

    def body(s, a):
        o, s, r, d, info = jax.vmap(env.step, in_axes=(None, 0, 0))(jax.random.key(2), s, a)
        return s, (o, r, d, info["final_obs"])

    final, (obs, rew, done, fin) = jax.jit(lambda s: jax.lax.scan(body, s, acts))(state)
    assert int(done.sum()) == 2 * 6  # every copy ended (truncated) at steps 20 and 40
    sim = Sim(env.cfg, jnp, jnp.float64)
    ref = sim.init(jnp.concatenate([env.copy_key(k) for k in keys]))
    step = jax.jit(sim.env_step)  # one compile instead of 45 eager steps
    for k in range(45):
        out = step(ref, jnp.transpose(acts[k], (1, 2, 0)))
        ref = out.state
        np.testing.assert_allclose(np.transpose(obs[k], (1, 2, 0)), out.obs, rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(np.transpose(fin[k], (1, 2, 0)), out.final_obs, rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(rew[k].T, out.reward, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(done[k], out.done)
    np.testing.assert_array_equal(np.moveaxis(np.asarray(final.episode)[:, 0], 0, -1),
                                  ref.episode)


def test_float32_default_and_errors(x64):
    env = FunctionalEnv("paper_2d")
    obs, state = env.reset(jax.random.key(3))
    assert obs.dtype == jnp.float32 and obs.shape == (env.n_agents, env.obs_size)
    with pytest.raises(ValueError, match=r"action: got shape \(4, 5\)"):
        env.step(jax.random.key(0), state, jnp.zeros((4, 5)))
    with pytest.raises(ValueError, match="params"):
        env.reset(jax.random.key(0), params=FunctionalEnv("paper_3d").cfg)
    assert env.reset(jax.random.key(3), params=env.default_params)[0].shape == obs.shape
    with pytest.raises(ValueError, match="dtype"):
        FunctionalEnv("paper_2d", dtype="float16")


def test_refuses_to_run_without_64_bit_integers():
    old = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(RuntimeError, match="jax_enable_x64"):
            FunctionalEnv("paper_3d")
    finally:
        jax.config.update("jax_enable_x64", old)
