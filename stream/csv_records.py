"""siwnet-stream's records as CSV rows (`-o FILE.csv`): the fields of the JSON line, one row per record.

The same file handling as the JSON lines (stream/records.py): appended to, one write call per
whole row, flushed at once and fsynced once a second. A file that is not empty is appended to
only when its first line is this header; anything else is refused and left as it was.
A run that reports wheel tracks has siwnet-infer's track columns after `error` (TRACK_FIELDS), and
a run whose model skipped its self-test appends one column, `self_test` (`skipped` in every row),
as siwnet-infer's CSV does; a file of another kind is refused.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import TRACK_FIELDS
from siwnet.stream.records import MAX_RECORD_LINE, JsonLinesOutput, StreamRecord

# The JSON line's keys in its order (tests/stream/test_recordings.py holds them equal).
CSV_FIELDS = (
    "schema",
    "seq",
    "status",
    "frame",
    "capture_utc",
    "capture_mono",
    "time_source",
    "position_s",
    "friction",
    "sigma",
    "lower",
    "upper",
    "grip",
    "age_ms",
    "latency_ms",
    "dropped",
    "error",
)
HEADER = ",".join(CSV_FIELDS) + "\n"
SKIPPED_FIELDS = (*CSV_FIELDS, "self_test")  # a run whose model's self-test was skipped


def fields_of(self_test_skipped: bool = False, tracks: bool = False) -> tuple[str, ...]:
    """The columns of a run's rows: the wheel tracks' after `error`, then `self_test` where it was skipped."""
    return (*CSV_FIELDS, *(TRACK_FIELDS if tracks else ()), *(("self_test",) if self_test_skipped else ()))


def _kind(self_test_skipped: bool, tracks: bool) -> str:
    checked = "skipped its self-test" if self_test_skipped else "passed its self-test"
    return f"whose model {checked}, {'with' if tracks else 'without'} wheel tracks"


def is_csv_output(path: Path | None) -> bool:
    return path is not None and path.suffix.lower() == ".csv"


def csv_row(record: StreamRecord, fields: tuple[str, ...] = CSV_FIELDS) -> str:
    """One CSV line; null fields are empty, the error text quoted where it needs to be."""
    values = record.as_dict()
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerow("" if values.get(name) is None else values[name] for name in fields)
    return text.getvalue()


class CsvRecordOutput(JsonLinesOutput):
    """Records as CSV rows to a file, with a header row when the file is new."""

    def __init__(self, path: Path | None, self_test_skipped: bool = False, tracks: bool = False):
        self.fields = fields_of(self_test_skipped, tracks)
        self.header = ",".join(self.fields) + "\n"
        super().__init__(path)

    def _check_existing(self, path: Path) -> bool:
        with open(path, "rb") as file:
            first = file.readline(MAX_RECORD_LINE + 1)
            if not first:
                return False
            if first.decode("utf-8", "replace") != self.header:
                other = {
                    ",".join(fields_of(skipped, tracks)) + "\n": _kind(skipped, tracks)
                    for skipped in (False, True)
                    for tracks in (False, True)
                }.get(first.decode("utf-8", "replace"))
                raise OutputError(
                    f"{path} is not a siwnet-stream CSV record file of this kind (its first line is not "
                    f"the record header{'' if other is None else ': it holds the records of a run ' + other}); "
                    "it is left as it was: give another output file"
                )
            file.seek(-1, os.SEEK_END)
            return file.read(1) != b"\n"

    def _begin(self, descriptor: int) -> None:
        if os.fstat(descriptor).st_size == 0:  # a new file, or a pipe or terminal
            os.write(descriptor, self.header.encode("ascii"))

    def _line(self, record: StreamRecord) -> str:
        return csv_row(record, self.fields)
