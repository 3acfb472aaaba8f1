//! layoutd's messages as raw bytes, for exact replay.
//!
//! A raw message is the `#[repr(C)]` header struct's bytes followed by its
//! slice payload's bytes, in the host's byte order (layoutd runs on
//! little-endian machines; the schema record says so). The structs have no
//! implicit padding and every bit pattern of their fields is a valid value
//! (integers and floats only), which is what makes the byte view sound; the
//! C and Python mirrors in `clients/` rely on the same layout. A [`Layout`]
//! is recorded whole (its fixed arrays, about 30 kB, compress to almost
//! nothing).

use layoutd_ipc::{
    AlignedPose, AlignmentStatus, FrameHeader, LabelsHeader, Layout, LidarSample, ScanHeader,
    Topic, SCHEMA_VERSION,
};
use thiserror::Error;

/// Message encoding of the raw channels.
pub const RAW_ENCODING: &str = "layoutd-repr-c";

/// Prefix of the raw channels' topics: `/layoutd/<topic>`.
pub const RAW_PREFIX: &str = "/layoutd/";

/// A raw message that does not decode.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum RawError {
    /// Shorter than its header, or than its header says.
    #[error("{topic}: {len} bytes, {what} needs {need}")]
    Short {
        /// Topic.
        topic: &'static str,
        /// Bytes present.
        len: usize,
        /// What was being read.
        what: &'static str,
        /// Bytes needed.
        need: usize,
    },
    /// Written by another schema version.
    #[error("{topic}: schema version {found}, this build reads {SCHEMA_VERSION}")]
    Schema {
        /// Topic.
        topic: &'static str,
        /// Version in the message.
        found: u32,
    },
    /// The channel's topic is not one of layoutd's raw topics.
    #[error("{0:?} is not a raw layoutd topic (/layoutd/scan, /layoutd/frame, ...)")]
    Topic(String),
}

/// Types whose bytes are their value: `#[repr(C)]`, no padding, every bit
/// pattern valid.
///
/// # Safety
/// Implement only for such types.
unsafe trait Pod: Copy + Default {}
// SAFETY: each is #[repr(C)] of integers, floats and arrays of them, without
// implicit padding (layoutd-ipc's messages.rs; checked against the C mirrors
// by tests/tests/client_layouts.rs).
unsafe impl Pod for ScanHeader {}
// SAFETY: as above.
unsafe impl Pod for LidarSample {}
// SAFETY: as above.
unsafe impl Pod for FrameHeader {}
// SAFETY: as above.
unsafe impl Pod for AlignedPose {}
// SAFETY: as above.
unsafe impl Pod for Layout {}
// SAFETY: as above.
unsafe impl Pod for AlignmentStatus {}
// SAFETY: as above.
unsafe impl Pod for LabelsHeader {}

fn bytes_of<T: Pod>(v: &T) -> &[u8] {
    // SAFETY: T is Pod (no padding, so every byte is initialised).
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

fn slice_bytes<T: Pod>(v: &[T]) -> &[u8] {
    // SAFETY: as bytes_of, over a contiguous slice.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}

fn read_pod<T: Pod>(b: &[u8]) -> T {
    debug_assert!(b.len() >= size_of::<T>());
    // SAFETY: at least size_of::<T>() bytes (checked by every caller) and any
    // bit pattern is a valid T; read_unaligned needs no alignment.
    unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) }
}

/// One layoutd message, owned.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// A LiDAR revolution.
    Scan {
        /// Header.
        header: ScanHeader,
        /// The `sample_count` valid samples.
        samples: Vec<LidarSample>,
    },
    /// A camera frame.
    Frame {
        /// Header.
        header: FrameHeader,
        /// The `payload_len` bytes of the image.
        pixels: Vec<u8>,
    },
    /// A keyframe pose.
    Pose(AlignedPose),
    /// A floor plan.
    Layout(Box<Layout>),
    /// The alignment status.
    Alignment(AlignmentStatus),
    /// Segmentation labels.
    Labels {
        /// Header.
        header: LabelsHeader,
        /// `width * height` labels.
        pixels: Vec<u8>,
    },
}

/// The raw topic name of a layoutd topic: `/layoutd/scan`, ...
pub fn raw_topic(topic: Topic) -> String {
    format!("{RAW_PREFIX}{}", topic.as_str())
}

/// The layoutd topic of a raw topic name.
pub fn parse_raw_topic(name: &str) -> Option<Topic> {
    name.strip_prefix(RAW_PREFIX).and_then(Topic::parse)
}

/// The schema record of a raw channel: name, encoding, data (a description).
pub fn raw_schema(topic: Topic) -> (String, &'static str, String) {
    let (name, text) = match topic {
        Topic::Scan => (
            "layoutd.v2.ScanHeader+LidarSample[]",
            format!(
                "ScanHeader ({} bytes) then sample_count x LidarSample ({} bytes)",
                size_of::<ScanHeader>(),
                size_of::<LidarSample>()
            ),
        ),
        Topic::Frame => (
            "layoutd.v2.FrameHeader+u8[]",
            format!(
                "FrameHeader ({} bytes) then payload_len bytes of pixels",
                size_of::<FrameHeader>()
            ),
        ),
        Topic::Pose => (
            "layoutd.v2.AlignedPose",
            format!("AlignedPose ({} bytes)", size_of::<AlignedPose>()),
        ),
        Topic::Layout => (
            "layoutd.v2.Layout",
            format!("Layout ({} bytes)", size_of::<Layout>()),
        ),
        Topic::Alignment => (
            "layoutd.v2.AlignmentStatus",
            format!("AlignmentStatus ({} bytes)", size_of::<AlignmentStatus>()),
        ),
        Topic::Labels => (
            "layoutd.v2.LabelsHeader+u8[]",
            format!(
                "LabelsHeader ({} bytes) then width x height labels",
                size_of::<LabelsHeader>()
            ),
        ),
    };
    (
        name.to_string(),
        RAW_ENCODING,
        format!(
            "layoutd schema {SCHEMA_VERSION}, #[repr(C)] little-endian as in ipc_schema/src/messages.rs: {text}"
        ),
    )
}

impl Message {
    /// Its topic.
    pub fn topic(&self) -> Topic {
        match self {
            Message::Scan { .. } => Topic::Scan,
            Message::Frame { .. } => Topic::Frame,
            Message::Pose(_) => Topic::Pose,
            Message::Layout(_) => Topic::Layout,
            Message::Alignment(_) => Topic::Alignment,
            Message::Labels { .. } => Topic::Labels,
        }
    }

    /// Its CLOCK_MONOTONIC stamp (a scan's: the middle of the revolution, its
    /// keyframe stamp, docs/design.md §4.1). 0 when the writer gave none (the
    /// status at start-up).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Message::Scan { header, .. } => header.stamp_start_ns / 2 + header.stamp_end_ns / 2,
            Message::Frame { header, .. } => header.stamp_ns,
            Message::Pose(p) => p.stamp_ns,
            Message::Layout(l) => l.stamp_ns,
            Message::Alignment(s) => s.stamp_ns,
            Message::Labels { header, .. } => header.stamp_ns,
        }
    }

    /// The monotonic-to-Unix offset the message carries (poses and status).
    pub fn mono_to_unix_ns(&self) -> Option<i64> {
        match self {
            Message::Pose(p) => Some(p.mono_to_unix_ns),
            Message::Alignment(s) => Some(s.mono_to_unix_ns),
            _ => None,
        }
    }

    /// Appends the raw bytes to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Message::Scan { header, samples } => {
                out.extend_from_slice(bytes_of(header));
                out.extend_from_slice(slice_bytes(samples));
            }
            Message::Frame { header, pixels } => {
                out.extend_from_slice(bytes_of(header));
                out.extend_from_slice(pixels);
            }
            Message::Pose(p) => out.extend_from_slice(bytes_of(p)),
            Message::Layout(l) => out.extend_from_slice(bytes_of(l.as_ref())),
            Message::Alignment(s) => out.extend_from_slice(bytes_of(s)),
            Message::Labels { header, pixels } => {
                out.extend_from_slice(bytes_of(header));
                out.extend_from_slice(pixels);
            }
        }
    }

    /// The raw bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }

    /// Decodes the raw bytes of `topic`.
    pub fn decode(topic: Topic, data: &[u8]) -> Result<Message, RawError> {
        let name = topic.as_str();
        let need = |what: &'static str, n: usize| {
            if data.len() < n {
                Err(RawError::Short {
                    topic: name,
                    len: data.len(),
                    what,
                    need: n,
                })
            } else {
                Ok(())
            }
        };
        let version = |v: u32| {
            if v == SCHEMA_VERSION {
                Ok(())
            } else {
                Err(RawError::Schema {
                    topic: name,
                    found: v,
                })
            }
        };
        Ok(match topic {
            Topic::Scan => {
                let h = size_of::<ScanHeader>();
                need("the header", h)?;
                let header: ScanHeader = read_pod(data);
                version(header.schema_version)?;
                let n = header.sample_count as usize;
                let s = size_of::<LidarSample>();
                need("sample_count samples", h + n * s)?;
                let samples = data[h..h + n * s].chunks_exact(s).map(read_pod).collect();
                Message::Scan { header, samples }
            }
            Topic::Frame => {
                let h = size_of::<FrameHeader>();
                need("the header", h)?;
                let header: FrameHeader = read_pod(data);
                version(header.schema_version)?;
                let n = usize::try_from(header.payload_len).unwrap_or(usize::MAX);
                need("payload_len bytes", h.saturating_add(n))?;
                Message::Frame {
                    header,
                    pixels: data[h..h + n].to_vec(),
                }
            }
            Topic::Pose => {
                need("an AlignedPose", size_of::<AlignedPose>())?;
                let p: AlignedPose = read_pod(data);
                version(p.schema_version)?;
                Message::Pose(p)
            }
            Topic::Layout => {
                need("a Layout", size_of::<Layout>())?;
                let l: Box<Layout> = Box::new(read_pod(data));
                version(l.schema_version)?;
                Message::Layout(l)
            }
            Topic::Alignment => {
                need("an AlignmentStatus", size_of::<AlignmentStatus>())?;
                let s: AlignmentStatus = read_pod(data);
                version(s.schema_version)?;
                Message::Alignment(s)
            }
            Topic::Labels => {
                let h = size_of::<LabelsHeader>();
                need("the header", h)?;
                let header: LabelsHeader = read_pod(data);
                version(header.schema_version)?;
                let n = header.width as usize * header.height as usize;
                need("width x height labels", h + n)?;
                Message::Labels {
                    header,
                    pixels: data[h..h + n].to_vec(),
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_round_trips_and_a_short_one_is_named() {
        let scan = Message::Scan {
            header: ScanHeader {
                schema_version: SCHEMA_VERSION,
                sequence: 9,
                stamp_start_ns: 100,
                stamp_end_ns: 300,
                sample_count: 2,
                ..Default::default()
            },
            samples: vec![
                LidarSample {
                    angle_rad: 0.5,
                    range_m: 2.25,
                    quality: 40,
                    ..Default::default()
                },
                LidarSample {
                    angle_rad: 1.5,
                    range_m: f32::from_bits(0x7fc0_0001),
                    ..Default::default()
                },
            ],
        };
        let frame = Message::Frame {
            header: FrameHeader {
                schema_version: SCHEMA_VERSION,
                width: 2,
                height: 2,
                stride: 2,
                payload_len: 4,
                ..Default::default()
            },
            pixels: vec![1, 2, 3, 4],
        };
        let mut layout = Box::<Layout>::default();
        layout.wall_count = 1;
        layout.walls[0].a = [1.0, -2.0];
        let status = AlignmentStatus {
            schema_version: SCHEMA_VERSION,
            sigma3_height: f64::NAN,
            ..Default::default()
        };
        let pose = AlignedPose {
            schema_version: SCHEMA_VERSION,
            lidar_pose: [1.0, 2.0, 3.0],
            ..Default::default()
        };
        let labels = Message::Labels {
            header: LabelsHeader {
                schema_version: SCHEMA_VERSION,
                width: 3,
                height: 1,
                ..Default::default()
            },
            pixels: vec![0, 1, 255],
        };
        for m in [
            scan.clone(),
            frame,
            Message::Pose(pose),
            Message::Layout(layout),
            Message::Alignment(status),
            labels,
        ] {
            let b = m.to_bytes();
            let back = Message::decode(m.topic(), &b).expect("decodes");
            // Bit-exact (NaNs included): compare the bytes again.
            assert_eq!(back.to_bytes(), b, "{:?}", m.topic());
        }
        assert_eq!(scan.stamp_ns(), 200);
        let b = scan.to_bytes();
        let e = Message::decode(Topic::Scan, &b[..b.len() - 1]).unwrap_err();
        assert!(e.to_string().contains("sample_count samples"), "{e}");
        assert_eq!(
            parse_raw_topic(&raw_topic(Topic::Labels)),
            Some(Topic::Labels)
        );
        assert_eq!(parse_raw_topic("/tf"), None);
    }
}
