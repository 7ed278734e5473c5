"""siwnet-infer's output (docs/inference.md): CSV or JSONL rows, each flushed as written.

A row is written with a single write call of a complete line and flushed at once, so
a run that is killed leaves only complete rows behind (at worst a last line without
its newline, which the reader drops). --resume keeps the `ok` rows of an earlier run
and lets the others be computed again.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, TextIO

import numpy as np

FIELDS = ("image", "status", "friction", "sigma", "lower", "upper", "grip", "error")
NUMBER_FIELDS = ("friction", "sigma", "lower", "upper", "grip")
FORMATS = {".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl"}


@dataclass(frozen=True)
class ResultRow:
    name: str  # the input's name, written to the `image` column
    status: str  # "ok" or "error"
    friction: float | None = None
    sigma: float | None = None
    lower: float | None = None
    upper: float | None = None
    grip: float | None = None
    error: str = ""

    @classmethod
    def ok(cls, name: str, estimate) -> "ResultRow":
        return cls(name, "ok", estimate.friction, estimate.sigma, estimate.lower, estimate.upper, estimate.grip)

    @classmethod
    def failed(cls, name: str, reason: str) -> "ResultRow":
        return cls(name, "error", error=" ".join(str(reason).split()))  # one line, always


def output_format(path: str | Path) -> str:
    """"csv" or "jsonl" from the file name; ValueError for anything else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"output {path}: unknown format {suffix or '(no extension)'!r}; use .csv or .jsonl")
    return FORMATS[suffix]


def format_number(value: float | None) -> str:
    """Shortest text that reads back to the same float32, which is what the model computes."""
    if value is None or not math.isfinite(value):
        return ""
    return np.format_float_positional(np.float32(value), unique=True, trim="-")


def format_line(row: ResultRow, fmt: str) -> str:
    numbers = {name: format_number(getattr(row, name)) for name in NUMBER_FIELDS}
    if fmt == "jsonl":
        record = {"image": row.name, "status": row.status}
        record.update({name: (float(text) if text else None) for name, text in numbers.items()})
        record["error"] = row.error
        return json.dumps(record, ensure_ascii=False) + "\n"
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(
        [row.name, row.status, *(numbers[name] for name in NUMBER_FIELDS), row.error]
    )
    return buffer.getvalue()


def header_line(fmt: str) -> str:
    return ",".join(FIELDS) + "\n" if fmt == "csv" else ""


class ResultWriter:
    """Writes rows to a file (or stdout when path is None), one flushed line per row."""

    def __init__(self, path: str | Path | None, fmt: str = "csv", append: bool = False):
        self.fmt = fmt
        self.path = Path(path) if path is not None else None
        if self.path is None:
            self._file: TextIO = sys.stdout
            self._owned = False
            self._write_raw(header_line(fmt))
            return
        starts_empty = not append or not self.path.exists() or self.path.stat().st_size == 0
        self._file = open(self.path, "a" if append else "w", encoding="utf-8", newline="")
        self._owned = True
        if starts_empty:
            self._write_raw(header_line(fmt))

    def write(self, row: ResultRow) -> None:
        self._write_raw(format_line(row, self.fmt))

    def _write_raw(self, text: str) -> None:
        if text:
            self._file.write(text)
            self._file.flush()

    def close(self) -> None:
        if self._owned:
            self._file.close()

    def __enter__(self) -> "ResultWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_rows(path: str | Path, fmt: str) -> Iterator[dict]:
    """Complete rows of an output file as dicts of strings (numbers as text, "" when empty).

    A last line without its newline (a run killed during a write) and lines that do not
    parse are skipped; the run that resumes computes those inputs again.
    """
    with open(path, encoding="utf-8", newline="") as file:
        for number, line in enumerate(file):
            if not line.endswith("\n"):
                return
            if fmt == "csv":
                if number == 0 and line.rstrip("\r\n") == ",".join(FIELDS):
                    continue
                values = next(csv.reader([line]), [])
                if len(values) != len(FIELDS):
                    continue
                row = dict(zip(FIELDS, values))
            else:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if not isinstance(record, dict) or any(key not in record for key in FIELDS):
                    continue
                row = {key: "" if record[key] is None else str(record[key]) for key in FIELDS}
            if row["status"] in ("ok", "error"):
                yield row


def _row_from_text(row: dict) -> ResultRow:
    numbers = {name: (float(row[name]) if row[name] else None) for name in NUMBER_FIELDS}
    return ResultRow(row["image"], row["status"], error=row["error"], **numbers)


def keep_ok_rows(path: str | Path, fmt: str) -> set[str]:
    """For --resume: rewrite the file with only its complete `ok` rows; return their input names.

    Rows with status error are dropped so that those inputs are tried again; the file
    is replaced atomically, so a kill during this step loses nothing.
    """
    path = Path(path)
    if not path.exists():
        return set()
    done: set[str] = set()
    temporary = path.with_name(path.name + ".resume-tmp")
    with open(temporary, "w", encoding="utf-8", newline="") as out:
        out.write(header_line(fmt))
        for row in read_rows(path, fmt):
            if row["status"] == "ok" and row["image"] not in done:
                done.add(row["image"])
                out.write(format_line(_row_from_text(row), fmt))
    os.replace(temporary, path)
    return done


def sort_rows(path: str | Path, fmt: str, order: Iterable[str]) -> None:
    """Rewrite the file with its rows in the given order of input names (after a resumed run)."""
    path = Path(path)
    rank = {name: index for index, name in enumerate(order)}
    rows = sorted(read_rows(path, fmt), key=lambda row: rank.get(row["image"], len(rank)))
    temporary = path.with_name(path.name + ".sort-tmp")
    with open(temporary, "w", encoding="utf-8", newline="") as out:
        out.write(header_line(fmt))
        for row in rows:
            out.write(format_line(_row_from_text(row), fmt))
    os.replace(temporary, path)
