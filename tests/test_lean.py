"""The lean step (issue 23, part 2): infos computed only when asked for.

``FormationVectorEnv(infos=False)`` and ``Sim.env_step(..., infos=())`` skip the per-vehicle
infos; observations, rewards, flags and the autoreset keys must stay the same bits as the
full step on every backend, and reading a skipped info must say why.
"""

from __future__ import annotations

import pickle
from functools import partial
from typing import Any

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from uuv_marl.config import load_config
from uuv_marl.core import Sim, initial_keys, namespace
from uuv_marl.core import backend as core_backend
from uuv_marl.core.rewards import METRIC_KEYS, LazyMetrics, metrics
from uuv_marl.errors import ConfigError
from uuv_marl.vector import FormationVectorEnv, Infos

#: scenarios whose step draws random numbers, ends episodes and runs world features
CONFIGS = {
    "paper_3d": {},
    "challenge_current": {},
    "comm_bursty": {},
    "obstacle_field": {},
    # the cell list (its cell_overflow info) on 12 vehicles with capped slots
    "formation_3d": {
        "n_vehicles": 12,
        "observation": {"max_neighbors": 4, "cell_capacity": 4},
        "initial": {"spread": 6.0},
    },
}
MAX_CYCLES = 11  # several same-step autoresets in STEPS steps
STEPS = 25
AUTORESET_KEYS = ("done", "_final_obs", "final_obs", "final_observation")


def _backend_kwargs(backend: str) -> dict[str, Any]:
    if backend == "numpy":
        return {}
    pytest.importorskip(backend)
    return {"backend": backend, "layout": "batch_last"}


def _run(config: str, backend: str, infos: Any, **kw: Any) -> list[tuple[Any, ...]]:
    """Reset and STEPS steps under fixed random actions, every output as numpy."""
    env = FormationVectorEnv(
        config,
        num_envs=5,
        max_cycles=MAX_CYCLES,
        infos=infos,
        **_backend_kwargs(backend),
        **CONFIGS[config],
        **kw,
    )
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=4)
    out: list[tuple[Any, ...]] = [(np.asarray(obs), {k: np.asarray(v) for k, v in info.items()})]
    for _ in range(STEPS):
        act = rng.uniform(-1.2, 1.2, env.action_space.shape).astype(np.float32)
        if backend != "numpy":
            act = env.sim.xp.asarray(act)
        res = env.step(act)
        out.append(
            tuple(np.asarray(x) for x in res[:4]) + ({k: np.asarray(v) for k, v in res[4].items()},)
        )
    env.close()
    return out


def _same_bits(a: Any, b: Any) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("backend", ["numpy", "jax", "torch"])
@pytest.mark.parametrize("config", list(CONFIGS))
def test_lean_step_equals_full_step_bit_for_bit(config: str, backend: str) -> None:
    full = _run(config, backend, True)
    lean = _run(config, backend, False)
    some = _run(config, backend, ["min_distance", "reward_effort"])
    ended = 0
    for f, n, s in zip(full, lean, some, strict=True):
        for x, y, z in zip(f[:-1], n[:-1], s[:-1], strict=True):
            assert _same_bits(x, y) and _same_bits(x, z)
        finfo, ninfo, sinfo = f[-1], n[-1], s[-1]
        assert set(ninfo) == {k for k in finfo if k in AUTORESET_KEYS}
        assert set(sinfo) == set(ninfo) | {"min_distance", "reward_effort"}
        for key in ninfo:
            assert _same_bits(finfo[key], ninfo[key]), key
        for key in sinfo:
            assert _same_bits(finfo[key], sinfo[key]), key
        ended += "final_obs" in finfo
    assert ended >= 2  # the autoreset ran


def test_lean_numpy_threads_and_next_step() -> None:
    """The numpy shards and NEXT_STEP autoresets give the full step's bits too."""
    for kw in ({"threads": 2}, {"autoreset_mode": AutoresetMode.NEXT_STEP}):
        full = _run("challenge_current", "numpy", True, **kw)
        lean = _run("challenge_current", "numpy", False, **kw)
        for f, n in zip(full, lean, strict=True):
            for x, y in zip(f[:-1], n[:-1], strict=True):
                assert _same_bits(x, y)
            assert all(_same_bits(f[-1][k], v) for k, v in n[-1].items())


def test_skipped_info_raises_naming_the_option() -> None:
    env = FormationVectorEnv("paper_3d", num_envs=2, infos=["min_distance"])
    assert env.info_keys == ("min_distance",)
    _, info = env.reset(seed=0)
    assert set(info) == {"min_distance"}
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert isinstance(info, Infos)
    with pytest.raises(
        KeyError,
        match=r"formation_error.*not computed.*infos=\['min_distance'\]"
        r".*infos=True",
    ):
        info["formation_error"]
    with pytest.raises(KeyError, match="no_such_key"):  # not an info key at all: a bare one
        info["no_such_key"]
    assert info.get("formation_error") is None
    again = pickle.loads(pickle.dumps(info))
    assert isinstance(again, Infos) and again.skipped == info.skipped
    with pytest.raises(KeyError, match="not computed"):
        again["formation_error"]
    assert FormationVectorEnv("paper_3d", num_envs=2, infos=False).info_keys == ()


@pytest.mark.parametrize("bad", ["min_distance", 3, ["min_distance", "nope"]])
def test_bad_infos_refused(bad: Any) -> None:
    with pytest.raises(ConfigError, match="infos: got") as err:
        FormationVectorEnv("paper_3d", num_envs=2, infos=bad)
    assert err.value.field == "infos" and "formation_error" in err.value.allowed


def test_default_infos_unchanged() -> None:
    """infos=True is the default: every info key, as before the option."""
    env = FormationVectorEnv("challenge_current", num_envs=2)
    _, info = env.reset(seed=0)
    assert tuple(info) == env.info_keys == tuple(env.fleet.sim.info_keys)


@pytest.mark.parametrize("backend", ["numpy", "jax", "torch"])
def test_core_lean_env_step(backend: str) -> None:
    """``Sim.env_step(infos=())``: no info terms, the full step's state and outputs."""
    if backend != "numpy":
        pytest.importorskip(backend)
    xp = namespace(backend)
    cfg = load_config("challenge_current", max_cycles=7)
    with core_backend.x64(xp):
        sim = Sim(cfg, xp)
        full_step = partial(sim.env_step, infos=None)
        lean_step = partial(sim.env_step, infos=())
        if backend == "jax":  # as the vector env runs it: one compiled program each
            import jax

            full_step, lean_step = jax.jit(full_step), jax.jit(lean_step)
        state = sim.init(initial_keys(np.random.SeedSequence(1).spawn(3)))
        rng = np.random.default_rng(2)
        for _ in range(10):
            act = xp.asarray(rng.uniform(-1, 1, (cfg.n_vehicles, cfg.n_dof, 3)))
            full, lean = full_step(state, act), lean_step(state, act)
            assert lean.infos == {}
            for name in ("obs", "reward", "terminated", "truncated", "done", "final_obs"):
                assert _same_bits(getattr(full, name), getattr(lean, name)), name
            for x, y in zip(full.state, lean.state, strict=True):
                if x is not None and not isinstance(x, tuple):
                    assert _same_bits(x, y)
            state = full.state


def test_lazy_metrics_compute_on_read() -> None:
    sim = Sim(load_config("paper_3d"))
    state = sim.init(initial_keys(np.random.SeedSequence(0).spawn(2)))
    der = sim.derive(state)
    lazy, eager = metrics(sim, state, der, lazy=True), metrics(sim, state, der)
    assert isinstance(lazy, LazyMetrics) and not lazy._done
    assert _same_bits(lazy["min_distance"], eager["min_distance"])
    assert list(lazy._done) == ["min_distance"]
    assert tuple(lazy) == tuple(eager) == METRIC_KEYS and len(lazy) == 5
    assert sim.info_selection(True) is None and sim.info_selection(False) == ()
    assert sim.info_selection(["min_distance", "formation_error"]) == (
        "formation_error",
        "min_distance",
    )  # in info_keys' order
