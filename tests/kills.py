"""Test helper: a kill at a chosen file-system call (tests of the checkpoint writes)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest

#: the file-system calls a kill can fall between
CALLS = ("open", "write", "fsync", "chmod", "link", "replace", "unlink")


class Killed(BaseException):
    """The process died here (a BaseException: nothing catches it as an error)."""


@contextmanager
def killed_at(monkeypatch: pytest.MonkeyPatch, at: int | None) -> Iterator[list[str]]:
    """Within the block the ``at``-th call (0-based; None: none) of :data:`CALLS` kills the
    process: that call is not made (a ``write`` is made with half its bytes: partial output)
    and every later one raises :class:`Killed` too, so no clean-up runs: the files are those
    a killed process leaves. Yields the names of the calls made (to count them)."""
    made: list[str] = []
    dead = [False]

    def wrap(name: str, real: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            if dead[0]:
                raise Killed(name)
            if len(made) == at:
                dead[0] = True
                if name == "write":
                    real(args[0], bytes(args[1])[: len(args[1]) // 2])
                raise Killed(name)
            made.append(name)
            return real(*args, **kwargs)
        return call

    with monkeypatch.context() as m:
        for name in CALLS:
            m.setattr(os, name, wrap(name, getattr(os, name)))
        yield made
