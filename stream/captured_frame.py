"""What every frame source hands over and how it fails: CapturedFrame, SourceError, EndOfStreamError.

The source kinds (mjpeg_source, video_source, folder_source, video_file) and the capture thread
share these, so that none of them imports another kind.
"""

from __future__ import annotations

import http.client
from dataclasses import dataclass

import numpy as np

from siwnet.text_escape import escape_text


class SourceError(Exception):
    """The source cannot be opened or stopped giving frames; the message says which and why."""


class EndOfStreamError(Exception):
    """A video file has no more frames."""


@dataclass
class CapturedFrame:
    """One frame as it left the source: encoded bytes (decoded later, only if the model takes it)
    or a decoded BGR image, or the reason it could not be read. The capture thread fills in the
    index and the times."""

    data: bytes | None = None
    image: np.ndarray | None = None
    error: str | None = None
    source_utc: float | None = None  # the source's own wall-clock timestamp (Unix seconds), where it has one
    position_s: float | None = None  # position in a video file
    index: int = -1
    arrival_mono: float = 0.0
    capture_mono: float = 0.0
    capture_utc: float = 0.0
    time_source: str = "arrival"  # "source": capture times come from source_utc


def describe_error(error: BaseException) -> str:
    """One line for a network or OS error (urllib wraps the useful part)."""
    reason = getattr(error, "reason", None) or getattr(error, "strerror", None) or error
    if isinstance(reason, http.client.HTTPException):
        reason = f"a malformed HTTP response ({type(reason).__name__}: {' '.join(str(reason).split())[:80]})"
    return escape_text(" ".join(str(reason).split())[:300]) or type(error).__name__
