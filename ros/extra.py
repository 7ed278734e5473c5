"""Whether the [ros] extra is installed: a bag, an MCAP output or DDS without it is refused in one line."""

from __future__ import annotations

import importlib.util

# What each use needs, by import name.
NEEDS = {
    "bags": ("rosbags",),
    "mcap": ("mcap", "mcap_ros2"),
    "dds": ("cyclonedds",),
}


class RosExtraError(Exception):
    """A ROS format or DDS was asked for but the libraries of the [ros] extra are not installed."""


def require(use: str, what: str) -> None:
    """RosExtraError naming the extra when the libraries for `use` (bags, mcap, dds) are missing."""
    missing = [name for name in NEEDS[use] if importlib.util.find_spec(name) is None]
    if missing:
        raise RosExtraError(
            f"{what} needs the [ros] extra ({', '.join(missing)} not installed): pip install 'siwnet[ros]'"
        )
