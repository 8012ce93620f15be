"""The JAX PPO's optimizer (uuv_marl.agents.jax_ppo.optimizer): optax's clip + Adam equal the
hand-written SB3-style Adam it replaced to float32 rounding, the learning-rate schedules,
and the ``lr_schedule`` key's checks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("optax")

import jax.numpy as jnp  # noqa: E402

from uuv_marl.agents.config import load_train_config, with_overrides  # noqa: E402
from uuv_marl.agents.jax_ppo import PPOSettings, learning_rate, optimizer  # noqa: E402
from uuv_marl.core import backend  # noqa: E402
from uuv_marl.errors import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _settings(**hp: object) -> PPOSettings:
    return PPOSettings.of(dict(hp), (8,), -1.0, True)


def _hand_written(params: dict, grads: list[dict], lr: float, max_norm: float) -> dict:
    """The JAX PPO's Adam before optax (torch.optim.Adam's formula with torch's clipping)."""
    m = {k: jnp.zeros_like(v) for k, v in params.items()}
    v = {k: jnp.zeros_like(x) for k, x in params.items()}
    b1, b2 = 0.9, 0.999
    for t, g in enumerate(grads, start=1):
        norm = jnp.sqrt(sum(jnp.sum(x * x) for x in g.values()))
        g = {k: x * jnp.minimum(1.0, max_norm / (norm + 1e-6)) for k, x in g.items()}
        m = {k: b1 * m[k] + (1 - b1) * g[k] for k in g}
        v = {k: b2 * v[k] + (1 - b2) * g[k] * g[k] for k in g}
        tf = jnp.float32(t)
        step = lr * jnp.sqrt(1 - b2 ** tf) / (1 - b1 ** tf)
        params = {k: params[k] - step * m[k] / (jnp.sqrt(v[k]) + 1e-5 * jnp.sqrt(1 - b2 ** tf))
                  for k in params}
    return params


def test_optax_adam_is_the_hand_written_adam_to_float32_rounding() -> None:
    import optax

    rng = np.random.default_rng(0)
    params = {"w": jnp.asarray(rng.normal(size=(16, 8)), jnp.float32),
              "b": jnp.zeros(8, jnp.float32)}
    # large gradients (clipped) and small ones (not), as in training
    grads = [{k: jnp.asarray(rng.normal(size=x.shape) * scale, jnp.float32)
              for k, x in params.items()} for scale in (3.0, 0.01, 1.0, 0.05) * 10]
    s = _settings(learning_rate=1e-3, max_grad_norm=0.5)
    tx = optimizer(s, iterations=1, per_iteration=1)
    state, got = tx.init(params), params
    for g in grads:
        updates, state = tx.update(g, state, got)
        got = optax.apply_updates(got, updates)
    want = _hand_written(params, grads, 1e-3, 0.5)
    for k in params:
        assert got[k].dtype == jnp.float32
        # the same update to float32 rounding: within a few ulp of 1 (the parameters' scale)
        np.testing.assert_allclose(np.asarray(got[k]), np.asarray(want[k]), rtol=0,
                                   atol=8 * float(np.finfo(np.float32).eps), err_msg=k)
    assert not all(np.array_equal(np.asarray(got[k]), np.asarray(params[k])) for k in params)


@pytest.mark.parametrize("name", ["constant", "linear", "cosine"])
def test_schedules_decay_over_the_iterations_held_within_each(name: str) -> None:
    s = _settings(learning_rate=0.01, lr_schedule=name)
    rate = learning_rate(s, iterations=4, per_iteration=3)
    if name == "constant":
        assert rate == 0.01
        return
    got = [float(rate(jnp.asarray(c, jnp.int32))) for c in range(12)]
    frac = [1 - k / 4 if name == "linear" else 0.5 * (1 + math.cos(math.pi * k / 4))
            for k in range(4)]
    np.testing.assert_allclose(got, [0.01 * f for f in frac for _ in range(3)], rtol=1e-6)
    with backend.x64(jnp):  # the learner runs in the x64 context: still float32
        assert rate(jnp.asarray(5, jnp.int32)).dtype == jnp.float32


def test_a_linear_schedule_starts_at_the_rate_and_then_decays() -> None:
    """In the compiled iteration: the first iteration of a linear schedule is the constant
    rate's, bit for bit (iteration 0 runs at ``learning_rate``); the second is not."""
    from uuv_marl.agents.jax_train import make_learner

    cfg = load_train_config(ROOT / "configs" / "residual_ppo_jax.yaml")
    hp = dict(cfg.algorithm.hyperparameters, n_steps=5, batch_size=40, n_epochs=2)
    params = {}
    for name in ("constant", "linear"):
        run = with_overrides(cfg, env={"config": "challenge_current",
                                       "overrides": {"max_cycles": 100}},
                             algorithm={"copies": 4, "total_timesteps": 320,
                                        "hyperparameters": dict(hp, lr_schedule=name)},
                             eval={"after": 0.5})
        ppo = make_learner(run)
        assert ppo.samples == 80 and ppo.iterations == 4 and ppo.s.lr_schedule == name
        with backend.x64(ppo.env.xp):
            state = ppo.init()
            first, _ = ppo.iteration(state)
            after_one = {k: np.asarray(v) for k, v in first.params.items()}
            second, _ = ppo.iteration(first)
            params[name] = (after_one, {k: np.asarray(v) for k, v in second.params.items()})
    for k, value in params["constant"][0].items():
        np.testing.assert_array_equal(params["linear"][0][k], value, err_msg=k)
        assert value.dtype == np.float32
    assert not all(np.array_equal(params["linear"][1][k], v)
                   for k, v in params["constant"][1].items())


@pytest.mark.parametrize(("trainer", "value", "needle"), [
    ("jax", "exponential", "constant"),
    ("jax", 3, "constant"),
    ("sb3", "linear", "trainer jax"),
])
def test_lr_schedule_is_checked(trainer: str, value: object, needle: str) -> None:
    name = "residual_ppo_jax.yaml" if trainer == "jax" else "residual_ppo.yaml"
    cfg = load_train_config(ROOT / "configs" / name)
    hp = dict(cfg.algorithm.hyperparameters, lr_schedule=value)
    with pytest.raises(ConfigError, match=needle) as info:
        with_overrides(cfg, algorithm={"hyperparameters": hp})
    assert info.value.field == "algorithm.hyperparameters.lr_schedule"
    assert info.value.value == value
