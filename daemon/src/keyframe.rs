//! Scan-frame pairing.
//!
//! The LiDAR odometry decides which scans are keyframes (every 10-20 cm of
//! travel or a turn, `fusion::engine::ScanTracker`); each keyframe scan is
//! paired here with the camera frame nearest in time, within a tolerance.
//! The pairer is generic over the frame so the daemon can hold iceoryx2
//! samples in it (read in place, released as soon as they are passed over).

use std::collections::VecDeque;

/// A short history of frames (stamp, payload) to pair keyframe scans with.
#[derive(Debug)]
pub struct FramePairer<T> {
    tolerance_ns: u64,
    capacity: usize,
    frames: VecDeque<(u64, T)>,
}

impl<T> FramePairer<T> {
    /// Keeps at most `capacity` frames; pairs within `tolerance_ns`.
    pub fn new(tolerance_ns: u64, capacity: usize) -> Self {
        Self {
            tolerance_ns,
            capacity: capacity.max(1),
            frames: VecDeque::new(),
        }
    }

    /// Adds a frame, dropping the oldest beyond capacity (returned).
    pub fn push(&mut self, stamp_ns: u64, frame: T) -> Option<T> {
        self.frames.push_back((stamp_ns, frame));
        if self.frames.len() > self.capacity {
            self.frames.pop_front().map(|(_, f)| f)
        } else {
            None
        }
    }

    /// Takes the frame nearest to `stamp_ns` if within the tolerance, and
    /// drops every older frame (they can never pair with a later scan better).
    pub fn take_nearest(&mut self, stamp_ns: u64) -> Option<(u64, T)> {
        let (idx, dist) = self
            .frames
            .iter()
            .enumerate()
            .map(|(i, (s, _))| (i, s.abs_diff(stamp_ns)))
            .min_by_key(|&(_, d)| d)?;
        if dist > self.tolerance_ns {
            return None;
        }
        self.frames.drain(..idx);
        self.frames.pop_front()
    }

    /// Changes the pairing tolerance (live reload).
    pub fn set_tolerance(&mut self, tolerance_ns: u64) {
        self.tolerance_ns = tolerance_ns;
    }

    /// Stamp of the newest frame held.
    pub fn newest_stamp(&self) -> Option<u64> {
        self.frames.back().map(|(s, _)| *s)
    }

    /// Releases all but the newest `n` frames (returned oldest first).
    pub fn retain_newest(&mut self, n: usize) -> Vec<T> {
        let excess = self.frames.len().saturating_sub(n);
        self.frames.drain(..excess).map(|(_, f)| f).collect()
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_nearest_within_tolerance() {
        let mut p = FramePairer::new(20, 4);
        for s in [100u64, 133, 166, 200] {
            p.push(s, s);
        }
        assert_eq!(p.take_nearest(160), Some((166, 166)));
        assert_eq!(p.len(), 1);
        assert_eq!(p.take_nearest(400), None);
        assert_eq!(p.push(233, 233), None);
        assert_eq!(p.newest_stamp(), Some(233));
        assert_eq!(p.retain_newest(1), vec![200]);
        assert_eq!(p.len(), 1);
        p.set_tolerance(200);
        assert_eq!(p.take_nearest(400), Some((233, 233)));
        assert!(p.is_empty());
    }
}
