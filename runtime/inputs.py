"""The inputs of a run: image files and folders, as (name, path) pairs in sorted order."""

from __future__ import annotations

import os
from pathlib import Path

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def collect_inputs(paths: list[str], recursive: bool) -> list[tuple[str, Path]]:
    """(name, path) for every input, sorted by name, without duplicates.

    Folder entries are picked by extension only, whatever they are, so that a
    directory or a non-image named like an image gets its own error row.
    """
    found: dict[str, Path] = {}
    for argument in paths:
        path = Path(argument)
        if path.is_dir() and path.suffix.lower() not in IMAGE_SUFFIXES:
            for entry in _walk(path, recursive):
                found.setdefault(str(entry), entry)
        else:
            found.setdefault(str(path), path)
    return sorted(found.items())


def _walk(folder: Path, recursive: bool):
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError:
        return
    for entry in entries:
        path = folder / entry.name
        if entry.name.lower().endswith(IMAGE_SUFFIXES):
            yield path
        elif recursive and entry.is_dir(follow_symlinks=False):
            yield from _walk(path, recursive)
