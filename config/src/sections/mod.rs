//! One module per `[section]` of the config file.

pub mod bridge;
pub mod camera;
pub mod common;
pub mod daemon;
pub mod replay;
pub mod rplidar;
pub mod viz;
