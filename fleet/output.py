"""The fleet's result file: Parquet (default), CSV or JSONL, with siwnet-infer's columns.

CSV and JSONL are written by siwnet-infer's own ResultWriter, a flushed line per row.
Parquet has the same columns (`image`, `status`, the five numbers as float64, null where a
row has none, `error`); rows are buffered into row groups, and the file gets its footer
when the run ends, also when it is stopped by a signal. A file killed without warning
(SIGKILL, power loss) is not readable Parquet: use CSV or JSONL where that matters.
"""

from __future__ import annotations

from pathlib import Path

from siwnet.batch.results import FIELDS, ResultRow, ResultWriter
from siwnet.runtime.estimate import NUMBER_FIELDS

FORMATS = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl"}
ROW_GROUP_ROWS = 10_000


def output_format(path: str | Path) -> str:
    """"parquet", "csv" or "jsonl" from the file name; ValueError for anything else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"output {path}: unknown format {suffix or '(no extension)'!r}; "
                         "use .parquet, .csv or .jsonl (or name the format)")
    return FORMATS[suffix]


def parquet_schema():
    import pyarrow as pa

    fields = [pa.field(name, pa.float64() if name in NUMBER_FIELDS else pa.string(),
                       nullable=name in NUMBER_FIELDS) for name in FIELDS]
    return pa.schema(fields)


class FleetWriter:
    """Rows into the output file; opening it raises OSError when it cannot be created."""

    def __init__(self, path: Path, fmt: str):
        self.path, self.fmt = Path(path), fmt
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._pending: list[ResultRow] = []
        if fmt == "parquet":
            import pyarrow.parquet as pq

            self._parquet = pq.ParquetWriter(str(self.path), parquet_schema())
            self._lines = None
        else:
            self._parquet = None
            self._lines = ResultWriter(self.path, fmt)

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
        columns = {"image": [row.name for row in self._pending], "status": [row.status for row in self._pending],
                   "error": [row.error for row in self._pending]}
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
            self._parquet.close()

    def __enter__(self) -> "FleetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
