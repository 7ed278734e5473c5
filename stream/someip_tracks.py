"""The SOME/IP notification of friction per wheel track (docs/stream.md#friction-per-wheel-track-on-someip).

In a run that reports wheel tracks (runtime/track_outputs.py), each record also goes as the
notification of a second service (0x4654, with the first one's instance, event group and
event IDs), so a subscriber of the first service gets exactly what it got before (someipy's
daemon sends every event of a service to each of its subscriptions, whatever their event
group: an event group of its own would reach the first service's subscribers too, and twice
those of both groups). Big-endian, as SOME/IP serialises; 56 bytes.
"""

from __future__ import annotations

import math
import struct

from siwnet.stream.records import StreamRecord

TRACKS_PAYLOAD_VERSION = 1
TRACK_NAMES = ("left", "right")  # the payload's order
TRACK_FIELDS = ("friction", "sigma", "lower", "upper")
STATUS_CODES = {"ok": 0, "late": 1, "error": 2, "stale": 3}
# seq, status, payload version, track count, (pad), frame, capture UTC (ns), then per track (left,
# right) four float32: friction, sigma, lower, upper.
TRACKS_PAYLOAD = struct.Struct(">IBBBxqQ8f")


def pack_tracks_payload(record: StreamRecord, capture_utc_ns: int) -> bytes:
    """The tracks notification's payload: NaN where a number is not available. A record with numbers
    but none per track (a fused result) says error (2), never its whole-ROI numbers as a track's."""
    tracks = record.estimate.tracks if record.estimate is not None else None
    status = record.status
    if status in ("ok", "late") and (tracks is None or any(name not in tracks for name in TRACK_NAMES)):
        status, tracks = "error", None
    numbers = [
        math.nan if tracks is None else float(getattr(tracks[name], field))
        for name in TRACK_NAMES
        for field in TRACK_FIELDS
    ]
    return TRACKS_PAYLOAD.pack(
        record.seq % (1 << 32),
        STATUS_CODES[status],
        TRACKS_PAYLOAD_VERSION,
        len(TRACK_NAMES),
        -1 if record.frame is None else record.frame,
        capture_utc_ns,
        *numbers,
    )


def unpack_tracks_payload(payload: bytes) -> dict[str, int | float]:
    """The payload's fields by name (friction_left, ..., upper_right), the receiving side's decoding."""
    names = ("seq", "status", "version", "tracks", "frame", "capture_utc_ns") + tuple(
        f"{field}_{name}" for name in TRACK_NAMES for field in TRACK_FIELDS
    )
    return dict(zip(names, TRACKS_PAYLOAD.unpack(payload), strict=True))
