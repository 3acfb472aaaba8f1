//! Standard nodes (0x81, docs/design.md §3.3): 5-byte nodes with their own check bits,
//! decoded once several consecutive nodes agree.

use super::super::protocol::ans;
use super::{DecodeStats, Decoder, Event, Node, PacketMark, FULL_Q6};

/// Consecutive plausible nodes needed before the standard decoder trusts its
/// alignment.
const STANDARD_LOCK_NODES: usize = 3;
/// Largest forward angle step between consecutive standard nodes (q6): 10 deg,
/// generous for 2-4 k samples/s at up to 15 Hz (about 1-3 deg).
const STANDARD_MAX_STEP_Q6: i64 = 10 * 64;

/// Parses a 5-byte standard node if its check bits pass (S != S-bar, C = 1,
/// angle < 360 deg).
pub fn parse_standard_node(b: &[u8]) -> Option<Node> {
    if b.len() < 5 {
        return None;
    }
    let s = b[0] & 1;
    let s_bar = (b[0] >> 1) & 1;
    if s == s_bar || b[1] & 1 != 1 {
        return None;
    }
    let angle_q6 = u16::from_le_bytes([b[1], b[2]]) >> 1;
    if angle_q6 as i64 >= FULL_Q6 {
        return None;
    }
    let dist_q2 = u16::from_le_bytes([b[3], b[4]]) as u32;
    Some(Node {
        angle_q6,
        dist_q2,
        quality: (b[0] >> 2) << 2,
        sync: s == 1,
    })
}

fn forward_step_q6(from: u16, to: u16) -> i64 {
    (to as i64 - from as i64).rem_euclid(FULL_Q6)
}

/// Decoder for standard nodes.
#[derive(Debug, Default)]
pub struct StandardDecoder {
    pending: Vec<u8>,
    locked: bool,
    last_angle: Option<u16>,
    /// Angle of the last node emitted, across lost locks.
    last_emitted: Option<u16>,
    /// Samples accounted for in the events so far (nodes and gaps).
    samples: u64,
    marks: Vec<PacketMark>,
    epoch: u32,
    stats: DecodeStats,
}

impl StandardDecoder {
    /// A fresh decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a node may follow `prev`: a small forward step, and the S bit
    /// only where the angle wraps (or within a step of 0 deg).
    fn plausible_next(prev: u16, n: &Node) -> bool {
        let step = forward_step_q6(prev, n.angle_q6);
        if step > STANDARD_MAX_STEP_Q6 {
            return false;
        }
        let wrapped = n.angle_q6 < prev || (n.angle_q6 as i64) < STANDARD_MAX_STEP_Q6;
        !n.sync || wrapped
    }
}

impl Decoder for StandardDecoder {
    fn answer_type(&self) -> u8 {
        ans::MEASUREMENT
    }
    fn packet_len(&self) -> usize {
        5
    }
    fn samples_per_packet(&self) -> usize {
        1
    }

    fn push(&mut self, data: &[u8], out: &mut Vec<Event>) {
        self.stats.bytes += data.len() as u64;
        self.pending.extend_from_slice(data);
        let mut pos = 0;
        loop {
            let avail = self.pending.len() - pos;
            if self.locked {
                if avail < 5 {
                    break;
                }
                let node = parse_standard_node(&self.pending[pos..pos + 5]);
                let ok = match (node, self.last_angle) {
                    (Some(n), Some(prev)) => Self::plausible_next(prev, &n),
                    (Some(_), None) => true,
                    (None, _) => false,
                };
                if let (true, Some(mut n)) = (ok, node) {
                    self.stats.packets += 1;
                    self.stats.nodes += 1;
                    // Standard angles rise monotonically: a wrap whose S node
                    // was lost (garbage) still starts a revolution.
                    if let Some(prev) = self.last_emitted {
                        if !n.sync && (prev as i64 - n.angle_q6 as i64) > FULL_Q6 / 2 {
                            n.sync = true;
                        }
                    }
                    self.last_angle = Some(n.angle_q6);
                    self.last_emitted = Some(n.angle_q6);
                    self.marks.push(PacketMark {
                        first_sample: self.samples,
                        epoch: self.epoch,
                    });
                    self.samples += 1;
                    out.push(Event::Node(n));
                    pos += 5;
                } else {
                    // Lost alignment: re-hunt from the next byte.
                    self.stats.implausible += 1;
                    self.locked = false;
                    self.last_angle = None;
                    // The count of lost nodes is a guess: a new epoch.
                    self.samples += 1;
                    self.epoch = self.epoch.wrapping_add(1);
                    out.push(Event::Gap { lost: 1 });
                    self.stats.skipped_bytes += 1;
                    pos += 1;
                }
            } else {
                let need = 5 * STANDARD_LOCK_NODES;
                if avail < need {
                    break;
                }
                let w = &self.pending[pos..pos + need];
                let mut prev: Option<u16> = None;
                let mut ok = true;
                for k in 0..STANDARD_LOCK_NODES {
                    match parse_standard_node(&w[5 * k..5 * k + 5]) {
                        Some(n) => {
                            if let Some(p) = prev {
                                if !Self::plausible_next(p, &n) {
                                    ok = false;
                                    break;
                                }
                            }
                            prev = Some(n.angle_q6);
                        }
                        None => {
                            ok = false;
                            break;
                        }
                    }
                }
                if ok {
                    self.locked = true;
                    self.last_angle = None;
                } else {
                    self.stats.skipped_bytes += 1;
                    pos += 1;
                }
            }
        }
        self.pending.drain(..pos);
    }

    fn stats(&self) -> DecodeStats {
        self.stats
    }

    fn reset(&mut self) {
        self.pending.clear();
        self.locked = false;
        self.last_angle = None;
        self.last_emitted = None;
        self.samples = 0;
        self.marks.clear();
        self.epoch = self.epoch.wrapping_add(1);
    }

    fn take_marks(&mut self, out: &mut Vec<PacketMark>) {
        out.append(&mut self.marks);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).unwrap())
            .collect()
    }

    #[test]
    fn standard_vectors() {
        let n = parse_standard_node(&hex("3D 01 2D A0 0F")).unwrap();
        assert!(n.sync);
        assert_eq!(n.quality, 15 << 2);
        assert_eq!(n.angle_cw_deg(), 90.0);
        assert_eq!(n.dist_mm(), 1000.0);
        let n = parse_standard_node(&hex("BE FF B3 81 BB")).unwrap();
        assert!(!n.sync);
        assert_eq!(n.quality, 47 << 2);
        assert_eq!(n.angle_cw_deg(), 359.984375);
        assert_eq!(n.dist_mm(), 12000.25);
        // S == S-bar, C == 0.
        assert!(parse_standard_node(&hex("3F 01 2D A0 0F")).is_none());
        assert!(parse_standard_node(&hex("3C 01 2D A0 0F")).is_none());
        assert!(parse_standard_node(&hex("3D 00 2D A0 0F")).is_none());
    }
}
