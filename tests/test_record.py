"""Recording episodes (uuv_marl/video.py, scripts/record.py) and the links and contacts the
renderer draws: frame counts, a GIF written and read back, errors on bad input."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from uuv_marl.baselines.controllers import FormationController, ZeroPolicy
from uuv_marl.config import load_config
from uuv_marl.errors import ConfigError
from uuv_marl.fleet import Fleet
from uuv_marl.render import Renderer
from uuv_marl.tasks import get_task
from uuv_marl.video import (
    RENDER_FPS,
    check_video_path,
    encode_gif,
    frame_every,
    record,
    write_video,
)

ROOT = Path(__file__).resolve().parents[1]
W, H = 96, 72


def red_pixels(frame: np.ndarray) -> int:
    return int(np.sum((frame[..., 0] > 200) & (frame[..., 1] < 80) & (frame[..., 2] < 80)))


def test_frame_every_plays_speed_seconds_per_second() -> None:
    assert RENDER_FPS == 20  # the envs' metadata["render_fps"]
    assert frame_every(0.01) == 5            # 20 frames per simulated second
    assert frame_every(0.01, 10, 2.0) == 20  # 10 fps at twice real time
    assert frame_every(0.5) == 1             # never less than one step per frame
    with pytest.raises(ConfigError, match="^speed: got 0"):
        frame_every(0.01, speed=0.0)


@pytest.mark.parametrize("config", ["paper_2d", "paper_3d"])
def test_record_frames_and_gif_round_trip(config: str, tmp_path: Path) -> None:
    cfg = load_config(config, max_cycles=23)
    frames = record(cfg, FormationController(cfg, "smdo_apf"), seed=5, every=5, width=W,
                    height=H)
    assert len(frames) == 1 + 4 + 1  # the reset, steps 5, 10, 15, 20, and the last (23)
    assert all(f.shape == (H, W, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])
    path = write_video(tmp_path / "run.gif", frames)
    with Image.open(path) as im:
        assert im.n_frames == len(frames) and im.size == (W, H)
        assert im.info["duration"] == 1000 // RENDER_FPS and im.info["loop"] == 0
        im.seek(len(frames) - 1)
        back = np.asarray(im.convert("RGB"))
    # a 48-colour palette: close to the frame, not equal
    assert np.abs(back.astype(int) - frames[-1]).mean() < 12


def test_same_seed_same_frames() -> None:
    cfg = load_config("paper_2d", max_cycles=10)
    a = record(cfg, FormationController(cfg), seed=3, every=5, width=W, height=H)
    b = record(cfg, FormationController(cfg), seed=3, every=5, width=W, height=H)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_a_contact_between_frames_still_shows() -> None:
    # vehicles 0 and 1 start 0.4 m apart (< 2 r_c = 0.6 m) and separate at 3 m/s: in contact
    # for the first steps only, apart (0.7 m) at the 10th step, where the frame is taken
    start = [[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [5.0, 5.0, 0.0], [-5.0, 5.0, 0.0]]
    moving = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    cfg = load_config("paper_2d", max_cycles=10, disturbance=[{"kind": "none"}],
                      initial={"positions": start, "velocities": moving, "noise": 0.0})
    fleet = Fleet(cfg, 1)
    fleet.reset(seed=[0])
    for _ in range(10):
        fleet.step(np.zeros((1, 4, 3)))
    assert not fleet.contact[0].any()  # apart when the frame is drawn
    touched = record(cfg, ZeroPolicy(3), seed=0, every=10, width=160, height=120)[-1]
    far = load_config(cfg, initial={"positions": [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]] + start[2:]})
    apart = record(far, ZeroPolicy(3), seed=0, every=10, width=160, height=120)[-1]
    assert red_pixels(touched) > red_pixels(apart) + 50  # red discs and the red title


def test_links_and_the_leaders_lines_are_drawn() -> None:
    pos = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    lead = np.array([6.0, 6.0])
    r = Renderer(2, 0.3, 0.8, 160, 120, trail_length=0)
    r.update(pos, lead)
    bare = r.rgb_array()
    r.update(pos, lead, links=np.ones((3, 3)) - np.eye(3))
    linked = r.rgb_array()
    r.update(pos, lead, links=np.ones((3, 3)) - np.eye(3), informed=np.array([1, 0, 0]))
    informed = r.rgb_array()
    assert not np.array_equal(bare, linked) and not np.array_equal(linked, informed)
    with pytest.raises(ConfigError, match="^links: got 'shape"):
        r.update(pos, lead, links=np.ones((2, 2)))
    r.close()


def test_dropped_links_are_the_messages_that_did_not_arrive() -> None:
    from uuv_marl.render import show_fleet

    cfg = load_config("comm_loss30")
    fleet = Fleet(cfg, 2)
    fleet.reset(seed=3)
    ctrl = FormationController(cfg)
    ctrl.reset(2)
    r = Renderer(3, cfg.collision_radius, cfg.safety_radius, 160, 120, trail_length=0)
    adjacency = fleet.formation.adjacency != 0
    seen_drop = False
    for _ in range(5):
        fleet.step(ctrl.act(fleet.observe(np.float64)))
        show_fleet(r, fleet, copy=1)
        nb, _ = fleet.sim.comm.split(fleet.sim_state.comm)
        fresh = np.asarray(nb.fresh)[..., 1]
        np.testing.assert_array_equal(r._dropped, adjacency & ~fresh)
        np.testing.assert_array_equal(r._links, adjacency & fresh)
        seen_drop |= bool(r._dropped.any())
    assert seen_drop  # 30 % loss on 8 directed links drops some within 5 steps
    lost = r.rgb_array()
    r.update(fleet.p[1, :, :3], fleet.leader_p[1, :3], links=adjacency)
    assert not np.array_equal(lost, r.rgb_array())  # the dashed red links are drawn
    r.close()
    fleet = Fleet(load_config("paper_3d"), 1)  # no communication model: nothing dropped
    fleet.reset(seed=0)
    show_fleet(r, fleet)
    assert r._dropped is None


def test_env_frames_show_the_graph() -> None:
    from uuv_marl.envs.formation_v0 import parallel_env

    env = parallel_env("paper_2d", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    r = Renderer(2, env.cfg.collision_radius, env.cfg.safety_radius)
    r.update(env.fleet.p[0, :, :2], env.fleet.leader_p[0, :2])
    assert not np.array_equal(frame, r.rgb_array(time=0.0, in_collision=np.zeros(4, bool)))
    env.close()
    r.close()


def test_video_path_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="^--out: got .*run.avi.*allowed: a .gif or .mp4"):
        check_video_path(tmp_path / "run.avi")
    with pytest.raises(ConfigError, match="frames: got 0"):
        encode_gif([])
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match=r"uuv-marl\[video\]"):
            check_video_path(tmp_path / "run.mp4")
    cfg = load_config("paper_2d", max_cycles=10)
    with pytest.raises(ConfigError, match="^steps: got 11"):
        record(cfg, ZeroPolicy(3), 0, steps=11)


def script() -> Any:
    spec = importlib.util.spec_from_file_location("record_script", ROOT / "scripts" / "record.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_script_records_a_task(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "run.gif"
    assert script().main(["--task", "ChallengeCurrent", "--policy", "smdo_apf", "--out",
                          str(out), "--episode-seconds", "0.5", "--width", "80",
                          "--height", "60"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 1 + 10  # 50 steps at 5 steps per frame
    seed = get_task("ChallengeCurrent-v0").seeds()[0]
    assert f"seed {seed}" in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["--task", "Nope", "--policy", "smdo_apf"], "error: task: got 'Nope'"),
    (["--task", "Saturation", "--policy", "xyz"], "error: --policy: got 'xyz'"),
])
def test_script_bad_input(argv: list[str], match: str, tmp_path: Path, capsys: Any) -> None:
    assert script().main(argv + ["--out", str(tmp_path / "r.gif")]) == 2
    assert capsys.readouterr().err.startswith(match)
    assert not (tmp_path / "r.gif").exists()


def test_mp4_with_the_video_extra(tmp_path: Path) -> None:
    iio = pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    cfg = load_config("paper_2d", max_cycles=20)
    frames = record(cfg, FormationController(cfg), seed=1, every=2, width=96, height=64)
    path = write_video(tmp_path / "run.mp4", frames)
    reader = iio.get_reader(path)
    assert reader.count_frames() == len(frames) and reader.get_meta_data()["fps"] == RENDER_FPS
