"""The siwnet_msgs/msg/RoadFriction message: its definition, and one from a row or a record.

The definition ships beside this module (RoadFriction.msg) and, for a ROS 2 workspace, as
the interface package siwnet_msgs/ at the top of the repository; the two are one text.
"""

from __future__ import annotations

import math
from importlib import resources

from siwnet.runtime.estimate import NUMBER_FIELDS, Estimate

TYPE_NAME = "siwnet_msgs/msg/RoadFriction"
DEFAULT_TOPIC = "/road/friction"
STATUS_OK, STATUS_LATE, STATUS_ERROR, STATUS_STALE = 0, 1, 2, 3
STATUSES = {"ok": STATUS_OK, "late": STATUS_LATE, "error": STATUS_ERROR, "stale": STATUS_STALE}
MAX_REASON_CHARS = 300

# The ros2msg schema of an MCAP channel carries the definitions it depends on, as `ros2 bag record` writes them.
_SEPARATOR = "=" * 80
DEPENDENCIES = (
    ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
)


def definition() -> str:
    """The text of RoadFriction.msg."""
    return resources.files("siwnet.ros").joinpath("RoadFriction.msg").read_text(encoding="utf-8")


def schema_text() -> str:
    """The message definition with its dependencies, the ros2msg schema encoding of MCAP."""
    return with_dependencies(definition())


def with_dependencies(definition_text: str) -> str:
    """A message definition followed by those of DEPENDENCIES, as the ros2msg schema encoding has them."""
    parts = [definition_text.rstrip("\n") + "\n"]
    for name, text in DEPENDENCIES:
        parts.append(f"{_SEPARATOR}\nMSG: {name}\n{text}")
    return "".join(parts)


def split_stamp(stamp_ns: int) -> dict:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def road_friction(
    stamp_ns: int, frame_id: str, status: str, estimate: Estimate | None, interval_level: float, reason: str = ""
) -> dict:
    """A RoadFriction message as a dict of its fields (numbers NaN where there is no estimate)."""
    message = {"header": {"stamp": split_stamp(stamp_ns), "frame_id": frame_id}}
    for name in NUMBER_FIELDS:
        value = getattr(estimate, name, None) if estimate is not None else None
        message[name] = float(value) if value is not None and math.isfinite(value) else math.nan
    reason = " ".join(str(reason).split())
    message.update(
        interval_level=float(interval_level),
        status=STATUSES[status],
        reason=reason if len(reason) <= MAX_REASON_CHARS else reason[: MAX_REASON_CHARS - 3] + "...",
    )
    return message
