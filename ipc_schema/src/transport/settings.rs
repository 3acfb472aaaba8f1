//! The iceoryx2 settings of every layoutd service, fixed in one place.
//!
//! A publish-subscribe service preallocates, per publisher, a data segment of
//! `chunks x chunk_size` bytes, with
//! `chunks = max_subscribers x (subscriber_buffer + subscriber_borrowed) + history + publisher_loans`
//! and `chunk_size = iceoryx2 header + user header + max_slice_len x element size`
//! (iceoryx2 `required_amount_of_samples_per_data_segment`). With the iceoryx2
//! defaults (8 subscribers, buffer 2, borrowed 2, loans 2) a 4 MB frame service
//! takes about 141 MB, so every limit below is chosen on purpose; see
//! [`ServiceSettings::data_segment_bytes`] and the table in [`crate::transport`].
//!
//! Creator and opener verify these settings (a peer requiring more than the
//! existing service offers fails to open), so every process must take them from
//! here.

use core::time::Duration;

use crate::names::Topic;
use crate::{
    AlignedPose, AlignmentStatus, FrameHeader, LabelsHeader, Layout, LidarSample, ScanHeader,
};

/// Attribute key that carries the schema version of a service.
pub const SCHEMA_ATTRIBUTE_KEY: &str = "layoutd.schema";

/// Largest scan a publisher can loan: 8192 samples (the A3 gives ~1600 per
/// revolution at 10 Hz, ~3200 at 5 Hz; dense modes stay below 8192).
pub const SCAN_MAX_SAMPLES: usize = 8192;

/// Event id announced after every published sample.
pub const EVENT_SAMPLE: usize = 0;
/// Event id announced by iceoryx2 when a publisher's notifier is created.
pub const EVENT_PUBLISHER_CONNECTED: usize = 1;
/// Event id announced by iceoryx2 when a publisher's notifier is dropped.
pub const EVENT_PUBLISHER_DISCONNECTED: usize = 2;
/// Event id announced by iceoryx2 when a dead publisher's notifier is cleaned up.
pub const EVENT_PUBLISHER_DEAD: usize = 3;
/// Event id on the control event service: a request was sent.
pub const EVENT_CONTROL_REQUEST: usize = 4;
/// Event id on the control event service: a response was sent.
pub const EVENT_CONTROL_RESPONSE: usize = 5;
/// Largest event id used.
pub const EVENT_ID_MAX: usize = 7;

/// Publish-subscribe limits of one service (and of its paired event service).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSettings {
    /// Publishers at once. 2 so that a replacement can start while a crashed
    /// predecessor is not yet cleaned up.
    pub max_publishers: usize,
    /// Subscribers at once (each costs `subscriber_buffer + subscriber_borrowed`
    /// chunks in every publisher's data segment).
    pub max_subscribers: usize,
    /// Samples queued per subscriber; on overflow the oldest is replaced
    /// (safe overflow), so a slow subscriber never blocks the publisher.
    pub subscriber_buffer: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_borrowed: usize,
    /// Samples replayed to a late subscriber (the latest layout/status).
    pub history: usize,
    /// Samples a publisher may have loaned at once.
    pub publisher_loans: usize,
    /// Processes that may open the service.
    pub max_nodes: usize,
}

impl ServiceSettings {
    /// Chunks preallocated in each publisher's data segment.
    pub const fn chunks(&self) -> usize {
        self.max_subscribers * (self.subscriber_buffer + self.subscriber_borrowed)
            + self.history
            + self.publisher_loans
    }

    /// Approximate bytes of one publisher's data segment for a chunk holding a
    /// `user_header_size` header and `payload_bytes` of payload (iceoryx2 adds
    /// its own header of about 48 bytes and alignment).
    pub const fn data_segment_bytes(&self, user_header_size: usize, payload_bytes: usize) -> usize {
        self.chunks() * (ICEORYX2_HEADER_BYTES + user_header_size + payload_bytes)
    }
}

/// Approximate size of iceoryx2's own per-sample header (node id, port id,
/// element count, offset).
pub const ICEORYX2_HEADER_BYTES: usize = 48;

/// The settings of each topic.
///
/// | topic | subs | buffer | borrowed | history | loans | chunks | memory per publisher |
/// |---|---|---|---|---|---|---|---|
/// | scan | 8 | 4 | 2 | 0 | 2 | 50 | 50 x 131 KiB = 6.6 MB (8192 samples) |
/// | frame | 4 | 2 | 2 | 0 | 1 | 17 | 17 x w x h x bpp: 35 MB for 1920x1080 GREY, 70 MB YUYV |
/// | pose | 8 | 16 | 4 | 1 | 2 | 163 | 163 x 0.25 KiB = 40 KB |
/// | layout | 8 | 2 | 2 | 1 | 2 | 35 | 35 x 30.8 KiB = 1.1 MB |
/// | alignment | 8 | 8 | 2 | 1 | 2 | 83 | 83 x 0.23 KiB = 19 KB |
/// | labels | 4 | 1 | 1 | 0 | 1 | 9 | 9 x w x h: 18.7 MB for 1920x1080 |
///
/// Frames are the only large item: the daemon keeps at most two frames while
/// it pairs them with a scan (borrowed 2) and two may wait in its queue
/// (buffer 2); a fourth subscriber slot is left for `layoutctl echo` or an
/// application. History is 0 for sensor data (a late subscriber wants the
/// next revolution, not an old one) and 1 for the daemon's outputs (a late
/// subscriber gets the current layout and status at once).
pub const fn settings(topic: Topic) -> ServiceSettings {
    match topic {
        Topic::Scan => ServiceSettings {
            max_publishers: 2,
            max_subscribers: 8,
            subscriber_buffer: 4,
            subscriber_borrowed: 2,
            history: 0,
            publisher_loans: 2,
            max_nodes: 16,
        },
        Topic::Frame => ServiceSettings {
            max_publishers: 2,
            max_subscribers: 4,
            subscriber_buffer: 2,
            subscriber_borrowed: 2,
            history: 0,
            publisher_loans: 1,
            max_nodes: 16,
        },
        Topic::Pose => ServiceSettings {
            max_publishers: 2,
            max_subscribers: 8,
            subscriber_buffer: 16,
            subscriber_borrowed: 4,
            history: 1,
            publisher_loans: 2,
            max_nodes: 16,
        },
        Topic::Layout => ServiceSettings {
            max_publishers: 2,
            max_subscribers: 8,
            subscriber_buffer: 2,
            subscriber_borrowed: 2,
            history: 1,
            publisher_loans: 2,
            max_nodes: 16,
        },
        Topic::Alignment => ServiceSettings {
            max_publishers: 2,
            max_subscribers: 8,
            subscriber_buffer: 8,
            subscriber_borrowed: 2,
            history: 1,
            publisher_loans: 2,
            max_nodes: 16,
        },
        Topic::Labels => ServiceSettings {
            max_publishers: 2,
            max_subscribers: 4,
            subscriber_buffer: 1,
            subscriber_borrowed: 1,
            history: 0,
            publisher_loans: 1,
            max_nodes: 16,
        },
    }
}

/// Settings of the control request-response service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlSettings {
    /// Clients at once (`layoutctl` invocations, applications).
    pub max_clients: usize,
    /// Servers at once (layoutd; 2 for a restart overlapping a dead one).
    pub max_servers: usize,
    /// Requests a client may have in flight.
    pub max_active_requests_per_client: usize,
    /// Responses buffered per request.
    pub max_response_buffer: usize,
    /// Processes that may open the service.
    pub max_nodes: usize,
}

/// The control service's settings.
pub const CONTROL_SETTINGS: ControlSettings = ControlSettings {
    max_clients: 8,
    max_servers: 2,
    max_active_requests_per_client: 2,
    max_response_buffer: 2,
    max_nodes: 16,
};

/// Default time a control client waits for its response.
pub const CONTROL_TIMEOUT: Duration = Duration::from_secs(2);

/// Size of a frame service's slices, fixed when the publisher is created
/// (static allocation: a larger frame fails to loan instead of reallocating).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameGeometry {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes per pixel of the published format (1 GREY, 2 YUYV, 3 RGB3).
    pub bytes_per_pixel: u32,
}

impl FrameGeometry {
    /// Bytes of one frame: `width x height x bytes_per_pixel`.
    pub const fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * self.bytes_per_pixel as usize
    }

    /// Approximate bytes of the frame publisher's data segment.
    pub const fn data_segment_bytes(&self) -> usize {
        settings(Topic::Frame)
            .data_segment_bytes(core::mem::size_of::<FrameHeader>(), self.frame_bytes())
    }
}

/// Approximate bytes of the data segment of a publisher on `topic` whose
/// slices hold `max_elements` elements (ignored for fixed-size topics).
pub const fn data_segment_bytes(topic: Topic, max_elements: usize) -> usize {
    let s = settings(topic);
    match topic {
        Topic::Scan => s.data_segment_bytes(
            core::mem::size_of::<ScanHeader>(),
            max_elements * core::mem::size_of::<LidarSample>(),
        ),
        Topic::Frame => s.data_segment_bytes(core::mem::size_of::<FrameHeader>(), max_elements),
        Topic::Labels => s.data_segment_bytes(core::mem::size_of::<LabelsHeader>(), max_elements),
        Topic::Pose => s.data_segment_bytes(0, core::mem::size_of::<AlignedPose>()),
        Topic::Layout => s.data_segment_bytes(0, core::mem::size_of::<Layout>()),
        Topic::Alignment => s.data_segment_bytes(0, core::mem::size_of::<AlignmentStatus>()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_memory_is_sized_on_purpose() {
        let g = FrameGeometry {
            width: 1920,
            height: 1080,
            bytes_per_pixel: 1,
        };
        assert_eq!(settings(Topic::Frame).chunks(), 17);
        let mb = g.data_segment_bytes() as f64 / 1e6;
        assert!((35.0..36.0).contains(&mb), "{mb} MB");
    }

    #[test]
    fn history_fits_the_buffer() {
        // iceoryx2 refuses history > buffer without safe overflow; we use safe
        // overflow, but keep the rule anyway so the settings stay meaningful.
        for t in Topic::ALL {
            let s = settings(t);
            assert!(s.history <= s.subscriber_buffer, "{t:?}");
        }
    }
}
