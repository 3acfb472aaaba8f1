//! layoutd-drivers: the sensor driver processes' libraries.
//!
//! - [`rplidar`]: the RPLIDAR wire protocol (pure), the serial session (the
//!   emulator is the `layoutd-rplidar-emulator` crate).
//! - [`camera`]: V4L2 capture into shared memory.
//! - [`replay`]: publishing a recorded dataset into the same services.
//! - [`notify`]: systemd readiness and watchdog.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod camera;
pub mod cli;
pub mod notify;
pub mod replay;
pub mod rplidar;
