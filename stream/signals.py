"""SIGTERM and SIGINT as a stop request between two records, for a run made of several threads.

A Python signal handler runs in the main thread at an arbitrary point, and a process-directed
signal may be delivered to any thread (onnxruntime's and OpenCV's included) where the default
action would end the process at once. So the signals are blocked in the main thread before
any other thread exists (every thread inherits the mask), the run goes on a worker thread,
and the main thread waits for the signals with sigtimedwait and only sets the stop event:
the run finishes the record it is making, then returns.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Callable

from siwnet.stop_signals import STOP_SIGNALS

WAIT_S = 0.25  # how often the main thread looks whether the run ended by itself


@contextlib.contextmanager
def stop_signals_blocked():
    """Block SIGTERM/SIGINT in this thread and every thread started inside the block.

    Signals that arrive meanwhile stay pending for run_until_stopped; any still pending at
    the end are discarded, so that a second SIGTERM during shutdown cannot kill the process
    half-way through its summary.
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        while signal.sigtimedwait(STOP_SIGNALS, 0) is not None:
            pass
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def run_until_stopped(work: Callable[[], object], stop: threading.Event) -> tuple[object, int | None]:
    """work() on a thread, stop set at the first stop signal; (its result, the signal or None).

    Call inside stop_signals_blocked(). An exception of work() is raised here.
    """
    outcome: dict[str, object] = {}

    def target() -> None:
        try:
            outcome["result"] = work()
        except BaseException as error:  # handed to the main thread, which reports it
            outcome["error"] = error

    thread = threading.Thread(target=target, name="siwnet-stream-loop")
    thread.start()
    stopped_by = None
    while thread.is_alive():
        info = signal.sigtimedwait(STOP_SIGNALS, WAIT_S)
        if info is not None and stopped_by is None:
            stopped_by = info.si_signo
            stop.set()
    thread.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome.get("result"), stopped_by
