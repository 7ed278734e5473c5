"""The siwnet_msgs/msg/RoadFrictionTracks message: friction per wheel track, beside RoadFriction.

Written only in a run that reports wheel tracks (runtime/track_outputs.py), one message per
RoadFriction with the same stamp, on the RoadFriction topic + /tracks. The definition ships
beside this module (RoadFrictionTracks.msg) and in the interface package siwnet_msgs/.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from importlib import resources

from siwnet.ros.road_friction import MAX_REASON_CHARS, STATUSES, split_stamp, with_dependencies
from siwnet.runtime.estimate import Estimate

TYPE_NAME = "siwnet_msgs/msg/RoadFrictionTracks"
NUMBER_FIELDS = ("friction", "sigma", "lower", "upper")
NO_TRACK_NUMBERS = "this result has no per-track numbers (a fused result carries the whole ROI's only)"


def tracks_topic(topic: str) -> str:
    """The RoadFrictionTracks topic beside a RoadFriction topic: /road/friction -> /road/friction/tracks."""
    return topic.rstrip("/") + "/tracks"


def definition() -> str:
    """The text of RoadFrictionTracks.msg."""
    return resources.files("siwnet.ros").joinpath("RoadFrictionTracks.msg").read_text(encoding="utf-8")


def schema_text() -> str:
    """The message definition with its dependencies, the ros2msg schema encoding of MCAP."""
    return with_dependencies(definition())


def road_friction_tracks(
    stamp_ns: int,
    frame_id: str,
    status: str,
    estimate: Estimate | None,
    track_names: Sequence[str],
    interval_level: float,
    reason: str = "",
) -> dict:
    """A RoadFrictionTracks message as a dict of its fields: one entry per track name, NaN where
    there is no number. A result with numbers but none per track says error, never its whole-ROI
    numbers as a track's."""
    tracks = estimate.tracks if estimate is not None else None
    if status in ("ok", "late") and (tracks is None or any(name not in tracks for name in track_names)):
        status, tracks, reason = "error", None, NO_TRACK_NUMBERS
    message: dict = {"header": {"stamp": split_stamp(stamp_ns), "frame_id": frame_id}, "track": list(track_names)}
    for field in NUMBER_FIELDS:
        values = []
        for name in track_names:
            value = getattr(tracks[name], field) if tracks is not None else None
            values.append(float(value) if value is not None and math.isfinite(value) else math.nan)
        message[field] = values
    reason = " ".join(str(reason).split())
    message.update(
        interval_level=float(interval_level),
        status=STATUSES[status],
        reason=reason if len(reason) <= MAX_REASON_CHARS else reason[: MAX_REASON_CHARS - 3] + "...",
    )
    return message
