//! layoutd: the fusion daemon's library (the `layoutd` binary is a thin edge
//! over it; `layoutctl`, in its own crate, uses its offline runner).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod daemon;
pub mod keyframe;
pub mod offline;
pub mod state;
