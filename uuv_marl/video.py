"""Record an episode of any batched policy as a GIF (Pillow) or an MP4 (imageio-ffmpeg).

Frames come from the ``rgb_array`` renderer (:class:`uuv_marl.render.Renderer`: trails, the
leader, the graph's links, the informed vehicles' lines to the leader, contacts in red), one
every ``every`` physics steps; the file plays at ``fps`` frames per second. Following
Gymnasium's ``RecordVideo``, ``fps`` is the env's ``metadata["render_fps"]``
(:data:`RENDER_FPS`, 20); :func:`frame_every` chooses ``every`` so that the video plays
``speed`` simulated seconds per second (1: real time).

The policy drives one copy of :class:`uuv_marl.fleet.Fleet` exactly as
:func:`uuv_marl.baselines.rollout.rollout` does (float64 observations), so recording a task's
held-out seed ``s`` shows the episode the benchmark scored with seed ``s``.

GIF needs only Pillow (a dependency of matplotlib); MP4 needs the ``video`` extra
(``pip install "uuv-marl[video]"``: imageio and imageio-ffmpeg).
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from uuv_marl.config import Config
from uuv_marl.envs.formation_v0 import FormationParallelEnv
from uuv_marl.errors import ConfigError, require
from uuv_marl.fleet import Fleet
from uuv_marl.io import atomic_write_bytes, check_output_file
from uuv_marl.memory import check_bytes

#: the frame rate of the envs' ``metadata["render_fps"]`` (Gymnasium's RecordVideo uses it)
RENDER_FPS: int = FormationParallelEnv.metadata["render_fps"]
SUFFIXES = (".gif", ".mp4")
MP4_EXTRA = 'pip install "uuv-marl[video]" (imageio, imageio-ffmpeg)'


def check_video_path(path: str | Path, option: str = "--out") -> Path:
    """Refuse, before any work, a video path this module cannot write: another suffix, an
    MP4 without imageio-ffmpeg, or an unwritable place (ConfigError naming ``option``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    require(suffix in SUFFIXES, option, str(path), "a .gif or .mp4 file")
    if suffix == ".mp4":
        try:
            import imageio  # noqa: F401
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ConfigError(option, str(path), "a .gif (Pillow is enough), or for .mp4 "
                              f"the video extra: {MP4_EXTRA}") from None
    return check_output_file(path, option)


def frame_every(dt: float, fps: int = RENDER_FPS, speed: float = 1.0) -> int:
    """Physics steps between frames so that ``fps`` frames show ``speed`` simulated s."""
    require(speed > 0, "speed", speed, "> 0 (simulated seconds per second of video)")
    return max(1, round(speed / (fps * dt)))


#: peak bytes per pixel of a frame kept for the encoder: the RGB frame (3), the GIF's
#: palette-indexed copy (1) and the encoded file (at most about 1)
VIDEO_BYTES_PER_PIXEL = 5


def frame_count(steps: int, every: int) -> int:
    """Frames :func:`record` keeps at most: the reset state, every ``every``-th of ``steps``
    steps and the last one."""
    return 1 + steps // every + (1 if steps % every else 0)


def check_video_memory(width: int, height: int, frames: int) -> None:
    """ConfigError (field ``video``) before recording when ``frames`` frames of ``width`` x
    ``height`` pixels cannot fit in memory (:func:`uuv_marl.memory.check_bytes`): every frame
    is kept until the encoder runs."""
    check_bytes(float(width) * height * frames * VIDEO_BYTES_PER_PIXEL, "video",
                f"{frames} frames of {width}x{height}", "a video whose frames",
                "lower --width / --height or --fps, raise --speed, or record fewer seconds "
                "with --episode-seconds")


def record(cfg: Config, policy: Any, seed: int, steps: int | None = None, every: int = 5,
           width: int = 480, height: int = 360) -> list[np.ndarray]:
    """Frames (H, W, 3) uint8 of one episode of ``policy`` on ``cfg`` seeded with ``[seed]``:
    the reset state, then every ``every``-th step up to ``steps`` (default the horizon) or
    the step the episode ended (always its last frame). A vehicle is drawn in contact if it
    touched another at any step since the previous frame (a contact shorter than a frame
    still shows)."""
    from uuv_marl.render import Renderer, show_fleet  # matplotlib only here

    steps = cfg.max_cycles if steps is None else steps
    require(1 <= steps <= cfg.max_cycles, "steps", steps, f"in [1, {cfg.max_cycles}]")
    require(every >= 1, "every", every, ">= 1 (physics steps per frame)")
    fleet = Fleet(cfg, 1)
    fleet.reset(seed=[seed])
    policy.reset(1)
    renderer = Renderer(cfg.dim, cfg.collision_radius, cfg.safety_radius, width, height,
                        trail_length=max(1, steps // every + 1))
    try:
        frames = [renderer.rgb_array(**show_fleet(renderer, fleet))]
        touched = np.zeros(cfg.n_vehicles, dtype=bool)  # in contact since the last frame
        for k in range(1, steps + 1):
            fleet.step(policy.act(fleet.observe(np.float64)))
            touched |= fleet.contact[0].any(axis=1)
            ended = bool(fleet.terminated[0])
            if k % every == 0 or k == steps or ended:
                frame = show_fleet(renderer, fleet)
                frames.append(renderer.rgb_array(frame["time"], touched))
                touched[:] = False
            if ended:
                break
    finally:
        renderer.close()
    return frames


def encode_gif(frames: list[np.ndarray], fps: int = RENDER_FPS) -> bytes:
    """An animated GIF (looping) of ``frames``: one 48-colour palette from up to 8 frames
    spread over the episode and the contact red, no dithering, so that unchanged pixels
    compress."""
    from PIL import Image

    require(len(frames) > 0, "frames", len(frames), "at least one frame")
    picks = [frames[i] for i in np.linspace(0, len(frames) - 1, 8).astype(int)]
    red = np.zeros((8,) + frames[0].shape[1:], dtype=np.uint8)
    red[..., 0] = 255
    palette = Image.fromarray(np.concatenate(picks + [red])).quantize(
        colors=48, dither=Image.Dither.NONE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=round(1000 / fps), loop=0, optimize=False)
    return buf.getvalue()


def encode_mp4(frames: list[np.ndarray], fps: int = RENDER_FPS) -> bytes:
    """An H.264 MP4 of ``frames`` through imageio-ffmpeg (the ``video`` extra)."""
    import imageio

    with tempfile.TemporaryDirectory() as tmp:
        name = Path(tmp) / "video.mp4"
        imageio.mimwrite(name, frames, fps=fps, macro_block_size=1)  # type: ignore[attr-defined]
        return name.read_bytes()


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = RENDER_FPS) -> Path:
    """Write ``frames`` to ``path`` (.gif or .mp4, :func:`check_video_path`) atomically."""
    path = check_video_path(path)
    data = encode_gif(frames, fps) if path.suffix.lower() == ".gif" else encode_mp4(frames,
                                                                                     fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)
    return path
