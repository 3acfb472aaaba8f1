//! layoutd-ipc: the zero-copy message types every layoutd process shares over
//! iceoryx2 shared memory, their service names, the schema version, and the
//! transport that opens every service with the same settings.
//!
//! Every process opens an [`Ipc`](transport::Ipc) on a service root and asks
//! it for typed ports; a message published on one port is received on every
//! subscriber of the same root, without a copy. Here, within one process:
//!
//! ```
//! use layoutd_ipc::transport::{Ipc, IpcOptions};
//! use layoutd_ipc::{service_name, AlignedPose, Topic, SCHEMA_VERSION};
//! # fn main() -> Result<(), layoutd_ipc::transport::IpcError> {
//! // A root of its own, so these services meet no one else's.
//! let root = format!("layoutd-doctest/ipc-{}", std::process::id());
//! assert_eq!(service_name(&root, Topic::Pose), format!("{root}/pose"));
//!
//! let ipc = Ipc::open_with(&root, &IpcOptions::new("doctest"))?;
//! let poses = ipc.pose_publisher()?;
//! let subscriber = ipc.pose_subscriber()?;
//! let pose = AlignedPose {
//!     schema_version: SCHEMA_VERSION,
//!     keyframe_id: 7,
//!     lidar_pose: [1.0, 2.0, 0.5],
//!     ..Default::default()
//! };
//! poses.publish(&pose)?;
//! let received = subscriber.receive()?.expect("the pose just published");
//! assert_eq!(*received, pose);
//! # Ok(()) }
//! ```
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod codes;
pub mod lock;
pub mod lockstep;
mod map_messages;
mod messages;
mod names;
pub mod transport;
mod util;

pub use map_messages::*;
pub use messages::*;
pub use names::*;
pub use util::{fnv1a64, mono_to_unix_ns, monotonic_now_ns};
