"""Exceptions raised by uuv_marl.

Every error names the field (or agent), the value it got and what is allowed, so a user
can fix the input without reading the source. Messages are bounded in length: the value is
abbreviated (:func:`abbreviate`) without ever building its full ``repr``, because a hostile
input (a YAML alias bomb, a million-row matrix) would otherwise make a message of megabytes.
"""

from __future__ import annotations

import argparse
import math
import reprlib
import sys
from collections.abc import Callable
from typing import Any, NoReturn

#: longest value / field / allowed text in a message (characters); the message is then at
#: most about MAX_FIELD + MAX_VALUE + MAX_ALLOWED + 20 characters long
MAX_VALUE = 200
MAX_FIELD = 200
MAX_ALLOWED = 600

_REPR = reprlib.Repr()
# reprlib stops descending and listing early, so its cost is bounded by these limits, not by
# the size of the value (the point: a shared-reference DAG of 2**40 leaves is cheap to show)
_REPR.maxlevel = 3
_REPR.maxtuple = _REPR.maxlist = _REPR.maxdict = _REPR.maxset = 8
_REPR.maxstring = _REPR.maxother = 80
_REPR.maxlong = 40


def _cut(text: str, limit: int) -> str:
    """``text`` itself, or its head and tail around an ellipsis, at most ``limit`` characters."""
    if len(text) <= limit:
        return text
    keep = limit - 5
    return f"{text[: keep - keep // 3]} ... {text[-(keep // 3):]}"


def abbreviate(value: Any, limit: int = MAX_VALUE) -> str:
    """A ``repr`` of ``value`` at most ``limit`` characters long, cheap for any size of value."""
    try:
        text = _REPR.repr(value)
    except Exception:  # a hostile __repr__ must not hide the real error
        text = f"<{type(value).__name__}>"
    return _cut(text, limit)


class ConfigError(ValueError):
    """A configuration value is invalid: names the field, the value and what is allowed.

    ``field``, ``value`` and ``allowed`` are kept as given (tests and callers inspect them);
    only the message abbreviates them.
    """

    def __init__(self, field: str, value: Any, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{_cut(str(field), MAX_FIELD)}: got {abbreviate(value)}; "
                         f"allowed: {_cut(str(allowed), MAX_ALLOWED)}")

    def __reduce__(self) -> tuple[Any, ...]:
        # Exceptions pickle as cls(*self.args) by default, which would pass the message as the
        # field; keep the three parts so errors cross process boundaries (Ray, multiprocessing)
        return (type(self), (self.field, self.value, self.allowed))


def require(condition: bool, field: str, value: Any, allowed: str) -> None:
    """Raise ``ConfigError(field, value, allowed)`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(field, value, allowed)


class ArtifactError(ConfigError):
    """A file we were asked to load (model, checkpoint, statistics) is unusable: names the
    file, what is wrong and, for checkpoints, whether an older one can be used instead."""


def check_open(closed: bool, call: str, view: str) -> None:
    """Every view's ``close()`` convention: ``step`` / ``reset`` after ``close()`` raise
    RuntimeError naming the call and the view (instead of running on released resources)."""
    if closed:
        raise RuntimeError(f"{call}() called on a closed {view}; create a new one")


# ------------------------------------------------------------------------------- scripts
class ScriptParser(argparse.ArgumentParser):
    """argparse with the scripts' error convention: one line ``error: ...`` on stderr, exit 2
    (argparse's own prints the usage too; ``--help`` still shows it)."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {_cut(message, MAX_FIELD + MAX_VALUE + MAX_ALLOWED)}", file=sys.stderr)
        raise SystemExit(2)


def _number(text: str, option: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{option}: got {abbreviate(text)}; allowed: a number"
                                         ) from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{option}: got {text}; allowed: a finite number")
    return value


def int_option(low: int, high: int | None = None) -> Callable[[str], int]:
    """argparse ``type=``: an integer in [low, high] (high None: no upper bound)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"got {abbreviate(text)}; allowed: an integer >= {low}") from None
        if value < low or (high is not None and value > high):
            span = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"got {value}; allowed: an integer {span}")
        return value
    parse.__name__ = "integer"  # argparse names the type in its messages
    return parse


def float_option(low: float, high: float = math.inf, low_open: bool = False
                 ) -> Callable[[str], float]:
    """argparse ``type=``: a finite number in [low, high] (``low_open``: (low, high])."""
    def parse(text: str) -> float:
        value = _number(text, "value")
        if (value <= low if low_open else value < low) or value > high:
            span = f"{'>' if low_open else '>='} {low:g}" + (f" and <= {high:g}"
                                                            if math.isfinite(high) else "")
            raise argparse.ArgumentTypeError(f"got {value:g}; allowed: a finite number {span}")
        return value
    parse.__name__ = "number"
    return parse


def script_main(run: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """Run a script's ``run(argv)``: bad input (ConfigError: configs, options, paths, files to
    load) is one line ``error: ...`` on stderr and exit status 2; real bugs keep their
    traceback."""
    try:
        return run(argv)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
