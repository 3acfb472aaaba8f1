//! The view: the Foxglove channels and what turns layoutd's messages into
//! messages on them (the worker side of `layoutd-viz`).
//!
//! Frames are held ([`FrameHold`]) until a keyframe's pose picks the one
//! nearest its stamp (the frame the daemon paired with the keyframe), as
//! `layoutctl record --frames keyframes` does; that frame becomes the JPEG
//! image, the camera calibration and, with the keyframe's scan (the scan
//! whose stamp is the pose's), the latest floor plan and the status'
//! handedness, the calibration check ([`crate::check`]). Log times are Unix
//! ns: the message's monotonic stamp plus the offset the daemon publishes
//! (the recorder's rule).

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::Arc;

use foxglove::{
    ChannelBuilder, Context, Encode, FoxgloveError, PartialMetadata, RawChannel, Schema,
};
use layoutd::offline::gray;
use layoutd_config::{VizConfig, VizFrames};
use layoutd_fusion::camera::Intrinsics;
use layoutd_ipc::{Handedness, LidarSample, MAX_WALLS};
use layoutd_record::foxglove::{self as fx, FoxgloveEncoder, FoxgloveOptions};
use layoutd_record::live::FrameHold;
use layoutd_record::Message;
use nalgebra::Point2;

use crate::check::{self, TOPIC_CHECK};

/// Scans kept for the calibration check until their keyframe's pose arrives.
const HELD_SCANS: usize = 16;

/// What the view sends, from `[viz]` and the daemon's intrinsics.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// Which frames are sent.
    pub frames: VizFrames,
    /// Send the calibration check.
    pub calibration_check: bool,
    /// JPEG width (None: the frames' own) and quality.
    pub image_width: Option<u32>,
    /// JPEG quality, 1-100.
    pub jpeg_quality: u8,
    /// The camera's intrinsics (`[daemon.intrinsics]`).
    pub intrinsics: Intrinsics,
}

impl ViewOptions {
    /// From the config's `[viz]` and `[daemon.intrinsics]`.
    pub fn from_config(viz: &VizConfig, intrinsics: Intrinsics) -> Self {
        Self {
            frames: viz.frames,
            calibration_check: viz.calibration_check,
            image_width: (viz.image_width > 0).then_some(viz.image_width),
            jpeg_quality: viz.jpeg_quality.clamp(1, 100) as u8,
            intrinsics,
        }
    }
}

/// What the view counted.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct ViewCounts {
    /// layoutd messages handled, by topic.
    pub received: BTreeMap<&'static str, u64>,
    /// Messages sent, by channel.
    pub sent: BTreeMap<&'static str, u64>,
    /// Messages not encoded because no client subscribed to their channel.
    pub unsubscribed: u64,
    /// Messages that could not be encoded (logged).
    pub failed: u64,
}

/// The channels and the state between messages.
pub struct View {
    channels: HashMap<&'static str, Arc<RawChannel>>,
    encoder: FoxgloveEncoder,
    options: ViewOptions,
    frames: FrameHold<Message>,
    scans: VecDeque<(u64, Vec<LidarSample>)>,
    walls: Vec<(Point2<f64>, Point2<f64>)>,
    mirrored: bool,
    offset: i64,
    counts: ViewCounts,
}

impl View {
    /// Declares every channel in `ctx` (a client sees them all on connect).
    pub fn new(ctx: &Arc<Context>, options: ViewOptions) -> Result<Self, FoxgloveError> {
        let mut channels = HashMap::new();
        for (topic, schema, encoding) in fx::channels() {
            let frame_topic = topic == fx::TOPIC_IMAGE || topic == fx::TOPIC_CALIBRATION;
            if frame_topic && options.frames == VizFrames::None {
                continue;
            }
            let ch = ChannelBuilder::new(topic)
                .message_encoding(encoding)
                .schema(Schema::new(schema.name, schema.encoding, schema.data))
                .context(ctx)
                .build_raw()?;
            channels.insert(topic, ch);
        }
        if options.calibration_check && options.frames != VizFrames::None {
            let s = foxglove::messages::CompressedImage::get_schema();
            let ch = ChannelBuilder::new(TOPIC_CHECK)
                .message_encoding("protobuf")
                .schema(s)
                .context(ctx)
                .build_raw()?;
            channels.insert(TOPIC_CHECK, ch);
        }
        let i = options.intrinsics;
        let encoder = FoxgloveEncoder::new(FoxgloveOptions {
            image_width: options.image_width,
            jpeg_quality: options.jpeg_quality,
            intrinsics: Some(fx::Intrinsics {
                fx: i.fx,
                fy: i.fy,
                cx: i.cx,
                cy: i.cy,
                skew: i.skew,
                width: i.width,
                height: i.height,
            }),
        });
        Ok(Self {
            channels,
            encoder,
            options,
            frames: FrameHold::default(),
            scans: VecDeque::new(),
            walls: Vec::new(),
            mirrored: false,
            offset: layoutd_ipc::mono_to_unix_ns(),
            counts: ViewCounts::default(),
        })
    }

    /// The topics of the declared channels.
    pub fn topics(&self) -> Vec<&'static str> {
        let mut t: Vec<_> = self.channels.keys().copied().collect();
        t.sort_unstable();
        t
    }

    /// What was counted so far.
    pub fn counts(&self) -> &ViewCounts {
        &self.counts
    }

    fn subscribed(&self, topic: &str) -> bool {
        self.channels.get(topic).is_some_and(|c| c.has_sinks())
    }

    fn send(&mut self, topic: &'static str, data: &[u8], log_time: u64) {
        if let Some(ch) = self.channels.get(topic) {
            ch.log_with_meta(data, PartialMetadata::with_log_time(log_time));
            *self.counts.sent.entry(topic).or_insert(0) += 1;
        }
    }

    fn failed(&mut self, what: &dyn std::fmt::Display) {
        self.counts.failed += 1;
        if self.counts.failed <= 3 {
            tracing::warn!("not shown: {what}");
        }
    }

    /// Encodes `msg` onto the channels (what the recorder would write for
    /// it), stamped `log_time` (Unix ns).
    fn encode_and_send(&mut self, msg: &Message, log_time: u64) {
        match self.encoder.encode(msg, log_time) {
            Ok(out) => {
                for e in out {
                    self.send(e.topic, &e.data, log_time);
                }
            }
            Err(e) => self.failed(&e),
        }
    }

    /// Handles one message from layoutd, received at `received_ns`
    /// (CLOCK_MONOTONIC).
    pub fn handle(&mut self, msg: Message, received_ns: u64) {
        *self
            .counts
            .received
            .entry(msg.topic().as_str())
            .or_insert(0) += 1;
        if let Some(o) = msg.mono_to_unix_ns() {
            self.offset = o;
        }
        let stamp = match msg.stamp_ns() {
            0 => received_ns,
            s => s,
        };
        let log_time = stamp.saturating_add_signed(self.offset);
        match &msg {
            Message::Frame { .. } => {
                if self.options.frames == VizFrames::Keyframes {
                    self.frames.push(stamp, msg);
                }
            }
            Message::Scan { samples, .. } => {
                if self.options.calibration_check {
                    self.scans.push_back((stamp, samples.clone()));
                    while self.scans.len() > HELD_SCANS {
                        self.scans.pop_front();
                    }
                }
                self.maybe_send(fx::TOPIC_POINTS, &msg, log_time);
            }
            Message::Pose(p) => {
                let p = *p;
                self.keyframe(&p);
                self.maybe_send(fx::TOPIC_TF, &msg, log_time);
            }
            Message::Layout(l) => {
                let n = (l.wall_count as usize).min(MAX_WALLS);
                self.walls = check::wall_segments(&l.walls[..n]);
                self.maybe_send(fx::TOPIC_SCENE, &msg, log_time);
            }
            Message::Alignment(s) => {
                self.mirrored = s.handedness == Handedness::Mirrored as u32;
                self.maybe_send(fx::TOPIC_STATUS, &msg, log_time);
            }
            Message::Labels { .. } => self.maybe_send(fx::TOPIC_LABELS, &msg, log_time),
        }
    }

    fn maybe_send(&mut self, topic: &'static str, msg: &Message, log_time: u64) {
        if self.subscribed(topic) {
            self.encode_and_send(msg, log_time);
        } else {
            self.counts.unsubscribed += 1;
        }
    }

    /// A keyframe's pose: its frame (image, calibration) and its
    /// calibration check.
    fn keyframe(&mut self, p: &layoutd_ipc::AlignedPose) {
        let want_image = self.subscribed(fx::TOPIC_IMAGE) || self.subscribed(fx::TOPIC_CALIBRATION);
        let want_check = self.subscribed(TOPIC_CHECK);
        if !want_image && !want_check {
            return;
        }
        let Some(frame) = self.frames.pick(p.stamp_ns).cloned() else {
            return;
        };
        let frame_stamp = frame.stamp_ns();
        let log_time = frame_stamp.saturating_add_signed(self.offset);
        if want_image {
            self.encode_and_send(&frame, log_time);
        }
        if !want_check {
            return;
        }
        let Some(scan) = self
            .scans
            .iter()
            .find(|(s, _)| *s == p.stamp_ns)
            .map(|(_, samples)| samples.clone())
        else {
            return;
        };
        let Some(g) = gray(&frame) else {
            self.failed(&format_args!(
                "calibration check of keyframe {}: the frame is not GREY or YUYV, or shorter than its header says",
                p.keyframe_id
            ));
            return;
        };
        let Some(img) = check::picture(
            &g,
            p,
            &scan,
            &self.walls,
            self.mirrored,
            &self.options.intrinsics,
        ) else {
            return; // no valid alignment yet
        };
        let out = check::jpeg(
            &img,
            self.options.image_width,
            self.options.jpeg_quality,
            log_time,
        );
        match out {
            Ok(m) => {
                let mut data = Vec::with_capacity(m.data.len() + 64);
                match m.encode(&mut data) {
                    Ok(()) => self.send(TOPIC_CHECK, &data, log_time),
                    Err(e) => self.failed(&e),
                }
            }
            Err(e) => self.failed(&e),
        }
    }
}
