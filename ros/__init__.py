"""Recorded drives and ROS 2: bags in, MCAP out, RoadFriction over DDS (docs/ros.md).

Everything here needs the `[ros]` extra (rosbags, mcap, mcap-ros2-support, cyclonedds);
`require` says so in one line when it is missing, before any work starts.
"""
