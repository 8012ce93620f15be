"""Streaming scores (uuv_marl.streaming) against metrics.summarize, the streamed
evaluation on the compiled closed loop against the recorded rollout, on every backend, and the
streamed rows of any policy (learned ones included) against the recorded rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uuv_marl import metrics
from uuv_marl.agents.policy_spec import builder
from uuv_marl.baselines.benchmark import run_task
from uuv_marl.baselines.controllers import FormationController
from uuv_marl.baselines.evaluation import EvalSettings, evaluate, evaluate_streamed
from uuv_marl.baselines.rollout import streamed_rollout
from uuv_marl.config import load_config
from uuv_marl.errors import ConfigError
from uuv_marl.streaming import Sample, Scorer
from uuv_marl.tasks import get_task, shortened

ROOT = Path(__file__).resolve().parents[1]

BACKENDS = ["numpy"] + [pytest.param(b, marks=pytest.mark.skipif(
    not __import__("importlib").util.find_spec(b), reason=f"{b} not installed"))
    for b in ("jax", "torch")]


def _close(a: dict, b: dict, keys: list[str], rtol: float) -> None:
    for k in keys:
        x, y = np.asarray(a[k], dtype=float), np.asarray(b[k], dtype=float)
        assert np.array_equal(np.isfinite(x), np.isfinite(y)), (k, x, y)
        fin = np.isfinite(x)
        np.testing.assert_allclose(y[fin], x[fin], rtol=rtol, atol=1e-300, err_msg=k)
        assert np.array_equal(x[~fin], y[~fin]), k


def synthetic(t: int = 97, b: int = 5, n: int = 4, d: int = 3, seed: int = 0
              ) -> dict[str, np.ndarray]:
    """Random (T, B, N, D) series with settling, band re-entries and contacts that come and
    go (positions on a small ring so pairs cross 2 r_c)."""
    rng = np.random.default_rng(seed)
    decay = np.exp(-np.linspace(0, 4, t))[:, None, None, None]
    e_p = (2.0 * decay + 0.3 * rng.standard_normal((t, b, 1, 1))) * rng.standard_normal(
        (t, b, n, d))
    p = rng.uniform(-1.5, 1.5, (t, b, n, d))
    return {"e_p": e_p, "e_v": rng.standard_normal((t, b, n, d)),
            "tau": rng.uniform(-3, 3, (t, b, n, d)), "p": p,
            "omega": rng.standard_normal((t, b, n, d)),
            "omega_hat": rng.standard_normal((t, b, n, d))}


def stream(series: dict[str, np.ndarray], dt: float, band: float, r_c: float,
           after: float) -> dict[str, np.ndarray]:
    t, _, n, d = series["e_p"].shape
    scorer = Scorer(np, n, t, dt, band, r_c, after=after)
    last = {k: np.moveaxis(v, 0, -1) for k, v in series.items()}  # (B, N, D, T)
    acc = None
    for k in range(t):
        x = {key: np.transpose(v[..., k], (1, 2, 0)) for key, v in last.items()}  # (N, D, B)
        sp = x["p"][:, :2]
        rel = sp[:, None] - sp[None, :]
        dist = np.sqrt((rel * rel).sum(axis=2))
        sample = Sample(x["e_p"], x["e_v"], x["tau"], x["omega"], x["omega_hat"], dist,
                        (dist <= 2 * r_c) & ~np.eye(n, dtype=bool)[:, :, None])
        acc = scorer.init(sample) if acc is None else acc
        acc = scorer.update(acc, sample)
    return scorer.result(acc)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scorer_equals_summarize(seed: int) -> None:
    series = synthetic(seed=seed)
    dt, band, r_c, after = 0.05, 0.8, 0.4, 1.3
    ref = metrics.summarize(series, dt, band=band, r_c=r_c, after=after, n_spatial=2)
    got = stream(series, dt, band, r_c, after)
    assert set(metrics.SUMMARY_KEYS) <= set(got)
    assert ref["collision_events"].sum() > 0  # the series exercise the event count
    assert np.isfinite(ref["settling_time"]).any()
    _close(ref, got, list(metrics.SUMMARY_KEYS), 1e-12)
    np.testing.assert_array_equal(got["tau_peak"], np.abs(series["tau"]).max(axis=(0, 2, 3)))


def test_scorer_refuses_bad_settings() -> None:
    with pytest.raises(ConfigError, match="after"):
        Scorer(np, 2, 10, 0.1, 1.0, 0.1, after=5.0)
    with pytest.raises(ConfigError, match="window_steps"):
        Scorer(np, 2, 10, 0.1, 1.0, 0.1, window_steps=11)
    with pytest.raises(ConfigError, match="n_samples"):
        Scorer(np, 2, 0, 0.1, 1.0, 0.1)


def test_result_refuses_an_unfinished_run() -> None:
    series = synthetic(t=5)
    scorer = Scorer(np, 4, 6, 0.1, 1.0, 0.1)
    x = {k: np.transpose(v[0], (1, 2, 0)) for k, v in series.items()}
    dist = np.ones((4, 4, 5))
    sample = Sample(x["e_p"], x["e_v"], x["tau"], x["omega"], x["omega_hat"], dist, dist < 0)
    acc = scorer.update(scorer.init(sample), sample)
    with pytest.raises(RuntimeError, match="1 samples taken"):
        scorer.result(acc)


SCENARIOS = {
    # the paper's run with randomization: observers, APF, collisions possible for "none"
    "paper_3d": ({}, ["smdo_apf", "apf", "none", "sto_apf"]),
    # terminating copies: the termination hold of the recorded rollout
    "formation_2d": ({"terminate_on_collision": True}, ["none", "smdo_apf"]),
}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_streamed_evaluation_equals_recorded(name: str, backend: str) -> None:
    overrides, variants = SCENARIOS[name]
    cfg = load_config(name, max_cycles=200, **overrides)
    settings = EvalSettings(episodes=8, seed=3, after=0.5, init_noise=3.0)
    ref, ref_traces = evaluate(cfg, variants, settings)
    got, traces = evaluate_streamed(cfg, variants, settings, backend=backend,
                                    traces=backend == "numpy")
    for v in variants:
        keys = sorted(set(ref[v]) - {"wall_time"})
        assert sorted(set(got[v]) - {"wall_time"}) == keys
        _close(ref[v], got[v], keys, 1e-9)
    if name == "formation_2d":  # the scenario reaches what it is here for
        assert ref["none"]["terminated"].any()
    if backend == "numpy":  # copy 0 re-run alone: the batch's own episode, bit for bit
        for v in variants:
            for key in ("p", "e_p", "tau", "omega_hat"):
                np.testing.assert_array_equal(traces[v][key], ref_traces[v][key])


def test_streamed_float32_close() -> None:
    pytest.importorskip("jax")
    cfg = load_config("paper_3d", max_cycles=200)
    settings = EvalSettings(episodes=4, seed=3, after=0.5)
    ref, _ = evaluate(cfg, ["smdo_apf"], settings)
    got, _ = evaluate_streamed(cfg, ["smdo_apf"], settings, backend="jax", dtype="float32",
                               traces=False)
    for key in ("iae_formation", "final_formation_error", "min_distance", "control_effort"):
        np.testing.assert_allclose(got["smdo_apf"][key], ref["smdo_apf"][key], rtol=1e-3,
                                   err_msg=key)


def test_recorded_evaluation_refuses_series_that_do_not_fit(monkeypatch):
    """The recorded rollout keeps T × B × N × D series; past the memory limit it refuses,
    naming episodes and the streamed path, before allocating anything."""
    from uuv_marl.config import MEMORY_ENV

    monkeypatch.setenv(MEMORY_ENV, "0.01")  # 10 MiB: 2 variants × 64 episodes need ~730 MiB
    cfg = load_config("paper_3d")
    with pytest.raises(ConfigError) as err:
        evaluate(cfg, ["smdo_apf", "apf"], EvalSettings(episodes=64))
    assert err.value.field == "episodes" and "--backend" in err.value.allowed
    # the streamed evaluation needs no series: the same request runs (shortened here)
    got, _ = evaluate_streamed(load_config("paper_3d", max_cycles=20), ["smdo_apf", "apf"],
                               EvalSettings(episodes=64, after=0.1), traces=False)
    assert got["apf"]["iae_formation"].shape == (64,)


CELLS = ROOT / "docs" / "learned" / "cells"
#: task -> the policies streamed and recorded on it: a learned residual (a grid cell) alone
#: and behind the filter, obstacles, and a plant whose copies terminate
STREAMED_ROWS = {
    "ChallengeCurrent-v0": [f"{CELLS}/ChallengeCurrent-v0/residual/seed0/model.npz",
                            f"{CELLS}/ChallengeCurrent-v0/residual/seed0/model.npz+cbf",
                            "smdo_apf"],
    "ObstacleField-v0": ["smdo+cbf"],
    "NonlinearBlueROV2-v0": ["none", f"{CELLS}/NonlinearBlueROV2-v0/residual/seed0/model.npz"],
}


@pytest.mark.parametrize("task_id", sorted(STREAMED_ROWS))
def test_streamed_rows_equal_recorded_rows(task_id: str) -> None:
    """run_task(streamed=True), the path that scores learned policies at N = 64 without
    recording the episodes, gives the recorded rows to rounding."""
    task = shortened(get_task(task_id), 4, 240)
    ended = 0.0
    for spec in STREAMED_ROWS[task_id]:
        ref = run_task(task, builder(spec))
        got = run_task(task, builder(spec), streamed=True)
        keys = sorted(set(ref) - {"wall_time"})
        assert sorted(set(got) - {"wall_time"}) == keys, spec
        _close(ref, got, keys, 1e-9)
        ended = max(ended, ref["terminated"])
    if task_id == "NonlinearBlueROV2-v0":  # the termination hold is exercised
        assert ended > 0


def test_streamed_rollout_refuses_the_cell_list_and_a_wrong_scorer() -> None:
    cfg = load_config("formation_3d", max_cycles=10)
    with pytest.raises(ConfigError, match="scorer.n_samples"):
        streamed_rollout(cfg, FormationController(cfg), Scorer(np, 4, 5, cfg.dt, 1.0, 0.1))
    cells = load_config("formation_3d", max_cycles=10,
                        observation={"cell_capacity": 4, "max_neighbors": 2})
    with pytest.raises(ConfigError, match="cell_capacity"):
        streamed_rollout(cells, FormationController(cells),
                         Scorer(np, 4, 11, cfg.dt, 1.0, 0.1))
