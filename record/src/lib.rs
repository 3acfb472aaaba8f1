//! layoutd-record: layoutd sessions as [MCAP](https://mcap.dev) files.
//!
//! - [`raw`]: layoutd's own messages as bytes, exactly as they crossed shared
//!   memory (the `#[repr(C)]` structs of `layoutd-ipc`, which have no
//!   implicit padding, followed by their slice payload), on channels of their
//!   own (`/layoutd/scan`, `/layoutd/frame`, ...): what a replay or an offline
//!   run reads back, bit for bit.
//! - [`writer`]: the recorder's MCAP writer (chunked, zstd; log time = the
//!   message's CLOCK_MONOTONIC stamp plus the monotonic-to-Unix offset the
//!   daemon publishes, the raw stamp kept as the publish time; metadata
//!   records; size-based splitting; chunks closed at least every
//!   `flush_interval` so that a SIGKILL loses at most that much).
//! - [`reader`]: reads a recording front to back, also one cut by a SIGKILL or
//!   a full disk (everything up to the last complete chunk), and
//!   [`reader::repair`] rewrites such a file as a complete one.
//! - [`live`]: the subscriptions a recorder or a live view holds on
//!   layoutd's services, and the hold of frames a keyframe's pose picks from.
//! - [`foxglove`] (feature `foxglove`, on by default): the one encoding of
//!   layoutd's messages into Foxglove's published schemas, shared by the
//!   recorder and a live view.
//!
//! **Encoding choice.** The Foxglove channels are protobuf, with the schema
//! types and FileDescriptorSets of the `foxglove` crate (the Foxglove SDK)
//! built with `default-features = false`: that crate's schemas and protobuf
//! encoding need neither tokio nor a websocket (those are its `websocket`
//! feature), so the recorder in `layoutctl` stays free of them. The alignment
//! status is JSON (a `jsonschema` schema): it is layoutd's own message, not
//! one of Foxglove's. The raw channels use the message encoding
//! [`raw::RAW_ENCODING`], described in their schema records.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

#[cfg(feature = "foxglove")]
pub mod foxglove;
pub mod live;
pub mod order;
pub mod raw;
pub mod reader;
pub mod writer;

pub use order::SensorStream;
pub use raw::{Message, RawError};
pub use reader::{repair, End, ReadError, Recorded, RecordingReader, RepairReport};
pub use writer::{SessionWriter, WriteError, WriterOptions};

/// Metadata record names the recorder writes (each a string map).
pub mod meta {
    /// `{"layoutd": version, "schema": N, "recorder": "layoutctl record", "command": ...}`.
    pub const VERSIONS: &str = "layoutd.versions";
    /// `{"path": file, "text": the TOML}`: the config the recorder resolved.
    pub const CONFIG: &str = "layoutd.config";
    /// `{"mono_to_unix_ns": N, "source": "daemon" | "recorder"}`: the
    /// offset used for log times when the recording started.
    pub const CLOCK: &str = "layoutd.clock";
    /// `{"path": file, "json": content}`: the daemon's state file as it was
    /// when the recording started (absent when it could not be read).
    pub const STATE: &str = "layoutd.state";
    /// `{"messages": N, "dropped_...": N, ...}`: the recorder's counts at the end.
    pub const SUMMARY: &str = "layoutd.summary";
}
