//! Capsule formats (docs/design.md §3.3): legacy express (0x82, [`express`]), ultra
//! (0x84, [`ultra`]) and dense (0x85, [`dense`]) share the framing, the
//! checksum, the chaining of a capsule to its successor and the continuity
//! check here; each format's sample arithmetic is in its own module.

mod dense;
mod express;
mod ultra;

pub use ultra::{ultra_compensation_q16, varbitscale_decode};

use super::super::protocol::ans;
use super::{DecodeStats, Decoder, Event, Node, PacketMark, CAPSULE_QUALITY, FULL_Q6};

/// One revolution in q16 degrees.
const FULL_Q16: i64 = 360 << 16;

/// Which capsule format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CapsuleKind {
    /// Legacy express (0x82): 84 bytes, 32 samples, per-sample d-theta.
    Express,
    /// Ultra (0x84): 132 bytes, 96 samples, optical angle compensation.
    Ultra,
    /// Dense (0x85): 84 bytes, 40 samples, raw angles.
    Dense,
}

impl CapsuleKind {
    /// Bytes per capsule.
    pub const fn packet_len(self) -> usize {
        match self {
            CapsuleKind::Express | CapsuleKind::Dense => 84,
            CapsuleKind::Ultra => 132,
        }
    }
    /// Samples per capsule.
    pub const fn samples(self) -> usize {
        match self {
            CapsuleKind::Express => 32,
            CapsuleKind::Ultra => 96,
            CapsuleKind::Dense => 40,
        }
    }
    /// Answer type.
    pub const fn answer_type(self) -> u8 {
        match self {
            CapsuleKind::Express => ans::CAPSULED,
            CapsuleKind::Ultra => ans::CAPSULED_ULTRA,
            CapsuleKind::Dense => ans::DENSE_CAPSULED,
        }
    }
}

/// The capsule checksum: XOR of bytes 2.. of the capsule.
pub fn capsule_checksum(capsule: &[u8]) -> u8 {
    capsule.iter().skip(2).fold(0u8, |a, b| a ^ b)
}

/// Start angle (q6) and S flag of a capsule.
pub fn capsule_start(capsule: &[u8]) -> (u16, bool) {
    let w = u16::from_le_bytes([capsule[2], capsule[3]]);
    (w & 0x7FFF, w & 0x8000 != 0)
}

/// A validated capsule waiting for its successor.
#[derive(Debug, Clone)]
pub(super) struct Cached {
    pub(super) bytes: Vec<u8>,
    pub(super) start_q6: u16,
    /// Sample index of its first sample ([`PacketMark::first_sample`]).
    first_sample: u64,
}

/// Consecutive broken pairs after which the angular-step reference is
/// re-acquired if the recent steps agree on a new speed that is not a
/// multiple of the old step (the motor really changed speed).
const MAX_IMPLAUSIBLE_RUN: u32 = 4;
/// Consecutive broken pairs after which the reference is dropped whatever
/// the steps look like (about half a revolution of capsules).
const MAX_BROKEN_RUN: u32 = 64;

/// The tolerance on a start-angle step of `step_q6`: the quantisation of the
/// two q6 start angles it is the difference of (half a unit each, so 1 q6,
/// doubled for the SDK's truncation), plus 1/8 of the step for the motor's
/// speed regulation between two capsules. Both stay far below the half step
/// that would confuse one capsule's step with two.
fn step_tolerance_q6(step_q6: f64) -> f64 {
    2.0 + step_q6 / 8.0
}

/// Decoder for the capsule formats.
#[derive(Debug)]
pub struct CapsuleDecoder {
    kind: CapsuleKind,
    us_per_sample: f64,
    pending: Vec<u8>,
    cached: Option<Cached>,
    /// The capsule after `cached`, waiting for its own successor to confirm it.
    confirming: Option<Cached>,
    /// Bytes were skipped since the cached capsule ended.
    gap_since_cached: bool,
    /// The mode's angular step at the measured rotation speed: the expected
    /// start-angle difference (q6) of two consecutive capsules, tracked from
    /// the accepted pairs. `None` until the first consistent pair.
    step_q6: Option<f64>,
    /// The last few start-angle steps between received capsules.
    recent_deltas: std::collections::VecDeque<i64>,
    implausible_run: u32,
    /// Start angle and first sample index of the last received capsule.
    last_rx: Option<(u16, u64)>,
    /// Samples accounted for in the emitted events (nodes and gaps).
    samples_out: u64,
    epoch: u32,
    marks: Vec<PacketMark>,
    /// Dense: the previous sample was a sync candidate.
    dense_prev_candidate: bool,
    /// Dense: force a sync on the next sample (edge lost in a gap).
    dense_force_sync: bool,
    /// Raw angle (q16, mod 360) where the last emitted capsule ended.
    last_end_q16: Option<i64>,
    /// Samples were lost since the last emitted capsule.
    gap_before_emit: bool,
    stats: DecodeStats,
}

impl CapsuleDecoder {
    /// A decoder for `kind`.
    pub fn new(kind: CapsuleKind, us_per_sample: f64) -> Self {
        Self {
            kind,
            us_per_sample: if us_per_sample.is_finite() {
                us_per_sample
            } else {
                0.0
            },
            pending: Vec::with_capacity(4 * kind.packet_len()),
            cached: None,
            confirming: None,
            gap_since_cached: false,
            step_q6: None,
            recent_deltas: std::collections::VecDeque::with_capacity(8),
            implausible_run: 0,
            last_rx: None,
            samples_out: 0,
            epoch: 0,
            marks: Vec::new(),
            dense_prev_candidate: false,
            dense_force_sync: false,
            last_end_q16: None,
            gap_before_emit: false,
            stats: DecodeStats::default(),
        }
    }

    /// Drops the capsules waiting for successors (a gap): their samples are
    /// lost, never interpolated.
    fn drop_cached(&mut self, out: &mut Vec<Event>) {
        for c in [self.cached.take(), self.confirming.take()]
            .into_iter()
            .flatten()
        {
            self.gap_before_emit = true;
            self.stats.dropped_packets += 1;
            self.gap_for(&c, out);
        }
    }

    /// Accounts for the samples before `first_sample` that no event covers
    /// yet (capsules that vanished whole), so that event positions stay the
    /// device's sample indices.
    fn pad_to(&mut self, first_sample: u64, out: &mut Vec<Event>) {
        if first_sample > self.samples_out {
            let lost = first_sample - self.samples_out;
            out.push(Event::Gap {
                lost: lost.min(u32::MAX as u64) as u32,
            });
            self.samples_out = first_sample;
        }
    }

    /// A capsule's samples are lost: a gap in its place.
    fn gap_for(&mut self, c: &Cached, out: &mut Vec<Event>) {
        self.pad_to(c.first_sample, out);
        let n = self.kind.samples() as u64;
        out.push(Event::Gap { lost: n as u32 });
        self.samples_out += n;
    }

    /// The SDK's guard for dense capsules: no more than 40 samples' sweep at
    /// 100 Hz.
    fn dense_guard(&self, delta_q6: i64) -> bool {
        if self.kind == CapsuleKind::Dense && self.us_per_sample > 0.0 {
            let max_deg = 360.0 * 100.0 * 40.0 * self.us_per_sample / 1e6;
            if delta_q6 as f64 / 64.0 > max_deg {
                return false;
            }
        }
        true
    }

    /// Whether a start-angle step is exactly one capsule's angular step.
    fn continuous(delta_q6: i64, step_q6: f64) -> bool {
        Self::basic_delta(delta_q6)
            && (delta_q6 as f64 - step_q6).abs() <= step_tolerance_q6(step_q6)
    }

    /// Two steps that agree with each other (the reference before the step is
    /// known).
    fn consistent(d1: i64, d2: i64) -> bool {
        Self::basic_delta(d1) && Self::basic_delta(d2) && (d1 - d2).abs() <= d1 / 8 + 2
    }

    /// The sample index of a capsule starting at `start_q6`, counted from the
    /// last received capsule by the number of angular steps between them, and
    /// whether the count is unreliable (a new epoch).
    fn place(&mut self, start_q6: u16, restart: bool) -> (u64, bool) {
        let n = self.kind.samples() as u64;
        let Some((last_start, last_idx)) = self.last_rx else {
            return (self.samples_out, true);
        };
        if restart {
            return (last_idx + n, true);
        }
        let d = (start_q6 as i64 - last_start as i64).rem_euclid(FULL_Q6);
        let Some(step) = self.step_q6 else {
            return (last_idx + n, true);
        };
        // Up to a whole revolution of lost capsules can be counted from the
        // angles; a longer loss wraps and is left to the timestamp filter
        // (which notices that the count slipped).
        let k = (d as f64 / step).round();
        let tol = (2.0 + k * step / 16.0).min(step / 3.0);
        if k >= 1.0 && (d as f64 - k * step).abs() <= tol {
            let k = k as u64;
            if k > 1 {
                self.stats.vanished_packets += k - 1;
            }
            (last_idx + k * n, false)
        } else {
            (last_idx + n, true)
        }
    }

    /// Decides whether capsule `a` may be decoded with `b` as its successor:
    /// both steps a->b and b->new must be one capsule's angular step (so `b`
    /// is `a`'s immediate successor, and `b` is a real capsule). Keeps the
    /// step reference up to date.
    fn pair_ok(&mut self, d1: i64, d2: i64) -> bool {
        if !self.dense_guard(d1) {
            return false;
        }
        match self.step_q6 {
            Some(step) => {
                if Self::continuous(d1, step) && Self::continuous(d2, step) {
                    self.step_q6 = Some(step + (d1 as f64 - step) / 8.0);
                    return true;
                }
                // Locked onto a multiple of the true step (capsules were lost
                // while the reference was acquired): two agreeing steps well
                // below it are the truth.
                if Self::consistent(d1, d2) && (d1 as f64) < 0.75 * step {
                    self.stats.relocks += 1;
                    self.step_q6 = Some(d1 as f64);
                    return true;
                }
                false
            }
            None => {
                if Self::consistent(d1, d2) {
                    self.step_q6 = Some(d1 as f64);
                    true
                } else {
                    false
                }
            }
        }
    }

    /// After a run of broken pairs: re-acquire the reference if the recent
    /// steps agree on a speed that no count of lost capsules explains.
    fn maybe_relock(&mut self) {
        let Some(step) = self.step_q6 else { return };
        let forget = if self.implausible_run >= MAX_BROKEN_RUN {
            true
        } else if self.implausible_run >= MAX_IMPLAUSIBLE_RUN && self.recent_deltas.len() >= 4 {
            let r: Vec<i64> = self.recent_deltas.iter().rev().take(4).copied().collect();
            let agree = r.windows(2).all(|w| Self::consistent(w[0], w[1]));
            let ratio = r[0] as f64 / step;
            let multiple = ratio >= 0.75 && (ratio - ratio.round()).abs() < 0.25;
            agree && !multiple
        } else {
            false
        };
        if forget {
            self.stats.relocks += 1;
            self.step_q6 = None;
            self.implausible_run = 0;
        }
    }

    fn on_capsule(&mut self, cap: &[u8], out: &mut Vec<Event>) {
        self.stats.packets += 1;
        let (start_q6, restart) = capsule_start(cap);
        if start_q6 as i64 >= FULL_Q6 {
            self.stats.implausible += 1;
            self.drop_cached(out);
            self.gap_since_cached = true;
            return;
        }
        let (first_sample, new_epoch) = self.place(start_q6, restart);
        if let Some((last_start, _)) = self.last_rx {
            if self.recent_deltas.len() >= 8 {
                self.recent_deltas.pop_front();
            }
            self.recent_deltas
                .push_back((start_q6 as i64 - last_start as i64).rem_euclid(FULL_Q6));
        }
        self.last_rx = Some((start_q6, first_sample));
        if new_epoch {
            self.epoch = self.epoch.wrapping_add(1);
        }
        self.marks.push(PacketMark {
            first_sample,
            epoch: self.epoch,
        });
        if restart {
            self.stats.restarts += 1;
            let dropped =
                self.cached.take().is_some() as u64 + self.confirming.take().is_some() as u64;
            self.stats.dropped_packets += dropped;
            out.push(Event::Restart);
            self.last_end_q16 = None;
            self.gap_before_emit = false;
            // The motor keeps its speed across an angle-chain restart: the
            // step reference stays.
            self.implausible_run = 0;
            self.dense_prev_candidate = false;
        } else if self.gap_since_cached {
            self.drop_cached(out);
        }
        self.gap_since_cached = false;
        let new = Cached {
            bytes: cap.to_vec(),
            start_q6,
            first_sample,
        };
        let delta =
            |a: &Cached, b: &Cached| (b.start_q6 as i64 - a.start_q6 as i64).rem_euclid(FULL_Q6);
        match (self.cached.take(), self.confirming.take()) {
            (Some(a), Some(b)) => {
                // Capsule a is decoded with b's start angle only once b is
                // itself followed, without a gap, by a capsule whose angle step
                // agrees: a false sync inside garbage that passes the 8-bit
                // checksum (1 in 256) is practically never followed so.
                let (d1, d2) = (delta(&a, &b), delta(&b, &new));
                if self.pair_ok(d1, d2) {
                    self.implausible_run = 0;
                    self.pad_to(a.first_sample, out);
                    match self.kind {
                        CapsuleKind::Express => self.emit_express(&a, b.start_q6, out),
                        CapsuleKind::Ultra => self.emit_ultra(&a, &b.bytes, b.start_q6, out),
                        CapsuleKind::Dense => self.emit_dense(&a, b.start_q6, out),
                    }
                } else {
                    self.stats.implausible += 1;
                    self.stats.continuity_breaks += 1;
                    self.stats.dropped_packets += 1;
                    self.gap_before_emit = true;
                    self.gap_for(&a, out);
                    self.implausible_run += 1;
                    self.maybe_relock();
                }
                self.cached = Some(b);
                self.confirming = Some(new);
            }
            (Some(a), None) => {
                self.cached = Some(a);
                self.confirming = Some(new);
            }
            (None, _) => self.cached = Some(new),
        }
    }

    /// The format-independent bounds of a start-angle step: forward, under
    /// half a turn.
    fn basic_delta(delta_q6: i64) -> bool {
        delta_q6 > 0 && delta_q6 < FULL_Q6 / 2
    }

    /// Whether the revolution boundary (raw angle crossing 0 deg) lies
    /// between this sample and the next. The SDK tests
    /// `(raw + inc) mod 360 < inc`, which misses the crossing when the next
    /// capsule starts at exactly 0 deg (the truncated increments fall short
    /// of it); the last sample of a capsule is therefore tested against the
    /// next capsule's exact start angle.
    fn crosses(raw_q16: i64, next_raw_q16: i64) -> bool {
        raw_q16 < FULL_Q16 && next_raw_q16 >= FULL_Q16
    }

    /// Marks the first node of a capsule as a revolution start when the
    /// crossing fell into a gap before it (its sync sample was lost).
    fn gap_crossing(&mut self, cur_q16: i64) -> bool {
        let crossed = match (self.gap_before_emit, self.last_end_q16) {
            (true, Some(end)) => cur_q16 < end,
            _ => false,
        };
        self.gap_before_emit = false;
        crossed
    }

    fn emit(&mut self, n: Node, out: &mut Vec<Event>) {
        self.stats.nodes += 1;
        self.samples_out += 1;
        out.push(Event::Node(n));
    }
}

impl Decoder for CapsuleDecoder {
    fn answer_type(&self) -> u8 {
        self.kind.answer_type()
    }
    fn packet_len(&self) -> usize {
        self.kind.packet_len()
    }
    fn samples_per_packet(&self) -> usize {
        self.kind.samples()
    }

    fn push(&mut self, data: &[u8], out: &mut Vec<Event>) {
        self.stats.bytes += data.len() as u64;
        self.pending.extend_from_slice(data);
        let len = self.kind.packet_len();
        let mut pos = 0;
        while self.pending.len() - pos >= 2 {
            let b0 = self.pending[pos];
            let b1 = self.pending[pos + 1];
            if b0 >> 4 != 0xA || b1 >> 4 != 0x5 {
                self.stats.skipped_bytes += 1;
                if !self.gap_since_cached {
                    self.gap_since_cached = true;
                }
                pos += 1;
                continue;
            }
            if self.pending.len() - pos < len {
                break;
            }
            let cap = &self.pending[pos..pos + len];
            let want = (b0 & 0x0F) | ((b1 & 0x0F) << 4);
            if capsule_checksum(cap) != want {
                self.stats.checksum_failures += 1;
                self.stats.skipped_bytes += 1;
                // Search again inside the rejected bytes, from the next one.
                self.gap_since_cached = true;
                self.drop_cached(out);
                pos += 1;
                continue;
            }
            let cap = cap.to_vec();
            self.on_capsule(&cap, out);
            pos += len;
        }
        self.pending.drain(..pos);
    }

    fn stats(&self) -> DecodeStats {
        self.stats
    }

    fn reset(&mut self) {
        self.pending.clear();
        self.cached = None;
        self.confirming = None;
        self.gap_since_cached = false;
        self.step_q6 = None;
        self.recent_deltas.clear();
        self.implausible_run = 0;
        self.last_rx = None;
        self.samples_out = 0;
        self.marks.clear();
        self.epoch = self.epoch.wrapping_add(1);
        self.dense_prev_candidate = false;
        self.dense_force_sync = false;
        self.last_end_q16 = None;
        self.gap_before_emit = false;
    }

    fn take_marks(&mut self, out: &mut Vec<PacketMark>) {
        out.append(&mut self.marks);
    }
}
