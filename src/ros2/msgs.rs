//! The ROS 2 messages the node reads and writes, as serde structs in the field order of their
//! `.msg` definitions (the CDR layout follows from the order and types alone). Checked
//! against an independent DDS implementation (Eclipse Cyclone DDS, tests/ros2.rs), not
//! against this crate's own decoder.

// The fields are the .msg definitions', in their order; see the links on each type.
#![allow(missing_docs)]

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`
/// (<https://github.com/ros2/rcl_interfaces/blob/rolling/builtin_interfaces/msg/Time.msg>):
/// `int32 sec`, `uint32 nanosec`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`
/// (<https://github.com/ros2/common_interfaces/blob/rolling/std_msgs/msg/Header.msg>):
/// `builtin_interfaces/Time stamp`, `string frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/Image`
/// (<https://github.com/ros2/common_interfaces/blob/rolling/sensor_msgs/msg/Image.msg>):
/// `Header header`, `uint32 height`, `uint32 width`, `string encoding`, `uint8 is_bigendian`,
/// `uint32 step`, `uint8[] data`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    /// Read and written as one byte block (CDR `sequence<uint8>`: a u32 length, the bytes).
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `vision_msgs/msg/ObjectHypothesis`
/// (<https://github.com/ros-perception/vision_msgs/blob/ros2/vision_msgs/msg/ObjectHypothesis.msg>):
/// `string class_id`, `float64 score`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// `vision_msgs/msg/Classification`
/// (<https://github.com/ros-perception/vision_msgs/blob/ros2/vision_msgs/msg/Classification.msg>):
/// `std_msgs/Header header`, `ObjectHypothesis[] results`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Classification {
    pub header: Header,
    pub results: Vec<ObjectHypothesis>,
}

/// `std_msgs/msg/String`
/// (<https://github.com/ros2/common_interfaces/blob/rolling/std_msgs/msg/String.msg>):
/// `string data`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// `std_msgs/msg/Empty`
/// (<https://github.com/ros2/common_interfaces/blob/rolling/std_msgs/msg/Empty.msg>): no
/// fields; ROS 2's IDL gives an empty structure the one member
/// `uint8 structure_needs_at_least_one_member`, and that byte is what goes on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Empty {
    pub structure_needs_at_least_one_member: u8,
}
