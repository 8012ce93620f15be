"""Reading a training run folder without the training stack (no torch, no SB3): the
scripts that summarize and plot runs import only this.

``baseline.json`` is what :func:`uuv_marl.agents.train.write_run_files` writes at the start of a
run:
the baseline's held-out scores on the run's evaluation copies, strict JSON (a non-finite mean
is null; NaN / Infinity of older runs read too).
"""

from __future__ import annotations

import json
from pathlib import Path

from uuv_marl.errors import ConfigError


def baseline_error(run: Path) -> float | None:
    """The baseline's held-out mean formation error of ``run`` (m): None when the run has no
    baseline.json or its mean is null; ConfigError names a file of another layout."""
    path = run / "baseline.json"
    if not path.is_file():
        return None
    try:
        value = json.loads(path.read_text(encoding="utf-8"))["mean_formation_error"]["mean"]
    except (ValueError, KeyError, TypeError) as err:
        raise ConfigError(str(path), "<unreadable>",
                          f"a baseline.json of scripts/train_residual.py ({err})") from None
    return float(value) if isinstance(value, (int, float)) else None
