"""Files are replaced, and existing outputs read, only where they are regular files.

An atomic replace (write a temporary file beside the target, then rename it over the
target) turns whatever the target was into a regular file: a character device such as
/dev/null, a FIFO that another program reads, a socket. `replacing` refuses such targets
(and directories) in one line before anything is written, and checks again just before
the rename. `open_regular` opens an existing file for reading without blocking on a
FIFO and refuses anything but a regular file, so that a reader never waits for a writer
that does not come, nor reads a device that never ends. Every writer of the project
that replaces a file (calibration files, checkpoints, ONNX models, siwnet-infer's
--resume) goes through here.
"""

from __future__ import annotations

import errno
import os
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


class OutputError(Exception):
    """An output file that cannot or must not be written (locked by another run, one of the
    inputs, not a file of the expected kind, a full disk); str() is one line that says why."""


class NotARegularFileError(OSError):
    """A path that is to be replaced or read exists and is not a regular file; str() is one line."""

    def __init__(self, path: str | os.PathLike, mode: int):
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        code = errno.EISDIR if stat.S_ISDIR(mode) else errno.EINVAL
        super().__init__(
            code,
            f"{kind}, not a regular file; only regular files are replaced or read: give the name of a file",
            os.fspath(path),
        )

    def __str__(self) -> str:
        return f"{self.filename}: {self.strerror}"


def existing_regular_file(path: str | os.PathLike) -> os.stat_result | None:
    """The status of the regular file at `path` (links followed), None when nothing is there.

    NotARegularFileError when something else is there.
    """
    try:
        status = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):  # nothing is there; writing it says why it cannot be
        return None
    if not stat.S_ISREG(status.st_mode):
        raise NotARegularFileError(path, status.st_mode)
    return status


@contextmanager
def replacing(
    path: str | os.PathLike, mode: str = "wb", encoding: str | None = None, sync: bool = True
) -> Iterator[IO]:
    """A file open on a fresh temporary beside `path`, renamed over `path` when the block ends.

    Refused (NotARegularFileError) before anything is written when `path` exists and is
    not a regular file. The data is on disk before the rename (unless sync=False, for
    files that are cheap to make again), so the target is at every moment either the old
    file or the complete new one. A replaced file keeps its
    permissions; a new one gets the umask's. A block that raises leaves the target
    untouched and removes the temporary.
    """
    path = Path(path)
    existing = existing_regular_file(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    text = "b" not in mode
    # "x": a fresh file (never one that appeared meanwhile), its mode from the umask.
    # Closed by the `with file` below (noqa), which needs it open in the try first.
    file = open(temporary, "x+" if text else "x+b", encoding=encoding if text else None, newline="" if text else None)  # noqa: SIM115
    try:
        with file:
            if existing is not None:
                os.fchmod(file.fileno(), stat.S_IMODE(existing.st_mode))
            yield file
            file.flush()
            if sync:
                os.fsync(file.fileno())
        existing_regular_file(path)  # it may have been swapped for a device while we wrote
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def open_regular(path: str | os.PathLike, mode: str = "r", encoding: str | None = "utf-8") -> IO:
    """`path` opened for reading; NotARegularFileError (without waiting) for a FIFO, device, folder."""
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    try:
        status = os.fstat(descriptor)
        if not stat.S_ISREG(status.st_mode):
            raise NotARegularFileError(path, status.st_mode)
        os.set_blocking(descriptor, True)
        if "b" in mode:
            return os.fdopen(descriptor, mode)
        return os.fdopen(descriptor, mode, encoding=encoding, newline="")
    except BaseException:
        os.close(descriptor)
        raise
