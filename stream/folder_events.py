"""Change notification for a watch folder: Linux inotify through the C library, no package needed.

    events = FolderEvents.open(folder)      # None where the platform has no inotify
    names = events.read(timeout_s=0.05)     # names created, written, moved in or removed since
    events.close()

A folder of 50,000 old files costs nothing while nothing changes: the kernel says which names
changed, so the folder is never listed again. When the kernel's event queue overflows (a
burst of more events than it holds), read() returns None: the caller lists the folder once.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import select
import struct
import sys

IN_MODIFY = 0x002
IN_ATTRIB = 0x004
IN_CLOSE_WRITE = 0x008
IN_MOVED_FROM = 0x040
IN_MOVED_TO = 0x080
IN_CREATE = 0x100
IN_DELETE = 0x200
IN_DELETE_SELF = 0x400
IN_MOVE_SELF = 0x800
IN_Q_OVERFLOW = 0x4000
IN_IGNORED = 0x8000
IN_ONLYDIR = 0x01000000
IN_NONBLOCK = os.O_NONBLOCK
IN_CLOEXEC = os.O_CLOEXEC
WATCHED = (
    IN_MODIFY
    | IN_ATTRIB
    | IN_CLOSE_WRITE
    | IN_MOVED_FROM
    | IN_MOVED_TO
    | IN_CREATE
    | IN_DELETE
    | IN_DELETE_SELF
    | IN_MOVE_SELF
)
_EVENT = struct.Struct("iIII")  # wd, mask, cookie, len; then len bytes of NUL-padded name
READ_BYTES = 64 * 1024


class FolderGoneError(OSError):
    """The watched folder was removed or moved away."""


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.inotify_init1.argtypes = [ctypes.c_int]
        libc.inotify_add_watch.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_uint32]
        return libc
    except (OSError, AttributeError):
        return None


class FolderEvents:
    """An inotify watch on one folder."""

    def __init__(self, descriptor: int):
        self._descriptor = descriptor
        self._poll = select.poll()
        self._poll.register(descriptor, select.POLLIN)

    @classmethod
    def open(cls, folder: str | os.PathLike) -> FolderEvents | None:
        """A watch on the folder, or None where inotify is not available (another OS, no watches left)."""
        libc = _libc()
        if libc is None:
            return None
        descriptor = libc.inotify_init1(IN_NONBLOCK | IN_CLOEXEC)
        if descriptor < 0:
            return None
        if libc.inotify_add_watch(descriptor, os.fsencode(folder), WATCHED | IN_ONLYDIR) < 0:
            code = ctypes.get_errno()
            os.close(descriptor)
            if code in (errno.ENOSPC, errno.ENOSYS, errno.EMFILE):
                return None  # out of watches: the caller polls
            raise OSError(code, os.strerror(code), os.fspath(folder))
        return cls(descriptor)

    def read(self, timeout_s: float) -> set[str] | None:
        """Names that changed, waiting up to timeout_s for the first; None after an overflow
        (anything may have changed). FolderGoneError once the folder is removed or moved."""
        if not self._poll.poll(max(0, int(timeout_s * 1000))):
            return set()
        names: set[str] = set()
        overflow = False
        while True:
            try:
                data = os.read(self._descriptor, READ_BYTES)
            except BlockingIOError:
                break
            offset = 0
            while offset + _EVENT.size <= len(data):
                _, mask, _, length = _EVENT.unpack_from(data, offset)
                name = data[offset + _EVENT.size : offset + _EVENT.size + length].rstrip(b"\0")
                offset += _EVENT.size + length
                if mask & (IN_DELETE_SELF | IN_MOVE_SELF | IN_IGNORED):
                    raise FolderGoneError(errno.ENOENT, "the folder was removed or moved")
                if mask & IN_Q_OVERFLOW:
                    overflow = True
                elif name:
                    names.add(os.fsdecode(name))
            if len(data) < READ_BYTES // 2:
                break
        return None if overflow else names

    def close(self) -> None:
        if self._descriptor >= 0:
            os.close(self._descriptor)
            self._descriptor = -1
