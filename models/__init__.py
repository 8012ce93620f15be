"""Trained policies shipped with the package, as package data.

``residual_ppo_challenge/``: the residual PPO policy on ``challenge_current`` (``model.zip``,
Stable-Baselines3, loaded without unpickling) next to the training config it was made with
(``config.yaml``); README, "Residual RL".

In a checkout the folder is ``models/``; installed it is ``uuv_marl/models/``. :func:`path`
finds a shipped file either way::

    from uuv_marl.models import path
    model = path("residual_ppo_challenge")            # .../residual_ppo_challenge/model.zip
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from uuv_marl.errors import ConfigError

__all__ = ["available", "path"]


def available() -> list[str]:
    """The names of the shipped models (folders holding a ``model.zip`` or ``model.npz``)."""
    root = importlib.resources.files(__name__)
    return sorted(p.name for p in root.iterdir() if p.is_dir()
                  and any((p / f).is_file() for f in ("model.zip", "model.npz")))


def path(name: str, file: str | None = None) -> Path:
    """The file ``file`` of the shipped model ``name``; by default its ``model.zip`` (or
    ``model.npz``). Raises :class:`~uuv_marl.errors.ConfigError` naming what exists."""
    names = available()
    if name not in names:
        raise ConfigError("model", name, f"a shipped model: {names}")
    folder = importlib.resources.files(__name__) / name
    candidates = [file] if file is not None else ["model.zip", "model.npz"]
    for candidate in candidates:
        if "/" not in candidate and (folder / candidate).is_file():
            return Path(str(folder / candidate))
    files = sorted(p.name for p in folder.iterdir() if p.is_file())
    raise ConfigError("file", file, f"a file of the shipped model {name!r}: {files}")
