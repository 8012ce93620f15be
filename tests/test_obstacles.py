"""Obstacles: signed distances and normals against closed forms (sphere, infinite and capped
cylinder, circle), contacts and events counted apart from the vehicle ones, the observation's
obstacle fields (size 0 when off, the nearest M when on), the backends, deterministic random
placement with its clearance, bad input, the APF's obstacle term, the safety filter's obstacle
constraints, the scores, and off (or out of reach) = bit for bit unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uuv_marl import load_config, metrics
from uuv_marl.baselines import safety
from uuv_marl.baselines.controllers import controller_params
from uuv_marl.baselines.evaluation import EvalSettings, evaluate
from uuv_marl.baselines.law import APF, obstacle_avoidance
from uuv_marl.config import PATH_SAMPLES, ConfigError
from uuv_marl.core import Sim, backend, initial_keys, namespace
from uuv_marl.core.leaders import leader_state
from uuv_marl.core.obstacles import nearest_point, surface
from uuv_marl.core.sim import INFO_KEYS, OBSTACLE_INFO_KEYS
from uuv_marl.obs import ObsLayout

XP = namespace("numpy")
SPHERE = {"kind": "sphere", "center": [3.0, 1.0, -2.0], "radius": 1.5}
CAPPED = {"kind": "cylinder", "center": [0.0, 0.0, 0.0], "radius": 1.0, "height": 2.0}
PILLAR = {"kind": "cylinder", "center": [2.0, -1.0, 5.0], "radius": 0.5}
RANDOM = {"count": 5, "radius": [0.3, 0.9], "region": [[5.0, 25.0], [-3.0, 3.0], [-2.0, 2.0]],
          "clearance": 0.4}


def _geometry(fixed, dim=3):
    name = "paper_3d" if dim == 3 else "paper_2d"
    sim = Sim(load_config(name, max_cycles=50, obstacles={"fixed": fixed}))
    st = sim.init(np.zeros(1, dtype=np.int64))
    return sim, st.obst[0], st.obst[1]


def _points(rng, k, s=3, scale=4.0):
    return rng.uniform(-scale, scale, (k, s, 1))


def test_sphere_and_circle_distances_are_the_closed_form():
    rng = np.random.default_rng(0)
    for dim, spec in ((3, SPHERE), (2, {"kind": "circle", "center": [1.0, -2.0],
                                        "radius": 0.7})):
        sim, c, r = _geometry([spec], dim)
        p = _points(rng, 200, dim)
        sd, n = surface(XP, p, c, r, sim.obstacles.geo)
        rho = np.linalg.norm(p[:, :, 0] - np.asarray(spec["center"]), axis=1)
        np.testing.assert_allclose(sd[:, 0, 0], rho - spec["radius"], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(n[:, 0, :, 0], (p[:, :, 0] - np.asarray(spec["center"]))
                                   / rho[:, None], rtol=1e-12)
        q = nearest_point(p, sd, n)[:, 0]  # on the surface
        np.testing.assert_allclose(np.linalg.norm(q[:, :, 0] - np.asarray(spec["center"]),
                                                  axis=1), spec["radius"], rtol=1e-12)


def test_infinite_cylinder_ignores_z():
    sim, c, r = _geometry([PILLAR])
    p = _points(np.random.default_rng(1), 200, scale=20.0)
    sd, n = surface(XP, p, c, r, sim.obstacles.geo)
    rho = np.hypot(p[:, 0, 0] - 2.0, p[:, 1, 0] + 1.0)
    np.testing.assert_allclose(sd[:, 0, 0], rho - 0.5, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(n[:, 0, 2, 0], 0.0)  # horizontal normals
    np.testing.assert_allclose(np.linalg.norm(n[:, 0, :, 0], axis=1), 1.0, rtol=1e-13)


@pytest.mark.parametrize("point,expect,normal", [
    ((3.0, 0.0, 0.5), 2.0, (1, 0, 0)),  # beside the side
    ((0.3, 0.2, 4.0), 3.0, (0, 0, 1)),  # above the top cap
    ((0.0, 0.5, -1.8), 0.8, (0, 0, -1)),  # below the bottom cap
    ((4.0, 0.0, 5.0), 5.0, (0.6, 0, 0.8)),  # nearest the rim: sqrt(3^2 + 4^2)
    ((0.5, 0.0, 0.2), -0.5, (1, 0, 0)),  # inside, nearer the side (0.5) than a cap (0.8)
    ((0.1, 0.0, 0.9), -0.1, (0, 0, 1)),  # inside, nearer the top cap
    ((0.0, 0.0, 0.0), -1.0, (1, 0, 0)),  # on the axis: the side is nearest, normal +x
])
def test_capped_cylinder_is_the_exact_signed_distance(point, expect, normal):
    sim, c, r = _geometry([CAPPED])
    p = np.asarray(point, dtype=np.float64)[None, :, None]
    sd, n = surface(XP, p, c, r, sim.obstacles.geo)
    assert sd[0, 0, 0] == pytest.approx(expect, abs=1e-12)
    np.testing.assert_allclose(n[0, 0, :, 0], normal, atol=1e-12)
    q = nearest_point(p, sd, n)[0, 0, :, 0]  # a point of the solid's surface
    sd_q, _ = surface(XP, q[None, :, None], c, r, sim.obstacles.geo)
    assert abs(sd_q[0, 0, 0]) < 1e-12


def _crossing(obstacles, steps=300, extra=None):
    """Vehicle 0 crossing x at 1 m/s through obstacles, the others parked far away; no
    disturbance, τ = 0: positions are x0 + t exactly."""
    pos = [[-3.0, 0.0, 0.0, 0.0, 0.0], [0.0, 50.0, 0.0, 0.0, 0.0], [0.0, -50.0, 0.0, 0.0, 0.0],
           [50.0, 0.0, 0.0, 0.0, 0.0]]
    vel = [[1.0, 0.0, 0.0, 0.0, 0.0]] + [[0.0] * 5] * 3
    cfg = load_config("paper_3d", max_cycles=steps + 10, disturbance=[{"kind": "none"}],
                      initial={"positions": pos, "velocities": vel},
                      obstacles={"fixed": obstacles, **(extra or {})})
    sim = Sim(cfg)
    st = sim.init(np.zeros(1, dtype=np.int64))
    rows = [sim.reward_terms(st, sim.derive(st))]
    for _ in range(steps):
        st, der = sim.step_derive(st, np.zeros((4, 5, 1)))
        rows.append(sim.reward_terms(st, der))
    return sim, rows


def test_contacts_and_events_are_counted_apart_from_vehicle_ones():
    r_c = 0.3  # paper_3d's collision radius
    r1, r2 = 0.505, 0.405  # no contact boundary on a sample: x = -3 + 0.01 k
    spheres = [{"kind": "sphere", "center": [0.0, 0.0, 0.0], "radius": r1},
               {"kind": "sphere", "center": [1.2, 0.0, 0.0], "radius": r2}]
    sim, rows = _crossing(spheres, steps=520)  # x from -3 to 2.2 m
    assert sim.info_keys == INFO_KEYS + OBSTACLE_INFO_KEYS
    x = -3.0 + 0.01 * np.arange(len(rows))
    contact = np.array([r["obstacle_contact"][0, 0] for r in rows])
    expect = ((np.abs(x) <= r1 + r_c).astype(float)
              + (np.abs(x - 1.2) <= r2 + r_c).astype(float))
    assert contact.max() == 2  # both at once on [0.495, 0.805]
    np.testing.assert_array_equal(contact, expect)
    events = [r["obstacle_events"][0, 0] for r in rows]
    assert sum(events) == 2  # one rising edge per sphere
    assert np.nonzero(events)[0].tolist() == [220, 350]  # x = -0.8 and x = 0.5
    assert all(r["obstacle_events"][1, 0] == r["obstacle_events"][0, 0] for r in rows)
    assert all(r["collisions"].sum() == 0 and r["collision_events"].sum() == 0 for r in rows)
    mind = np.array([r["min_obstacle_distance"][0, 0] for r in rows])
    np.testing.assert_allclose(mind, np.minimum(np.abs(x) - r1, np.abs(x - 1.2) - r2),
                               atol=1e-9)
    reward = np.array([r["reward_obstacle"][0, 0] for r in rows])
    np.testing.assert_array_equal(reward, -sim.cfg.reward.collision * contact)


def test_terminate_on_collision_includes_obstacles():
    cfg = load_config("paper_3d", max_cycles=100, terminate_on_collision=True,
                      obstacles={"fixed": [{"kind": "sphere", "center": [-10.0, 10.0, 0.0],
                                            "radius": 0.1}]})
    sim = Sim(cfg)
    st = sim.init(np.zeros(1, dtype=np.int64))  # vehicle 0 starts inside it
    assert bool(sim.terminated(st)[0])


def test_off_is_the_default_and_the_layout_is_unchanged():
    for name in ("paper_3d", "paper_2d", "formation_3d", "challenge_current", "comm_delay"):
        cfg = load_config(name)
        assert not cfg.obstacles.enabled
        sim = Sim(cfg)
        st = sim.init(np.zeros(1, dtype=np.int64))
        assert sim.obstacles is None and st.obst is None
        assert sim.derive(st).obst_distance is None
        assert OBSTACLE_INFO_KEYS[0] not in sim.info_keys
        layout = ObsLayout.of(cfg)
        assert layout.obstacles == 0
        assert layout.size == ObsLayout(cfg.n_dof, cfg.n_spatial, layout.n_slots,
                                        layout.rel_velocity, layout.message_age).size
        parts = layout.split(np.zeros((2, layout.size)))
        assert parts.obstacle_flag.shape == (2, 0)
        assert parts.obstacle_normal.shape == (2, 0, cfg.n_spatial)
    assert ObsLayout.of(load_config("paper_3d")).size == 71  # the shipped models' input


def test_observation_holds_the_nearest_obstacles():
    fixed = [SPHERE, CAPPED, PILLAR, {"kind": "sphere", "center": [-9.0, 9.5, 0.2],
                                      "radius": 0.5}]
    cfg = load_config("paper_3d", max_cycles=60,
                      obstacles={"fixed": fixed, "nearest": 2, "sensing_radius": 6.0})
    sim = Sim(cfg)
    st = sim.init(initial_keys(np.random.SeedSequence(2).spawn(3)))
    rng = np.random.default_rng(0)
    for _ in range(40):
        st, der = sim.step_derive(st, rng.uniform(-20, 20, (4, 5, 3)))
    parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))  # (B, N, ...)
    assert sim.layout.size == 71 + 2 * (2 + 3)
    sd, n = der.obst_distance, der.obst_normal  # (N, O, B), (N, O, S, B)
    for b in range(3):
        for i in range(4):
            order = np.argsort(sd[i, :, b], kind="stable")[:2]
            near = sd[i, order, b] <= 6.0
            np.testing.assert_array_equal(parts.obstacle_flag[b, i], near)
            np.testing.assert_allclose(parts.obstacle_distance[b, i],
                                       np.where(near, sd[i, order, b], 0.0), rtol=1e-15)
            np.testing.assert_allclose(parts.obstacle_normal[b, i],
                                       n[i, order, :, b] * near[:, None], rtol=1e-15)
    obs = np.moveaxis(sim.observe(st, der), -1, 0)
    assert (obs >= sim.obs_low).all() and (obs <= sim.obs_high).all()
    assert parts.obstacle_flag.sum() > 0  # something was in range


def test_far_obstacles_leave_everything_bit_for_bit():
    """Obstacles that no vehicle ever comes near: the observation without its obstacle
    columns, the rewards and the states of the paper's APF law, with and without the safety
    filter, equal the run without obstacles."""
    far = {"fixed": [{"kind": "sphere", "center": [500.0, 500.0, 0.0], "radius": 1.0}],
           "random": {"count": 2, "radius": [1.0, 2.0],
                      "region": [[-900.0, -800.0], [800.0, 900.0], [0.0, 1.0]]}}
    base = load_config("paper_3d", max_cycles=700, observation={"relative_velocity": True})
    runs = []
    for cfg in (load_config(base, obstacles=far), base):
        variants = ["smdo_apf", "smdo_apf+cbf"]
        scores, traces = evaluate(cfg, variants, EvalSettings(episodes=2, seed=3))
        runs.append((scores, traces))
    (s_on, t_on), (s_off, t_off) = runs
    for v in ("smdo_apf", "smdo_apf+cbf"):
        for key in ("p", "tau", "e_p"):
            np.testing.assert_array_equal(t_on[v][key], t_off[v][key])
        assert s_on[v]["obstacle_events"].sum() == 0
        assert "obstacle_events" not in s_off[v]
    sim_on, sim_off = Sim(load_config(base, obstacles=far)), Sim(base)
    st_on = sim_on.init(initial_keys(np.random.SeedSequence(9).spawn(2)))
    st_off = sim_off.init(initial_keys(np.random.SeedSequence(9).spawn(2)))
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, (4, 5, 2))
        o_on, o_off = sim_on.env_step(st_on, a), sim_off.env_step(st_off, a)
        st_on, st_off = o_on.state, o_off.state
        np.testing.assert_array_equal(
            sim_on.layout.as_default(np.moveaxis(o_on.obs, -1, 0)),
            sim_off.layout.as_default(np.moveaxis(o_off.obs, -1, 0)))
        np.testing.assert_array_equal(o_on.reward, o_off.reward)


def test_random_placement_is_deterministic_per_seed_and_keeps_its_clearance():
    cfg = load_config("paper_3d", max_cycles=1000, leader={"kind": "line", "start": [0, 0, 0],
                                                          "velocity": [1.0, 0.0, 0.0]},
                      obstacles={"random": RANDOM})
    sim = Sim(cfg)
    seeds = np.random.SeedSequence(5).spawn(40)
    a = sim.init(initial_keys(seeds))
    b = sim.init(initial_keys(seeds))
    single = sim.init(initial_keys(seeds[7:8]))
    for x, y in zip(a.obst, b.obst, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.obst[0][..., 7], single.obst[0][..., 0])
    c, r = a.obst[0], a.obst[1]  # (O, S, B), (O, B)
    assert len({tuple(np.round(c[0, :, k], 9)) for k in range(40)}) == 40  # per copy
    assert (c >= np.array([5.0, -3.0, -2.0])[None, :, None]).all()
    assert (c <= np.array([25.0, 3.0, 2.0])[None, :, None]).all()
    assert ((r >= 0.3) & (r <= 0.9)).all()
    nxt = sim.reset(a, np.ones(40, dtype=bool))
    assert not np.array_equal(nxt.obst[0], a.obst[0])  # redrawn every episode
    # the clearance: every surface at least 0.4 m from the leader's path and the start slots
    t = np.linspace(0.0, cfg.max_cycles * cfg.dt, 4 * PATH_SAMPLES)
    path = np.asarray(leader_state(cfg.leader, XP.asarray(t), 3, XP)[0])[:3].T
    pts = np.concatenate([path, np.asarray(cfg.initial.positions)[:, :3]])
    d = np.linalg.norm(pts[:, None, :, None] - c[None], axis=2) - r[None]
    assert d.min() >= 0.4 - 1e-9
    # the other streams are unchanged: the same start and disturbance without obstacles
    plain = Sim(load_config(cfg, obstacles={"random": {"count": 0}}))
    p0 = plain.init(initial_keys(seeds))
    np.testing.assert_array_equal(p0.p, a.p)


def test_unsatisfiable_clearance_names_the_field():
    cfg = load_config("paper_3d", max_cycles=100, obstacles={"random": {
        "count": 2, "radius": [1.0, 1.0], "region": [[-10.0, -10.0], [10.0, 10.0], [0.0, 0.0]],
        "clearance": 0.5}})  # the region is vehicle 0's start
    with pytest.raises(ConfigError) as err:
        Sim(cfg).init(np.zeros(1, dtype=np.int64))
    assert err.value.field == "obstacles.random.clearance"


@pytest.mark.parametrize("obstacles,field", [
    ({"fixed": [{"kind": "circle", "center": [0, 0, 0]}]}, "obstacles.fixed[0].kind"),
    ({"fixed": [{"kind": "sphere", "center": [0, 0]}]}, "obstacles.fixed[0].center"),
    ({"fixed": [{"kind": "sphere", "radius": 0.0}]}, "obstacles.fixed[0].radius"),
    ({"fixed": [{"kind": "sphere", "height": 2.0}]}, "obstacles.fixed[0].height"),
    ({"fixed": [{"kind": "cylinder", "height": -1.0}]}, "obstacles.fixed[0].height"),
    ({"fixed": [{"kind": "sphere", "centre": [0, 0, 0]}]}, "obstacles.fixed[0].centre"),
    ({"random": {"count": -1}}, "obstacles.random.count"),
    ({"random": {"count": 2, "region": [[0, 1], [0, 1]]}}, "obstacles.random.region"),
    ({"random": {"count": 2, "region": [[1, 0], [0, 1], [0, 1]]}}, "obstacles.random.region"),
    ({"random": {"count": 2, "radius": [1.0, 0.5], "region": [[0, 1]] * 3}},
     "obstacles.random.radius"),
    ({"random": {"count": 2, "kind": "circle", "region": [[0, 1]] * 3}},
     "obstacles.random.kind"),
    ({"random": {"count": 1, "region": [[0, 1]] * 3, "clearance": -1.0}},
     "obstacles.random.clearance"),
    ({"fixed": [SPHERE], "nearest": 2}, "obstacles.nearest"),
    ({"fixed": [SPHERE], "sensing_radius": 0.0}, "obstacles.sensing_radius"),
    ({"walls": []}, "obstacles.walls"),
])
def test_bad_input_names_the_field_value_and_allowed(obstacles, field):
    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", obstacles=obstacles)
    assert err.value.field == field
    assert field in str(err.value) and "allowed" in str(err.value)


def test_apf_obstacle_radius_is_checked():
    obst = {"fixed": [SPHERE]}
    for r_o, allowed in ((0.2, "r_c"), (5.0, "sensing range")):
        cfg = load_config("paper_3d", obstacles=obst,
                          controller={"apf": {"obstacle_radius": r_o}})
        with pytest.raises(ConfigError) as err:
            controller_params(cfg, "smdo_apf")
        assert err.value.field == "controller.apf.obstacle_radius"
        assert allowed in err.value.allowed
    cfg = load_config("paper_3d", obstacles=obst)
    assert controller_params(cfg, "smdo_apf").obstacle_radius == pytest.approx(0.5)
    assert controller_params(load_config("paper_3d"), "smdo_apf").obstacle_radius == 0.0


def _parts(distance, normal, flag=None, velocity=(0.0, 0.0, 0.0)):
    """ObsParts of one vehicle with M obstacle slots (distance (M,), normal (M, 3))."""
    layout = ObsLayout(5, 3, 3, rel_velocity=True, obstacles=len(distance))
    obs = np.zeros((1, 1, layout.size))
    parts = layout.split(obs)
    parts.obstacle_distance[...] = distance
    parts.obstacle_normal[...] = normal
    parts.obstacle_flag[...] = 1.0 if flag is None else flag
    parts.own_velocity[..., :3] = velocity
    return parts


def test_apf_obstacle_term_pushes_away_inside_r_o_only():
    apf, r_c, r_o = APF(), 0.3, 0.5
    n = np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    for d in (0.1, 0.31, 0.4, 0.49):
        f = obstacle_avoidance(_parts([d, 0.6, 2.0], n), apf, r_c, r_o, 5)[0, 0]
        mag = apf.beta * apf.beta_bar / max(d, r_c) ** 2  # Eq. (10): -β ζ, ζ = -β̄/d²
        np.testing.assert_allclose(f[:3], mag * n[0], rtol=1e-12)  # along the outward normal
        np.testing.assert_array_equal(f[3:], 0.0)
    far = obstacle_avoidance(_parts([0.5, 0.51, 3.0], n), apf, r_c, r_o, 5)
    np.testing.assert_array_equal(far, 0.0)
    unseen = obstacle_avoidance(_parts([0.4, 0.4, 0.4], n, flag=0.0), apf, r_c, r_o, 5)
    np.testing.assert_array_equal(unseen, 0.0)


def test_filter_obstacle_constraint_brakes_before_the_surface():
    params = safety.SafetyParams()
    tau_max = (60.0,) * 5
    n = np.array([[-1.0, 0.0, 0.0]])  # the vehicle is on the -x side, heading +x at 2 m/s
    parts = _parts([0.6], n, velocity=(2.0, 0.0, 0.0))
    out = safety.apply(params, parts, np.array([[[60.0, 0, 0, 0, 0]]]), np.zeros((1, 1, 5)),
                       0.3, tau_max, 3)
    normals, bounds = safety.obstacle_constraints(params, parts, np.zeros((1, 1, 5)), 0.3,
                                                  tau_max, 3)
    a, ds, ddot = 0.5 * 60.0, 0.3 + params.buffer, -2.0
    root = math.sqrt(2 * a * (0.6 - ds))
    expect = -params.gamma * (root + ddot) - a * ddot / root + params.margin
    assert bounds[0, 0, 0] == pytest.approx(expect, rel=1e-12)
    assert float(np.sum(normals[0, 0, 0] * out.tau[0, 0, :3])) >= expect - 1e-3
    assert out.tau[0, 0, 0] < 0  # it brakes instead of pushing on
    unseen = _parts([0.6], n, flag=0.0, velocity=(2.0, 0.0, 0.0))
    free = safety.apply(params, unseen, np.array([[[60.0, 0, 0, 0, 0]]]),
                        np.zeros((1, 1, 5)), 0.3, tau_max, 3)
    assert free.tau[0, 0, 0] == 60.0 and not free.changed.any()


def test_filter_obstacle_braking_uses_each_vehicles_own_limit():
    """A heterogeneous fleet: each vehicle's obstacle half-space brakes at its own limit."""
    params = safety.SafetyParams()
    layout = ObsLayout(5, 3, 3, rel_velocity=True, obstacles=1)
    parts = layout.split(np.zeros((1, 2, layout.size)))
    parts.obstacle_distance[...] = 0.6
    parts.obstacle_normal[..., 0] = -1.0
    parts.obstacle_flag[...] = 1.0
    parts.own_velocity[..., 0] = 2.0
    rows = ((60.0,) * 5, (6.0,) * 5)
    _, both = safety.obstacle_constraints(params, parts, np.zeros((1, 2, 5)), 0.3, rows, 3)
    for i, row in enumerate(rows):
        _, alone = safety.obstacle_constraints(params, parts, np.zeros((1, 2, 5)), 0.3, row, 3)
        assert both[0, i, 0] == alone[0, i, 0]
    assert both[0, 0, 0] != both[0, 1, 0]


def test_filter_keeps_the_fleet_out_of_obstacles_on_its_way():
    """Spheres on two followers' straight paths: the law without the APF drives into them,
    behind the safety filter nobody touches one."""
    cfg = load_config("obstacle_field", max_cycles=1500, observation={"relative_velocity": True},
                      obstacles={"random": {"count": 0}, "nearest": None, "fixed": [
                          {"kind": "sphere", "center": [9.0, 0.6, 0.0], "radius": 0.5},
                          {"kind": "sphere", "center": [12.0, -0.6, 0.0], "radius": 0.5}]})
    scores, _ = evaluate(cfg, ["smdo", "smdo+cbf"], EvalSettings(episodes=1))
    assert scores["smdo"]["obstacle_events"][0] >= 1
    assert scores["smdo+cbf"]["obstacle_events"][0] == 0
    assert scores["smdo+cbf"]["min_obstacle_distance"][0] > cfg.collision_radius


def test_scores_count_obstacle_events_as_rising_edges():
    sd = np.full((6, 2, 1, 2), 5.0)
    sd[1:3, 0, 0, 0] = 0.1  # one contact of two samples
    sd[4, 0, 0, 0] = 0.3  # on the boundary: contact (<= r_c)
    sd[0, 1, 0, 1] = -0.2  # in contact at sample 0: one event
    np.testing.assert_array_equal(metrics.obstacle_events(sd, 0.3), [2, 1])
    e_p = np.zeros((6, 2, 1, 3))
    out = metrics.summarize({"e_p": e_p, "obstacle_distance": sd}, 0.1, r_c=0.3)
    np.testing.assert_array_equal(out["obstacle_events"], [2, 1])
    np.testing.assert_allclose(out["min_obstacle_distance"], [0.1, -0.2])
    fig = metrics.obstacle_summary(out["obstacle_events"], out["min_obstacle_distance"])
    assert fig["obstacle_safety_rate"] == 0.0 and fig["obstacle_events_per_1000"] == 1500.0
    with pytest.raises(ConfigError):
        metrics.summarize({"e_p": e_p, "obstacle_distance": sd[:, :1]}, 0.1)


def test_sim_with_obstacles_pickles():
    import pickle
    cfg = load_config("obstacle_field", max_cycles=50)
    sim = pickle.loads(pickle.dumps(Sim(cfg)))
    keys = initial_keys(np.random.SeedSequence(1).spawn(2))
    np.testing.assert_array_equal(sim.init(keys).obst[0], Sim(cfg).init(keys).obst[0])


@pytest.mark.parametrize("name", ["jax", "torch"])
def test_backends_equal_numpy(name):
    pytest.importorskip(name)
    cfg = load_config("paper_3d", max_cycles=60, terminate_on_collision=True,
                      initial={"noise": 1.0}, observation={"relative_velocity": True},
                      sensing={"position": {"noise": 0.05}},
                      obstacles={"fixed": [SPHERE, CAPPED, PILLAR, {  # beside vehicle 3's start
                          "kind": "sphere", "center": [-3.8, -5.0, 0.0], "radius": 0.8}],
                                 "nearest": 4,
                                 "random": dict(RANDOM, count=3, clearance=None,
                                                region=[[-12.0, 2.0], [-12.0, 12.0],
                                                        [-12.0, 2.0]]),
                                 "sensing_radius": 3.0})
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (150, 4, 5, 4))

    def run(xp):
        with backend.x64(xp):
            sim = Sim(cfg, xp, xp.float64)
            step = sim.env_step
            if backend.is_jax(xp):
                import jax
                step = jax.jit(step)
            st = sim.init(initial_keys(np.random.SeedSequence(3).spawn(4)))
            rows = []
            for a in actions:
                out = step(st, xp.asarray(a, dtype=sim.dtype))
                st = out.state
                rows.append([backend.to_numpy(x).astype(np.float64) for x in
                             (out.obs, out.reward, out.infos["min_obstacle_distance"],
                              out.infos["obstacle_events"], st.obst[0], out.done)])
            return rows

    ref, got = run(namespace("numpy")), run(namespace(name))
    assert sum(r[3].sum() for r in ref) > 0  # contacts happened
    assert sum(r[5].sum() for r in ref) >= 4  # and ended episodes (autoresets)
    for g, r in zip(got, ref, strict=True):
        for x, y in zip(g, r, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_streamed_scores_equal_the_recorded_ones():
    from uuv_marl.baselines.evaluation import evaluate_streamed
    from uuv_marl.tasks import make_task

    task = make_task("ObstacleField", episodes=6, horizon=1500)
    cfg = task.scenario()
    streamed, _ = evaluate_streamed(cfg, ["smdo"], task.settings, traces=False)
    recorded, _ = evaluate(cfg, ["smdo"], task.settings)
    np.testing.assert_array_equal(streamed["smdo"]["obstacle_events"],
                                  recorded["smdo"]["obstacle_events"])
    np.testing.assert_allclose(streamed["smdo"]["min_obstacle_distance"],
                               recorded["smdo"]["min_obstacle_distance"], rtol=1e-12)
    assert recorded["smdo"]["obstacle_events"].sum() > 0
