"""The RoadFriction message: one definition, shipped twice (package data and the ROS 2 interface package)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree

import pytest

from siwnet.ros import road_friction
from siwnet.runtime.estimate import Estimate

DEFINITION = """\
# Road surface friction from one camera frame (SIWNet).
uint8 STATUS_OK=0
uint8 STATUS_LATE=1
uint8 STATUS_ERROR=2
uint8 STATUS_STALE=3
std_msgs/Header header   # stamp: the frame's time; frame_id: the camera's
float32 friction         # f in [0, 1]; NaN unless status is OK or LATE
float32 sigma
float32 lower            # the highest-density interval at interval_level
float32 upper
float32 grip             # the model contract's grip from friction
float32 interval_level
uint8 status
string reason            # empty when status is OK
"""


def test_the_definition_is_the_documented_one_in_both_places(repo_root):
    assert road_friction.definition() == DEFINITION
    assert (repo_root / "siwnet_msgs" / "msg" / "RoadFriction.msg").read_text() == DEFINITION
    package = ElementTree.parse(repo_root / "siwnet_msgs" / "package.xml").getroot()
    assert package.findtext("name") == "siwnet_msgs"
    assert package.findtext("member_of_group") == "rosidl_interface_packages"
    assert "msg/RoadFriction.msg" in (repo_root / "siwnet_msgs" / "CMakeLists.txt").read_text()


def test_the_schema_parses_and_the_constants_match_the_statuses():
    pytest.importorskip("mcap_ros2")
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

    encode = serialize_dynamic(road_friction.TYPE_NAME, road_friction.schema_text())[road_friction.TYPE_NAME]
    decode = generate_dynamic(road_friction.TYPE_NAME, road_friction.schema_text())[road_friction.TYPE_NAME]
    message = road_friction.road_friction(
        1_700_000_000_000_000_123, "cam", "late", Estimate(0.25, 0.1, 0.1, 0.4, 0.2725), 0.9
    )
    back = decode(encode(message))
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (1_700_000_000, 123)
    assert back.status == road_friction.STATUS_LATE == 1 and back.friction == pytest.approx(0.25)
    failed = decode(encode(road_friction.road_friction(5, "", "error", None, 0.9, "corrupt JPEG data")))
    assert math.isnan(failed.friction) and failed.reason == "corrupt JPEG data" and failed.status == 2
    for name, value in road_friction.STATUSES.items():
        assert f"uint8 STATUS_{name.upper()}={value}" in DEFINITION
