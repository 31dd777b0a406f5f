"""Hold Ctrl-C (SIGINT) until the end of a block that mutates the run state.

A refinement step first computes gradients (nothing of the run state changes; an interrupt
there is harmless) and then commits them: optimizer moments, positions, colours, remeshing,
statistics. An interrupt half-way through the commit would leave a state that belongs to no
step, so :class:`DeferInterrupt` postpones it to the end of the block. A second Ctrl-C inside
the block interrupts at once (the block is marked dirty; nothing is checkpointed from it).
"""

from __future__ import annotations

import logging
import signal
import threading

log = logging.getLogger(__name__)


class DeferInterrupt:
    """``with DeferInterrupt() as d: ...`` raises a held KeyboardInterrupt on exit.

    Outside the main thread (where Python delivers no signals) it does nothing.

    Attributes:
        pending: a Ctrl-C arrived inside the block.
        dirty: the block was left by a second Ctrl-C before it finished.
    """

    def __init__(self) -> None:
        self.pending = False
        self.dirty = False
        self._old = None

    def __enter__(self) -> DeferInterrupt:
        self.pending = False
        self.dirty = False
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame) -> None:
        if self.pending:
            self.dirty = True
            raise KeyboardInterrupt
        self.pending = True
        log.warning("interrupt: finishing the current step (Ctrl-C again to stop at once)")

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            self.dirty = True
        elif self.pending and exc_type is None:
            raise KeyboardInterrupt
        return False
