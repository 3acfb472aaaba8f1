//! Incremental measurement decoders, fed bytes in arbitrary chunks: standard
//! nodes (0x81), legacy express capsules (0x82), ultra capsules (0x84, with the
//! optical angle compensation) and dense capsules (0x85) (docs/design.md §3.3),
//! plus revolution assembly (§3.4).
//!
//! The fixed-point arithmetic follows the Slamtec SDK bit for bit so that the
//! protocol documentation's golden vectors reproduce exactly. Beyond the SDK, the decoders:
//! - keep the bytes of a capsule that fails its checksum and resume the search
//!   for the next sync *inside* them (the SDK skips the whole block, so a false
//!   sync can swallow a real capsule);
//! - never pair two capsules across a gap (skipped bytes, a failed capsule, or
//!   a start angle step that disagrees with the previous one): the earlier
//!   capsule is dropped instead of being interpolated;
//! - lock onto standard nodes only after several consecutive plausible nodes,
//!   since their framing bits alone pass a random window one time in four.
//!
//! Angles stay in the device's clockwise q6 degrees here (`angle_q6`, in
//! [0, 360*64)); [`Node::angle_ccw_rad`] gives the REP 103 angle the scan
//! messages carry.

use super::protocol::ans;

/// One revolution in q6 degrees.
pub const FULL_Q6: i64 = 360 * 64;
/// One revolution in q16 degrees.
const FULL_Q16: i64 = 360 << 16;
/// The quality the SDK synthesises for capsule formats (`0x2F << 2`).
pub const CAPSULE_QUALITY: u8 = 0x2F << 2;
/// Nodes kept per revolution at most (the SDK's cap).
pub const MAX_REVOLUTION_NODES: usize = 8192;

/// One decoded measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Node {
    /// Clockwise angle in q6 degrees (1/64 deg), in [0, 23040).
    pub angle_q6: u16,
    /// Distance in q2 millimetres (1/4 mm); 0 = no return.
    pub dist_q2: u32,
    /// Quality, 0-255 (capsule formats: 188 for a return, 0 otherwise).
    pub quality: u8,
    /// First node of a new revolution.
    pub sync: bool,
}

impl Node {
    /// Clockwise angle, degrees.
    pub fn angle_cw_deg(&self) -> f64 {
        self.angle_q6 as f64 / 64.0
    }

    /// Counter-clockwise angle seen from above (REP 103), radians in [0, 2pi):
    /// angle_ccw = (2pi - angle_cw) mod 2pi.
    pub fn angle_ccw_rad(&self) -> f32 {
        cw_q6_to_ccw_rad(self.angle_q6)
    }

    /// Range, metres (0 = no return).
    pub fn range_m(&self) -> f32 {
        (self.dist_q2 as f64 / 4000.0) as f32
    }

    /// Distance, millimetres.
    pub fn dist_mm(&self) -> f64 {
        self.dist_q2 as f64 / 4.0
    }
}

/// Converts a clockwise q6-degree angle to a counter-clockwise angle in
/// radians, in [0, 2pi) also after rounding to f32.
pub fn cw_q6_to_ccw_rad(angle_q6: u16) -> f32 {
    let q = (angle_q6 as i64).rem_euclid(FULL_Q6);
    let ccw_q6 = (FULL_Q6 - q) % FULL_Q6;
    let r = (ccw_q6 as f64 * (std::f64::consts::TAU / FULL_Q6 as f64)) as f32;
    // The largest ccw_q6 is 23039 (2pi - 0.00027 rad), far from rounding up to 2pi in f32.
    if r >= std::f32::consts::TAU {
        0.0
    } else {
        r
    }
}

/// What a decoder produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A measurement.
    Node(Node),
    /// Samples were lost here (approximate count); the revolution continues
    /// with a hole, never with invented samples.
    Gap {
        /// Estimated samples lost.
        lost: u32,
    },
    /// The device restarted its angle chain (capsule S bit): throw the partial
    /// revolution away.
    Restart,
}

/// Counters a decoder keeps (exposed for diagnostics and in scan headers).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Bytes fed.
    pub bytes: u64,
    /// Bytes skipped while (re)synchronising.
    pub skipped_bytes: u64,
    /// Packets whose framing matched but whose checksum failed.
    pub checksum_failures: u64,
    /// Valid packets.
    pub packets: u64,
    /// Valid packets dropped because their neighbour was lost or implausible.
    pub dropped_packets: u64,
    /// Packets rejected as implausible (angle step, out-of-range angle).
    pub implausible: u64,
    /// Restart (S) flags seen.
    pub restarts: u64,
    /// Nodes emitted.
    pub nodes: u64,
}

/// An incremental decoder for one measurement format.
pub trait Decoder: Send {
    /// The answer type this decoder handles (`ans::*`).
    fn answer_type(&self) -> u8;
    /// Bytes per packet.
    fn packet_len(&self) -> usize;
    /// Samples per packet.
    fn samples_per_packet(&self) -> usize;
    /// Feeds bytes (any chunking) and appends the resulting events.
    fn push(&mut self, data: &[u8], out: &mut Vec<Event>);
    /// Counters so far.
    fn stats(&self) -> DecodeStats;
    /// Forgets all state (after a new scan command); keeps the counters.
    fn reset(&mut self);
}

/// The decoder for a descriptor's answer type, or `None` if unsupported.
/// `us_per_sample` feeds the dense format's discontinuity guard (0 disables it).
pub fn decoder_for(answer_type: u8, us_per_sample: f64) -> Option<Box<dyn Decoder>> {
    match answer_type {
        ans::MEASUREMENT => Some(Box::new(StandardDecoder::new())),
        ans::CAPSULED => Some(Box::new(CapsuleDecoder::new(
            CapsuleKind::Express,
            us_per_sample,
        ))),
        ans::CAPSULED_ULTRA => Some(Box::new(CapsuleDecoder::new(
            CapsuleKind::Ultra,
            us_per_sample,
        ))),
        ans::DENSE_CAPSULED => Some(Box::new(CapsuleDecoder::new(
            CapsuleKind::Dense,
            us_per_sample,
        ))),
        _ => None,
    }
}

fn wrap_q6(a: i64) -> u16 {
    a.rem_euclid(FULL_Q6) as u16
}

// ---------------------------------------------------------------------------
// Standard nodes (0x81)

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

/// Encodes a standard node (emulator). `quality6` is the 6-bit quality.
pub fn encode_standard_node(angle_q6: u16, dist_q2: u16, quality6: u8, sync: bool) -> [u8; 5] {
    let s = sync as u8;
    let b0 = ((quality6 & 0x3F) << 2) | ((1 - s) << 1) | s;
    let a = ((angle_q6 & 0x7FFF) << 1) | 1;
    let a = a.to_le_bytes();
    let d = dist_q2.to_le_bytes();
    [b0, a[0], a[1], d[0], d[1]]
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
                    out.push(Event::Node(n));
                    pos += 5;
                } else {
                    // Lost alignment: re-hunt from the next byte.
                    self.stats.implausible += 1;
                    self.locked = false;
                    self.last_angle = None;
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
    }
}

// ---------------------------------------------------------------------------
// Capsules (0x82, 0x84, 0x85)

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

/// Writes the sync nibbles and checksum into bytes 0-1 of a capsule whose
/// bytes 2.. are filled in (emulator).
pub fn seal_capsule(capsule: &mut [u8]) {
    let cs = capsule_checksum(capsule);
    capsule[0] = 0xA0 | (cs & 0x0F);
    capsule[1] = 0x50 | (cs >> 4);
}

/// Start angle (q6) and S flag of a capsule.
pub fn capsule_start(capsule: &[u8]) -> (u16, bool) {
    let w = u16::from_le_bytes([capsule[2], capsule[3]]);
    (w & 0x7FFF, w & 0x8000 != 0)
}

/// Decodes a 12-bit variable-bit-scale major into (mm, scale level) (docs/design.md §3.3).
pub fn varbitscale_decode(s: u32) -> (u32, u32) {
    const TABLE: [(u32, u32, u32); 5] = [
        (3328, 16384, 4),
        (1792, 4096, 3),
        (1280, 2048, 2),
        (512, 512, 1),
        (0, 0, 0),
    ];
    for (thr, base, lvl) in TABLE {
        if s >= thr {
            return (base + ((s - thr) << lvl), lvl);
        }
    }
    (s, 0)
}

/// Encodes a distance (mm) to the nearest 12-bit major code and its level
/// (emulator). Distances beyond 28656 mm saturate.
pub fn varbitscale_encode(mm: u32) -> (u32, u32) {
    const TABLE: [(u32, u32, u32); 5] = [
        (3328, 16384, 4),
        (1792, 4096, 3),
        (1280, 2048, 2),
        (512, 512, 1),
        (0, 0, 0),
    ];
    for (thr, base, lvl) in TABLE {
        if mm >= base {
            let step = 1u32 << lvl;
            let code = thr + (mm - base + step / 2) / step;
            let max = if thr == 3328 {
                4095
            } else {
                next_threshold(thr) - 1
            };
            return (code.min(max), lvl);
        }
    }
    (mm, 0)
}

fn next_threshold(thr: u32) -> u32 {
    match thr {
        0 => 512,
        512 => 1280,
        1280 => 1792,
        1792 => 3328,
        _ => 4096,
    }
}

/// The SDK's optical angle compensation for ultra capsules, in q16 degrees,
/// for a distance in mm (docs/design.md §3.3, comp(d)).
pub fn ultra_compensation_q16(dist_mm: u32) -> i64 {
    let d_q2 = dist_mm as i64 * 4;
    let c: i64 = if d_q2 < 200 {
        8578
    } else {
        let k2 = 98361 / d_q2;
        9150 - 64 * k2 - (k2 * k2 * k2) / 98304
    };
    // The SDK's own (truncated) pi, kept for bit-exact angles.
    #[allow(clippy::approx_constant)]
    const SDK_PI: f64 = 3.14159265;
    (c as f64 * 180.0 / SDK_PI) as i64
}

/// Sign-extends a 10-bit field.
fn sext10(v: u32) -> i32 {
    ((v << 22) as i32) >> 22
}

/// A validated capsule waiting for its successor.
#[derive(Debug, Clone)]
struct Cached {
    bytes: Vec<u8>,
    start_q6: u16,
}

/// Consecutive implausible capsule pairs after which the angle-step
/// reference is dropped (the motor may really have changed speed).
const MAX_IMPLAUSIBLE_RUN: u32 = 4;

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
    /// Start-angle step (q6) of the last accepted pair.
    last_delta_q6: Option<i64>,
    implausible_run: u32,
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
            last_delta_q6: None,
            implausible_run: 0,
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
            let _ = c;
            self.gap_before_emit = true;
            self.stats.dropped_packets += 1;
            out.push(Event::Gap {
                lost: self.kind.samples() as u32,
            });
        }
    }

    /// Whether a start-angle step is believable given the previous one.
    fn plausible_delta(&self, delta_q6: i64) -> bool {
        if !Self::basic_delta(delta_q6) {
            return false;
        }
        if self.kind == CapsuleKind::Dense && self.us_per_sample > 0.0 {
            // The SDK's guard: no more than 40 samples' sweep at 100 Hz.
            let max_deg = 360.0 * 100.0 * 40.0 * self.us_per_sample / 1e6;
            if delta_q6 as f64 / 64.0 > max_deg {
                return false;
            }
        }
        match self.last_delta_q6 {
            Some(ld) => (delta_q6 - ld).abs() <= ld / 8 + 2,
            None => true,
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
        if restart {
            self.stats.restarts += 1;
            let dropped =
                self.cached.take().is_some() as u64 + self.confirming.take().is_some() as u64;
            self.stats.dropped_packets += dropped;
            out.push(Event::Restart);
            self.last_end_q16 = None;
            self.gap_before_emit = false;
            self.last_delta_q6 = None;
            self.implausible_run = 0;
            self.dense_prev_candidate = false;
        } else if self.gap_since_cached {
            self.drop_cached(out);
        }
        self.gap_since_cached = false;
        let new = Cached {
            bytes: cap.to_vec(),
            start_q6,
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
                let consistent = (d1 - d2).abs() <= d1 / 8 + 2;
                if self.plausible_delta(d1) && consistent && Self::basic_delta(d2) {
                    self.last_delta_q6 = Some(d1);
                    self.implausible_run = 0;
                    match self.kind {
                        CapsuleKind::Express => self.emit_express(&a, b.start_q6, out),
                        CapsuleKind::Ultra => self.emit_ultra(&a, &b.bytes, b.start_q6, out),
                        CapsuleKind::Dense => self.emit_dense(&a, b.start_q6, out),
                    }
                } else {
                    self.stats.implausible += 1;
                    self.stats.dropped_packets += 1;
                    self.gap_before_emit = true;
                    out.push(Event::Gap {
                        lost: self.kind.samples() as u32,
                    });
                    self.implausible_run += 1;
                    if self.implausible_run >= MAX_IMPLAUSIBLE_RUN {
                        self.last_delta_q6 = None;
                        self.implausible_run = 0;
                    }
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

    fn emit_express(&mut self, cur: &Cached, next_q6: u16, out: &mut Vec<Event>) {
        let cur_q8 = (cur.start_q6 as i64) << 2;
        let next_q8 = (next_q6 as i64) << 2;
        let delta_q8 = (next_q8 - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = delta_q8 << 3;
        let mut raw_q16 = cur_q8 << 8;
        let end_q16 = (cur_q8 + delta_q8) << 8;
        let mut gap_sync = self.gap_crossing(raw_q16);
        let b = &cur.bytes;
        let mut k = 0;
        for cabin in 0..16 {
            let o = 4 + cabin * 5;
            let w1 = u16::from_le_bytes([b[o], b[o + 1]]) as u32;
            let w2 = u16::from_le_bytes([b[o + 2], b[o + 3]]) as u32;
            let nib = b[o + 4] as u32;
            let samples = [
                (w1 & 0xFFFC, ((w1 & 3) << 4) | (nib & 0x0F)),
                (w2 & 0xFFFC, ((w2 & 3) << 4) | (nib >> 4)),
            ];
            for (dist_q2, dtheta_q3) in samples {
                let next = if k == 31 { end_q16 } else { raw_q16 + inc_q16 };
                let sync = Self::crosses(raw_q16, next) || std::mem::take(&mut gap_sync);
                k += 1;
                let angle_q6 = (raw_q16 - ((dtheta_q3 as i64) << 13)) >> 10;
                raw_q16 += inc_q16;
                self.emit(
                    Node {
                        angle_q6: wrap_q6(angle_q6),
                        dist_q2,
                        quality: if dist_q2 != 0 { CAPSULE_QUALITY } else { 0 },
                        sync,
                    },
                    out,
                );
            }
        }
        self.last_end_q16 = Some(end_q16.rem_euclid(FULL_Q16));
    }

    fn emit_ultra(&mut self, cur: &Cached, next: &[u8], next_q6: u16, out: &mut Vec<Event>) {
        let cur_q8 = (cur.start_q6 as i64) << 2;
        let next_q8 = (next_q6 as i64) << 2;
        let delta_q8 = (next_q8 - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = (delta_q8 << 3) / 3;
        let mut raw_q16 = cur_q8 << 8;
        let end_q16 = (cur_q8 + delta_q8) << 8;
        let mut gap_sync = self.gap_crossing(raw_q16);
        let mut k = 0;
        let b = &cur.bytes;
        let cabin = |bytes: &[u8], j: usize| -> u32 {
            let o = 4 + 4 * j;
            u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]])
        };
        for j in 0..32 {
            let c = cabin(b, j);
            let next_major = if j == 31 {
                cabin(next, 0)
            } else {
                cabin(b, j + 1)
            } & 0xFFF;
            let (mj, lj) = varbitscale_decode(c & 0xFFF);
            let (mn, ln) = varbitscale_decode(next_major);
            let (base1, lvl1) = if mj == 0 && mn != 0 {
                (mn, ln)
            } else {
                (mj, lj)
            };
            let (base2, lvl2) = (mn, ln);
            let p1 = sext10((c >> 12) & 0x3FF);
            let p2 = sext10((c >> 22) & 0x3FF);
            let predict = |p: i32, base: u32, lvl: u32| -> u32 {
                if p == 511 || p == -512 {
                    return 0;
                }
                let v = (p as i64) * (1i64 << lvl) + base as i64;
                // A negative prediction is not a distance: treat it as no return.
                if v < 0 {
                    0
                } else {
                    v as u32
                }
            };
            let dists = [mj, predict(p1, base1, lvl1), predict(p2, base2, lvl2)];
            for d in dists {
                let next = if k == 95 { end_q16 } else { raw_q16 + inc_q16 };
                let sync = Self::crosses(raw_q16, next) || std::mem::take(&mut gap_sync);
                k += 1;
                let angle_q6 = (raw_q16 - ultra_compensation_q16(d)) >> 10;
                raw_q16 += inc_q16;
                let dist_q2 = d << 2;
                self.emit(
                    Node {
                        angle_q6: wrap_q6(angle_q6),
                        dist_q2,
                        quality: if dist_q2 != 0 { CAPSULE_QUALITY } else { 0 },
                        sync,
                    },
                    out,
                );
            }
        }
        self.last_end_q16 = Some(end_q16.rem_euclid(FULL_Q16));
    }

    fn emit_dense(&mut self, cur: &Cached, next_q6: u16, out: &mut Vec<Event>) {
        let cur_q8 = (cur.start_q6 as i64) << 2;
        let next_q8 = (next_q6 as i64) << 2;
        let delta_q8 = (next_q8 - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = (delta_q8 << 8) / 40;
        let mut raw_q16 = cur_q8 << 8;
        let end_q16 = (cur_q8 + delta_q8) << 8;
        if self.gap_crossing(raw_q16) {
            // The rising edge fell into the gap: the first sample starts the revolution.
            self.dense_prev_candidate = false;
            self.dense_force_sync = true;
        }
        let b = &cur.bytes;
        for k in 0..40 {
            let o = 4 + 2 * k;
            let d = u16::from_le_bytes([b[o], b[o + 1]]) as u32;
            let candidate = (raw_q16 + inc_q16).rem_euclid(FULL_Q16) < 2 * inc_q16;
            let sync = (candidate && !self.dense_prev_candidate)
                || std::mem::take(&mut self.dense_force_sync);
            self.dense_prev_candidate = candidate;
            let angle_q6 = raw_q16 >> 10;
            raw_q16 += inc_q16;
            let dist_q2 = d << 2;
            self.emit(
                Node {
                    angle_q6: wrap_q6(angle_q6),
                    dist_q2,
                    quality: if dist_q2 != 0 { CAPSULE_QUALITY } else { 0 },
                    sync,
                },
                out,
            );
        }
        self.last_end_q16 = Some(end_q16.rem_euclid(FULL_Q16));
    }

    fn emit(&mut self, n: Node, out: &mut Vec<Event>) {
        self.stats.nodes += 1;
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
        self.last_delta_q6 = None;
        self.implausible_run = 0;
        self.dense_prev_candidate = false;
        self.dense_force_sync = false;
        self.last_end_q16 = None;
        self.gap_before_emit = false;
    }
}

// ---------------------------------------------------------------------------
// Revolution assembly

/// One node with its sample index inside the revolution (lost samples count,
/// so `index * us_per_sample` is the sample's time offset).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexedNode {
    /// The node.
    pub node: Node,
    /// Index from the revolution's first sample, gaps included.
    pub index: u32,
}

/// A complete revolution.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Revolution {
    /// Nodes in arrival order (not sorted: compensated angles straddle the
    /// boundary).
    pub nodes: Vec<IndexedNode>,
    /// Samples lost inside the revolution.
    pub lost_samples: u32,
}

impl Revolution {
    /// Sample slots the revolution spans (received + lost).
    pub fn span(&self) -> u32 {
        self.nodes.last().map(|n| n.index + 1).unwrap_or(0)
    }
}

/// Splits the event stream into revolutions on sync nodes. Nodes before the
/// first sync are dropped (no partial first revolution), a restart throws the
/// partial revolution away, and at most [`MAX_REVOLUTION_NODES`] nodes are kept.
#[derive(Debug, Default)]
pub struct RevolutionAssembler {
    current: Revolution,
    next_index: u32,
    started: bool,
    discarded_nodes: u64,
}

impl RevolutionAssembler {
    /// A fresh assembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// Nodes thrown away (before the first sync, after restarts, over the cap).
    pub fn discarded_nodes(&self) -> u64 {
        self.discarded_nodes
    }

    /// Forgets the partial revolution.
    pub fn reset(&mut self) {
        self.discarded_nodes += self.current.nodes.len() as u64;
        self.current = Revolution::default();
        self.next_index = 0;
        self.started = false;
    }

    /// Consumes one event; returns a revolution when one completes.
    pub fn push(&mut self, ev: &Event) -> Option<Revolution> {
        match *ev {
            Event::Node(n) => {
                let mut done = None;
                if n.sync {
                    if self.started && !self.current.nodes.is_empty() {
                        done = Some(std::mem::take(&mut self.current));
                    }
                    self.started = true;
                    self.next_index = 0;
                }
                if !self.started {
                    self.discarded_nodes += 1;
                    return done;
                }
                if self.current.nodes.len() >= MAX_REVOLUTION_NODES {
                    self.discarded_nodes += 1;
                } else {
                    self.current.nodes.push(IndexedNode {
                        node: n,
                        index: self.next_index,
                    });
                }
                self.next_index = self.next_index.saturating_add(1);
                done
            }
            Event::Gap { lost } => {
                if self.started {
                    self.current.lost_samples = self.current.lost_samples.saturating_add(lost);
                    self.next_index = self.next_index.saturating_add(lost);
                }
                None
            }
            Event::Restart => {
                self.reset();
                None
            }
        }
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

    fn nodes(evs: &[Event]) -> Vec<Node> {
        evs.iter()
            .filter_map(|e| match e {
                Event::Node(n) => Some(*n),
                _ => None,
            })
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
        assert_eq!(
            encode_standard_node(5760, 4000, 15, true).to_vec(),
            hex("3D 01 2D A0 0F")
        );
    }

    #[test]
    fn ccw_conversion() {
        assert_eq!(cw_q6_to_ccw_rad(0), 0.0);
        let a = cw_q6_to_ccw_rad(90 * 64);
        assert!((a - 3.0 * std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        let a = cw_q6_to_ccw_rad(1);
        assert!(a < std::f32::consts::TAU && a > std::f32::consts::TAU - 0.001);
    }

    fn standard_stream(n: usize, garbage_every: usize) -> Vec<u8> {
        let mut s = Vec::new();
        for i in 0..n {
            let a = ((i * 320) % 23040) as u16;
            s.extend(encode_standard_node(a, 4000 + i as u16, 10, a < 320));
            if garbage_every > 0 && i % garbage_every == garbage_every - 1 {
                s.extend_from_slice(&[0x13, 0x37, 0x01][..1 + i % 3]);
            }
        }
        s
    }

    #[test]
    fn standard_resync_and_chunking() {
        let s = standard_stream(300, 0);
        let mut d = StandardDecoder::new();
        let mut out = Vec::new();
        d.push(&s, &mut out);
        // 300 nodes; the last two wait for the lock window only at stream start.
        assert_eq!(nodes(&out).len(), 300);
        let g = standard_stream(300, 20);
        let mut whole = Vec::new();
        StandardDecoder::new().push(&g, &mut whole);
        let got = nodes(&whole);
        assert!(got.len() >= 300 - 15 * 3, "{}", got.len());
        for n in &got {
            assert_eq!(n.angle_q6 % 320, 0);
        }
        for chunk in [1, 3, 7, 64] {
            let mut out = Vec::new();
            let mut d = StandardDecoder::new();
            for c in g.chunks(chunk) {
                d.push(c, &mut out);
            }
            assert_eq!(out, whole);
        }
    }

    /// The protocol documentation's legacy capsule pair (docs/design.md §3.3).
    #[test]
    fn express_vector() {
        let mut a = hex("AF 54 00 99 48 13 40 1F 08");
        for _ in 0..15 {
            a.extend(hex("D3 07 01 00 0F"));
        }
        assert_eq!(a.len(), 84);
        assert_eq!(capsule_checksum(&a), 0x4F);
        let mut b = hex("A9 55 40 19");
        b.extend([0u8; 80]);
        // A third capsule confirms B (decoding A needs B's start angle, and
        // B is trusted once C follows it with the same angle step).
        let mut c = vec![0u8; 84];
        c[2..4].copy_from_slice(&(102u16 * 64).to_le_bytes());
        seal_capsule(&mut c);
        let mut d = CapsuleDecoder::new(CapsuleKind::Express, 0.0);
        let mut out = Vec::new();
        d.push(&a, &mut out);
        assert_eq!(out, vec![Event::Restart]);
        out.clear();
        d.push(&b, &mut out);
        assert!(out.is_empty());
        d.push(&c, &mut out);
        let n = nodes(&out);
        assert_eq!(n.len(), 32);
        assert_eq!((n[0].dist_mm(), n[0].angle_cw_deg()), (1234.0, 99.0));
        assert_eq!((n[1].dist_mm(), n[1].angle_cw_deg()), (2000.0, 100.03125));
        assert_eq!((n[2].dist_mm(), n[2].angle_cw_deg()), (500.0, 92.1875));
        assert_eq!((n[3].dist_mm(), n[3].angle_cw_deg()), (0.0, 98.09375));
        assert_eq!(n[3].quality, 0);
        assert_eq!(n[0].quality, CAPSULE_QUALITY);
        // dtheta is unsigned (SDK rule): 63 subtracts 7.875 deg.
        assert_eq!(n[2].angle_cw_deg(), 100.0 + 2.0 / 32.0 - 63.0 / 8.0);
        // Checksum reject.
        let mut bad = a.clone();
        bad[40] ^= 0x10;
        let mut d = CapsuleDecoder::new(CapsuleKind::Express, 0.0);
        let mut out = Vec::new();
        d.push(&bad, &mut out);
        assert!(out.is_empty());
        assert_eq!(d.stats().checksum_failures, 1);
    }

    fn ultra_a() -> Vec<u8> {
        let mut a = hex("A6 53 80 59 E8 53 40 FF");
        for _ in 0..31 {
            a.extend(hex("E8 03 00 00"));
        }
        a
    }

    fn ultra_b() -> Vec<u8> {
        let mut b = hex("A4 53 00 01 58 F2 1F 80");
        b.extend([0u8; 124]);
        b
    }

    #[test]
    fn varbitscale_table() {
        let t = [
            (0, 0, 0),
            (511, 511, 0),
            (512, 512, 1),
            (1279, 2046, 1),
            (1280, 2048, 2),
            (1791, 4092, 2),
            (1792, 4096, 3),
            (3327, 16376, 3),
            (3328, 16384, 4),
            (4095, 28656, 4),
        ];
        for (s, mm, l) in t {
            assert_eq!(varbitscale_decode(s), (mm, l), "s={s}");
            assert_eq!(varbitscale_encode(mm), (s, l), "mm={mm}");
        }
        assert_eq!(sext10(0x1FF), 511);
        assert_eq!(sext10(0x200), -512);
        assert_eq!(sext10(0x3FD), -3);
    }

    /// The protocol documentation's ultra capsule pair (docs/design.md §3.3).
    #[test]
    fn ultra_vector() {
        let a = ultra_a();
        let b = ultra_b();
        assert_eq!(a.len(), 132);
        assert_eq!(capsule_checksum(&a), 0x36);
        assert_eq!(capsule_checksum(&b), 0x34);
        let c = ultra_capsule(10 * 64, false, 0);
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        d.push(&a, &mut out);
        d.push(&b, &mut out);
        d.push(&c, &mut out);
        let n = nodes(&out);
        assert_eq!(n.len(), 96);
        assert_eq!((n[0].dist_mm(), n[0].angle_cw_deg()), (1488.0, 350.890625));
        assert_eq!((n[1].dist_mm(), n[1].angle_cw_deg()), (1498.0, 350.953125));
        assert_eq!((n[2].dist_mm(), n[2].angle_cw_deg()), (1482.0, 351.015625));
        assert_eq!((n[3].dist_mm(), n[3].angle_cw_deg()), (1488.0, 351.078125));
        assert_eq!(
            (n[30].dist_mm(), n[30].angle_cw_deg()),
            (1488.0, 352.765625)
        );
        assert_eq!(
            (n[31].dist_mm(), n[31].angle_cw_deg()),
            (1488.0, 352.828125)
        );
        assert_eq!(
            (n[32].dist_mm(), n[32].angle_cw_deg()),
            (1488.0, 352.890625)
        );
        assert_eq!(n[94].angle_cw_deg(), 356.765625);
        assert_eq!((n[95].dist_mm(), n[95].angle_cw_deg()), (688.0, 357.890625));
        let syncs: Vec<usize> = (0..96).filter(|&i| n[i].sync).collect();
        assert_eq!(syncs, vec![31]);
        // A flipped bit fails the checksum: 0x37 against 0x36.
        let mut bad = a.clone();
        bad[50] ^= 0x01;
        assert_eq!(capsule_checksum(&bad), 0x37);
    }

    #[test]
    fn ultra_compensation_table() {
        let deg = |mm| ultra_compensation_q16(mm) as f64 / 65536.0;
        assert!((deg(0) - 7.5).abs() < 0.01);
        assert!((deg(200) - 1.16).abs() < 0.01);
        assert!((deg(500) - 5.26).abs() < 0.01);
        assert!((deg(1000) - 6.66).abs() < 0.01);
        assert!((deg(2000) - 7.33).abs() < 0.01);
        assert!((deg(5000) - 7.78).abs() < 0.01);
        assert!((deg(10000) - 7.89).abs() < 0.01);
        assert!((deg(25000) - 8.00).abs() < 0.01);
    }

    #[test]
    fn every_single_bit_flip_is_rejected() {
        let a = ultra_a();
        for byte in 2..132 {
            for bit in 0..8 {
                let mut bad = a.clone();
                bad[byte] ^= 1 << bit;
                assert_ne!(capsule_checksum(&bad), 0x36, "byte {byte} bit {bit}");
            }
        }
    }

    fn seal(mut c: Vec<u8>) -> Vec<u8> {
        seal_capsule(&mut c);
        c
    }

    fn ultra_capsule(start_q6: u16, restart: bool, major: u32) -> Vec<u8> {
        let mut c = vec![0u8; 132];
        let w = start_q6 | if restart { 0x8000 } else { 0 };
        c[2..4].copy_from_slice(&w.to_le_bytes());
        for j in 0..32 {
            c[4 + 4 * j..8 + 4 * j].copy_from_slice(&major.to_le_bytes());
        }
        seal(c)
    }

    #[test]
    fn capsule_gap_is_not_interpolated() {
        // Capsules 0..10, 1382 q6 apart; capsule 5 corrupted.
        let mut s = Vec::new();
        for i in 0..10u16 {
            let mut c = ultra_capsule((i * 1382) % 23040, i == 0, 1000);
            if i == 5 {
                c[77] ^= 0x20;
            }
            s.extend(c);
        }
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        d.push(&s, &mut out);
        // Decoded: 0, 1, 2 (each confirmed by the two after it), 6, 7. Lost:
        // 5 (corrupt), 4 (needs 5's start angle), 3 (4 is unconfirmed), and
        // 8, 9 wait for successors.
        assert_eq!(nodes(&out).len(), 96 * 5);
        assert_eq!(d.stats().checksum_failures, 1);
        assert!(out.contains(&Event::Gap { lost: 96 }));
        // A capsule that vanished whole (no bytes skipped) doubles the angle
        // step: caught by the plausibility check.
        let mut s = Vec::new();
        for i in 0..10u16 {
            if i != 5 {
                s.extend(ultra_capsule((i * 1382) % 23040, i == 0, 1000));
            }
        }
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        d.push(&s, &mut out);
        assert_eq!(nodes(&out).len(), 96 * 5);
        assert_eq!(d.stats().implausible, 2);
    }

    #[test]
    fn capsule_resync_inside_rejected_bytes() {
        // A false sync right before a real capsule: the real one must be found.
        let mut s = vec![0xA3, 0x5C, 0x11];
        for i in 0..4u16 {
            s.extend(ultra_capsule(i * 1382, i == 0, 700));
        }
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        d.push(&s, &mut out);
        assert_eq!(nodes(&out).len(), 96 * 2);
        assert!(d.stats().checksum_failures >= 1);
    }

    #[test]
    fn restart_flag_resets_chain() {
        let mut s = Vec::new();
        for i in 0..6u16 {
            s.extend(ultra_capsule(i * 1382, i == 0 || i == 3, 700));
        }
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        d.push(&s, &mut out);
        // 0 decoded, 1 and 2 dropped at the restart, 3 decoded, 4 and 5 wait.
        assert_eq!(nodes(&out).len(), 96 * 2);
        assert_eq!(out.iter().filter(|e| **e == Event::Restart).count(), 2);
    }

    /// Start angles that land exactly on 0 deg must still give one sync per
    /// revolution (the SDK's test misses them), and a revolution boundary
    /// lost in a gap still starts a revolution.
    #[test]
    fn one_sync_per_revolution_even_at_exact_zero() {
        let starts: Vec<u16> = (0..=101u64)
            .map(|p| ((p * 13824 + 5) / 10 % 23040) as u16)
            .collect();
        assert!(starts.contains(&0));
        let mut s = Vec::new();
        for (i, &a) in starts.iter().enumerate() {
            s.extend(ultra_capsule(a, i == 0, 900));
        }
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        d.push(&s, &mut out);
        let n = nodes(&out);
        // 100 capsules decoded = 9600 samples = 6 revolutions of 1600.
        assert_eq!(n.len(), 9600);
        let syncs: Vec<usize> = (0..n.len()).filter(|&i| n[i].sync).collect();
        assert_eq!(syncs, vec![1599, 3199, 4799, 6399, 7999, 9599]);
        // Lose the capsules around the third boundary (47..=50).
        let mut s = Vec::new();
        for (i, &a) in starts.iter().enumerate() {
            let mut c = ultra_capsule(a, i == 0, 900);
            if (48..=50).contains(&i) {
                c[20] ^= 1;
            }
            s.extend(c);
        }
        let mut out = Vec::new();
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        d.push(&s, &mut out);
        let mut asm = RevolutionAssembler::new();
        let revs: Vec<Revolution> = out.iter().filter_map(|e| asm.push(e)).collect();
        assert_eq!(revs.len(), 5, "the boundary in the gap still splits");
        assert!(
            revs.iter().all(|r| r.span() <= 1601),
            "{:?}",
            revs.iter().map(|r| r.span()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn express_wraparound() {
        let mk = |start_q6: u16, restart: bool| {
            let mut c = vec![0u8; 84];
            let w = start_q6 | if restart { 0x8000 } else { 0 };
            c[2..4].copy_from_slice(&w.to_le_bytes());
            seal(c)
        };
        let mut d = CapsuleDecoder::new(CapsuleKind::Express, 0.0);
        let mut out = Vec::new();
        d.push(&mk(359 * 64, true), &mut out);
        d.push(&mk(64, false), &mut out);
        d.push(&mk(3 * 64, false), &mut out);
        let n = nodes(&out);
        assert_eq!(n.len(), 32);
        // Delta = 2 deg: sample 16 sits at 360 = 0 deg.
        assert_eq!(n[15].angle_cw_deg(), 359.0 + 15.0 / 16.0);
        assert!(n[15].sync);
        assert_eq!(n[16].angle_cw_deg(), 0.0);
        assert_eq!(n.iter().filter(|x| x.sync).count(), 1);
    }

    #[test]
    fn dense_spacing_and_edge_sync() {
        let mk = |start_q6: u16, restart: bool| {
            let mut c = vec![0u8; 84];
            let w = start_q6 | if restart { 0x8000 } else { 0 };
            c[2..4].copy_from_slice(&w.to_le_bytes());
            for k in 0..40 {
                c[4 + 2 * k..6 + 2 * k].copy_from_slice(&(1000u16 + k as u16).to_le_bytes());
            }
            seal(c)
        };
        // 40 samples over 4 deg: 0.1 deg apart.
        let mut d = CapsuleDecoder::new(CapsuleKind::Dense, 0.0);
        let mut out = Vec::new();
        d.push(&mk(356 * 64, true), &mut out);
        d.push(&mk(0, false), &mut out);
        d.push(&mk(4 * 64, false), &mut out);
        d.push(&mk(8 * 64, false), &mut out);
        let n = nodes(&out);
        assert_eq!(n.len(), 80);
        assert_eq!(n[0].dist_mm(), 1000.0);
        assert_eq!(n[39].dist_mm(), 1039.0);
        // Truncation to q6 may lose up to 1/64 deg.
        assert!(
            (n[10].angle_cw_deg() - 357.0).abs() <= 1.0 / 64.0,
            "{:?}",
            &n[..12]
        );
        let syncs: Vec<usize> = (0..80).filter(|&i| n[i].sync).collect();
        assert_eq!(syncs.len(), 1, "{syncs:?}");
        // The guard: 40 samples at 100 Hz with 25 us/sample sweep 36 deg; a
        // 50 deg step drops the earlier capsule. us_per_sample = 0 disables it.
        for (us, want) in [(25.0, 0), (0.0, 40)] {
            let mut d = CapsuleDecoder::new(CapsuleKind::Dense, us);
            let mut out = Vec::new();
            d.push(&mk(0, true), &mut out);
            d.push(&mk(50 * 64, false), &mut out);
            d.push(&mk(100 * 64, false), &mut out);
            assert_eq!(nodes(&out).len(), want);
        }
    }

    #[test]
    fn assembler() {
        let n = |a: u16, sync: bool| {
            Event::Node(Node {
                angle_q6: a,
                dist_q2: 4,
                quality: 1,
                sync,
            })
        };
        let mut asm = RevolutionAssembler::new();
        let evs = [
            n(10, false),
            n(20, false),
            n(0, true),
            n(100, false),
            Event::Gap { lost: 3 },
            n(200, false),
            n(1, true),
            n(5, false),
            Event::Restart,
            n(6, false),
            n(2, true),
            n(3, false),
            n(4, true),
        ];
        let revs: Vec<Revolution> = evs.iter().filter_map(|e| asm.push(e)).collect();
        assert_eq!(revs.len(), 2);
        assert_eq!(revs[0].nodes.len(), 3);
        assert_eq!(revs[0].lost_samples, 3);
        assert_eq!(revs[0].nodes[2].index, 5);
        assert_eq!(revs[0].span(), 6);
        assert_eq!(revs[1].nodes.len(), 2);
        assert_eq!(asm.discarded_nodes(), 2 + 2 + 1);
    }
}
