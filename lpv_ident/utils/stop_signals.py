"""
SIGINT and SIGTERM as a stop request that a process handles at a moment of its choosing.

A ROS node must not take a Ctrl-C as an exception raised wherever Python happens to be: raised
inside a callback that the EventsExecutor runs from C++, it ends in ``std::terminate`` (an
abort), and rclpy's own handler shuts the context down under the running node (``context is
invalid`` errors, skipped state saves). :data:`STOP` records the first SIGINT or SIGTERM
instead; the process checks :attr:`StopSignals.requested` between steps.

Start-up work that owns nothing yet (imports, kernel compilation: seconds) runs inside
:meth:`StopSignals.interruptible`: a signal there ends the process at once with status 0 and
one line. It does not raise an exception, because the handler may run inside a ctypes callback
of the compiler or a ``__del__``, where Python only prints the exception and goes on.
"""

from contextlib import contextmanager
import os
import signal
import time
from typing import Callable, Iterator, Optional

SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: How long a process stopped during start-up lingers before it exits (s). A non-interactive
#: ``ros2 launch`` sends its own SIGINT right after the terminal's; asyncio there misreports a
#: child that already exited as "process has died [exit code 255]" (its send_signal reaps it).
LINGER_S = 0.3


class StopSignals:
    """The first SIGINT/SIGTERM of the process, remembered; later ones are ignored."""

    def __init__(self):
        self.signum: Optional[int] = None
        self._exit_as: Optional[str] = None
        self._cleanup: Optional[Callable[[], None]] = None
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
        if self._exit_as is not None:
            self.exit_now(self._exit_as)

    def ignore_from_now(self) -> None:
        """
        Ignore SIGINT and SIGTERM for the rest of the process (it is ending).

        At exit CPython restores the default action of every signal with a Python handler, so a
        second Ctrl-C (``ros2 launch`` forwards one after the terminal's) arriving while the
        interpreter finalizes (DDS teardown) killed the process with status -2; SIG_IGN is
        left in place.
        """
        for sig in SIGNALS:
            signal.signal(sig, signal.SIG_IGN)

    def exit_now(self, who: str) -> None:
        """End the process with status 0 after one line saying so (only the block's cleanup)."""
        if self._cleanup is not None:
            self._cleanup()
        line = f'[INFO] [{who}]: stopped by {self.name} during start-up\n'
        os.write(2, line.encode())
        time.sleep(LINGER_S)
        os._exit(0)

    @contextmanager
    def interruptible(self, who: str,
                      cleanup: Optional[Callable[[], None]] = None) -> Iterator[None]:
        """
        Inside this block a stop signal ends the process at once (``who`` names it).

        ``cleanup`` (say, removing a temporary directory) runs first: the process exits
        without unwinding, so no ``finally`` or ``with`` outside the block runs.
        """
        self._cleanup = cleanup
        if self.signum is not None:
            self.exit_now(who)
        self._exit_as = who
        try:
            yield
        finally:
            self._exit_as = None
            self._cleanup = None


#: The process-wide stop request (one per process, like the signal handlers themselves).
STOP = StopSignals()
