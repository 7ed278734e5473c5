"""siwnet-infer's output (docs/inference.md): CSV or JSONL rows, each flushed as written
(batch/result_writer.py writes them; this module has their format and reader).

A row is written with a single write call of a complete line and flushed at once, so
a run that is killed leaves only complete rows behind (at worst a last line without
its newline, which the reader drops). --resume keeps the `ok` rows of an earlier run
and lets the others be computed again.

The text cells (image, error) are escaped (siwnet.text_escape), so that every row is
one line of valid UTF-8 whatever the file names hold, and a CSV cell never starts a
spreadsheet formula. A run holds its output file locked (batch/output_lock.py), and
--resume rewrites a file only when every complete line of it is a row of the requested
format: anything else is refused and left as it was.

A run whose model was opened with --skip-self-test appends one column, `self_test`, with
`skipped` in every row (JSONL: the key), so that its file tells that its numbers were not
checked on that machine; the columns before it are the contract's. Resume keeps to the mode
the file was written in. A run that reports wheel tracks (runtime/track_outputs.py) has
TRACK_FIELDS after `error` (before `self_test`), as its file was written with them.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from siwnet.regular_files import OutputError, open_regular
from siwnet.runtime.estimate import NUMBER_FIELDS, TRACK_FIELDS, Estimate, format_number
from siwnet.text_escape import escape_text, unescape_text

FIELDS = ("image", "status", "friction", "sigma", "lower", "upper", "grip", "error")
# TRACK_FIELDS (runtime/estimate.py) follow `error`, only in a run that reports wheel tracks (runtime/track_outputs.py).
FORMATS = {".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl"}
HEADER = ",".join(FIELDS)
SELF_TEST_FIELD, SKIPPED = "self_test", "skipped"  # the column of a run whose model's self-test was skipped
# A cell starting with one of these is a formula to a spreadsheet: its first character is
# written as a \xHH escape in CSV (tab and CR, the other triggers, are escaped anyway).
FORMULA_STARTS = ("=", "+", "-", "@")
MAX_LINE = 65536  # bytes; a row is far shorter (a path is at most 4096 bytes, 16 KiB escaped)


@dataclass(frozen=True)
class ResultRow:
    """One input's row: its name and either the estimate (status ok) or why there is none."""

    name: str  # the input's name, written to the `image` column
    estimate: Estimate | None = None
    error: str = ""

    @property
    def status(self) -> str:
        return "ok" if self.estimate is not None else "error"

    @classmethod
    def ok(cls, name: str, estimate: Estimate) -> ResultRow:
        return cls(name, estimate)

    @classmethod
    def failed(cls, name: str, reason: str) -> ResultRow:
        return cls(name, error=" ".join(str(reason).split()))  # one line, always

    def numbers(self) -> dict[str, float | None]:
        """The five numbers as written (None on an error row)."""
        return {name: getattr(self.estimate, name, None) for name in NUMBER_FIELDS}

    def track_numbers(self) -> dict[str, float | None]:
        """The wheel tracks' numbers, TRACK_FIELDS (None on an error row or without tracks)."""
        tracks = getattr(self.estimate, "tracks", None) or {}
        return {
            field: getattr(tracks.get(field.rpartition("_")[2]), field.rpartition("_")[0], None)
            for field in TRACK_FIELDS
        }


def fields_of(tracks: bool) -> tuple[str, ...]:
    """The contract's columns (CSV) or keys (JSONL) of a run's rows: the wheel tracks' after the others."""
    return FIELDS + TRACK_FIELDS if tracks else FIELDS


def header_of(tracks: bool) -> str:
    return ",".join(fields_of(tracks))


def output_format(path: str | Path) -> str:
    """ "csv" or "jsonl" from the file name; ValueError for anything else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"output {path}: unknown format {suffix or '(no extension)'!r}; use .csv or .jsonl")
    return FORMATS[suffix]


def text_cell(text: str, fmt: str) -> str:
    """A text cell as written: escaped, and in CSV never the start of a formula."""
    cell = escape_text(text)
    if fmt == "csv" and cell.startswith(FORMULA_STARTS):
        cell = f"\\x{ord(cell[0]):02x}{cell[1:]}"
    return cell


def format_line(row: ResultRow, fmt: str, self_test_skipped: bool = False, tracks: bool = False) -> str:
    numbers = {name: format_number(value) for name, value in row.numbers().items()}
    track_numbers = {name: format_number(value) for name, value in row.track_numbers().items()} if tracks else {}
    image, error = text_cell(row.name, fmt), text_cell(row.error, fmt)
    if fmt == "jsonl":
        record: dict[str, object] = {"image": image, "status": row.status}
        record.update({name: (float(text) if text else None) for name, text in numbers.items()})
        record["error"] = error
        record.update({name: (float(text) if text else None) for name, text in track_numbers.items()})
        if self_test_skipped:
            record[SELF_TEST_FIELD] = SKIPPED
        return json.dumps(record, ensure_ascii=False) + "\n"
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(
        [
            image,
            row.status,
            *(numbers[name] for name in NUMBER_FIELDS),
            error,
            *track_numbers.values(),
            *([SKIPPED] * self_test_skipped),
        ]
    )
    return buffer.getvalue()


def header_line(fmt: str, self_test_skipped: bool = False, tracks: bool = False) -> str:
    if fmt != "csv":
        return ""
    return header_of(tracks) + (f",{SELF_TEST_FIELD}" if self_test_skipped else "") + "\n"


def read_rows(
    path: str | Path, fmt: str, self_test_skipped: bool = False, tracks: bool = False
) -> Iterator[dict[str, str]]:
    """Complete rows of an output file as dicts of strings (numbers as text, "" when empty).

    Text cells are unescaped, so `image` is the input's name as the run had it. A last
    line without its newline (a run killed during a write) is skipped; the run that
    resumes computes that input again. OutputError when any other line is not a row
    of `fmt` (or the CSV header is missing), NotARegularFileError for a FIFO or device.
    """
    with open_regular(path, "rb") as file:
        yield from parse_rows(file, fmt, str(path), self_test_skipped, tracks)


def parse_rows(
    file: IO[bytes], fmt: str, source: str, self_test_skipped: bool = False, tracks: bool = False
) -> Iterator[dict[str, str]]:
    """The rows of a results file open in binary, checked line by line (see read_rows); with
    self_test_skipped, those of a run whose self-test was skipped (OutputError for the other kind).

    A line is read up to MAX_LINE bytes at a time, so that a file without newlines is
    refused rather than read whole into memory.
    """
    for number, raw in enumerate(iter(lambda: file.readline(MAX_LINE + 1), b""), start=1):
        try:
            line = raw.decode("utf-8")
        except UnicodeDecodeError:
            line = None
        if not raw.endswith(b"\n"):
            if len(raw) > MAX_LINE:
                raise _not_results(source, fmt, number, f"a line longer than {MAX_LINE} bytes")
            if number == 1 and not (line is not None and _starts_like_a_row(line, fmt, tracks)):
                raise _not_results(source, fmt, number, "a last line that does not start like a row")
            return  # cut short by a kill: that input is computed again
        if line is None:
            raise _not_results(source, fmt, number, "not UTF-8 text")
        if fmt == "csv" and number == 1:
            header = line.rstrip("\r\n")
            if header != header_line(fmt, self_test_skipped, tracks).rstrip("\n"):
                if header == header_line(fmt, not self_test_skipped, tracks).rstrip("\n"):
                    raise _other_self_test(source, not self_test_skipped)
                raise _not_results(source, fmt, number, f"no header {header_of(tracks)!r}")
            continue
        row, problem = _parse_line(line, fmt, self_test_skipped, tracks)
        if row is None and _parse_line(line, fmt, not self_test_skipped, tracks)[0] is not None:
            raise _other_self_test(source, not self_test_skipped)
        if row is None:
            raise _not_results(source, fmt, number, problem)
        yield row


def _starts_like_a_row(line: str, fmt: str, tracks: bool = False) -> bool:
    if fmt == "csv":
        return any(header.startswith(line) for header in (header_of(tracks), header_line(fmt, True, tracks)))
    return '{"image": "'.startswith(line) or line.startswith('{"image": "')


def _not_results(source: str, fmt: str, number: int, problem: str) -> OutputError:
    return OutputError(
        f"{source} is not a siwnet-infer {fmt.upper()} results file (line {number}: {problem}); "
        "it is left as it was: give another output file, or the format it was written in"
    )


def _other_self_test(source: str, skipped: bool) -> OutputError:
    how = "skipped its self-test (its self_test column)" if skipped else "passed its self-test"
    return OutputError(
        f"{source} holds the rows of a run whose model {how}; resume it the same way, or give another output file"
    )


def _parse_line(
    line: str, fmt: str, self_test_skipped: bool = False, tracks: bool = False
) -> tuple[dict[str, str] | None, str]:
    """(row, "") for a valid row, (None, what is wrong) otherwise."""
    fields = fields_of(tracks)
    number_fields = NUMBER_FIELDS + (TRACK_FIELDS if tracks else ())
    if fmt == "csv":
        try:
            values = next(csv.reader([line.rstrip("\r\n")]), [])
        except csv.Error as error:
            return None, f"not CSV ({error})"
        if self_test_skipped:
            if not values or values[-1] != SKIPPED:
                return None, f"no {SELF_TEST_FIELD} cell {SKIPPED!r}"
            values = values[:-1]
        if len(values) != len(fields):
            return None, f"{len(values)} columns, not the {len(fields)} of {header_of(tracks)}"
        cells = dict(zip(fields, values))
    else:
        try:
            record = json.loads(line)
        except (ValueError, RecursionError):
            return None, "not a JSON object"
        if not isinstance(record, dict) or any(key not in record for key in fields):
            return None, f"not a JSON object with the keys {', '.join(fields)}"
        if record.get(SELF_TEST_FIELD, "") != (SKIPPED if self_test_skipped else ""):
            return None, f"{SELF_TEST_FIELD} is not {SKIPPED!r}" if self_test_skipped else f"a {SELF_TEST_FIELD} key"
        if not all(isinstance(record[key], str) for key in ("image", "status", "error")):
            return None, "image, status and error are not all texts"
        if not all(record[key] is None or type(record[key]) in (int, float) for key in number_fields):
            return None, f"{', '.join(number_fields)} are not all numbers or null"
        cells = {key: "" if record[key] is None else str(record[key]) for key in fields}
    if cells["status"] not in ("ok", "error"):
        return None, f"status {cells['status'][:20]!r}, not ok or error"
    try:
        numbers = [float(cells[name]) for name in number_fields if cells[name]]
        cells["image"], cells["error"] = unescape_text(cells["image"]), unescape_text(cells["error"])
    except ValueError as error:
        return None, str(error)[:80]
    if cells["status"] == "ok" and (len(numbers) != len(number_fields) or not all(map(math.isfinite, numbers))):
        return None, "an ok row without all its numbers"
    return cells, ""


def row_from_text(row: dict[str, str]) -> ResultRow:
    def estimate(suffix: str, grip: float, tracks: dict[str, Estimate] | None = None) -> Estimate:  # no track grip
        friction, sigma, lower, upper = (float(row[f"{name}{suffix}"]) for name in NUMBER_FIELDS[:4])
        return Estimate(friction, sigma, lower, upper, grip, tracks)

    if row["status"] != "ok":
        return ResultRow.failed(row["image"], row["error"])
    tracks = None if TRACK_FIELDS[0] not in row else {t: estimate(f"_{t}", math.nan) for t in ("left", "right")}
    return ResultRow.ok(row["image"], estimate("", float(row["grip"]), tracks))
