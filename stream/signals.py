"""SIGTERM and SIGINT as a stop request between two records, for a run made of several threads.

A Python signal handler runs in the main thread at an arbitrary point, and a process-directed
signal may be delivered to any thread (onnxruntime's and OpenCV's included) where the default
action would end the process at once. So the signals are blocked in the main thread before
any other thread exists (every thread inherits the mask), the run goes on a worker thread,
and the main thread waits for the signals with sigtimedwait and only sets the stop event:
the run finishes the record it is making, then returns.

SIGHUP, which systemd sends to reload a service and a terminal sends when it closes, does not
stop the stream: there is nothing to reload (the settings are read at the start), so it is
said in one line and the stream goes on. The signals stay blocked until the process ends
(the command blocks them before its imports, which start threads of their own), so neither an
early SIGTERM nor one repeated during shutdown ends the process with the default action.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable

from siwnet.stop_signals import STOP_SIGNALS

HELD_SIGNALS = (*STOP_SIGNALS, signal.SIGHUP)
WAIT_S = 0.25  # how often the main thread looks whether the run ended by itself


@contextlib.contextmanager
def stop_signals_blocked():
    """Block SIGTERM/SIGINT/SIGHUP in this thread and every thread started inside the block.

    Signals that arrive meanwhile stay pending for run_until_stopped; any still pending at
    the end are discarded, so that a second SIGTERM during shutdown cannot kill the process
    half-way through its summary.
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    try:
        yield
    finally:
        while signal.sigtimedwait(HELD_SIGNALS, 0) is not None:
            pass
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def run_until_stopped(
    work: Callable[[], object], stop: threading.Event, hangup: Callable[[], None] = lambda: None
) -> tuple[object, int | None]:
    """work() on a thread, stop set at the first stop signal; (its result, the signal or None).

    hangup() is called at each SIGHUP, which does not stop the work. Call inside
    stop_signals_blocked(). An exception of work() is raised here.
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
        info = signal.sigtimedwait(HELD_SIGNALS, WAIT_S)
        if info is not None and info.si_signo == signal.SIGHUP:
            hangup()
        elif info is not None and stopped_by is None:
            stopped_by = info.si_signo
            stop.set()
    thread.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome.get("result"), stopped_by
