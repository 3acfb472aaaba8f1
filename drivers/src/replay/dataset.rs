//! The dataset folder, from `layoutd-dataset` (the format's one home, shared
//! with the simulator and the offline runner), with its errors as
//! [`ReplayError`]s.

use super::ReplayError;

pub use layoutd_dataset::{trailing_number, Dataset, DatasetError, Keyframe, KeyframeFiles};

impl From<DatasetError> for ReplayError {
    fn from(e: DatasetError) -> Self {
        match e {
            DatasetError::Dataset { dir, reason } => ReplayError::Dataset { dir, reason },
            DatasetError::Malformed {
                path,
                line,
                message,
            } => ReplayError::Malformed {
                path,
                line,
                message,
            },
        }
    }
}

/// Loads one keyframe whole ([`layoutd_dataset::load_keyframe`]): a
/// malformed scan or image is an error naming the file (and the line for a
/// scan); nothing half-parsed comes out.
pub fn load_keyframe(files: &KeyframeFiles) -> Result<Keyframe, ReplayError> {
    layoutd_dataset::load_keyframe(files).map_err(ReplayError::from)
}
