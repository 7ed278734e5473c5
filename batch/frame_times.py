"""When each frame was taken, for fusion along a drive: from a CSV of times or the files' times.

The CSV is a labels file (docs/training.md) or any CSV with a header naming `image` and
`timestamp` columns; image paths are relative to the CSV's folder (or absolute) and
timestamps are seconds since the epoch or ISO 8601 date-times (UTC when naive). Without
one, a frame's time is its file's modification time.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

from siwnet.labelled.labels import parse_timestamp

MAX_TIMES_BYTES = 64 * 1024 * 1024


class FrameTimesError(ValueError):
    """A times CSV that cannot be used; str() is one line."""


def read_times(path: str | os.PathLike) -> dict[str, float]:
    """realpath of each image -> its time, from a CSV with `image` and `timestamp` columns."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_TIMES_BYTES:
            raise FrameTimesError(f"times file {path}: larger than {MAX_TIMES_BYTES >> 20} MiB")
        with open(path, newline="") as stream:
            rows = list(csv.reader(stream))
    except OSError as error:
        raise FrameTimesError(f"times file {path}: cannot read ({error.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as error:
        raise FrameTimesError(f"times file {path}: not a CSV ({error})") from None
    header = [cell.strip().lower() for cell in rows[0]] if rows else []
    if "image" not in header or "timestamp" not in header:
        raise FrameTimesError(f"times file {path}: needs a header row naming `image` and `timestamp` columns")
    image, stamp = header.index("image"), header.index("timestamp")
    times = {}
    for number, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        try:
            times[os.path.realpath(path.parent / row[image].strip())] = parse_timestamp(row[stamp].strip())
        except (IndexError, ValueError) as error:
            raise FrameTimesError(f"times file {path} line {number}: {error or 'missing column'}") from None
    return times


def frame_times(inputs: list[tuple[str, Path]], times_csv: str | os.PathLike | None = None) -> dict[str, float]:
    """name -> time for every input: from the CSV where it lists the frame, else the file's time
    (NaN for a file that cannot be read: its row will be an error anyway)."""
    listed = read_times(times_csv) if times_csv is not None else {}
    times = {}
    for name, path in inputs:
        found = listed.get(os.path.realpath(path))
        if found is None:
            try:
                found = os.stat(path).st_mtime
            except OSError:
                found = math.nan
        times[name] = found
    return times
