"""The inputs of a run: image files and folders, as (name, path) pairs in sorted order."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from siwnet.runtime.frames import IMAGE_SUFFIXES


@dataclass
class Inputs:
    """The (name, path) pairs of a run, and how many folder entries were passed over as not images."""

    items: list[tuple[str, Path]]
    not_images: int = 0

    def describe_skipped(self) -> str | None:
        """The summary's note on files skipped as not images, or None when there were none."""
        if not self.not_images:
            return None
        return (
            f"{self.not_images} file{'s' * (self.not_images != 1)} in the folders skipped as not images "
            f"(names not ending in {' '.join(IMAGE_SUFFIXES)})"
        )


def collect_inputs(paths: list[str], recursive: bool) -> list[tuple[str, Path]]:
    """(name, path) for every input, sorted by name, without duplicates (see find_inputs)."""
    return find_inputs(paths, recursive).items


def find_inputs(paths: list[str], recursive: bool) -> Inputs:
    """Every input, sorted by name, without duplicates, and the count of entries that are not images.

    Folder entries are picked by extension only, whatever they are, so that a
    directory or a non-image named like an image gets its own error row. A folder
    that cannot be read (an unreadable sub-folder under --recursive) is an input
    too, so that it gets an error row instead of being passed over in silence.
    """
    found: dict[str, Path] = {}
    inputs = Inputs([])
    for argument in paths:
        path = Path(argument)
        if path.is_dir() and path.suffix.lower() not in IMAGE_SUFFIXES:
            for entry in _walk(path, recursive, inputs):
                found.setdefault(str(entry), entry)
        else:
            found.setdefault(str(path), path)
    inputs.items = sorted(found.items())
    return inputs


def _walk(folder: Path, recursive: bool, inputs: Inputs) -> Iterator[Path]:
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError:
        yield folder  # its row says why it could not be read
        return
    for entry in entries:
        path = folder / entry.name
        if entry.name.lower().endswith(IMAGE_SUFFIXES):
            yield path
        elif recursive and _is_folder(entry):
            yield from _walk(path, recursive, inputs)
        elif not _is_folder(entry):
            inputs.not_images += 1


def _is_folder(entry: os.DirEntry[str]) -> bool:
    try:
        return entry.is_dir(follow_symlinks=False)
    except OSError:
        return False
