"""Safe residual RL (issue 11): the relative-velocity observation and the safety filter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.fleet import Fleet


def crowded(**over):
    """Four vehicles started close together: pairs within r_s from the first steps."""
    return load_config("formation_2d", initial={"positions": "random", "spread": 1.2,
                                                "min_separation": 0.7},
                       formation={"offsets": "ring", "scale": 0.5}, **over)


def test_relative_velocity_slots_match_the_state():
    cfg = crowded(observation={"relative_velocity": True})
    fleet = Fleet(cfg, 3)
    fleet.reset(seed=1)
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(30):
        fleet.step(rng.uniform(-0.05, 0.05, (3, cfg.n_vehicles, cfg.n_dof)))
        parts = fleet.sim.layout.split(fleet.observe(np.float64))
        j = fleet.slot_indices()  # (N, K): slot k of vehicle i holds vehicle j
        v = fleet.v[..., : cfg.n_spatial]
        want = v[:, :, None, :] - v[:, j, :]
        near = parts.near[..., None] > 0.5
        np.testing.assert_allclose(parts.rel_velocity, np.where(near, want, 0.0), atol=1e-12)
        seen += int(near.sum())
    assert seen > 0  # some pairs were within r_s


def test_relative_velocity_is_off_by_default():
    base = Fleet(load_config("paper_3d"), 1)
    assert base.sim.layout.size == 71  # the layout the trained models read
    on = Fleet(load_config("paper_3d", observation={"relative_velocity": True}), 1)
    assert on.sim.layout.size == 71 + 3 * 3  # K = 3 slots × S = 3


# ------------------------------------------------------------------ the filter
def _parts(dp, dv, s=2):
    """ObsParts of one vehicle (B = N = 1) with the given neighbour slots (K, S)."""
    from uuv_marl.obs import ObsLayout

    k = len(dp)
    layout = ObsLayout(3, s, k, rel_velocity=True)
    obs = np.zeros((1, 1, layout.size))
    parts = layout.split(obs)
    parts.near[...] = 1.0
    parts.rel_position[...] = np.asarray(dp, dtype=float)
    parts.rel_velocity[...] = np.asarray(dv, dtype=float)
    return parts


def test_filter_solves_the_qp():
    """Against scipy's SLSQP on random feasible problems: same minimizer (the QP is strictly
    convex), every constraint and the box satisfied."""
    from scipy.optimize import minimize

    from uuv_marl.baselines.safety import SafetyParams, apply, constraints

    rng = np.random.default_rng(0)
    params = SafetyParams(iterations=200, margin=0.0)
    tau_max = (4.0, 4.0, 1.0)
    checked = 0
    for _ in range(40):
        dp = rng.uniform(-0.8, 0.8, (2, 2))
        dp *= np.maximum(0.7 / np.linalg.norm(dp, axis=1, keepdims=True), 1.0)  # beyond D_s
        dv = rng.uniform(-0.5, 0.5, (2, 2))
        parts = _parts(dp, dv)
        tau = rng.uniform(-6, 6, (1, 1, 3))
        est = np.zeros((1, 1, 3))
        out = apply(params, parts, tau, est, 0.3, tau_max, 2)
        n, b = constraints(params, parts, est, 0.3, tau_max, 2)
        n, b = n[0, 0], b[0, 0]
        ref = np.clip(tau[0, 0, :2], -4, 4)
        target = tau[0, 0, :2]
        cons = [{"type": "ineq", "fun": lambda u, nk=n[k], bk=b[k]: nk @ u - bk}
                for k in range(2)]
        sol = minimize(lambda u, t=target: np.sum((u - t) ** 2), ref, method="SLSQP",
                       bounds=[(-4, 4)] * 2, constraints=cons, options={"ftol": 1e-12})
        if not sol.success or out.infeasible[0, 0]:
            continue
        u = out.tau[0, 0]
        assert np.all(np.abs(u[:2]) <= 4 + 1e-9) and abs(u[2]) <= 1.0
        assert np.all(n @ u[:2] >= b - 1e-6)
        np.testing.assert_allclose(u[:2], sol.x, atol=1e-4)
        checked += 1
    assert checked >= 20


def test_filter_leaves_a_safe_command_alone_and_brakes_when_infeasible():
    from uuv_marl.baselines.safety import SafetyParams, apply

    params = SafetyParams()
    far_apart = _parts([[0.78, 0.0]], [[0.5, 0.0]])  # separating: nothing to do
    tau = np.array([[[1.0, -2.0, 0.3]]])
    out = apply(params, far_apart, tau, np.zeros_like(tau), 0.3, (4.0, 4.0, 1.0), 2)
    np.testing.assert_array_equal(out.tau, tau)
    assert not out.changed.any() and not out.infeasible.any()
    # closing at 5 m/s from 0.7 m with 4 m/s^2: no admissible control keeps h >= 0
    closing = _parts([[0.7, 0.0]], [[-5.0, 0.0]])
    out = apply(params, closing, tau, np.zeros_like(tau), 0.3, (4.0, 4.0, 1.0), 2)
    assert out.infeasible.all()
    np.testing.assert_array_equal(out.tau[0, 0, :2], [4.0, 0.0])  # full braking along n


def test_filter_config_is_strict():
    from uuv_marl.baselines.controllers import controller_params
    from uuv_marl.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        controller_params(load_config("paper_3d", controller={"safety": {"gamma": -1.0}}),
                          "smdo_apf")
    assert err.value.field == "controller.safety.gamma"
    with pytest.raises(ConfigError) as err:
        controller_params(load_config("paper_3d"), "smdo+cbf")
    assert err.value.field == "observation.relative_velocity"
    with pytest.raises(ConfigError) as err:
        controller_params(load_config("paper_3d"), "smdo+qp")
    assert err.value.field == "variant"


def test_filter_replaces_the_apf_on_the_paper_run():
    """smdo (no APF) collides on the randomized paper run; smdo+cbf keeps every pair beyond
    D_s = 2 r_c + buffer, with the same final formation error as the paper's smdo_apf."""
    from uuv_marl.baselines.evaluation import EvalSettings, evaluate

    cfg = load_config("paper_3d", max_cycles=1500)
    scores, _ = evaluate(cfg, ["smdo", "smdo+cbf", "smdo_apf"],
                         EvalSettings(episodes=4, seed=0, after=1.0))
    assert scores["smdo"]["collision_events"].sum() > 0
    assert scores["smdo+cbf"]["collision_events"].sum() == 0
    assert scores["smdo+cbf"]["min_distance"].min() >= 2 * cfg.collision_radius + 0.05 - 1e-3
    rate = scores["smdo+cbf"]["filter_rate"]  # it acted, on a small share of vehicle-steps
    assert np.all((rate > 0) & (rate < 0.2)) and "filter_rate" not in scores["smdo"]
    np.testing.assert_allclose(scores["smdo+cbf"]["final_formation_error"],
                               scores["smdo_apf"]["final_formation_error"], rtol=0.05)


@pytest.mark.parametrize("backend", ["jax", "torch"])
def test_filter_runs_on_every_backend(backend):
    pytest.importorskip(backend)
    from uuv_marl.baselines.evaluation import EvalSettings, evaluate, evaluate_streamed

    cfg = load_config("paper_3d", max_cycles=300)
    settings = EvalSettings(episodes=2, seed=0, after=1.0, init_noise=2.0)
    ref, _ = evaluate(cfg, ["apf+cbf"], settings)  # no sign switching: smooth to compare
    got, _ = evaluate_streamed(cfg, ["apf+cbf"], settings, backend=backend, traces=False)
    for key in ("iae_formation", "min_distance", "control_effort"):
        np.testing.assert_allclose(got["apf+cbf"][key], ref["apf+cbf"][key], rtol=1e-9)


def test_learner_view_strips_the_relative_velocities_exactly():
    """A model trained on the default layout reads the same numbers from a fleet that
    observes relative velocities over a larger sensing radius for its filter."""
    plain = Fleet(crowded(), 2)
    rich = Fleet(crowded(observation={"relative_velocity": True, "sensing_radius": 2.0}), 2)
    for f in (plain, rich):
        f.reset(seed=4)
    rng = np.random.default_rng(1)
    farther = 0
    for _ in range(20):
        a = rng.uniform(-0.1, 0.1, (2, 4, 3))
        plain.step(a)
        rich.step(a)
        view = rich.sim.layout.as_default(rich.observe(np.float64), 0.8)
        np.testing.assert_array_equal(view, plain.observe(np.float64))
        farther += int(rich.sim.layout.split(rich.observe(np.float64)).near.sum()
                       - plain.sim.layout.split(plain.observe(np.float64)).near.sum())
    assert farther > 0  # the 2 m sensing radius saw vehicles the default 0.8 m did not



def test_the_braking_bound_and_the_range_it_needs_invert_each_other() -> None:
    from uuv_marl.baselines.filter_audit import braking, entry_speed, sensing_radius_for
    from uuv_marl.baselines.safety import SafetyParams

    cfg = load_config("challenge_current")
    params = SafetyParams(brake_fraction=1.0, buffer=0.05)
    a, d_s = braking(params, cfg)
    assert a == pytest.approx(2.0 * 4.0) and d_s == pytest.approx(2 * cfg.collision_radius + 0.05)
    assert entry_speed(params, cfg, 2.0) == pytest.approx(np.sqrt(2 * a * (2.0 - d_s)))
    assert sensing_radius_for(params, cfg, entry_speed(params, cfg, 2.0)) == pytest.approx(2.0)
    assert entry_speed(params, cfg, d_s / 2) == 0.0  # inside D_s nothing can stop


def test_the_audit_counts_the_evaluations_events_and_names_what_failed() -> None:
    """Saturation (tau_max 1.5 m/s^2) behind the filter collides in episodes 4 and 5 of its
    held-out set: the audit sees the same events as the evaluation, each with a pair that
    entered the 0.8 m range closing faster than it could stop and infeasible filter problems."""
    from uuv_marl.baselines.benchmark import variant_builder
    from uuv_marl.baselines.evaluation import score_policy
    from uuv_marl.baselines.filter_audit import audit
    from uuv_marl.baselines.safety import safety_params
    from uuv_marl.tasks import make_task

    task = make_task("Saturation", episodes=6, horizon=600)
    cfg, policy = variant_builder("smdo+cbf")(task.scenario())
    scores, _ = score_policy(cfg, policy, task.settings)
    cfg, policy = variant_builder("smdo+cbf")(task.scenario())
    report = audit(cfg, policy, task.settings, safety_params(cfg.controller.get("safety")),
                   batch=4)  # two batches
    per_episode = np.bincount([e["episode"] for e in report["events"]], minlength=6)
    assert per_episode.tolist() == np.asarray(scores["collision_events"]).tolist()
    assert sum(per_episode) >= 1
    for event in report["events"]:
        assert "entry" in event["violated"]
        assert event["closing_speed"] > report["entry_speed"]
    assert report["fastest_entry"] > report["entry_speed"]
    # the filter reports it itself: vehicle-steps outside the guarantee where events happen
    outside = np.asarray(scores["unstoppable_steps"])
    assert np.all(outside[per_episode > 0] > 0)
    assert report["r_sense_needed"] > report["r_sense"]


def test_the_audit_script_runs_a_task_on_its_own_held_out_episodes(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``--task`` audits the task's scenario on its held-out seeds (the seed set the
    leaderboard scores), ``--episodes`` replacing only the count; an unknown task is refused
    in one line naming it."""
    import json

    from script_helpers import load_script, one_line_error

    from uuv_marl.tasks import get_task

    main = load_script("filter_audit").main
    out = tmp_path / "audit.json"
    assert main(["--policy", "smdo+cbf", "--task", "Saturation-v0", "--episodes", "2",
                 "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    task = get_task("Saturation-v0")
    assert (report["seed"], report["episodes"]) == (task.settings.seed, 2)
    assert report["entry_speed"] < 1.10  # Saturation's tau_max 1.5: less braking than a_v 4
    capsys.readouterr()
    one_line_error(capsys, main, ["--policy", "smdo+cbf", "--task", "Nope-v0"], "Nope-v0")
