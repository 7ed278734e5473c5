"""Labels CSV: the reference format and its optional columns, read and checked as a whole.

Two formats are accepted (docs/training.md):
- the reference format, no header: `<image path>,<grip factor>`;
- a header row naming the columns: `image`, `grip` and optionally `timestamp` (ISO 8601
  or seconds), `group` and the grip under each wheel track, `grip_left` and `grip_right`
  (both or neither); other columns are kept as they are and otherwise ignored.

Image paths are relative to the CSV's folder, or absolute. Every row is checked before
anything uses the file, and all problems are reported together, by line number, in one
`LabelsError`, so a data set is fixed in one pass instead of one crash at a time.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from siwnet.model_contract import GRIP_RANGE, friction_from_grip
from siwnet.regular_files import replacing

REQUIRED_COLUMNS = ("image", "grip")
OPTIONAL_COLUMNS = ("timestamp", "group", "grip_left", "grip_right")
TRACK_COLUMNS = {"left": "grip_left", "right": "grip_right"}  # the wheel tracks' grip, by track

# A labels file is text listing frames; anything larger is not one.
MAX_LABELS_BYTES = 256 * 1024 * 1024
# Rounding in a CSV writer must not turn the range ends into errors.
GRIP_TOLERANCE = 1e-9


def parse_timestamp(text: str) -> float:
    """Seconds since the epoch from a number of seconds or an ISO 8601 date-time."""
    try:
        seconds = float(text)
    except ValueError:
        pass
    else:
        if not math.isfinite(seconds):
            raise ValueError(f"timestamp {text!r} is not finite")
        return seconds
    try:
        # Python 3.10's fromisoformat does not read a trailing Z (UTC).
        moment = datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith(("Z", "z")) else text)
    except ValueError:
        raise ValueError(f"timestamp {text!r} is neither seconds nor ISO 8601 (e.g. 2025-01-31T08:15:00Z)") from None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=timezone.utc)
    return moment.timestamp()


class LabelsError(ValueError):
    """A labels CSV that cannot be used. `problems` lists (line number, message) pairs;
    str() is one line naming the file and every bad row."""

    def __init__(self, path: Path, problems: list[tuple[int, str]] | str):
        self.path = Path(path)
        if isinstance(problems, str):
            self.problems: list[tuple[int, str]] = []
            message = f"{self.path}: {problems}"
        else:
            self.problems = list(problems)
            rows = "row" if len(self.problems) == 1 else "rows"
            listed = "; ".join(f"line {line}: {text}" for line, text in self.problems)
            message = f"{self.path}: {len(self.problems)} bad {rows} (fix or remove them, nothing was used): {listed}"
        super().__init__(message)


@dataclass(frozen=True)
class LabelledFrame:
    """One row of a labels CSV."""

    line: int  # 1-based line number in the CSV, for messages
    image: Path  # absolute path of the frame
    grip: float
    timestamp: float | None  # seconds since the epoch (ISO 8601 values are taken as UTC when naive)
    group: str | None
    cells: tuple[str, ...]  # the row as written, so a split can rewrite it in the same format
    track_grip: dict[str, float] | None = None  # per wheel track (left, right), where the file has them

    @property
    def friction(self) -> float:
        return friction_from_grip(self.grip)

    @property
    def track_friction(self) -> dict[str, float] | None:
        """Friction under each wheel track, or None for a file without per-track labels."""
        if self.track_grip is None:
            return None
        return {name: friction_from_grip(grip) for name, grip in self.track_grip.items()}


@dataclass(frozen=True)
class Labels:
    """A checked labels CSV: its header (None for the reference format) and its rows."""

    path: Path
    header: tuple[str, ...] | None
    frames: tuple[LabelledFrame, ...]

    @property
    def has_timestamps(self) -> bool:
        return self.header is not None and "timestamp" in self.header

    @property
    def has_groups(self) -> bool:
        return self.header is not None and "group" in self.header

    @property
    def has_tracks(self) -> bool:
        """Whether every frame carries per-wheel-track grip (grip_left, grip_right)."""
        return self.header is not None and all(name in self.header for name in TRACK_COLUMNS.values())

    def __len__(self) -> int:
        return len(self.frames)


def read_labels(path: str | os.PathLike, check_files: bool = True) -> Labels:
    """Read and check a labels CSV; raises LabelsError listing every bad row."""
    path = Path(path)
    text = _read_text(path)
    folder = path.resolve().parent
    rows = [(number, cells) for number, cells in _csv_rows(text) if _is_content(cells)]
    if not rows:
        raise LabelsError(
            path, "no rows; expected lines `<image path>,<grip>` or a header image,grip[,timestamp][,group]"
        )

    header, columns = _header(path, rows[0][1])
    if header is not None:
        rows = rows[1:]
        if not rows:
            raise LabelsError(path, "a header but no rows")

    problems: list[tuple[int, str]] = []
    frames: list[LabelledFrame] = []
    for number, cells in rows:
        frame, row_problems = _parse_row(number, cells, columns, header, folder, check_files)
        problems += [(number, problem) for problem in row_problems]
        if frame is not None:
            frames.append(frame)
    if problems:
        raise LabelsError(path, problems)
    return Labels(path=path, header=header, frames=tuple(frames))


def write_labels(
    path: str | os.PathLike, labels: Labels, frames: list[LabelledFrame] | tuple[LabelledFrame, ...]
) -> None:
    """Write `frames` (rows of `labels`) to a CSV in the same format as `labels`.

    Relative image paths are rewritten relative to the new file's folder; absolute ones
    and every other cell are kept as written. The file appears atomically.
    """
    path = Path(path)
    folder = path.resolve().parent
    image_column = labels.header.index("image") if labels.header is not None else 0
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if labels.header is not None:
        writer.writerow(labels.header)
    for frame in frames:
        cells = list(frame.cells)
        if not Path(cells[image_column].strip()).is_absolute():
            cells[image_column] = Path(os.path.relpath(frame.image, folder)).as_posix()
        writer.writerow(cells)
    with replacing(path, "w", encoding="utf-8") as file:
        file.write(buffer.getvalue())


def _read_text(path: Path) -> str:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise LabelsError(path, "file not found") from None
    except OSError as error:
        raise LabelsError(path, f"cannot read: {error.strerror}") from None
    if not path.is_file():
        raise LabelsError(path, "not a file; expected a labels CSV")
    if size > MAX_LABELS_BYTES:
        raise LabelsError(path, f"{size} bytes is over the {MAX_LABELS_BYTES} byte limit for a labels CSV")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise LabelsError(path, f"not UTF-8 text (byte {error.start}); save it as UTF-8 CSV") from None
    except OSError as error:
        raise LabelsError(path, f"cannot read: {error.strerror}") from None


def _csv_rows(text: str):
    """(line number, cells) per record; line numbers count physical lines from 1."""
    reader = csv.reader(io.StringIO(text, newline=""))
    start = 1
    for cells in reader:
        yield start, cells
        start = reader.line_num + 1


def _is_content(cells: list[str]) -> bool:
    """Blank lines and `#` comment lines carry no row."""
    if not any(cell.strip() for cell in cells):
        return False
    return not cells[0].lstrip().startswith("#")


def _header(path: Path, first: list[str]) -> tuple[tuple[str, ...] | None, dict[str, int]]:
    """The header and column positions, or (None, reference columns) without one."""
    names = tuple(cell.strip().lower() for cell in first)
    if not any(name in REQUIRED_COLUMNS + OPTIONAL_COLUMNS for name in names):
        return None, {"image": 0, "grip": 1}
    missing = [name for name in REQUIRED_COLUMNS if name not in names]
    if missing:
        raise LabelsError(path, f"line 1: header lacks column(s) {', '.join(missing)}; it needs image and grip")
    repeated = sorted({name for name in names if names.count(name) > 1 and name})
    if repeated:
        raise LabelsError(path, f"line 1: header repeats column(s) {', '.join(repeated)}")
    tracks = [name for name in TRACK_COLUMNS.values() if name in names]
    if len(tracks) == 1:
        raise LabelsError(
            path,
            f"line 1: header has {tracks[0]} without its other track; give both grip_left and grip_right, or neither",
        )
    return names, {name: names.index(name) for name in REQUIRED_COLUMNS + OPTIONAL_COLUMNS if name in names}


def _parse_row(
    number: int,
    cells: list[str],
    columns: dict[str, int],
    header: tuple[str, ...] | None,
    folder: Path,
    check_files: bool,
) -> tuple[LabelledFrame | None, list[str]]:
    expected = len(header) if header is not None else 2
    if len(cells) != expected:
        what = "columns (" + ",".join(header) + ")" if header is not None else "columns `<image path>,<grip>`"
        return None, [f"{len(cells)} cells where {expected} {what} were expected"]
    problems: list[str] = []

    image_text = cells[columns["image"]].strip()
    image = None
    if not image_text:
        problems.append("empty image path")
    else:
        image = Path(image_text)
        image = image if image.is_absolute() else Path(os.path.normpath(folder / image))
        if check_files and not image.is_file():
            problems.append(f"image {image_text} not found (looked for {image})")

    grip = _grip(cells[columns["grip"]].strip(), "grip", problems)
    track_grip = None
    if "grip_left" in columns:
        track_grip = {
            name: _grip(cells[columns[column]].strip(), column, problems) for name, column in TRACK_COLUMNS.items()
        }

    timestamp = None
    if "timestamp" in columns:
        timestamp_text = cells[columns["timestamp"]].strip()
        if not timestamp_text:
            problems.append("empty timestamp")
        else:
            try:
                timestamp = parse_timestamp(timestamp_text)
            except ValueError as error:
                problems.append(str(error))

    group = None
    if "group" in columns:
        group = cells[columns["group"]].strip()
        if not group:
            problems.append("empty group")

    if problems or image is None:  # no image path is a problem already
        return None, problems
    return LabelledFrame(number, image, grip, timestamp, group, tuple(cells), track_grip), []


def _grip(text: str, column: str, problems: list[str]) -> float:
    """A grip factor cell, NaN (with the problem added) when it is no number in the sensor's range."""
    try:
        grip = float(text)
    except ValueError:
        problems.append(f"{column} {text!r} is not a number")
        return math.nan
    low, high = GRIP_RANGE
    if not (low - GRIP_TOLERANCE <= grip <= high + GRIP_TOLERANCE):  # also refuses NaN
        problems.append(f"{column} {text} outside {low} ... {high}")
    return grip
