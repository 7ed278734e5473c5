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
from dataclasses import dataclass
from pathlib import Path

from siwnet.labelled.labels import parse_timestamp
from siwnet.text_escape import escape_text

MAX_TIMES_BYTES = 64 * 1024 * 1024


class FrameTimesError(ValueError):
    """A times CSV that cannot be used; str() is one line."""


def read_times(path: str | os.PathLike[str]) -> dict[str, float]:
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


def frame_times(inputs: list[tuple[str, Path]], times_csv: str | os.PathLike[str] | None = None) -> dict[str, float]:
    """name -> time for every input: from the CSV when one is given, else the file's time.

    A frame the CSV does not list gets NaN (no time: it is written unfused, after the
    others), never its file's time, which runs on another clock; a CSV that lists none of
    the inputs is refused (FrameTimesError), as its paths are then wrong. Without a CSV,
    a file that cannot be read gets NaN too: its row will be an error anyway.
    """
    if times_csv is not None:
        listed = read_times(times_csv)
        times = {name: listed.get(os.path.realpath(path), math.nan) for name, path in inputs}
        if inputs and all(math.isnan(t) for t in times.values()):
            raise FrameTimesError(
                f"times file {times_csv} lists none of the {len(inputs)} inputs (e.g. {escape_text(inputs[0][0])}); "
                "its image paths are relative to its own folder: check them"
            )
        return times
    times = {}
    for name, path in inputs:
        try:
            times[name] = os.stat(path).st_mtime
        except OSError:
            times[name] = math.nan
    return times


def unlisted(times: dict[str, float]) -> list[str]:
    """The names without a time, in name order."""
    return sorted(name for name, time in times.items() if math.isnan(time))


def time_order(inputs: list[tuple[str, Path]], times: dict[str, float]) -> list[tuple[str, Path]]:
    """The inputs by (time, name); those without a time last, by name (NaN is no order)."""

    def key(item: tuple[str, Path]) -> tuple[int, float, str]:
        time = times[item[0]]
        return (1, 0.0, item[0]) if math.isnan(time) else (0, time, item[0])

    return sorted(inputs, key=key)


@dataclass(frozen=True)
class DriveResume:
    """What --resume needs to know of a fused run: the time order, the times and the window."""

    order: list[str]
    times: dict[str, float]
    window_s: float

    def keep(self, done: set[str]) -> set[str]:
        """The names whose rows a resumed run keeps (drive_restart)."""
        return drive_restart(self.order, self.times, self.window_s, done)

    def fused_rows(self, rows: list[dict[str, str]]) -> list[dict[str, str]]:
        """The ok rows, in time order, that fusion changes: each follows an ok row of its drive."""
        by_name = {row["image"]: row for row in rows}
        changed = []
        for before, name in zip(self.order, self.order[1:]):
            row, previous = by_name.get(name), by_name.get(before)
            if row is None or previous is None or row["status"] != "ok" or previous["status"] != "ok":
                continue
            gap = self.times[name] - self.times[before]
            if 0 <= gap <= self.window_s:  # False for NaN: no time, no fusion
                changed.append(row)
        return changed


def drive_restart(order: list[str], times: dict[str, float], window_s: float, done: set[str]) -> set[str]:
    """The names in `done` whose fused rows a resumed run keeps: those before the last point,
    at or before the first name not done, where the fusion restarts (a frame without a time,
    or one more than window_s after the frame before or before it). From there the fusion is
    replayed, so each row is the one an uninterrupted run writes."""
    first = next((index for index, name in enumerate(order) if name not in done), len(order))
    start = 0
    for index in range(1, min(first, len(order) - 1) + 1):
        before, now = times[order[index - 1]], times[order[index]]
        if math.isnan(now) or math.isnan(before) or not 0 <= now - before <= window_s:
            start = index
    if first == len(order):
        start = len(order)
    return set(order[:start])
