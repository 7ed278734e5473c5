"""The fleet's result file: Parquet (default), CSV or JSONL, with siwnet-infer's columns.

CSV and JSONL are written by siwnet-infer's own ResultWriter, a flushed line per row.
Parquet has the same columns (`image`, `status`, the five numbers as float64, null where a
row has none, `error`); rows are buffered into row groups, and the file gets its footer
when the run ends, also when it is stopped by a signal. A file killed without warning
(SIGKILL, power loss) is not readable Parquet: use CSV or JSONL where that matters.
Whatever the format, a run holds its output locked (batch/output_lock.py): a second run on
the same file is refused before it changes anything, and an output that is one of the
run's inputs (a frame, a manifest, the model, the calibration) is refused too.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

from siwnet.batch.output_lock import lock_output
from siwnet.batch.result_writer import ResultWriter
from siwnet.batch.results import FIELDS, ResultRow
from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import NUMBER_FIELDS
from siwnet.text_escape import escape_text

FORMATS = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl"}
ROW_GROUP_ROWS = 10_000


def output_format(path: str | Path) -> str:
    """ "parquet", "csv" or "jsonl" from the file name; ValueError for anything else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(
            f"output {path}: unknown format {suffix or '(no extension)'!r}; "
            "use .parquet, .csv or .jsonl (or name the format)"
        )
    return FORMATS[suffix]


def parquet_schema():
    import pyarrow as pa

    fields = [
        pa.field(name, pa.float64() if name in NUMBER_FIELDS else pa.string(), nullable=name in NUMBER_FIELDS)
        for name in FIELDS
    ]
    return pa.schema(fields)


def check_not_an_input(output: Path, inputs: Iterable[str | os.PathLike]) -> None:
    """OutputError when the output file (if it exists) is one of the local inputs, by device and inode."""
    try:
        status = os.stat(output)
    except OSError:
        return
    if not stat.S_ISREG(status.st_mode):
        return  # a device or FIFO is written as a stream, never read
    for path in inputs:
        try:
            other = os.stat(path)
        except (OSError, ValueError):
            continue
        if (other.st_dev, other.st_ino) == (status.st_dev, status.st_ino):
            raise OutputError(
                f"{output} is one of the inputs ({escape_text(os.fspath(path))}); give another output file"
            )


class FleetWriter:
    """Rows into the output file; opening it raises OSError when it cannot be created, OutputError
    when another run holds it."""

    def __init__(self, path: Path, fmt: str, self_test_skipped: bool = False):
        """self_test_skipped: CSV and JSONL rows get the self_test column (batch/results.py), a
        Parquet file the key-value metadata siwnet.self_test = skipped."""
        self.path, self.fmt = Path(path), fmt
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._pending: list[ResultRow] = []
        if fmt == "parquet":
            import pyarrow.parquet as pq

            self._sink = _open_locked(self.path)
            try:
                schema = parquet_schema()
                if self_test_skipped:
                    schema = schema.with_metadata({"siwnet.self_test": "skipped"})
                self._parquet = pq.ParquetWriter(self._sink, schema)
            except BaseException:
                self._sink.close()
                raise
            self._lines = None
        else:
            self._parquet = None
            self._lines = ResultWriter(self.path, fmt, self_test_skipped=self_test_skipped)

    def write(self, row: ResultRow) -> None:
        if self._lines is not None:
            self._lines.write(row)
            return
        self._pending.append(row)
        if len(self._pending) >= ROW_GROUP_ROWS:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        import pyarrow as pa

        numbers = [row.numbers() for row in self._pending]
        columns = {
            "image": [row.name for row in self._pending],
            "status": [row.status for row in self._pending],
            "error": [row.error for row in self._pending],
        }
        columns.update({name: [n[name] for n in numbers] for name in NUMBER_FIELDS})
        self._parquet.write_table(pa.table(columns, schema=parquet_schema()))
        self._pending = []

    def close(self) -> None:
        if self._lines is not None:
            self._lines.close()
            return
        try:
            self._flush()
        finally:
            try:
                self._parquet.close()
            finally:
                self._sink.close()

    def __enter__(self) -> FleetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _open_locked(path: Path):
    """A binary file to write the Parquet into: the regular file locked and emptied, or a device as it is."""
    try:
        status = os.stat(path)
    except FileNotFoundError:
        status = None
    if status is not None and not stat.S_ISREG(status.st_mode):
        if stat.S_ISDIR(status.st_mode):
            raise IsADirectoryError(21, "Is a directory", str(path))
        return open(path, "wb")  # /dev/null, a FIFO: a stream, without lock
    descriptor, _ = lock_output(path)
    try:
        os.ftruncate(descriptor, 0)
        return os.fdopen(descriptor, "wb")
    except BaseException:
        os.close(descriptor)
        raise
