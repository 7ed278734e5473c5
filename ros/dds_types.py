"""ROS 2 messages as Cyclone DDS types, under the names ROS 2 gives them on the wire.

rosidl maps a message pkg/msg/Name to the DDS type `pkg::msg::dds_::Name_`, and
rmw_cyclonedds matches types by that name; the fields follow the .msg definitions in order
(the CDR layout is the field order). A module that declares IdlStructs must not use
`from __future__ import annotations`: cyclonedds reads the field types from the annotations at run time.
"""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, int32, sequence, uint8, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


def _data_as_bytes(kind) -> None:
    """Carry `data` (uint8[] on the wire, sequence<uint8>) as one bytes object.

    cyclonedds maps a sequence of uint8 to a Python list of ints, which costs hundreds of
    milliseconds for a camera frame each way; its bytes machine writes and reads the same
    wire format (a uint32 length, then the octets) in a copy. The declared type, which
    discovery compares, stays sequence<uint8>.
    """
    from cyclonedds.idl._machinery import BytesMachine

    kind.__idl__.populate()
    for machine in (kind.__idl__.v1_machine, kind.__idl__.v2_machine):
        if machine is not None:
            machine.members_machines["data"] = BytesMachine()


_data_as_bytes(CompressedImage)
_data_as_bytes(Image)


@dataclass
class RoadFriction(IdlStruct, typename="siwnet_msgs::msg::dds_::RoadFriction_"):
    header: Header
    friction: float32
    sigma: float32
    lower: float32
    upper: float32
    grip: float32
    interval_level: float32
    status: uint8
    reason: str


@dataclass
class RoadFrictionTracks(IdlStruct, typename="siwnet_msgs::msg::dds_::RoadFrictionTracks_"):
    header: Header
    track: sequence[str]
    friction: sequence[float32]
    sigma: sequence[float32]
    lower: sequence[float32]
    upper: sequence[float32]
    interval_level: float32
    status: uint8
    reason: str
