//! layoutd-ipc: the zero-copy message types every layoutd process shares over
//! iceoryx2 shared memory, their service names, the schema version, and the
//! transport that opens every service with the same settings.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod lock;
pub mod lockstep;
mod messages;
mod names;
pub mod transport;
mod util;

pub use messages::*;
pub use names::*;
pub use util::{fnv1a64, mono_to_unix_ns, monotonic_now_ns};
