"""The inputs of a fleet run: local paths, folders, globs, manifests and filesystem URIs.

Every input becomes a (name, location) pair: the name is what the result's `image` column
says (for local files the same text as siwnet-infer writes), the location is what
`read_input` reads on whichever machine scores the frame. A URI is anything pyarrow's
`FileSystem.from_uri` opens (file://, s3://, gs://, hdfs://, ...). Missing or unreadable
files listed explicitly or by a manifest still get their own error row; an argument that
names nothing at all (a missing folder, a glob without a match) stops the run before it
starts, as in siwnet-infer.
"""

from __future__ import annotations

import csv
import glob
import io
import os
import re
from pathlib import Path

from siwnet.batch.inputs import collect_inputs
from siwnet.runtime import frames
from siwnet.runtime.frames import IMAGE_SUFFIXES

MANIFEST_SUFFIX = ".csv"
# A manifest is a list of paths, not a data set: this bounds what is read into the driver.
MAX_MANIFEST_BYTES = 512 * 1024 * 1024
_URI = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_GLOB = re.compile(r"[*?[]")


class FleetError(ValueError):
    """An input that names nothing usable, or a Ray that cannot be started or joined; str() is one line."""


def is_uri(location: str) -> bool:
    return bool(_URI.match(str(location)))


def expand_inputs(arguments: list[str], recursive: bool = False) -> list[tuple[str, str]]:
    """(name, location) for every input, sorted by name, without duplicates (FleetError if an argument is empty)."""
    found: dict[str, str] = {}
    for argument in arguments:
        for name, location in _expand(argument, recursive):
            found.setdefault(name, location)
    return sorted(found.items())


def _expand(argument: str, recursive: bool) -> list[tuple[str, str]]:
    if is_uri(argument):
        return _expand_uri(argument, recursive)
    if argument.lower().endswith(MANIFEST_SUFFIX) and os.path.isfile(argument):
        return _read_manifest(argument)
    if _GLOB.search(argument) and not os.path.lexists(argument):
        matches = sorted(glob.glob(argument, recursive=recursive))
        if not matches:
            raise FleetError(f"no file matches {argument}")
        return [(name, str(path)) for name, path in collect_inputs(matches, recursive)]
    if not os.path.lexists(argument):
        raise FleetError(f"no such file or folder: {argument}")
    return [(name, str(path)) for name, path in collect_inputs([argument], recursive)]


def _expand_uri(uri: str, recursive: bool) -> list[tuple[str, str]]:
    filesystem, path = _open_filesystem(uri)
    try:
        info = filesystem.get_file_info(path)
    except OSError as error:
        raise FleetError(f"cannot look at {uri}: {_first_line(error)}") from None
    if info.type == _file_type().NotFound:
        raise FleetError(f"no such file or folder: {uri}")
    if info.type != _file_type().Directory:
        if uri.lower().endswith(MANIFEST_SUFFIX):
            return _read_manifest(uri)
        return [(uri, uri)]
    try:
        entries = filesystem.get_file_info(_selector(path, recursive))
    except OSError as error:
        raise FleetError(f"cannot list {uri}: {_first_line(error)}") from None
    base = uri.rstrip("/")
    root = path.rstrip("/")
    listed = []
    for entry in entries:
        # Picked by extension only, as siwnet-infer does: a folder named like an image gets its error row.
        if entry.base_name.lower().endswith(IMAGE_SUFFIXES):
            child = f"{base}/{entry.path[len(root) :].lstrip('/')}"
            listed.append((child, child))
    return listed


def _read_manifest(location: str) -> list[tuple[str, str]]:
    """Paths from a CSV: the `image` or `path` column of a header row, else the first column.

    Relative paths are relative to the manifest's folder, so a manifest travels with its frames.
    """
    try:
        data = _read_limited(location, MAX_MANIFEST_BYTES)
        text = data.decode("utf-8-sig")
    except (frames.FrameError, UnicodeDecodeError) as error:
        raise FleetError(f"manifest {location}: cannot read it ({error})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        rows = [row for row in reader if row and row[0].strip()]
    except csv.Error as error:  # a field over the csv module's limit (131,072 characters), a stray NUL
        raise FleetError(f"manifest {location} line {reader.line_num}: not a CSV list of paths ({error})") from None
    column = 0
    if rows:
        header = [cell.strip().lower() for cell in rows[0]]
        named = [index for index, cell in enumerate(header) if cell in ("image", "path")]
        if named:
            column, rows = named[0], rows[1:]
    base = location.rsplit("/", 1)[0] if is_uri(location) else str(Path(location).parent)
    listed = []
    for row in rows:
        if column >= len(row) or not row[column].strip():
            continue
        entry = row[column].strip()
        if is_uri(entry) or os.path.isabs(entry):
            resolved = entry
        elif is_uri(location):
            resolved = f"{base}/{entry}"
        else:
            resolved = str(Path(base) / entry)
        listed.append((resolved, resolved))
    if not listed:
        raise FleetError(f"manifest {location}: lists no paths")
    return listed


def read_input(location: str, max_bytes: int = frames.MAX_FILE_BYTES) -> bytes:
    """The frame's bytes, or FrameError with the same reasons siwnet-infer gives for local files."""
    return _read_limited(location, max_bytes)


def _read_limited(location: str, max_bytes: int) -> bytes:
    if not is_uri(location):
        return frames.read_frame_bytes(location, max_bytes)
    try:
        filesystem, path = _open_filesystem(location)
        info = filesystem.get_file_info(path)
        kind = _file_type()
        if info.type == kind.NotFound:
            raise frames.FrameError("file not found")
        if info.type == kind.Directory:
            raise frames.FrameError("is a directory, not an image file")
        if info.size is not None and info.size > max_bytes:
            raise frames.FrameError(f"file is {info.size} bytes, more than the {max_bytes} a frame may have")
        with filesystem.open_input_stream(path) as stream:
            data = stream.read(max_bytes + 1)
    except FleetError as error:
        raise frames.FrameError(str(error)) from None
    except PermissionError:
        raise frames.FrameError("cannot read the file: permission denied") from None
    except OSError as error:
        raise frames.FrameError(f"cannot read the file: {_first_line(error)}") from None
    if len(data) > max_bytes:
        raise frames.FrameError(f"file is more than the {max_bytes} bytes a frame may have")
    if not data:
        raise frames.FrameError("empty file (0 bytes)")
    return bytes(data)


def _open_filesystem(uri: str):
    """pyarrow's filesystem for a URI and the path inside it (FleetError when pyarrow cannot open it)."""
    try:
        from pyarrow import ArrowInvalid, fs
    except ImportError:
        raise FleetError(f"{uri}: URIs need the [fleet] extra (pyarrow): pip install 'siwnet[fleet]'") from None

    try:
        return fs.FileSystem.from_uri(uri)
    except (ArrowInvalid, OSError, ValueError) as error:
        raise FleetError(f"cannot open {uri}: {_first_line(error)}") from None


def _file_type():
    from pyarrow import fs

    return fs.FileType


def _selector(path: str, recursive: bool):
    from pyarrow import fs

    return fs.FileSelector(path, recursive=recursive)


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return text.splitlines()[0][:200] if text else type(error).__name__
