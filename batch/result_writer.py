"""siwnet-infer's output file (docs/inference.md): rows written and flushed one line at a time,
the file locked for the run, and --resume's rewrite of an earlier run's file (batch/results.py
has the row format and its reader)."""

from __future__ import annotations

import errno
import os
import stat
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TextIO

from siwnet.batch.output_lock import lock_descriptor, lock_output
from siwnet.batch.results import ResultRow, format_line, header_line, parse_rows, row_from_text
from siwnet.regular_files import NotARegularFileError, OutputError, replacing
from siwnet.text_escape import escape_text


class ResultWriter:
    """Writes rows to a file (or stdout when path is None), one flushed line per row.

    A file is held under an exclusive lock from open to close: a second writer of the
    same file gets OutputError before it changes anything. A file that is one of
    `inputs` is refused (OutputError). With resume=True the existing file's
    complete `ok` rows are kept, in a file that replaces it atomically, and `done` names
    their inputs; rows with status error are dropped so that those inputs are tried
    again. keep(names with an ok row) -> the names whose rows resume keeps (default: all): a
    fused run keeps only the rows before the point its fusion can restart from. A FIFO or
    character device (-o /dev/stdout) is written as a stream, without
    lock or header check, and refused for resume (NotARegularFileError), which rewrites
    its file.
    """

    def __init__(
        self,
        path: str | Path | None,
        fmt: str = "csv",
        resume: bool = False,
        inputs: Iterable[str | Path] = (),
        keep: Callable[[set[str]], set[str]] | None = None,
        self_test_skipped: bool = False,
        tracks: bool = False,
    ):
        """tracks: the rows carry the wheel tracks' numbers too (TRACK_FIELDS, after `error`)."""
        self.fmt = fmt
        self.self_test_skipped = self_test_skipped
        self.tracks = tracks
        self.path = Path(path) if path is not None else None
        self.done: set[str] = set()
        self._owned = self.path is not None
        self._locked = False
        if self.path is None:
            self._file: TextIO = sys.stdout
            self._write_raw(header_line(fmt, self_test_skipped, tracks))
            return
        if self._open_stream(self.path, resume):
            return
        descriptor, existed = lock_output(self.path)
        try:
            if existed:
                _refuse_an_input(self.path, descriptor, inputs)
            if resume:
                rows: Iterable[ResultRow] = self._kept_rows(descriptor)
                if keep is not None:
                    rows = list(rows)
                    self.done = set(keep(set(self.done)))
                    rows = [row for row in rows if row.name in self.done]
                replacement = self._rewrite(self.path, rows)
                os.close(descriptor)  # the old file's lock: the new one is held already
                descriptor = replacement
            else:
                os.ftruncate(descriptor, 0)
        except BaseException:
            os.close(descriptor)
            raise
        self._file = os.fdopen(descriptor, "w", encoding="utf-8", newline="")
        self._locked = True
        if not resume:
            self._write_raw(header_line(fmt, self_test_skipped, tracks))

    def _open_stream(self, path: Path, resume: bool) -> bool:
        """Open a FIFO or device target as a stream; False when the target is a regular file or missing."""
        try:
            status = os.stat(path)
        except FileNotFoundError:
            return False
        if stat.S_ISREG(status.st_mode):
            return False
        if resume or stat.S_ISDIR(status.st_mode):
            raise NotARegularFileError(path, status.st_mode)
        try:
            descriptor = os.open(path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
        except OSError as error:
            if stat.S_ISFIFO(status.st_mode) and error.errno == errno.ENXIO:
                raise OutputError(f"{path} is a FIFO that no program reads; start its reader first") from None
            raise
        os.set_blocking(descriptor, True)
        self._file = os.fdopen(descriptor, "w", encoding="utf-8", newline="")
        self._write_raw(header_line(self.fmt, self.self_test_skipped, self.tracks))
        return True

    def _kept_rows(self, descriptor: int) -> Iterator[ResultRow]:
        """The first ok row of each input in the locked file, checked line by line as it is read."""
        with os.fdopen(os.dup(descriptor), "rb") as reader:
            reader.seek(0)
            for row in parse_rows(reader, self.fmt, str(self.path), self.self_test_skipped, self.tracks):
                if row["status"] == "ok" and row["image"] not in self.done:
                    self.done.add(row["image"])
                    yield row_from_text(row)

    def _rewrite(self, path: Path, rows: Iterable[ResultRow]) -> int:
        """Replace the file by one of `rows`; the locked descriptor of the new file.

        The new file is locked before it is renamed into place (the caller then releases
        the old one), so no other run gets in between.
        """
        replacement = -1
        try:
            with replacing(path, "w", encoding="utf-8") as out:
                out.write(header_line(self.fmt, self.self_test_skipped, self.tracks))
                for row in rows:
                    out.write(format_line(row, self.fmt, self.self_test_skipped, self.tracks))
                out.flush()
                replacement = os.dup(out.fileno())
                lock_descriptor(replacement)
        except BaseException:
            if replacement >= 0:
                os.close(replacement)
            raise
        return replacement

    def sort_rows(self, order: Iterable[str]) -> None:
        """Rewrite the file with its rows in the given order of input names (after a resumed run)."""
        if not self._locked or self.path is None:  # a locked output is a file
            return
        self._file.flush()
        rank = {name: index for index, name in enumerate(order)}
        with os.fdopen(os.dup(self._file.fileno()), "rb") as reader:
            reader.seek(0)
            rows = sorted(
                parse_rows(reader, self.fmt, str(self.path), self.self_test_skipped, self.tracks),
                key=lambda row: rank.get(row["image"], len(rank)),
            )
        replacement = self._rewrite(self.path, (row_from_text(row) for row in rows))
        self._file.close()
        self._file = os.fdopen(replacement, "w", encoding="utf-8", newline="")

    def write(self, row: ResultRow) -> None:
        self._write_raw(format_line(row, self.fmt, self.self_test_skipped, self.tracks))

    def _write_raw(self, text: str) -> None:
        if text:
            self._file.write(text)
            self._file.flush()

    def close(self) -> None:
        if self._owned:
            self._file.close()

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _refuse_an_input(path: Path, descriptor: int, inputs: Iterable[str | Path]) -> None:
    """OutputError when the output file is one of the inputs (by device and inode)."""
    output = os.fstat(descriptor)
    for name in inputs:
        try:
            status = os.stat(name)
        except OSError:
            continue
        if (status.st_dev, status.st_ino) == (output.st_dev, output.st_ino):
            raise OutputError(f"{path} is one of the inputs ({escape_text(os.fspath(name))}); give another output file")
