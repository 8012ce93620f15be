"""Tests for uuv_marl.render: frame shape/dtype/content, trails, headless human mode, validation."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from uuv_marl import render
from uuv_marl.render import Renderer

W, H = 160, 120  # small frames keep the tests fast


def _state(dim: int, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A fleet on a ring around a leader: ``(N, S)`` positions and ``(S,)`` leader, metres."""
    s = 3 if dim == 3 else 2
    rng = np.random.default_rng(seed)
    leader = rng.normal(0.0, 5.0, s)
    angles = 2.0 * np.pi * np.arange(n) / n
    ring = np.zeros((n, s))
    ring[:, 0], ring[:, 1] = 4.0 * np.cos(angles), 4.0 * np.sin(angles)
    if s == 3:
        ring[:, 2] = rng.normal(0.0, 1.0, n)
    return leader + ring, leader


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("n", [2, 4, 8])
def test_frame_shape_dtype_content(dim: int, n: int) -> None:
    r = Renderer(dim, r_c=0.5, r_s=1.5, width=W, height=H)
    pos, lead = _state(dim, n)
    r.update(pos, lead)
    frame = r.rgb_array(time=1.25)
    assert frame.shape == (H, W, 3)
    assert frame.dtype == np.uint8
    assert frame.min() != frame.max()  # something was drawn
    # a different fleet state (and a collision flag) gives a different frame
    r.update(pos + 3.0, lead - 2.0)
    flags = np.zeros(n, dtype=bool)
    flags[0] = True
    frame2 = r.rgb_array(time=2.5, in_collision=flags)
    assert frame2.shape == (H, W, 3) and frame2.dtype == np.uint8
    assert not np.array_equal(frame, frame2)
    r.close()


def test_default_size_and_collision_highlight() -> None:
    r = Renderer(2, r_c=0.5, r_s=1.5)
    pos, lead = _state(2, 4)
    r.update(pos, lead)
    plain = r.rgb_array(time=0.0)
    hit = r.rgb_array(time=0.0, in_collision=np.array([True, False, False, False]))
    assert plain.shape == (480, 640, 3)
    assert not np.array_equal(plain, hit)
    # the highlight is red: more strongly red pixels with the collision than without
    def red(f: np.ndarray) -> int:
        return int(np.sum((f[..., 0] > 200) & (f[..., 1] < 80) & (f[..., 2] < 80)))

    assert red(hit) > red(plain)
    r.close()


@pytest.mark.parametrize("dim", [2, 3])
def test_trail_bounded(dim: int) -> None:
    r = Renderer(dim, r_c=0.5, r_s=1.5, width=W, height=H, trail_length=5)
    pos, lead = _state(dim, 3)
    for k in range(12):
        r.update(pos + 0.1 * k, lead + 0.1 * k)
    trail, leader_trail = r.trail
    assert trail.shape == (5, 3, r.S)
    assert leader_trail.shape == (5, r.S)
    np.testing.assert_allclose(trail[-1], pos + 1.1)  # newest last
    np.testing.assert_allclose(trail[0], pos + 0.7)  # oldest kept
    assert r.rgb_array().shape == (H, W, 3)
    r.reset()
    trail, leader_trail = r.trail
    assert len(trail) == 0 and len(leader_trail) == 0
    with pytest.raises(RuntimeError, match="update"):
        r.rgb_array()
    # after reset the number of vehicles may change
    pos8, lead8 = _state(dim, 8)
    r.update(pos8, lead8)
    assert r.rgb_array().shape == (H, W, 3)
    r.close()


def test_zero_trail_length_still_draws() -> None:
    r = Renderer(3, r_c=0.5, r_s=1.5, width=W, height=H, trail_length=0)
    pos, lead = _state(3, 2)
    r.update(pos, lead)
    assert len(r.trail[0]) == 0
    frame = r.rgb_array(time=0.0)
    assert frame.min() != frame.max()


def test_human_headless_warns_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(render.sys, "platform", "linux")
    assert not render.display_available()
    r = Renderer(2, r_c=0.5, r_s=1.5, width=W, height=H)
    pos, lead = _state(2, 4)
    r.update(pos, lead)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r.human(time=0.0)
        r.human(time=0.1)
        r.human(time=0.2, in_collision=np.zeros(4, dtype=bool))
    msgs = [w for w in caught if "display" in str(w.message)]
    assert len(msgs) == 1
    assert issubclass(msgs[0].category, RuntimeWarning)
    r.close()


def test_human_non_interactive_backend_warns(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(render, "_current_backend", lambda: "agg")
    assert not render.display_available()
    r = Renderer(3, r_c=0.5, r_s=1.5, width=W, height=H)
    pos, lead = _state(3, 2)
    r.update(pos, lead)
    with pytest.warns(RuntimeWarning, match="non-interactive"):
        r.human()
    r.close()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dim": 4}, "dim"),
        ({"dim": 1}, "dim"),
        ({"r_c": 0.0}, "r_c"),
        ({"r_s": -1.0}, "r_s"),
        ({"r_s": float("nan")}, "r_s"),
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"trail_length": -1}, "trail_length"),
    ],
)
def test_bad_constructor_args(kwargs: dict, field: str) -> None:
    args = {"dim": 2, "r_c": 0.5, "r_s": 1.5, **kwargs}
    with pytest.raises(ValueError, match=field):
        Renderer(**args)


@pytest.mark.parametrize("dim", [2, 3])
def test_bad_shapes_raise(dim: int) -> None:
    r = Renderer(dim, r_c=0.5, r_s=1.5, width=W, height=H)
    s = r.S
    other = 2 if s == 3 else 3
    lead = np.zeros(s)
    with pytest.raises(ValueError, match=rf"positions.*\(4, {other}\).*\(N, {s}\)"):
        r.update(np.zeros((4, other)), lead)
    with pytest.raises(ValueError, match="positions"):
        r.update(np.zeros(s), lead)
    with pytest.raises(ValueError, match="positions"):
        r.update(np.zeros((1, 4, s)), lead)
    with pytest.raises(ValueError, match="positions"):
        r.update(np.full((3, s), np.nan), lead)
    with pytest.raises(ValueError, match="leader"):
        r.update(np.zeros((3, s)), np.zeros(other))
    r.update(np.zeros((3, s)), lead)
    with pytest.raises(ValueError, match="positions.*reset"):
        r.update(np.zeros((4, s)), lead)
    with pytest.raises(ValueError, match="in_collision"):
        r.rgb_array(in_collision=np.zeros(4, dtype=bool))
    with pytest.raises(ValueError, match="in_collision"):
        r.rgb_array(in_collision=np.array([0.5, 0.0, 1.0]))
    # 0/1 integer flags are accepted
    assert r.rgb_array(in_collision=np.array([0, 1, 0])).shape == (H, W, 3)


def _reddish(f: np.ndarray) -> int:
    """Pixels with red well above green and blue (red lines and translucent red fills)."""
    c = f.astype(int)
    return int(np.sum(c[..., 0] - np.maximum(c[..., 1], c[..., 2]) > 50))


def _grey(f: np.ndarray) -> int:
    """Pixels of the obstacles' grey (not the white background or the light grid)."""
    c = f.astype(int)
    return int(np.sum((np.abs(c[..., 0] - c[..., 1]) < 12) & (np.abs(c[..., 1] - c[..., 2]) < 12)
                      & (c[..., 0] > 90) & (c[..., 0] < 190)))


@pytest.mark.parametrize("dim", [2, 3])
def test_obstacles_drawn_grey_and_red_when_touched(dim: int) -> None:
    """Obstacles (2-D circles; 3-D a sphere, a capped and an infinite cylinder) add grey;
    the touched ones are red."""
    r = Renderer(dim, r_c=0.3, r_s=0.8, width=W, height=H, trail_length=0)
    pos = np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 1.5, 0.0]])[:, :dim]
    lead = pos.mean(axis=0)
    if dim == 3:
        obst = np.array([[0.7, -1.0, 0.0, 0.5, 0.0], [2.2, 1.2, 0.0, 0.4, 0.5],
                         [-1.0, 1.0, 0.0, 0.3, np.inf]])
    else:
        obst = np.array([[0.7, -1.0, 0.5, 0.0], [2.2, 1.2, 0.4, 0.0], [-1.0, 1.0, 0.3, 0.0]])
    r.update(pos, lead)
    none = r.rgb_array()
    r.update(pos, lead, obstacles=obst)
    grey = r.rgb_array()
    r.update(pos, lead, obstacles=obst, obstacle_hit=np.array([True, True, True]))
    red = r.rgb_array()
    assert _grey(grey) > _grey(none)
    assert _reddish(red) > _reddish(grey) + 20
    r.close()


def test_bad_obstacles_raise() -> None:
    r = Renderer(3, r_c=0.3, r_s=0.8, width=W, height=H)
    pos, lead = _state(3, 2)
    for bad in (np.zeros((2, 4)), np.array([[0.0, 0.0, 0.0, -1.0, 0.0]]),
                np.array([[0.0, 0.0, np.nan, 1.0, 0.0]])):
        with pytest.raises(ValueError, match="obstacles"):
            r.update(pos, lead, obstacles=bad)
    with pytest.raises(ValueError, match="obstacle_hit"):
        r.update(pos, lead, obstacles=np.array([[0.0, 0.0, 0.0, 1.0, 0.0]]),
                 obstacle_hit=np.ones(2))


def test_show_fleet_marks_obstacle_contacts() -> None:
    from uuv_marl import load_config
    from uuv_marl.fleet import Fleet

    cfg = load_config("paper_3d", max_cycles=20, obstacles={"fixed": [
        {"kind": "sphere", "center": [-10.0, 10.5, 0.0], "radius": 0.4},  # touches uuv 0
        {"kind": "cylinder", "center": [30.0, 30.0, 0.0], "radius": 1.0}]})
    fleet = Fleet(cfg, 1)
    fleet.reset(seed=0)
    r = Renderer(3, cfg.collision_radius, cfg.safety_radius, width=W, height=H)
    frame = render.show_fleet(r, fleet)
    np.testing.assert_array_equal(frame["in_collision"], [True, False, False, False])
    np.testing.assert_array_equal(r._obstacle_hit, [True, False])
    np.testing.assert_array_equal(r._obstacles[:, 4], [0.0, np.inf])  # sphere, pillar
    assert r.rgb_array(**frame).shape == (H, W, 3)
    r.close()
