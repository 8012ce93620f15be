"""record.py keeps every frame until it encodes: a video that cannot fit in memory is refused
up front (uuv_marl.video.check_video_memory, the limit of uuv_marl.memory)."""

from __future__ import annotations

from pathlib import Path

import pytest
from script_helpers import load_script, one_line_error

from uuv_marl.baselines.benchmark import variant_builder
from uuv_marl.config import load_config
from uuv_marl.errors import ConfigError
from uuv_marl.memory import MEMORY_ENV
from uuv_marl.tasks import get_task
from uuv_marl.video import VIDEO_BYTES_PER_PIXEL, check_video_memory, frame_count, record

record_script = load_script("record")


def test_the_largest_documented_video_is_refused_before_recording(
        capsys: pytest.CaptureFixture, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(MEMORY_ENV, "64")
    one_line_error(capsys, record_script.main,
                   ["--task", "PaperFormation3D-v0", "--policy", "smdo_apf", "--out",
                    str(tmp_path / "big.gif"), "--width", "4096", "--height", "4096",
                    "--fps", "100"],
                   "error: video: got '", "frames of 4096x4096'", "GiB; the limit is 64 GiB",
                   "--width / --height", "--episode-seconds", MEMORY_ENV, seconds=10)
    assert not (tmp_path / "big.gif").exists()


def test_the_estimate_counts_every_pixel_of_every_frame(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    monkeypatch.setenv(MEMORY_ENV, "1")
    frames = 2**30 // (640 * 480 * VIDEO_BYTES_PER_PIXEL)
    check_video_memory(640, 480, frames)
    with pytest.raises(ConfigError, match="^video: got '"):
        check_video_memory(640, 480, frames + 1)


@pytest.mark.parametrize("steps, every", [(7, 3), (6, 3), (1, 5), (4, 1)])
def test_frame_count_bounds_what_record_keeps(steps: int, every: int) -> None:
    cfg = load_config(get_task("PaperFormation2D-v0").scenario(), max_cycles=steps)
    _, policy = variant_builder("smdo_apf")(cfg)
    frames = record(cfg, policy, 1, steps, every, 32, 32)
    assert len(frames) == frame_count(steps, every)
