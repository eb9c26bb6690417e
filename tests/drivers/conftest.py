"""Fixtures of the driver tests: child processes never outlive their test."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Callable, Iterator
from typing import Any

import pytest


def _default_sigint() -> None:
    """In the child: SIGINT delivered and with its default action, whatever the test
    process inherited (a runner may start the suite with SIGINT ignored or blocked), so
    the tests' Ctrl-C reaches the driver as it would from a terminal."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def spawn() -> Iterator[Callable[..., subprocess.Popen[str]]]:
    """``spawn(args, **popen_kwargs)``: a text-mode Popen killed at teardown if still alive."""
    procs: list[subprocess.Popen[str]] = []

    def _spawn(args: list[str], **kw: Any) -> subprocess.Popen[str]:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("preexec_fn", _default_sigint)
        p = subprocess.Popen(args, text=True, **kw)
        procs.append(p)
        return p

    yield _spawn
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
