"""One run at a time per output file: an exclusive, non-blocking lock on the file itself.

Two runs appending to one file interleave and garble rows, so a run holds an exclusive
`flock` on its output from open to close, and a second run on the same file is refused
before it changes anything. The lock is on the file (its inode), not on a lock file
beside it, so nothing is left behind. --resume replaces the file atomically; the new file
is locked before it is renamed into place, and a run that locked a file that was then
replaced under it sees that the path names another file, and tries again.
"""

from __future__ import annotations

import fcntl
import os
import stat
from pathlib import Path

from siwnet.regular_files import NotARegularFileError, OutputError


def lock_output(path: Path) -> tuple[int, bool]:
    """A read-write descriptor of the regular file at `path`, exclusively locked, and whether it existed.

    The file is created (empty) when missing and never truncated here: that is the
    caller's choice once the lock is held. OutputError when another run holds it,
    NotARegularFileError when the path names something other than a regular file.
    """
    while True:
        existed = os.path.lexists(path)
        descriptor = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC, 0o666)
        try:
            opened = os.fstat(descriptor)
            if not stat.S_ISREG(opened.st_mode):
                raise NotARegularFileError(path, opened.st_mode)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise OutputError(
                    f"{path} is being written by another run (it is locked); wait for that run "
                    "to end, or give another output file"
                ) from None
            if _same_file(path, opened):
                os.set_blocking(descriptor, True)
                return descriptor, existed
        except BaseException:
            os.close(descriptor)
            raise
        os.close(descriptor)  # the file was replaced while we locked it: lock the one there now


def lock_descriptor(descriptor: int) -> None:
    """Lock a file this run has just made (a replacement, before it is renamed into place)."""
    fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)


def _same_file(path: Path, opened: os.stat_result) -> bool:
    try:
        current = os.stat(path)
    except FileNotFoundError:
        return False
    return (current.st_dev, current.st_ino) == (opened.st_dev, opened.st_ino)
