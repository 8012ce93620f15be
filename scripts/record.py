#!/usr/bin/env python
"""Record one episode of a policy on a benchmark task as a GIF or MP4 (uuv_marl/video.py).

The frames come from the rgb_array renderer (trails, the leader, the graph's links, the
informed vehicles' dotted lines to the leader, obstacles in grey, contacts with a vehicle or
an obstacle in red), at the env's render_fps
(20 frames/s, Gymnasium's RecordVideo convention; --fps to change it), one frame every
--speed / (fps dt) physics steps. The default seed is the
task's first held-out seed, so the video shows episode 0 of the benchmark. GIF needs only
Pillow; MP4 needs the video extra (pip install "uuv-marl[video]"). Every frame is kept until
the encoder runs, so a video whose frames (width x height x 5 bytes each, with the encoder's
copies) cannot fit in memory is refused before recording, naming the options that shrink it.

Examples:
    python scripts/record.py --task PaperFormation3D-v0 --policy smdo_apf --out run.gif
    python scripts/record.py --task Saturation --policy smdo_apf+cbf --out sat.mp4 --speed 2
    python scripts/record.py --task ObstacleField --policy smdo --out obstacles.gif --speed 2
    python scripts/record.py --task ChallengeCurrent-v0 \\
        --policy models/residual_ppo_challenge/model.zip --out residual.gif --episode-seconds 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uuv_marl.agents.policy_spec import builder, policy_parser
from uuv_marl.baselines.benchmark import NotApplicable
from uuv_marl.config import load_config
from uuv_marl.errors import ConfigError, float_option, int_option, script_main
from uuv_marl.tasks import get_task
from uuv_marl.video import (
    RENDER_FPS,
    check_video_memory,
    check_video_path,
    frame_count,
    frame_every,
    record,
    write_video,
)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = policy_parser(__doc__, argv)
    p.add_argument("--task", required=True, help="task id (Name-vK or Name)")
    p.add_argument("--out", type=Path, required=True, help="run.gif or run.mp4")
    p.add_argument("--seed", type=int_option(0, 2**64 - 1), default=None,
                   help="episode seed (default: the task's first held-out seed)")
    p.add_argument("--episode-seconds", type=float_option(0.0, 1e6, low_open=True),
                   default=None, help="record only the first so many seconds (default: all)")
    p.add_argument("--speed", type=float_option(0.0, 1e3, low_open=True), default=1.0,
                   help="simulated seconds per second of video (default 1: real time)")
    p.add_argument("--fps", type=int_option(1, 100), default=RENDER_FPS,
                   help=f"frames per second of the video (default: the env's render_fps, "
                        f"{RENDER_FPS})")
    p.add_argument("--width", type=int_option(16, 4096), default=480, help="pixels")
    p.add_argument("--height", type=int_option(16, 4096), default=360, help="pixels")
    return p.parse_args(argv)


def run(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    task = get_task(args.task)
    out = check_video_path(args.out)
    cfg = task.scenario()
    steps = cfg.max_cycles
    if args.episode_seconds is not None:
        steps = min(steps, max(1, round(args.episode_seconds / cfg.dt)))
    every = frame_every(cfg.dt, args.fps, args.speed)
    check_video_memory(args.width, args.height, frame_count(steps, every))
    build = builder(args.policy, args.model_config)
    try:
        run_cfg, policy = build(cfg)
    except NotApplicable as why:
        raise ConfigError("--policy", args.policy, f"a policy that runs {task.short_id} "
                          f"({why})") from None
    run_cfg = load_config(run_cfg, max_cycles=steps)
    seed = task.seeds()[0] if args.seed is None else args.seed
    frames = record(run_cfg, policy, seed, steps, every, args.width, args.height)
    write_video(out, frames, args.fps)
    print(f"{out}: {task.short_id}, policy {args.policy}, seed {seed}, {len(frames)} frames "
          f"at {args.fps} fps ({steps * cfg.dt:g} s simulated, {every} steps per frame), "
          f"{out.stat().st_size / 1024:.0f} KiB")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Bad input: one line ``error: ...`` and exit status 2 (see uuv_marl.errors)."""
    return script_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
