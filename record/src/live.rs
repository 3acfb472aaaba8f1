//! A live session's messages as owned [`Message`]s: the subscriptions a
//! recorder (`layoutctl record`) and a live view (`layoutd-viz`) hold on
//! layoutd's services, and the frame hold that picks the frames the daemon
//! paired with its keyframes.
//!
//! A consumer sleeps in one WaitSet on every [`Subscriptions::listeners`]
//! and calls [`Subscriptions::drain`] when it wakes: each sample is copied
//! out of shared memory at once, so the publisher's buffer is freed (an
//! iceoryx2 publisher never waits for a subscriber anyway: a slow one loses
//! its oldest samples, which shows as gaps in the sequence numbers).

use std::collections::VecDeque;

use iceoryx2::port::listener::Listener;
use layoutd_ipc::transport::{
    AlignmentSubscriber, FrameSubscriber, Ipc, IpcError, IpcService, LabelsSubscriber,
    LayoutSubscriber, PoseSubscriber, ScanSubscriber,
};
use layoutd_ipc::Topic;

use crate::raw::Message;

/// Subscribers on the selected services of one root.
pub struct Subscriptions {
    scans: Option<ScanSubscriber>,
    frames: Option<FrameSubscriber>,
    poses: Option<PoseSubscriber>,
    layouts: Option<LayoutSubscriber>,
    statuses: Option<AlignmentSubscriber>,
    labels: Option<LabelsSubscriber>,
}

impl Subscriptions {
    /// Subscribes to every topic of `topics` (frames only when `frames`:
    /// they are the heaviest stream).
    pub fn open(ipc: &Ipc, topics: &[Topic], frames: bool) -> Result<Self, IpcError> {
        let want = |t: Topic| topics.contains(&t);
        Ok(Self {
            scans: want(Topic::Scan)
                .then(|| ipc.scan_subscriber())
                .transpose()?,
            frames: (want(Topic::Frame) && frames)
                .then(|| ipc.frame_subscriber())
                .transpose()?,
            poses: want(Topic::Pose)
                .then(|| ipc.pose_subscriber())
                .transpose()?,
            layouts: want(Topic::Layout)
                .then(|| ipc.layout_subscriber())
                .transpose()?,
            statuses: want(Topic::Alignment)
                .then(|| ipc.alignment_subscriber())
                .transpose()?,
            labels: want(Topic::Labels)
                .then(|| ipc.labels_subscriber())
                .transpose()?,
        })
    }

    /// The listeners to attach to a WaitSet (one per subscriber).
    pub fn listeners(&self) -> Vec<&Listener<IpcService>> {
        let mut out = Vec::new();
        if let Some(s) = &self.scans {
            out.push(s.listener());
        }
        if let Some(s) = &self.frames {
            out.push(s.listener());
        }
        if let Some(s) = &self.poses {
            out.push(s.listener());
        }
        if let Some(s) = &self.layouts {
            out.push(s.listener());
        }
        if let Some(s) = &self.statuses {
            out.push(s.listener());
        }
        if let Some(s) = &self.labels {
            out.push(s.listener());
        }
        out
    }

    /// Copies every waiting sample out of shared memory and hands it to
    /// `f`, topic by topic (scans, frames, poses, layouts, statuses,
    /// labels). Returns false as soon as `f` does (the consumer stopped).
    pub fn drain(&self, mut f: impl FnMut(Message) -> bool) -> Result<bool, IpcError> {
        if let Some(s) = &self.scans {
            s.take_announcements()?;
            while let Some(x) = s.receive()? {
                let header = *x.user_header();
                let n = (header.sample_count as usize).min(x.payload().len());
                let samples = x.payload()[..n].to_vec();
                drop(x);
                if !f(Message::Scan { header, samples }) {
                    return Ok(false);
                }
            }
        }
        if let Some(s) = &self.frames {
            s.take_announcements()?;
            while let Some(x) = s.receive()? {
                let mut header = *x.user_header();
                let n = usize::try_from(header.payload_len)
                    .unwrap_or(usize::MAX)
                    .min(x.payload().len());
                let pixels = x.payload()[..n].to_vec();
                drop(x);
                header.payload_len = n as u64;
                if !f(Message::Frame { header, pixels }) {
                    return Ok(false);
                }
            }
        }
        if let Some(s) = &self.poses {
            s.take_announcements()?;
            while let Some(x) = s.receive()? {
                let p = *x.payload();
                drop(x);
                if !f(Message::Pose(p)) {
                    return Ok(false);
                }
            }
        }
        if let Some(s) = &self.layouts {
            s.take_announcements()?;
            while let Some(x) = s.receive()? {
                let l = Box::new(*x.payload());
                drop(x);
                if !f(Message::Layout(l)) {
                    return Ok(false);
                }
            }
        }
        if let Some(s) = &self.statuses {
            s.take_announcements()?;
            while let Some(x) = s.receive()? {
                let st = *x.payload();
                drop(x);
                if !f(Message::Alignment(st)) {
                    return Ok(false);
                }
            }
        }
        if let Some(s) = &self.labels {
            s.take_announcements()?;
            while let Some(x) = s.receive()? {
                let header = *x.user_header();
                let n = (header.width as usize * header.height as usize).min(x.payload().len());
                let pixels = x.payload()[..n].to_vec();
                drop(x);
                if !f(Message::Labels { header, pixels }) {
                    return Ok(false);
                }
            }
        }
        Ok(true)
    }
}

/// Frames held until a pose picks one (`--frames keyframes`).
pub const HELD_FRAMES: usize = 8;

/// The last [`HELD_FRAMES`] frames (any item carrying one), so that a
/// keyframe's pose can pick the frame nearest its stamp: the frame the
/// daemon paired with the keyframe (it pairs the nearest within its
/// tolerance). Each frame is picked at most once.
#[derive(Debug)]
pub struct FrameHold<T> {
    held: VecDeque<(u64, T, bool)>,
}

impl<T> Default for FrameHold<T> {
    fn default() -> Self {
        Self {
            held: VecDeque::new(),
        }
    }
}

impl<T> FrameHold<T> {
    /// Holds `item`, a frame stamped `stamp_ns`, dropping the oldest beyond
    /// [`HELD_FRAMES`].
    pub fn push(&mut self, stamp_ns: u64, item: T) {
        self.held.push_back((stamp_ns, item, false));
        while self.held.len() > HELD_FRAMES {
            self.held.pop_front();
        }
    }

    /// The held frame nearest `stamp_ns` (a pose's), unless it was picked
    /// before.
    pub fn pick(&mut self, stamp_ns: u64) -> Option<&T> {
        let (_, item, picked) = self
            .held
            .iter_mut()
            .min_by_key(|(s, _, _)| s.abs_diff(stamp_ns))?;
        if *picked {
            return None;
        }
        *picked = true;
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_picks_the_nearest_frame_once() {
        let mut h = FrameHold::default();
        for s in 0..20u64 {
            h.push(s * 100, s);
        }
        // Only the last eight are held (1200..=1900).
        assert_eq!(h.pick(0), Some(&12));
        assert_eq!(h.pick(1_640), Some(&16));
        assert_eq!(h.pick(1_610), None, "16 was picked");
    }
}
