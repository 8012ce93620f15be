"""uuv_marl: multi-UUV formation control as a PettingZoo / Gymnasium environment.

Importing the package registers the environments:

- PettingZoo: ``pettingzoo.make("parallel", "uuv_marl/Formation-v0")`` and
  ``pettingzoo.make("aec", "uuv_marl/Formation-v0")``;
- Gymnasium: ``gymnasium.make("uuv_marl/Formation-v0")`` (a centralized single-agent view:
  joint observation and action, team reward), or
  ``gymnasium.make("uuv_marl:uuv_marl/Formation-v0")``
  from a fresh interpreter (Gymnasium imports the module before the id);
- the benchmark tasks (:mod:`uuv_marl.tasks`), each under its versioned id with all three
  (``gymnasium.make("uuv_marl/PaperFormation3D-v0")``, ``pettingzoo.make("parallel",
  "uuv_marl/Fleet16-v0")``).
"""

from __future__ import annotations

import gymnasium
import pettingzoo

from uuv_marl.config import Config, load_config
from uuv_marl.envs import formation_v0
from uuv_marl.fleet import Fleet
from uuv_marl.obs import ObsLayout

__all__ = ["Config", "Fleet", "ObsLayout", "formation_v0", "load_config", "tasks", "ENV_ID"]
__version__ = "0.1.0"

ENV_ID = "uuv_marl/Formation-v0"


def _register() -> None:
    if ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", ENV_ID, "uuv_marl.envs.formation_v0:parallel_env")
    if ENV_ID not in pettingzoo.aec_registry:
        pettingzoo.register("aec", ENV_ID, "uuv_marl.envs.formation_v0:env")
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="uuv_marl.wrappers:CentralizedFormationEnv")


_register()

from uuv_marl import tasks  # noqa: E402  (registers the benchmark tasks and their ids)
