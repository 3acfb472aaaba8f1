//! layoutd-sim: synthetic indoor worlds with exact ground truth.
//!
//! A scenario (TOML, see `sim/scenarios/*.toml` and [`scenario`]) describes
//! walls, furniture, glass and appearance, the robot's stop-and-go path, a 2D
//! LiDAR (an RPLIDAR A3 by default) and a camera on a mount that may be
//! bumped. The [`Simulator`] answers "the scan / the frame / the labels at
//! time t" for streaming consumers (the RPLIDAR emulator, the fake camera),
//! and [`write_dataset`] writes the paper dataset's layout plus a
//! machine-readable `truth.json` (see [`truth`]).
//!
//! Frames: world = the scenario file's frame (z up, floor at z = 0); the
//! physical LiDAR frame is x forward, y left, z up at the LiDAR centre; the map
//! frame is the physical LiDAR frame at keyframe 1; the camera frame is
//! OpenCV's (x right, y down, z forward).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod camera;
pub mod dataset;
pub mod lidar;
mod noise;
pub mod probe;
pub mod rig;
pub mod scenario;
pub mod simulator;
pub mod sweep;
pub mod texture;
pub mod trajectory;
pub mod truth;
pub mod world;

pub use camera::Frame;
pub use dataset::{write_dataset, DatasetSummary};
pub use lidar::{LidarSample, Scan};
pub use scenario::{Scenario, ScenarioError};
pub use simulator::{Extrinsic, Labels, SimError, Simulator};
