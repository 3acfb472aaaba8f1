//! layoutd-ipc: the zero-copy message types every layoutd process shares over
//! iceoryx2 shared memory, their service names, and the schema version.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

mod messages;
mod names;

pub use messages::*;
pub use names::*;
