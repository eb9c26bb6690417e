"""A costly step (a localizer) off the bus loop: it always works on the newest data.

:class:`NewestStepper` runs ``step(work)`` on a worker thread.  ``submit(work)`` never
blocks: work submitted while a step runs waits, and the next step takes everything
pending fused into one item (``fuse(older, newer)``, on the worker thread), so the loop
that assembles epochs keeps its rate whatever a step costs and the step is never more
than one step behind the newest epoch.  A step that costs more than an epoch
then works on batches of several epochs (every range in them is fused, none dropped);
``fused`` counts the epochs that went into another one's step.  ``fuse_epochs=k``
makes every step take at least ``k`` submitted items (fused) even when the step keeps
up: a localizer whose cost has a fixed part per step (health, the estimate's message)
then pays it once per ``k`` epochs (a big team's configuration: estimates at
``1/k`` of the epoch rate, each ``k`` epochs of ranges; ``idle`` steps what is pending
whatever its size).  ``max_epochs=m`` bounds what a step takes after a stall: of more
than ``m`` pending items the oldest are dropped unstepped (``dropped`` counts them; the
ranges and scans of those epochs are lost to the step), so the first step after a stall
of the process costs at most ``m`` epochs and the next estimate is of fresh data (None,
the default: every item is fused, none dropped).  ``on_result(work,
result)`` runs on the worker thread after each step (the team publishes the estimate
there).  Threads share the interpreter lock: this decouples the epoch clock from the
step's duration, it does not give the step more CPU.

:class:`ChildStep` is a step that runs in a child process (``spawn``: its own
interpreter, so its own interpreter lock): ``NewestStepper(ChildStep(factory), ...)``
steps there, and the parent's threads (the bus intake, the epoch loop) no longer wait for
the lock while the localizer computes.  The child builds its step with ``factory()`` (a
picklable callable: it may warm the step up first); each call pickles the work to it and
the result back (about 1 ms for a few hundred ranges).  An exception in the step comes
back as :class:`StepError`; a child that dies takes the step down with the same error.

:func:`fuse_localization_epochs` is the fusion for :class:`LocalizationEpoch`: ranges,
lidar scans concatenated in time order; the newest VIO sample and range-finder reading
per robot; the later epoch's time.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Generic, TypeVar

from covis.errors import CovisError
from covis.localization import LocalizationEpoch
from covis.stamps import stamp_ns

__all__ = ["ChildStep", "NewestStepper", "StepError", "fuse_localization_epochs",
           "newest_per_pair"]

log = logging.getLogger(__name__)

W = TypeVar("W")
R = TypeVar("R")


def fuse_localization_epochs(a: LocalizationEpoch, b: LocalizationEpoch) -> LocalizationEpoch:
    """``a`` then ``b`` as one epoch at ``b``'s time (see the module docstring)."""
    rf = dict(a.rangefinder_m)
    rf.update({k: v for k, v in b.rangefinder_m.items() if v is not None or k not in rf})
    late = b if stamp_ns(b.t_ns, b.t_s) >= stamp_ns(a.t_ns, a.t_s) else a
    return LocalizationEpoch(t_s=late.t_s, ranges=(*a.ranges, *b.ranges),
                             vio={**a.vio, **b.vio}, rangefinder_m=rf,
                             lidar=(*a.lidar, *b.lidar), t_ns=late.t_ns)


def newest_per_pair(epoch: LocalizationEpoch) -> LocalizationEpoch:
    """``epoch`` with only the newest range of each node pair (the last of equal stamps),
    in the epoch's order: a step's work bounded by the number of pairs, however many
    epochs were fused into it (after a stall, the source's skip to the newest epoch and
    the stepper's fusing hand over every range since).  An epoch of one range per pair
    is returned as it is."""
    newest: dict[tuple[str, str], int] = {}
    for k, m in enumerate(epoch.ranges):
        key = (m.a, m.b) if m.a <= m.b else (m.b, m.a)
        j = newest.get(key)
        if j is None or stamp_ns(m.t_ns, m.t_s) >= stamp_ns(epoch.ranges[j].t_ns,
                                                             epoch.ranges[j].t_s):
            newest[key] = k
    if len(newest) == len(epoch.ranges):
        return epoch
    keep = sorted(newest.values())
    return replace(epoch, ranges=tuple(epoch.ranges[k] for k in keep))


class NewestStepper(Generic[W, R]):
    """``step`` on a worker thread, always on the newest (fused) work; see the module."""

    def __init__(self, step: Callable[[W], R], fuse: Callable[[W, W], W],
                 on_result: Callable[[W, R], None] | None = None,
                 name: str = "covis-step", fuse_epochs: int = 1,
                 max_epochs: int | None = None) -> None:
        if fuse_epochs < 1:
            raise ValueError(f"fuse_epochs must be at least 1, got {fuse_epochs}")
        if max_epochs is not None and max_epochs < fuse_epochs:
            raise ValueError(f"max_epochs ({max_epochs}) must be at least fuse_epochs "
                             f"({fuse_epochs})")
        self._step, self._fuse, self._on_result = step, fuse, on_result
        self.fuse_epochs = fuse_epochs
        self.max_epochs = max_epochs
        self._pending: deque[W] = deque()     # submitted, not yet stepped (oldest first)
        self._flush = False                  # idle(): step the pending items whatever their number
        self._cv = threading.Condition()
        self._closed = False
        self._busy = False
        self.submitted = 0
        self.steps = 0
        self.fused = 0
        """Submitted items that were fused into a later one (not stepped on their own)."""
        self.dropped = 0
        """Submitted items dropped unstepped (more than ``max_epochs`` pending: the oldest)."""
        self.error: BaseException | None = None
        self.latest: tuple[W, R] | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, work: W) -> None:
        """Hand over new work (never blocks; fused with what is pending when stepped)."""
        with self._cv:
            self.submitted += 1
            self._pending.append(work)
            if self.max_epochs is not None and len(self._pending) > self.max_epochs:
                self._pending.popleft()
                self.dropped += 1
            self._cv.notify()

    def idle(self, timeout_s: float) -> bool:
        """Wait until nothing is pending or running; False after ``timeout_s``."""
        with self._cv:
            self._flush = True
            self._cv.notify_all()
            try:
                return self._cv.wait_for(lambda: (not self._pending and not self._busy)
                                         or self._closed, timeout=timeout_s)
            finally:
                self._flush = False

    def close(self, timeout_s: float = 5.0) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._closed or (bool(self._pending) and (
                    len(self._pending) >= self.fuse_epochs or self._flush)))
                if self._closed:
                    return
                items = list(self._pending)
                self._pending.clear()
                self.fused += len(items) - 1
                self._busy = True
            try:
                work = functools.reduce(self._fuse, items)
                result = self._step(work)
                self.latest = (work, result)
                self.steps += 1
                if self._on_result is not None:
                    self._on_result(work, result)
            except Exception as exc:       # keep the error for the caller; stop stepping
                log.error("step failed: %s", exc)
                self.error = exc
                with self._cv:
                    self._busy = False
                    self._closed = True
                    self._cv.notify_all()
                return
            with self._cv:
                self._busy = False
                self._cv.notify_all()


class StepError(CovisError):
    """A step in a child process failed (its message), or the child died."""


def _child_main(conn: Any, factory: Callable[[], Callable[[Any], Any]]) -> None:
    """The child: build the step, then answer each work item until None or EOF."""
    try:
        step = factory()
        conn.send(("ready", None, time.process_time()))
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}", time.process_time()))
        return
    while True:
        try:
            work = conn.recv()
        except (EOFError, OSError):           # the parent is gone
            return
        if work is None:
            return
        try:
            conn.send(("ok", step(work), time.process_time()))
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}", time.process_time()))


class ChildStep(Generic[W, R]):
    """``factory()``'s step, run in a child process; call it like the step (see module)."""

    def __init__(self, factory: Callable[[], Callable[[W], R]], name: str = "covis-step",
                 start_timeout_s: float = 600.0) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_child_main, args=(child, factory), name=name,
                                 daemon=True)
        self._proc.start()
        child.close()
        self.cpu_s = 0.0
        """CPU seconds the child used so far (its start-up included)."""
        self._lock = threading.Lock()
        if not self._conn.poll(start_timeout_s):
            self.close()
            raise StepError(f"{name}: the child process did not start within "
                            f"{start_timeout_s:g} s")
        self._answer()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def _answer(self) -> Any:
        try:
            kind, value, cpu = self._conn.recv()
        except (EOFError, OSError):
            raise StepError(f"{self._proc.name}: the child process died "
                            f"(exit code {self._proc.exitcode})") from None
        self.cpu_s = cpu
        if kind == "error":
            raise StepError(value)
        return value

    def __call__(self, work: W) -> R:
        with self._lock:
            try:
                self._conn.send(work)
            except (BrokenPipeError, OSError):
                raise StepError(f"{self._proc.name}: the child process died "
                                f"(exit code {self._proc.exitcode})") from None
            result: R = self._answer()
            return result

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the child (asks it, then terminates it after ``timeout_s``)."""
        if self._proc.is_alive():
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout_s)
        self._conn.close()
