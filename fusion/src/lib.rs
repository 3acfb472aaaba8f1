//! layoutd-fusion: the algorithms of layoutd, pure (no I/O, no IPC).
//!
//! The same code runs in the daemon, in the offline runner, in the tests and in
//! the benches. The method follows Li & Stevenson, "2D LiDAR and Camera Fusion
//! Using Motion Cues for Indoor Layout Estimation" (FUSION 2021); equation
//! numbers in doc comments refer to that paper.
//!
//! Units are SI everywhere (metres, radians, seconds). Frames:
//! - LiDAR `l`: x forward, y left, z up, counter-clockwise angles.
//! - Camera `c`: OpenCV convention (x right, y down, z forward).
//! - Top-down `g`: centred at the camera, `e_Z` points to the floor (eq. 1).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod align;
pub mod camera;
pub mod engine;
pub mod eval;
pub mod flood;
pub mod geometry;
pub mod lidar;
pub mod map;
pub mod pipeline;
pub mod plan_check;
pub mod planar;
pub mod render;
pub mod vision;
