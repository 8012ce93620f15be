"""``--policy module:callable`` (agents/policy_spec.py): the policy runs behind CheckedPolicy,
so a bad action or an exception inside it is one line ``error: --policy ...`` and exit 2 in
``benchmark.py`` and ``record.py``, never a traceback or NaN scores."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from script_helpers import load_script, one_line_error

from uuv_marl.agents.policy_spec import CheckedPolicy, builder
from uuv_marl.config import Config
from uuv_marl.errors import ConfigError

benchmark = load_script("benchmark")
record = load_script("record")
TASK = "PaperFormation2D-v0"


class _Policy:
    """A batched policy whose ``act`` returns ``make(obs)``."""

    def __init__(self, make: Any) -> None:
        self.make = make
        self.estimate = None

    def reset(self, batch: int, seed: Any = None, mask: Any = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> Any:
        return self.make(obs)


def _zeros(obs: np.ndarray, d: int = 3) -> np.ndarray:
    return np.zeros((obs.shape[0], obs.shape[1], d))


def _raise(obs: np.ndarray) -> Any:
    raise KeyError("no such gain")


BAD_ACTS: dict[str, tuple[Any, str]] = {
    "nan": (lambda o: _zeros(o) * np.nan, "act() returned nan for vehicle 0, DOF 0 of copy 0"),
    "inf": (lambda o: np.where(np.arange(3) == 2, np.inf, _zeros(o)), "returned inf"),
    "shape": (lambda o: np.zeros(3), "act() returned shape (3,)"),
    "dof": (lambda o: _zeros(o, 5), "returned shape"),
    "strings": (lambda o: [["a"]], "act() returned dtype <U1"),
    "objects": (lambda o: np.array([object()]), "act() returned dtype object"),
    "bool": (lambda o: _zeros(o) > 1, "act() returned dtype bool"),
    "complex": (lambda o: _zeros(o) + 1j, "act() returned dtype complex128"),
    "ragged": (lambda o: [[0.0], [0.0, 1.0]], "ValueError"),
    "none": (lambda o: None, "act() returned dtype object"),
    "raises": (_raise, "act() runs; it raised KeyError: 'no such gain'"),
}


def _factory(kind: str) -> Any:
    def make(cfg: Config) -> _Policy:
        return _Policy(BAD_ACTS[kind][0])
    return make


for _kind in BAD_ACTS:  # module:callable targets, e.g. test_policy_checks:bad_nan
    globals()[f"bad_{_kind}"] = _factory(_kind)


def raising_factory(cfg: Config) -> Any:
    raise RuntimeError("factory broke")


class _ResetRaises(_Policy):
    def reset(self, batch: int, seed: Any = None, mask: Any = None) -> None:
        raise ZeroDivisionError("division by zero")


def reset_raises(cfg: Config) -> _Policy:
    return _ResetRaises(_zeros)


def good(cfg: Config) -> _Policy:
    return _Policy(lambda o: _zeros(o, cfg.n_dof).astype(np.float32))


@pytest.mark.parametrize("kind", sorted(BAD_ACTS))
def test_checked_policy_refuses_each_bad_action(kind: str) -> None:
    policy = CheckedPolicy(_Policy(BAD_ACTS[kind][0]), f"m:{kind}", (2, 3))
    with pytest.raises(ConfigError, match="--policy: got 'm:") as err:
        policy.act(np.zeros((4, 2, 7)))
    assert BAD_ACTS[kind][1] in str(err.value)


def test_checked_policy_passes_a_good_action_and_the_policy_attributes() -> None:
    _, policy = builder("test_policy_checks:good")(benchmark.get_task(TASK).scenario())
    out = policy.act(np.zeros((2, 4, 30)))
    assert out.dtype == np.float64 and out.shape == (2, 4, 3)
    assert policy.estimate is None  # the evaluation reads it


@pytest.mark.parametrize("kind", ["nan", "shape", "strings", "raises"])
def test_benchmark_names_the_bad_policy(capsys: pytest.CaptureFixture, tmp_path: Path,
                                        kind: str) -> None:
    one_line_error(capsys, benchmark.main,
                   ["--policy", f"test_policy_checks:bad_{kind}", "--tasks", TASK,
                    "--out", str(tmp_path)], "error: --policy: got 'test_policy_checks:bad_",
                   BAD_ACTS[kind][1], seconds=60)


@pytest.mark.parametrize("factory, needle", [
    ("raising_factory", "the factory runs; it raised RuntimeError: factory broke"),
    ("reset_raises", "reset() runs; it raised ZeroDivisionError: division by zero"),
    ("bad_dof", "act() returned shape (1, 4, 5)"),
    ("bad_inf", "returned inf for vehicle 0, DOF 2 of copy 0"),
])
def test_record_names_the_bad_policy(capsys: pytest.CaptureFixture, tmp_path: Path,
                                     factory: str, needle: str) -> None:
    one_line_error(capsys, record.main,
                   ["--policy", f"test_policy_checks:{factory}", "--task", TASK,
                    "--out", str(tmp_path / "run.gif"), "--episode-seconds", "0.5"],
                   f"error: --policy: got 'test_policy_checks:{factory}'", needle, seconds=60)
    assert not (tmp_path / "run.gif").exists()
