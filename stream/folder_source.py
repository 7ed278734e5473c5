"""A watch folder as a frame source: new image files a recorder writes, each taken once it has
stopped changing (a file being written is never read half-way)."""

from __future__ import annotations

import os
import stat
import time
from collections import deque
from pathlib import Path

from siwnet.runtime import frames
from siwnet.runtime.frames import IMAGE_SUFFIXES
from siwnet.stream.captured_frame import CapturedFrame, SourceError, describe_error
from siwnet.stream.folder_events import FolderEvents, FolderGoneError
from siwnet.text_escape import escape_text

FOLDER_POLL_S = 0.05  # how often files still being written are looked at again


class FolderSource:
    """New image files of a folder a recorder writes into, oldest first.

    Files present when the source opens are not new and are skipped. A file is taken once its
    size and modification time have stayed the same for settle_s (or it was last modified more
    than settle_s ago, as after a recorder's rename); hidden files and names without an image
    suffix (.tmp, .part) are never taken. Its modification time is the frame's capture time.

    The folder is listed once; after that the kernel says which names changed (inotify,
    siwnet.stream.folder_events), so only those are looked at and the cost of waiting does
    not grow with the old files. Where there is no inotify, the folder is listed again only
    when its own modification time says that names were added or removed.
    """

    finite = False

    def __init__(self, folder: Path, settle_s: float, poll_s: float = FOLDER_POLL_S):
        self.folder = folder
        self.settle_s = settle_s
        self.poll_s = poll_s
        self._seen = set(self._names())
        self._pending: dict[str, tuple[tuple[int, int], float]] = {}  # name -> ((size, mtime_ns), unchanged since)
        self._ready: deque[tuple[str, int]] = deque()
        self._changed: set[str] = set()  # names the kernel reported since the last scan
        self._relist = False
        self._listed_mtime_ns = self._folder_mtime_ns()
        self._events = self._watch()

    def _watch(self):
        try:
            return FolderEvents.open(self.folder)
        except OSError as error:
            raise SourceError(f"cannot watch the folder {self.folder}: {describe_error(error)}") from None

    def _names(self) -> dict[str, os.DirEntry]:
        try:
            with os.scandir(self.folder) as entries:
                return {e.name: e for e in entries if _is_frame_name(e.name) and e.is_file(follow_symlinks=False)}
        except OSError as error:
            raise SourceError(f"cannot read the folder {self.folder}: {describe_error(error)}") from None

    def _folder_mtime_ns(self) -> int | None:
        try:
            return os.stat(self.folder).st_mtime_ns
        except OSError:
            return None

    def reconnect(self) -> None:
        self._names()  # the folder is back (or SourceError again); what was seen stays seen
        if self._events is not None:
            self._events.close()
        self._events = self._watch()
        self._relist = True

    def read(self) -> CapturedFrame | None:
        if not self._ready:
            self._scan()
        if not self._ready:
            self._wait()
            return None
        name, mtime_ns = self._ready.popleft()
        shown = escape_text(name)
        try:
            data = frames.read_frame_bytes(self.folder / name)
        except frames.FrameError as error:
            return CapturedFrame(error=f"{shown}: {error}", source_utc=mtime_ns / 1e9)
        return CapturedFrame(data=data, source_utc=mtime_ns / 1e9)

    def _wait(self) -> None:
        """Up to poll_s for something to change (files still settling are looked at again after it)."""
        if self._events is None:
            time.sleep(self.poll_s)
            mtime_ns = self._folder_mtime_ns()
            # A name added within the folder's timestamp granularity of the last listing leaves its
            # time unchanged: list again while the folder changed in the last second.
            if mtime_ns != self._listed_mtime_ns or (mtime_ns is not None and time.time() - mtime_ns / 1e9 < 1.0):
                self._relist = True
            return
        try:
            names = self._events.read(self.poll_s)
        except FolderGoneError:
            raise SourceError(f"the folder {self.folder} was removed or moved") from None
        except OSError as error:
            raise SourceError(f"cannot watch the folder {self.folder}: {describe_error(error)}") from None
        if names is None:
            self._relist = True  # the kernel's queue overflowed: anything may have changed
        else:
            self._changed |= names

    def _scan(self) -> None:
        now_mono, now_utc = time.monotonic(), time.time()
        if self._relist:
            self._relist = False
            self._listed_mtime_ns = self._folder_mtime_ns()
            listed = self._names()
            self._seen &= listed.keys()  # a name that was removed and written again is new again
            candidates = listed.keys() - self._seen
        else:
            changed, self._changed = self._changed, set()
            candidates = {name for name in changed | self._pending.keys() if _is_frame_name(name)}
        settled = []
        for name in candidates:
            try:
                status = os.lstat(self.folder / name)
            except OSError:  # removed: a name written again later is new again
                self._seen.discard(name)
                self._pending.pop(name, None)
                continue
            if not stat.S_ISREG(status.st_mode):
                self._pending.pop(name, None)
                continue
            if name in self._seen:
                continue
            key = (status.st_size, status.st_mtime_ns)
            previous = self._pending.get(name)
            if now_utc - status.st_mtime >= self.settle_s:
                settled.append((status.st_mtime_ns, name))
            elif previous is None or previous[0] != key:
                self._pending[name] = (key, now_mono)
            elif now_mono - previous[1] >= self.settle_s:
                settled.append((status.st_mtime_ns, name))
        for mtime_ns, name in sorted(settled):
            self._seen.add(name)
            self._pending.pop(name, None)
            self._ready.append((name, mtime_ns))

    def close(self) -> None:
        if self._events is not None:
            self._events.close()
            self._events = None


def _is_frame_name(name: str) -> bool:
    return not name.startswith(".") and name.lower().endswith(IMAGE_SUFFIXES)
