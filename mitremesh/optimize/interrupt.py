"""Ctrl-C (SIGINT) only at the step boundaries of a refinement run.

A refinement step first computes gradients (the run state does not change) and then
commits them: optimizer moments, positions, colours, remeshing, statistics. Python runs a
signal handler at whatever bytecode comes next, which may be inside a Dr.Jit callback that
swallows the exception, or half-way through the commit, where it would leave a state that
belongs to no step. :class:`DeferInterrupt` therefore only records the interrupt; the loop
asks :meth:`DeferInterrupt.check` after the gradients (stop before anything changes) and the
block raises on exit (after the commit). A second Ctrl-C interrupts at once; inside
:meth:`DeferInterrupt.critical` that leaves the state dirty, so nothing is checkpointed.
"""

from __future__ import annotations

import logging
import signal
import threading
from contextlib import contextmanager

log = logging.getLogger(__name__)


class DeferInterrupt:
    """``with DeferInterrupt() as d: ...`` holds SIGINT and raises KeyboardInterrupt on exit.

    Outside the main thread (where Python delivers no signals) it only forwards exceptions.

    Attributes:
        pending: a Ctrl-C arrived inside the block.
        dirty: the block was left by an interrupt inside :meth:`critical`.
    """

    def __init__(self) -> None:
        self.pending = False
        self.dirty = False
        self._critical = False
        self._old = None

    def __enter__(self) -> DeferInterrupt:
        self.pending = self.dirty = self._critical = False
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame) -> None:
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True
        log.warning("interrupt: stopping at the end of the current step (Ctrl-C again: now)")

    def check(self) -> None:
        """Raise KeyboardInterrupt now if a Ctrl-C is pending (call where nothing changed)."""
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt

    @contextmanager
    def critical(self):
        """A part that mutates the run state: an interrupt escaping it marks ``dirty``."""
        self._critical = True
        try:
            yield
        except KeyboardInterrupt:
            self.dirty = True
            raise
        finally:
            self._critical = False

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None
        if exc_type is None and self.pending:
            self.pending = False
            raise KeyboardInterrupt
        return False
