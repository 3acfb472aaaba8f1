//! layoutd-dataset: the sensor sample types every crate shares and the
//! dataset format, read and written in one place.
//!
//! - [`Return`]: one LiDAR return (angle rad, range m, quality), the unit of
//!   a scan for the drivers, the fusion algorithms and the simulator.
//! - [`text`]: the dataset's text files (`lidar/N.txt`, `pose.txt`,
//!   `floorPlan.txt`) parsed from and formatted to `&str`, with errors
//!   located by file and line. Pure: no I/O.
//! - [`folder`] (feature `files`, on by default): a dataset folder listed,
//!   a keyframe loaded whole, gray images written. The replay driver, the
//!   offline runner and the simulator share it.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

mod sensor;
pub mod text;

#[cfg(feature = "files")]
pub mod folder;

pub use sensor::Return;
pub use text::{
    format_pose_line, format_scan, format_wall_line, parse_floorplan, parse_poses, parse_scan,
    ParseError, PlanarPose, Wall,
};

#[cfg(feature = "files")]
pub use folder::{
    load_keyframe, trailing_number, write_gray_image, Dataset, DatasetError, ImageEncoding,
    Keyframe, KeyframeFiles, WriteError,
};
