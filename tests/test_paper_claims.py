"""The paper's claims in its own scenario (configs/paper_3d.yaml), one deterministic episode each.

Numbers measured with the paper config (offsets: the square of side 1.2 m; dt = 0.01 s):

- Collision avoidance: with the APF (smdo_apf) the closest approach is 0.766 m > 2 r_c = 0.6 m;
  without it (smdo) one pair is in contact (distance <= 2 r_c) from 4.05 s to 5.82 s, closest
  0.105 m — the paper's Fig. 8 shows collisions between 4 s and 6 s (COLLISION_WINDOW allows
  0.5 s either side).
- smdo_apf: fleet-mean formation error inside the 1.0 m band from t = 9.63 s on, final value
  (mean of the last 3 s) 0.485 m — the neighbourhood left by the leader acceleration, which
  the paper's law does not feed forward (docs/PAPER.md §4). Asserted: settles by 15 s, final
  <= 0.6 m.
- apf (no observer): final formation error 2.77 m, never inside the band; ratio apf / smdo_apf
  = 5.72. Asserted: ratio >= 3.
- SMDO: quasi-sliding band dt (K + sup|omega|) = 0.01 (1.1 + 0.94) = 0.0204 m/s. In the loop
  e_o starts on the surface (z_0 = v_0) and never leaves the band (max 0.02024). Restarted
  from e_o(0) = +-1 m/s on every channel, on the recorded closed-loop inputs, it is back in
  |e_o| <= 0.03 m/s for good by 0.46 s (+) / 0.77 s (-), within the continuous-time reaching
  bound 0.92 s. (e_o does not depend on the control: e_o,k+1 = e_o,k + dt v_s - int omega.)

The APF force = -grad delta_ij is tested in tests/test_potential.py (not repeated here).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from recorder import Recorder

from uuv_marl import metrics
from uuv_marl.baselines.controllers import FormationController
from uuv_marl.baselines.evaluation import EvalSettings, evaluate
from uuv_marl.baselines.rollout import rollout
from uuv_marl.config import load_config

ROOT = Path(__file__).resolve().parents[1]
BAND = 1.0  # m, the settling band (EvalSettings default, the table's "settle" column)
COLLISION_WINDOW = (3.5, 6.5)  # s: Fig. 8's 4-6 s, 0.5 s slack either side
E_O_THRESHOLD = 0.03  # m/s, above the quasi-sliding band 0.0204
E_O_START = 1.0  # m/s, initial observer error of the restarted SMDO


@pytest.fixture(scope="module")
def cfg():
    return load_config("paper_3d")


@pytest.fixture(scope="module")
def paper_run(cfg):
    """Scores and traces of the paper scenario, one deterministic episode per variant."""
    return evaluate(cfg, ("smdo_apf", "smdo", "apf"), EvalSettings(episodes=1, band=BAND))


def score(paper_run, variant: str, key: str) -> float:
    scores, _ = paper_run
    return float(np.asarray(scores[variant][key])[0])


def contacts(trace: dict, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) at which some pair enters contact (distance <= 2 r_c), and all contact times."""
    dist = metrics.pairwise_distances(trace["p"][..., : cfg.n_spatial])  # (T, N, N)
    contact = metrics.in_collision(dist, cfg.collision_radius)
    prev = np.concatenate([np.zeros_like(contact[:1]), contact[:-1]])
    rising = (contact & ~prev).any(axis=(1, 2))
    return trace["t"][rising], trace["t"][contact.any(axis=(1, 2))]


# ----------------------------------------------------------------------------- collision avoidance


def test_with_apf_no_pair_closer_than_two_r_c(paper_run, cfg) -> None:
    assert score(paper_run, "smdo_apf", "min_distance") > 2 * cfg.collision_radius
    assert score(paper_run, "smdo_apf", "collision_events") == 0
    assert contacts(paper_run[1]["smdo_apf"], cfg)[1].size == 0


def test_without_apf_collisions_occur_in_documented_window(paper_run, cfg) -> None:
    onsets, during = contacts(paper_run[1]["smdo"], cfg)
    events = score(paper_run, "smdo", "collision_events")
    assert events >= 1, (
        f"no collision without APF: d_min = {score(paper_run, 'smdo', 'min_distance'):.3f} m "
        f"> 2 r_c = {2 * cfg.collision_radius} m (the offsets must make the fleet collide)")
    lo, hi = COLLISION_WINDOW
    assert onsets.size == events
    assert np.all((during >= lo) & (during <= hi)), (
        f"contacts from {during.min()} s to {during.max()} s, outside {COLLISION_WINDOW}")


# ----------------------------------------------------------------------------- formation error


def test_smdo_formation_error_settles_into_band(paper_run) -> None:
    settle = score(paper_run, "smdo_apf", "settling_time")
    final = score(paper_run, "smdo_apf", "final_formation_error")
    assert settle <= 15.0  # measured 9.63 s
    assert final <= 0.6  # measured 0.485 m
    # the settling time is the last exit from the band, recomputed from the trace
    _, traces = paper_run
    fe = metrics.fleet_formation_error(traces["smdo_apf"]["e_p"])
    t = traces["smdo_apf"]["t"]
    assert np.all(fe[t >= settle] <= BAND) and fe[t < settle][-1] > BAND


def test_without_observer_formation_error_is_clearly_larger(paper_run) -> None:
    smdo = score(paper_run, "smdo_apf", "final_formation_error")
    none = score(paper_run, "apf", "final_formation_error")
    assert none / smdo >= 3.0  # measured 5.72
    assert none > BAND and np.isinf(score(paper_run, "apf", "settling_time"))


# ----------------------------------------------------------------------------- the SMDO's e_o


@pytest.fixture(scope="module")
def smdo_loop(cfg):
    rec = Recorder(FormationController(cfg, "smdo_apf"))
    series = rollout(cfg, rec, 1, seed=0)
    return rec, series


def reaching_bound(p, omega_sup: float, e0: float, e1: float) -> float:
    """Continuous-time time for |e_o| to fall from e0 to e1 when
    d|e|/dt <= -(lambda1 |e| + lambda2 |e|^{m/n} + K - sup|omega|)."""
    e = np.linspace(e1, e0, 20001)
    lam1, lam2, k = (float(np.max(x)) for x in (p.lambda1, p.lambda2, p.K))
    rate = lam1 * e + lam2 * e ** (p.m / p.n) + k - omega_sup
    f = 1.0 / rate
    return float(np.sum((f[1:] + f[:-1]) / 2 * np.diff(e)))


def test_smdo_e_o_stays_in_quasi_sliding_band_in_loop(smdo_loop, cfg) -> None:
    rec, series = smdo_loop
    p = rec.inner.observer
    e_o = np.abs(np.stack(rec.e_o))
    band = cfg.dt * (float(np.max(p.K)) + np.abs(series["omega"]).max())
    assert 0.0203 < band < 0.0205
    assert e_o.max() <= E_O_THRESHOLD
    assert e_o.max() <= band * 1.001  # measured 0.02024 <= 0.02040


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_smdo_e_o_reaches_threshold_in_finite_time(smdo_loop, cfg, sign) -> None:
    """The SMDO restarted with e_o(0) = +-1 m/s on every channel, fed the recorded closed-loop
    (velocity, applied control), reaches |e_o| <= 0.03 m/s and stays there; measured 0.46 s
    (+) and 0.77 s (-), against the continuous reaching bound 0.92 s."""
    rec, series = smdo_loop
    p = rec.inner.observer
    v, u, t = np.stack(rec.v), np.stack(rec.u), series["t"]
    state = p.init(v[0])
    e0 = np.full_like(state.z, sign * E_O_START)
    state = dataclasses.replace(state, z=state.z + e0, e_o=e0, v_s=p.switching(e0))
    worst = [float(np.abs(state.e_o).max())]
    for k in range(1, len(t)):
        state, _, _ = p.step(state, v[k], u[k], cfg.dt)
        worst.append(float(np.abs(state.e_o).max()))
    worst = np.array(worst)
    outside = np.flatnonzero(worst > E_O_THRESHOLD)
    reach = t[outside[-1] + 1]
    bound = reaching_bound(p, np.abs(series["omega"]).max(), E_O_START, E_O_THRESHOLD)
    assert 0.88 < bound < 0.96
    assert 0.1 < reach <= bound + 2 * cfg.dt
    assert np.all(worst[t >= reach] <= E_O_THRESHOLD)


# ----------------------------------------------------------------------------- 2-D end to end


def _eval_script():
    spec = importlib.util.spec_from_file_location("eval_baseline",
                                                  ROOT / "scripts" / "eval_baseline.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_paper_2d_runs_end_to_end(tmp_path, capsys) -> None:
    script = _eval_script()
    out = tmp_path / "paper_2d"
    assert script.main(["--config", "paper_2d", "--out", str(out), "--episodes", "3"]) == 0
    printed = capsys.readouterr().out

    data = json.loads((out / "results.json").read_text())
    variants = list(script.DEFAULT_VARIANTS)
    assert list(data["results"]) == variants
    assert data["meta"]["config"]["dim"] == 2
    for v in variants:
        fe = data["results"][v]["final_formation_error"]
        assert len(fe["values"]) == 3 and np.isfinite(fe["mean"]) and np.isfinite(fe["std"])
    assert "estimation_rms" in data["results"]["smdo_apf"]
    assert "estimation_rms" not in data["results"]["apf"]

    rows = (out / "results.csv").read_text().strip().splitlines()
    assert rows[0].startswith("variant,") and [r.split(",")[0] for r in rows[1:]] == variants

    pngs = sorted(out.glob("*.png"))
    assert {p.name for p in pngs} >= {"trajectories.png", "distances.png", "errors.png"}
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000

    lines = printed.splitlines()
    # each variant's row of means, then the row of its standard deviations (±)
    table = {line.split()[0]: lines[i + 1] for i, line in enumerate(lines)
             if line.split() and line.split()[0] in variants}
    assert set(table) == set(variants)
    assert all(spread.startswith(" ") and "±" in spread for spread in table.values())
    assert "3 episodes (mean ± std)" in printed
