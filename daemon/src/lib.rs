//! layoutd: the fusion daemon's library (the `layoutd` and `layoutctl` binaries
//! are thin edges over it).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod ctl;
pub mod daemon;
pub mod keyframe;
pub mod offline;
pub mod state;
