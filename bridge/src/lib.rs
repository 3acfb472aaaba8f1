//! layoutd-bridge: layoutd's results off the robot and into ROS 2.
//!
//! A process of its own (so the daemon never links Zenoh) that subscribes to
//! layoutd's iceoryx2 services as one more subscriber and republishes them
//! with the `zenoh` crate as standard ROS 2 messages in CDR, under the key
//! expressions and liveliness tokens of ROS 2 Jazzy's `rmw_zenoh`, so that a
//! ROS 2 node on `rmw_zenoh_cpp` sees them in `ros2 topic list` and can echo
//! them, and any plain Zenoh subscriber (a base station, a fleet dashboard)
//! can read them with a wildcard key (`*/robot1/**`).
//!
//! - [`idl`]: the message definitions and their RIHS01 type hashes (REP-2011),
//!   computed from the definitions;
//! - [`msgs`]: the messages as serde types and their CDR encoding;
//! - [`keys`]: rmw_zenoh's key expressions, liveliness tokens, QoS strings
//!   and sample attachments;
//! - [`convert`]: layoutd's messages as ROS 2 messages (ROS time =
//!   monotonic stamp + the daemon's `mono_to_unix_ns`);
//! - [`service`]: the daemon's control service as ROS 2 services;
//! - [`bridge`]: the running bridge.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod bridge;
pub mod convert;
pub mod idl;
pub mod keys;
pub mod msgs;
pub mod rate;
pub mod service;
