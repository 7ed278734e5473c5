"""Copies of one frame in a set that counts frames: the conformal set, the int8 frames.

A rule such as "at least 9 frames" or a drift measured on held-out frames means something
only when the frames are distinct: nine copies of one frame pass the count yet fit a sigma
scale to a single error, and a held-out frame that is also an activation frame measures no
drift. Frames are compared by their files' bytes (SHA-256), so a copy under another name is
found; a re-encoded copy is a different image.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

CHUNK = 1 << 20


class DuplicateFramesError(ValueError):
    """A set of frames that holds copies of one frame; str() is one line."""


def content_key(path: str | Path) -> bytes | None:
    """The SHA-256 of a file's bytes, or None when it cannot be read (its loader says why)."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as file:
            while chunk := file.read(CHUNK):
                digest.update(chunk)
    except OSError:
        return None
    return digest.digest()


def check_distinct(paths: Iterable[str | Path], what: str) -> int:
    """The number of frames when all are distinct; DuplicateFramesError naming a copy otherwise."""
    first: dict[bytes, str] = {}
    copies: list[tuple[str, str]] = []
    count = 0
    for path in paths:
        count += 1
        key = content_key(path)
        if key is None:
            continue
        if key in first:
            copies.append((str(path), first[key]))
        else:
            first[key] = str(path)
    if copies:
        copy, original = copies[0]
        distinct = count - len(copies)
        more = f" (and {len(copies) - 1} more copies)" if len(copies) > 1 else ""
        raise DuplicateFramesError(
            f"{what}: {count} frames but only {distinct} distinct: {copy} is a copy of {original}{more}; "
            "a copy adds no evidence, so remove the copies or add other frames"
        )
    return count
