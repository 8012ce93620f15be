"""A policy named on a command line: a baseline variant, a trained residual (an SB3
``model.zip`` or a JAX trainer's ``model.npz``; with ``+cbf`` appended, behind the safety
filter), or ``module:callable`` (``scripts/benchmark.py`` and ``scripts/record.py``
``--policy``).

:func:`builder` turns the name into a :data:`uuv_marl.baselines.benchmark.Builder`, ``build(cfg) ->
(run_cfg, policy)`` for a task's scenario ``cfg``; a bad name is a ConfigError naming
``--policy`` before anything runs. A residual model is loaded once (nothing unpickled:
:func:`uuv_marl.agents.evaluate.load_model`) and runs on a task only if its learner spaces equal the
model's (:class:`uuv_marl.baselines.benchmark.NotApplicable` otherwise; a deepsets model,
``algorithm.policy: deepsets``, fits a task with any number of neighbour slots whose head,
slot and tail hold its fields, e.g. another fleet size). ``module:callable`` is a
factory called with the task's Config that returns a batched policy (``reset(batch,
seed=None, mask=None)``, ``act(obs (B, N, obs_dim)) -> (B, N, D)`` in [-1, 1]); importing the
module runs its code (docs/SECURITY.md). That policy runs behind :class:`CheckedPolicy`: an
action of the wrong shape or kind, NaN or inf, or an exception inside the policy is a
ConfigError naming ``--policy`` and what was wrong.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from uuv_marl.baselines.benchmark import Builder, NotApplicable, variant_builder
from uuv_marl.baselines.controllers import FILTER_SUFFIX, variant_names
from uuv_marl.baselines.evaluation import with_relative_velocity
from uuv_marl.config import Config
from uuv_marl.core.backend import to_numpy
from uuv_marl.errors import ConfigError, ScriptParser, abbreviate
from uuv_marl.plugins import load_plugins_of

MODEL_KINDS = "an SB3 model.zip or a JAX trainer's model.npz, +cbf: behind the safety filter"
POLICY_HELP = (f"a variant from {variant_names()}, the path of a trained residual ({MODEL_KINDS}), "
               "or module:callable (a factory (cfg) -> batched policy)")


def policy_parser(description: str | None, argv: list[str] | None,
                  many: bool = False) -> ScriptParser:
    """The parser of a script that takes ``--policy`` (several with ``many``), with
    ``--model-config`` and ``--plugin`` (imported now, before the rest is parsed, so that
    the tasks and variants it registers are accepted)."""
    load_plugins_of(argv)
    p = ScriptParser(description=description, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import a plug-in first (registers tasks, variants, kinds)")
    p.add_argument("--policy", nargs="+" if many else None, default=None, metavar="POLICY",
                   required=not many, help=POLICY_HELP)
    p.add_argument("--model-config", type=Path, default=None,
                   help="training YAML of a .zip policy (default: config.yaml next to it)")
    return p


def model_builder(path: Path, config: Path | None, safety: bool = False) -> Builder:
    """The builder of a trained residual (uuv_marl.agents.evaluate), an SB3 ``.zip`` or the
    JAX trainer's ``.npz``: runs a task whose learner spaces equal the model's, NotApplicable
    otherwise; ``safety``: behind the safety filter (the task's scenario then observes
    relative velocities, an observation-only change the learner does not see)."""
    if not path.is_file():
        raise ConfigError("--policy", str(path), f"an existing model file ({MODEL_KINDS})")
    cfg_path = config or path.parent / "config.yaml"
    if not cfg_path.is_file():
        raise ConfigError("--model-config", str(cfg_path), "an existing training YAML "
                          "(default: config.yaml next to the model)")
    from uuv_marl.agents.config import load_train_config  # torch and SB3 only for a .zip
    from uuv_marl.agents.evaluate import check_spaces, learner_spaces, load_model, residual_policy
    from uuv_marl.residual import unfiltered

    train_cfg = load_train_config(cfg_path)
    model = load_model(path, train_cfg)

    def build(cfg: Config) -> tuple[Config, Any]:
        try:
            # the learner reads the scenario without the filter's sensing (learner_view)
            check_spaces(model, *learner_spaces(train_cfg, unfiltered(cfg)), f"model {path.name}")
        except ConfigError:
            raise NotApplicable(f"its spaces differ from the model's, trained on "
                                f"{train_cfg.scenario().name}") from None
        run_cfg = with_relative_velocity(cfg) if safety else cfg
        return run_cfg, residual_policy(train_cfg, model, run_cfg, safety=safety)

    return build


def factory_builder(spec: str) -> Builder:
    """The builder of ``module:callable`` (called with the task's Config)."""
    module_name, _, attr = spec.partition(":")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise ConfigError("--policy", spec, f"an importable module:callable ({err})") from None
    if not callable(factory):
        raise ConfigError("--policy", spec, "module:callable naming a callable")

    def build(cfg: Config) -> tuple[Config, Any]:
        policy = _guarded(spec, "the factory", factory, cfg)
        for method in ("reset", "act"):
            if not callable(getattr(policy, method, None)):
                raise ConfigError("--policy", spec, f"a factory whose policy has {method}()")
        return cfg, CheckedPolicy(policy, spec, (cfg.n_vehicles, cfg.n_dof))

    return build


def _guarded(spec: str, what: str, call: Any, *args: Any, **kwargs: Any) -> Any:
    """``call(*args, **kwargs)`` of a user's policy code: an exception it raises becomes a
    ConfigError naming ``--policy``, what raised and the exception's type and message (a
    script then prints one line ``error: ...``, exit 2). NotApplicable passes: it skips a
    task."""
    try:
        return call(*args, **kwargs)
    except NotApplicable:
        raise
    except Exception as err:  # noqa: BLE001 - any failure of user code is the input's fault
        raise ConfigError("--policy", spec, f"a policy whose {what} runs; it raised "
                          f"{type(err).__name__}: {err}") from None


class CheckedPolicy:
    """A ``module:callable`` policy behind the checks of every call: ``act`` must return
    real (float or integer), finite numbers of shape (B, N, D) for observations (B, N, F);
    anything else, or an exception inside the policy, is a ConfigError naming ``--policy``
    and what was wrong (instead of a traceback deep in the simulator, or a NaN in the
    scores). Other attributes (``estimate``, ``filter_stats``, ...) are the policy's own.

    Args:
        policy: the factory's batched policy (``reset``, ``act``).
        spec: the ``--policy`` text (named in the errors).
        per_copy: (N, D), the action shape of one copy.
    """

    def __init__(self, policy: Any, spec: str, per_copy: tuple[int, int]) -> None:
        self.policy, self.spec, self.per_copy = policy, spec, per_copy

    def __getattr__(self, name: str) -> Any:
        if name == "policy":  # not set yet (copy, pickle): no recursion
            raise AttributeError(name)
        return getattr(self.policy, name)

    def reset(self, batch: int, seed: Any = None, mask: Any = None) -> Any:
        """The policy's ``reset`` (an exception in it is a ConfigError naming ``--policy``)."""
        return _guarded(self.spec, "reset()", self.policy.reset, batch, seed=seed, mask=mask)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The policy's action for ``obs`` (B, N, F), checked, as float64 (B, N, D)."""
        return self.check(_guarded(self.spec, "act()", self.policy.act, obs), obs.shape[0])

    def check(self, action: Any, batch: int) -> np.ndarray:
        """``action`` as float64 (B, N, D), or a ConfigError naming what is wrong with it."""
        shape = (batch, *self.per_copy)
        wanted = f"act() returning real, finite numbers of shape {shape} (copies, vehicles, DOF)"

        def refuse(what: str) -> NoReturn:
            raise ConfigError("--policy", self.spec, f"a policy with {wanted}; {what}")

        try:
            arr = np.asarray(to_numpy(action) if hasattr(action, "detach") else action)
        except Exception as err:  # noqa: BLE001 - ragged lists, hostile __array__
            refuse(f"act() returned {abbreviate(action, 80)} ({type(err).__name__})")
        if arr.dtype.kind not in "fiu":
            refuse(f"act() returned dtype {arr.dtype}")
        if arr.shape != shape:
            refuse(f"act() returned shape {arr.shape}")
        bad = ~np.isfinite(arr)
        if bad.any():
            b, i, j = np.argwhere(bad)[0]
            refuse(f"act() returned {arr[b, i, j]} for vehicle {i}, DOF {j} of copy {b}")
        return arr.astype(np.float64)


def builder(spec: str, model_config: Path | None = None) -> Builder:
    """A --policy value's builder (ConfigError naming --policy for a bad one)."""
    if spec in variant_names():
        return variant_builder(spec)
    model, plus, rest = spec.partition(FILTER_SUFFIX)
    if model.endswith((".zip", ".npz")) and not rest:
        return model_builder(Path(model), model_config, safety=bool(plus))
    if ":" in spec and all(part.isidentifier() for part in spec.split(":")[0].split(".")):
        return factory_builder(spec)
    raise ConfigError("--policy", spec, POLICY_HELP)
