"""SIGTERM and SIGINT as an exception in the main thread, so that a run ends between two rows."""

from __future__ import annotations

import contextlib
import signal

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class StopSignalError(BaseException):
    """A stop signal arrived. A BaseException, like KeyboardInterrupt: the per-frame
    `except Exception` handlers must not turn a stop request into an error row."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_stop(signum, frame):
    raise StopSignalError(signum)


@contextlib.contextmanager
def stop_on_signals():
    """Raise StopSignalError on SIGTERM/SIGINT inside the block; the old handlers come back after."""
    previous = {sig: signal.signal(sig, _raise_stop) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
