//! The sensor messages of a recording in stamp order.
//!
//! A recording holds the messages in the order the recorder received them;
//! with `--frames keyframes` a keyframe's frame is written when its pose
//! arrives, after later scans. Replay and the offline runner want what the
//! drivers published: scans and frames in stamp order (a scan and a frame
//! with the same stamp, as a lockstep replay publishes them, scan first).
//! [`SensorStream`] restores that order over a window of
//! [`REORDER_MESSAGES`] messages spanning at most [`REORDER_SPAN_NS`].

use crate::raw::Message;
use crate::reader::{ReadError, Recorded, RecordingReader};

/// Messages held back at most.
pub const REORDER_MESSAGES: usize = 64;
/// Stamps held back span at most this, ns.
pub const REORDER_SPAN_NS: u64 = 2_000_000_000;

struct Held {
    key: (u64, u8, u64),
    recorded: Recorded,
}

/// Scans and frames of a recording in stamp order.
pub struct SensorStream {
    reader: RecordingReader,
    held: Vec<Held>,
    index: u64,
    done: bool,
}

impl SensorStream {
    /// Over `reader`'s remaining messages.
    pub fn new(reader: RecordingReader) -> Self {
        Self {
            reader,
            held: Vec::new(),
            index: 0,
            done: false,
        }
    }

    /// The reader (its metadata, how the file ended).
    pub fn reader(&self) -> &RecordingReader {
        &self.reader
    }

    fn ready(&self) -> bool {
        match (self.held.first(), self.held.last()) {
            (Some(f), Some(l)) => {
                self.done
                    || self.held.len() > REORDER_MESSAGES
                    || l.key.0.saturating_sub(f.key.0) > REORDER_SPAN_NS
            }
            _ => false,
        }
    }

    /// The next scan or frame in stamp order.
    pub fn next_sensor(&mut self) -> Result<Option<Recorded>, ReadError> {
        while !self.ready() {
            if self.done {
                return Ok(None);
            }
            match self.reader.next_message()? {
                None => self.done = true,
                Some(r) => {
                    let kind = match r.message {
                        Message::Scan { .. } => 0,
                        Message::Frame { .. } => 1,
                        _ => continue,
                    };
                    let key = (r.message.stamp_ns(), kind, self.index);
                    self.index += 1;
                    let at = self.held.partition_point(|h| h.key <= key);
                    self.held.insert(at, Held { key, recorded: r });
                }
            }
        }
        Ok(Some(self.held.remove(0).recorded))
    }
}

impl Iterator for SensorStream {
    type Item = Result<Recorded, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_sensor().transpose()
    }
}
