"""Communication: loss statistics against the chains' stationary values, exact delays, the
zero-order hold and its ages, range-limited links, λ2, the law on the current graph, the
bundled configs, determinism and bad input. (Backends against numpy: tests/test_backends.py,
scenario ``comm``.)"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from uuv_marl import load_config
from uuv_marl.baselines.law import Gains, centralized_consensus, consensus
from uuv_marl.config import ConfigError, to_dict
from uuv_marl.core import COMM_INFO_KEYS, INFO_KEYS, Sim, initial_keys
from uuv_marl.core.comm import Channel, algebraic_connectivity

OFF = {"loss": {"kind": "none"}, "delay": {"kind": "none"}, "range": None}


def _cfg(**comm):
    return load_config("paper_3d", max_cycles=400, communication=comm)


def _channel(spec, r=8, s=8, b=64):
    ch = _cfg(neighbours=spec).communication.neighbours
    return Channel(ch, np.ones((r, s)), 0, np, np.float64, None), \
        initial_keys(np.random.SeedSequence(11).spawn(b))


def _lost(spec, steps, r=8, s=8, b=64):
    """(T, R, S, B) bool: the messages lost at steps 1..T (no delay: not fresh = lost)."""
    chan, keys = _channel(spec, r, s, b)
    content = np.zeros((s, 1, b))
    dist = np.zeros((r, s, b))
    st = chan.start(np, keys, content, dist)
    out = np.empty((steps, r, s, b), dtype=bool)
    for m in range(1, steps + 1):
        st = chan.step(np, st, keys, np.full(b, m, dtype=np.int64), content, dist)
        out[m - 1] = ~st.fresh
    return out


def _ge_stationary(p_gb, p_bg, lg, lb):
    """Loss rate and mean loss-burst length of a Gilbert-Elliott chain in closed form: the
    rate Σ_s π_s l_s; the mean burst P(L) / P(L_t, R_{t+1}) (losses per run end)."""
    pi = np.array([p_bg, p_gb]) / (p_gb + p_bg)  # (good, bad)
    loss = np.array([lg, lb])
    trans = np.array([[1 - p_gb, p_gb], [p_bg, 1 - p_bg]])
    rate = float(pi @ loss)
    end = float(sum(pi[a] * loss[a] * trans[a, c] * (1 - loss[c])
                    for a in range(2) for c in range(2)))
    return rate, rate / end


def _runs(lost):
    """Per link: losses and loss-run ends (a loss followed by a delivery) over time."""
    ends = np.logical_and(lost[:-1], ~lost[1:]).sum(axis=0)
    return lost[:-1].sum(axis=0), ends


def test_bernoulli_loss_rate():
    p = 0.3
    lost = _lost({"loss": {"kind": "bernoulli", "rate": p}}, 400)
    n = lost.size  # independent trials
    tol = 5 * math.sqrt(p * (1 - p) / n)
    assert abs(lost.mean() - p) < tol
    # independent in time: P(loss | loss before) = p too
    cond = lost[1:][lost[:-1]].mean()
    assert abs(cond - p) < 5 * math.sqrt(p * (1 - p) / lost[:-1].sum())


@pytest.mark.parametrize("params", [
    dict(p_gb=0.05, p_bg=0.25, loss_good=0.0, loss_bad=1.0),   # Gilbert: bursts of 1/p_bg
    dict(p_gb=0.1, p_bg=0.3, loss_good=0.05, loss_bad=0.8),    # Gilbert-Elliott
])
def test_gilbert_elliott_rate_and_burst_length(params):
    lost = _lost({"loss": {"kind": "gilbert_elliott", **params}}, 1000)
    rate, burst = _ge_stationary(params["p_gb"], params["p_bg"], params["loss_good"],
                                 params["loss_bad"])
    # tolerances from the sample: 5 standard errors over independent groups of links
    per_link = lost.reshape(lost.shape[0], -1)
    groups = np.array_split(np.arange(per_link.shape[1]), 32)
    rates = np.array([per_link[:, g].mean() for g in groups])
    assert abs(per_link.mean() - rate) < 5 * rates.std(ddof=1) / math.sqrt(len(groups))
    losses, ends = (x.reshape(-1) for x in _runs(lost))
    bursts = np.array([losses[g].sum() / ends[g].sum() for g in groups])
    assert abs(losses.sum() / ends.sum() - burst) < 5 * bursts.std(ddof=1) / math.sqrt(
        len(groups))
    if params["loss_good"] == 0.0 and params["loss_bad"] == 1.0:
        assert burst == pytest.approx(1 / params["p_bg"])
    # the chain starts stationary: the first 5 steps lose at the stationary rate already
    first = lost[:5].mean()
    assert abs(first - rate) < 5 * math.sqrt(rate * (1 - rate) / lost[:5].size) * 3


def _content_run(spec, steps=60, b=4):
    """Channel whose content at step m is m: held content == send step of the held message."""
    chan, keys = _channel(spec, 3, 3, b)
    dist = np.zeros((3, 3, b))

    def content(m):
        return np.full((3, 1, b), float(m))

    st = chan.start(np, keys, content(0), dist)
    rows = []
    for m in range(1, steps + 1):
        st = chan.step(np, st, keys, np.full(b, m, dtype=np.int64), content(m), dist)
        rows.append((m, st))
    return chan, rows


def test_fixed_delay_is_exact():
    d = 7
    chan, rows = _content_run({"delay": {"kind": "fixed", "steps": d}})
    for m, st in rows:
        seen = max(m - d, 0)  # before step d the receivers hold the step-0 message
        np.testing.assert_array_equal(st.held[:, :, 0], seen)
        np.testing.assert_array_equal(st.stamp, seen)
        np.testing.assert_array_equal(chan.age(np, st, np.full(4, m), 0.01), (m - seen) * 0.01)
        assert st.fresh.all() == (m > d)  # the first message sent (step 1) arrives at 1 + d


def test_fixed_delay_shifts_the_lossy_arrivals_exactly():
    """Loss is decided at the send step, so with a fixed delay d the receivers hold at step m
    exactly what they held at step m - d without delay (ring buffers vs the direct path)."""
    loss = {"kind": "gilbert_elliott", "p_gb": 0.2, "p_bg": 0.3, "loss_good": 0.1}
    d = 5
    _, now = _content_run({"loss": loss}, steps=200)
    _, late = _content_run({"loss": loss, "delay": {"kind": "fixed", "steps": d}}, steps=200)
    for (m, st), (_, early) in zip(late[d:], now, strict=False):
        np.testing.assert_array_equal(st.stamp, early.stamp, err_msg=f"step {m}")
        np.testing.assert_array_equal(st.held, early.held)
        np.testing.assert_array_equal(st.fresh, early.fresh)
    assert 0 < np.mean([st.fresh.mean() for _, st in now]) < 1


def test_uniform_delay_within_bounds_and_newest_kept():
    chan, rows = _content_run({"delay": {"kind": "uniform", "min_steps": 2, "max_steps": 6}},
                              steps=300)
    prev = np.zeros_like(rows[0][1].stamp)
    lags = []
    for m, st in rows:
        np.testing.assert_array_equal(st.held[:, :, 0], st.stamp)  # content of that step
        assert (st.stamp >= prev).all()  # the newest is kept (out-of-order arrivals dropped)
        if m > 6:
            lag = m - st.stamp
            assert lag.min() >= 2 and lag.max() <= 6
            lags.append(lag)
        prev = st.stamp
    # every lag in [2, 6] occurs (random delays, not a fixed one)
    assert set(np.unique(np.concatenate(lags))) == {2, 3, 4, 5, 6}


def test_zero_order_hold_and_ages():
    """Rate 1: nothing arrives; the receivers act on the step-0 messages, ages grow by dt.
    Rate 0.5: a step without a newer message holds the value and ages by exactly dt."""
    cfg = _cfg(neighbours={"loss": {"kind": "bernoulli", "rate": 1.0}})
    sim = Sim(cfg)
    st = sim.init(initial_keys(np.random.SeedSequence(1).spawn(2)))
    p0 = st.p.copy()
    rng = np.random.default_rng(0)
    for m in range(1, 30):
        st, der = sim.step_derive(st, rng.uniform(-5, 5, (4, 5, 2)))
        parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))
        age = parts.age[..., 0]  # (B, N, K)
        link = parts.link
        np.testing.assert_allclose(age, m * cfg.dt * link, rtol=0, atol=1e-12)
        # the slot of j: e_pi(t) - (p_j(0) - p_l(t) - ε_j)
        off = sim.formation.offsets
        for i in range(4):
            for k, j in enumerate(sim.others_np[i]):
                want = ((st.p[i] - der.leader_p - off[i][:, None])
                        - (p0[j] - der.leader_p - off[j][:, None])) * sim.formation.adjacency[i, j]
                np.testing.assert_allclose(parts.rel_pos_error[:, i, k], want.T, atol=1e-9)

    sim = Sim(_cfg(neighbours={"loss": {"kind": "bernoulli", "rate": 0.5}}))
    st = sim.init(initial_keys(np.random.SeedSequence(2).spawn(3)))
    nb = sim.comm.neighbours
    for _ in range(50):
        before = sim.comm.split(st.comm)[0]
        st = sim.step(st, rng.uniform(-5, 5, (4, 5, 3)))
        after = sim.comm.split(st.comm)[0]
        hold = ~after.fresh[:, :, None]
        np.testing.assert_array_equal(np.where(hold, after.held, 0), np.where(hold, before.held, 0))
        grew = nb.age(np, after, st.steps, sim.dt) - nb.age(np, before, st.steps - 1, sim.dt)
        np.testing.assert_allclose(grew[~after.fresh], sim.dt, rtol=1e-12)
        np.testing.assert_array_equal(nb.age(np, after, st.steps, sim.dt)[after.fresh], 0.0)


def test_leader_delay_seen_exactly():
    d = 50  # 0.5 s
    cfg = _cfg(leader={"delay": {"kind": "fixed", "steps": d}})
    sim = Sim(cfg)
    st = sim.init(initial_keys(np.random.SeedSequence(5).spawn(2)))
    for m in range(1, 120):
        st, der = sim.step_derive(st, np.zeros((4, 5, 2)))
        if m < d:
            continue
        parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))
        lp, lv, _ = sim.leader(np, st.t - d * cfg.dt)
        theta = sim.formation.leader_access
        want = (st.p - lp[None] - sim.formation.offsets[:, :, None]) * theta[:, None, None]
        np.testing.assert_allclose(parts.leader_pos_error, np.moveaxis(want, -1, 0),
                                   atol=1e-9)
        np.testing.assert_allclose(parts.leader_age[..., 0],
                                   np.broadcast_to(d * cfg.dt * theta, (2, 4)), atol=1e-12)


def test_range_links_and_lambda2():
    r = 3.0
    cfg = _cfg(neighbours={"range": r})
    sim = Sim(cfg)
    st = sim.init(initial_keys(np.random.SeedSequence(3).spawn(4)))
    rng = np.random.default_rng(2)
    seen_changes = 0
    a = sim.formation.adjacency
    for _ in range(150):
        st, der = sim.step_derive(st, rng.uniform(-20, 20, (4, 5, 4)))
        parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))
        dist = np.linalg.norm(st.p[:, None, :3] - st.p[None, :, :3], axis=2)  # (N, N, B)
        up = (a[:, :, None] > 0) & (dist <= r)
        slot_up = np.stack([up[i, sim.others_np[i]] for i in range(4)])  # (N, K, B)
        np.testing.assert_array_equal(parts.link, np.moveaxis(slot_up, -1, 0).astype(float))
        terms = sim.reward_terms(st, der)
        np.testing.assert_array_equal(terms["links_up"], up.sum(axis=1))
        for c in range(4):
            lap = np.diag(up[:, :, c].sum(axis=1)) - up[:, :, c]
            lam = np.linalg.eigvalsh(lap.astype(float))[1]
            np.testing.assert_allclose(terms["lambda2"][:, c], lam, atol=1e-12)
        seen_changes += int(up.sum() != a.sum() * 4)
    assert seen_changes > 0  # the graph did vary
    # λ2 of known graphs: the path on 4 nodes 2 - 2 cos(π/4), the complete graph N
    path = np.zeros((4, 4, 1), dtype=bool)
    for i in range(3):
        path[i, i + 1] = path[i + 1, i] = True
    assert algebraic_connectivity(np, path)[0] == pytest.approx(2 - 2 * math.cos(math.pi / 4))
    full = ~np.eye(5, dtype=bool)[:, :, None]
    assert algebraic_connectivity(np, full)[0] == pytest.approx(5.0)
    split = np.zeros((6, 6, 1), dtype=bool)  # two triangles: disconnected, λ2 = 0 exactly
    split[:3, :3] = split[3:, 3:] = ~np.eye(3, dtype=bool)[:, :, None]
    assert algebraic_connectivity(np, split)[0] >= 0.0
    assert algebraic_connectivity(np, split)[0] == pytest.approx(0.0, abs=1e-12)


def test_law_uses_current_graph():
    """With range-limited links the consensus term from the observation equals the matrix
    form with the Laplacian of the current graph."""
    cfg = _cfg(neighbours={"range": 4.0})
    sim = Sim(cfg)
    st = sim.init(initial_keys(np.random.SeedSequence(8).spawn(3)))
    rng = np.random.default_rng(4)
    gains = Gains()
    a = sim.formation.adjacency
    for _ in range(60):
        st, der = sim.step_derive(st, rng.uniform(-20, 20, (4, 5, 3)))
        parts = sim.layout.split(np.moveaxis(sim.observe(st, der), -1, 0))
        up = sim.comm.split(st.comm)[0].up
        for c in range(3):
            adj = a * up[:, :, c]
            lap = np.diag(adj.sum(axis=1)) - adj
            ep, ev = der.e_p[:, :, c][None], der.e_v[:, :, c][None]
            want = centralized_consensus(ep, ev, lap, sim.formation.leader_access, gains)
            got = consensus(parts._replace(**{f: getattr(parts, f)[c:c + 1]
                                              for f in parts._fields}), gains)
            np.testing.assert_allclose(got, want, atol=1e-9)


CAPPED = dict(n_vehicles=6, observation={"max_neighbors": 2},
              initial={"spread": 1.5, "min_separation": 0.7})


@pytest.mark.parametrize("name,extra,sizes", [("paper_3d", {}, (71, 75)),
                                              ("formation_3d", CAPPED, (56, 59))])
def test_lossless_links_equal_no_communication_bit_for_bit(name, extra, sizes):
    """Communication switched on but perfect (0 loss, 0 delay, a range nobody leaves): the
    observation without its age columns, the rewards and the states equal the default run
    (all slots, and a capped neighbour list)."""
    perfect = {"neighbours": {"loss": {"kind": "bernoulli", "rate": 0.0}, "range": 1e6},
               "leader": {"delay": {"kind": "fixed", "steps": 0}}}
    on = load_config(name, max_cycles=400, communication=perfect, **extra)
    off = load_config(name, max_cycles=400, **extra)
    n, d = on.n_vehicles, on.n_dof
    runs = []
    for cfg in (on, off):
        sim = Sim(cfg)
        st = sim.init(initial_keys(np.random.SeedSequence(9).spawn(3)))
        rng = np.random.default_rng(0)
        rows = []
        for _ in range(450):  # crosses an episode end (max_cycles 400)
            out = sim.env_step(st, rng.uniform(-1, 1, (n, d, 3)))
            st = out.state
            obs = sim.layout.as_default(np.moveaxis(out.obs, -1, 0))
            rows.append((obs, out.reward, st.p))
        runs.append(rows)
    assert (Sim(off).layout.size, Sim(on).layout.size) == sizes
    for x, y in zip(runs[0], runs[1], strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


def test_default_is_off():
    for name in ("paper_3d", "paper_2d", "formation_3d", "challenge_current"):
        cfg = load_config(name)
        assert not cfg.communication.enabled
        sim = Sim(cfg)
        assert sim.comm is None and sim.info_keys == INFO_KEYS
        assert not sim.layout.message_age
        assert sim.init(np.zeros(1, dtype=np.int64)).comm is None


def test_infos_and_bounds():
    cfg = load_config("comm_bursty", max_cycles=200)
    sim = Sim(cfg)
    out = None
    st = sim.init(initial_keys(np.random.SeedSequence(4).spawn(2)))
    for _ in range(250):
        out = sim.env_step(st, np.zeros((4, 5, 2)))
        st = out.state
        assert (out.obs >= sim.obs_low[None, :, None]).all()
        assert (out.obs <= sim.obs_high[None, :, None]).all()
    assert sim.info_keys == INFO_KEYS + COMM_INFO_KEYS
    assert set(out.infos) == set(sim.info_keys)
    assert sim.obs_high[sim.layout.size - 1] == pytest.approx(cfg.max_cycles * cfg.dt)


def test_sim_with_communication_pickles():
    sim = Sim(load_config("comm_delay", max_cycles=50))
    again = pickle.loads(pickle.dumps(sim))
    keys = initial_keys(np.random.SeedSequence(1).spawn(2))
    a, b = sim.init(keys), again.init(keys)
    for _ in range(60):
        a, b = sim.step(a, np.ones((4, 5, 2))), again.step(b, np.ones((4, 5, 2)))
    np.testing.assert_array_equal(sim.observe_state(a), again.observe_state(b))


def test_determinism_and_batch_equals_singles():
    cfg = load_config("comm_bursty", max_cycles=50,
                      communication={"neighbours": {"delay": {"kind": "uniform",
                                                              "min_steps": 0,
                                                              "max_steps": 5}}})
    sim = Sim(cfg)

    def run(seeds):
        st = sim.init(initial_keys([np.random.SeedSequence(s) for s in seeds]))
        rng = np.random.default_rng(1)
        obs = []
        for _ in range(80):
            act = rng.uniform(-1, 1, (4, 5, 1))
            out = sim.env_step(st, np.broadcast_to(act, (4, 5, len(seeds))))
            st = out.state
            obs.append(out.obs)
        return np.stack(obs)

    batch = run([3, 4])
    np.testing.assert_array_equal(batch, run([3, 4]))
    np.testing.assert_array_equal(batch[..., 1:], run([4]))
    assert not np.array_equal(batch[..., 0], batch[..., 1])


@pytest.mark.parametrize("name,kind", [("comm_loss30", "bernoulli"),
                                       ("comm_bursty", "gilbert_elliott"),
                                       ("comm_delay", "fixed")])
def test_bundled_configs_are_paper_3d_plus_communication(name, kind):
    cfg = load_config(name)
    assert cfg.communication.enabled
    ch = cfg.communication.neighbours
    assert kind in (ch.loss.kind, ch.delay.kind)
    base, mine = to_dict(load_config("paper_3d")), to_dict(cfg)
    for key in ("name", "communication"):
        base.pop(key), mine.pop(key)
    assert mine == base


@pytest.mark.parametrize("comm,field", [
    ({"neighbours": {"loss": {"kind": "bernoulli", "rate": 1.5}}},
     "communication.neighbours.loss.rate"),
    ({"leader": {"loss": {"kind": "gilbert_elliott", "p_gb": 0.0, "p_bg": 0.0}}},
     "communication.leader.loss.p_bg"),
    ({"neighbours": {"loss": {"kind": "gilbert_elliott", "loss_bad": -0.1}}},
     "communication.neighbours.loss.loss_bad"),
    ({"neighbours": {"delay": {"kind": "fixed", "steps": -1}}},
     "communication.neighbours.delay.steps"),
    ({"leader": {"delay": {"kind": "fixed", "steps": 10**5}}},
     "communication.leader.delay.steps"),
    ({"neighbours": {"delay": {"kind": "uniform", "min_steps": 5, "max_steps": 2}}},
     "communication.neighbours.delay.max_steps"),
    ({"neighbours": {"delay": {"kind": "fixed", "steps": 2.5}}},
     "communication.neighbours.delay.steps"),
    ({"neighbours": {"range": 0.0}}, "communication.neighbours.range"),
    ({"leader": {"range": float("nan")}}, "communication.leader.range"),
    ({"neighbours": {"loss": {"kind": "sometimes"}}}, "communication.neighbours.loss.kind"),
    ({"neighbours": {"loss": {"kind": "bernoulli", "p": 0.3}}},
     "communication.neighbours.loss.p"),
    ({"neighbors": {}}, "communication.neighbors"),
])
def test_bad_input_names_the_field(comm, field):
    with pytest.raises(ConfigError) as err:
        load_config("paper_3d", communication=comm)
    assert err.value.field == field
    assert field in str(err.value)


def test_learner_view_drops_the_ages():
    """A model trained on the default observation reads a communication scenario through
    residual.learner_view: the same fields without the message ages, the default bounds."""
    from uuv_marl.fleet import Fleet
    from uuv_marl.obs import ObsLayout
    from uuv_marl.residual import learner_view

    cfg = load_config("comm_delay")
    view, low, high = learner_view(cfg)
    fleet = Fleet(cfg, 2)
    fleet.reset(seed=0)
    for _ in range(80):
        fleet.step(np.full((2, 4, 5), 0.3))
    obs = fleet.observe(np.float64)
    seen = view(obs)
    default = ObsLayout(5, 3, 3)
    assert seen.shape == (2, 4, default.size) == (2, 4, low.shape[0])
    full, mine = fleet.layout.split(obs), default.split(seen)
    for name in mine._fields:
        if name not in ("leader_age", "age"):
            np.testing.assert_array_equal(getattr(mine, name), getattr(full, name))
    assert full.age.max() > 0 and mine.age.shape[-1] == 0
    np.testing.assert_array_equal(low, Fleet(load_config("paper_3d"), 1).obs_low)
