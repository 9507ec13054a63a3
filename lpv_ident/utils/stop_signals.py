"""
SIGINT and SIGTERM as a stop request that a process handles at a moment of its choosing.

A ROS node must not take a Ctrl-C as an exception raised wherever Python happens to be: raised
inside a callback that the EventsExecutor runs from C++, it ends in ``std::terminate`` (an
abort), and rclpy's own handler shuts the context down under the running node (``context is
invalid`` errors, skipped state saves). :data:`STOP` records the first SIGINT or SIGTERM
instead; the process checks :attr:`StopSignals.requested` between steps. Only inside
:meth:`StopSignals.interruptible` (start-up work that owns no ROS entity yet: imports, kernel
compilation) does the first signal raise :class:`Interrupted`, so that a long start can be cut
short at once.
"""

from contextlib import contextmanager
import signal
from typing import Iterator, Optional

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """A stop signal arrived during interruptible start-up work (not an ``Exception``)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopSignals:
    """The first SIGINT/SIGTERM of the process, remembered; later ones are ignored."""

    def __init__(self):
        self.signum: Optional[int] = None
        self._raising = False
        self._installed = False

    def install(self) -> 'StopSignals':
        """Take over SIGINT and SIGTERM (idempotent); return self."""
        if not self._installed:
            for sig in SIGNALS:
                signal.signal(sig, self._handle)
            self._installed = True
        return self

    @property
    def requested(self) -> bool:
        """Return whether a stop signal has arrived."""
        return self.signum is not None

    @property
    def name(self) -> str:
        """Return the name of the signal received ('' before any)."""
        return signal.Signals(self.signum).name if self.signum is not None else ''

    def _handle(self, signum: int, _frame) -> None:
        if self.signum is not None:
            return
        self.signum = signum
        if self._raising:
            self._raising = False
            raise Interrupted(signum)

    @contextmanager
    def interruptible(self) -> Iterator[None]:
        """Let the first stop signal raise :class:`Interrupted` inside this block."""
        if self.signum is not None:
            raise Interrupted(self.signum)
        self._raising = True
        try:
            yield
        finally:
            self._raising = False


#: The process-wide stop request (one per process, like the signal handlers themselves).
STOP = StopSignals()
