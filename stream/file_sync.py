"""How often record files reach the disk: a kill loses nothing written, a power cut at most about a second.

Every record is written and flushed to the operating system at once, so SIGKILL (or a
crash) of siwnet-stream loses nothing that was written: the kernel holds it. A power cut
loses what the kernel has not yet put on the storage, so a regular file is also fsynced,
from a thread of its own, once a second when something was written since the last
fsync: never per record, which on an SD card or eMMC (no power-loss protection, flash
pages rewritten on every sync) would multiply the writes and the wear by the record rate
and stall the record loop on the card's latency. An MCAP file's open chunk is closed by
the same thread every half second (ros/mcap_output.py), so that its messages are
readable after a kill too.
"""

from __future__ import annotations

import os
import stat
import threading
from collections.abc import Callable

FSYNC_INTERVAL_S = 1.0


def is_regular(descriptor: int) -> bool:
    """Only a regular file is fsynced: a pipe, terminal or device refuses it (EINVAL)."""
    return stat.S_ISREG(os.fstat(descriptor).st_mode)


class PeriodicSync:
    """Calls `sync` every interval_s on a daemon thread while something was written since its last call.

    An OSError of `sync` (a failing card) is kept in `failure` for the writer to report; the
    thread goes on, since the next fsync may succeed and the records are still written.
    """

    def __init__(self, sync: Callable[[], None], interval_s: float = FSYNC_INTERVAL_S, name: str = "siwnet-sync"):
        self._sync = sync
        self._interval_s = interval_s
        self._written = False
        self._stopping = threading.Event()
        self.failure: OSError | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def written(self) -> None:
        self._written = True

    def _run(self) -> None:
        while not self._stopping.wait(self._interval_s):
            if self._written:
                self._written = False
                try:
                    self._sync()
                except OSError as error:
                    self.failure = error
                except ValueError:
                    return  # the file was closed under us: the writer is ending

    def close(self) -> None:
        """Stop the thread (its last sync finishes first); the writer does its own final sync."""
        self._stopping.set()
        self._thread.join()
