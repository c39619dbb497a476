"""The Cyclone DDS types (``IdlStruct``) of the ROS 2 interfaces in
:data:`smms.live.ros2_messages.MSG_DEFS`, with ROS 2's DDS type names.

Imported only by :func:`smms.live.ros2_messages.dds_types` (it needs the ``ros2`` extra). No
``from __future__ import annotations`` here: Cyclone DDS reads the field types from the
annotations at class creation.
"""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    """``builtin_interfaces/msg/Time``."""

    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    """``std_msgs/msg/Header``."""

    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    """``sensor_msgs/msg/JointState``."""

    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    """``std_msgs/msg/MultiArrayDimension``."""

    label: str
    size: uint32
    stride: uint32


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    """``std_msgs/msg/MultiArrayLayout``."""

    dim: sequence[MultiArrayDimension]
    data_offset: uint32


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    """``std_msgs/msg/Float64MultiArray``."""

    layout: MultiArrayLayout
    data: sequence[float64]


TYPES = {"builtin_interfaces/msg/Time": Time, "std_msgs/msg/Header": Header,
         "sensor_msgs/msg/JointState": JointState,
         "std_msgs/msg/MultiArrayDimension": MultiArrayDimension,
         "std_msgs/msg/MultiArrayLayout": MultiArrayLayout,
         "std_msgs/msg/Float64MultiArray": Float64MultiArray}
