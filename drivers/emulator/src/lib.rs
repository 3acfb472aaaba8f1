//! An RPLIDAR emulator: the device's side of the protocol, driven by a 2D
//! world, served on a pseudo-terminal so the real driver (and `serialport`)
//! talk to it exactly as to a USB adapter.
//!
//! - [`DeviceModel`] is the device itself, without I/O: it answers requests
//!   and, while scanning, turns the world into standard nodes, express, ultra
//!   or dense capsules at the mode's sample rate. Its encoders mirror the
//!   decoders' fixed-point arithmetic, so the angle a sample is measured at is
//!   exactly the angle the driver will compute for it.
//! - [`WorldSource`] is where ranges come from: [`PolygonRoom`] now, the
//!   simulator later.
//! - [`Faults`] corrupts the outgoing byte stream: garbage, dropped bytes,
//!   flipped bits (in bursts), stalls; whole packets dropped or corrupted
//!   (seeded); a writer that pauses and then sends its backlog in a burst.
//! - The truth stream ([`TruthSample`], [`Emulator::record_truth`]): the
//!   acquisition time (CLOCK_MONOTONIC) and the exact angle and range of every
//!   sample the device generates, and whether its packet was sent, so tests
//!   can check the driver's samples and stamps against what the device did.
//! - [`Emulator`] runs a device on a pty in a thread, optionally behind a
//!   symlink that [`Emulator::disconnect`] removes and [`Emulator::reconnect`]
//!   recreates to a new pty, as a USB unplug and replug does to
//!   /dev/serial/by-id.

use std::os::fd::{AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

pub mod encode;

use encode::{encode_standard_node, seal_capsule, varbitscale_encode};
use layoutd_drivers::rplidar::decode::{ultra_compensation_q16, varbitscale_decode, FULL_Q6};
use layoutd_drivers::rplidar::protocol::{
    ans, conf, encode_conf_answer, Descriptor, DeviceInfo, Health, HealthStatus, Request, SendMode,
};
use layoutd_drivers::rplidar::session::monotonic_ns;

/// Where the emulated LiDAR's ranges come from.
pub trait WorldSource: Send {
    /// Range in metres along `angle_ccw` (radians, LiDAR frame, counter-clockwise
    /// seen from above, REP 103) at `t` seconds since the emulator started;
    /// `None` for no return.
    fn range(&mut self, t: f64, angle_ccw: f64) -> Option<f64>;
}

/// A closed polygon room seen by a LiDAR at a fixed pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PolygonRoom {
    /// Vertices in metres, in order (the last joins the first).
    pub vertices: Vec<[f64; 2]>,
    /// LiDAR position in the room (m).
    pub origin: [f64; 2],
    /// LiDAR heading in the room (rad, CCW).
    pub heading: f64,
}

impl PolygonRoom {
    /// An L-shaped room (non-convex, so some rays see occlusion edges) about
    /// 8 m x 6 m, with the LiDAR off-centre.
    pub fn l_shaped() -> Self {
        Self {
            vertices: vec![
                [0.0, 0.0],
                [8.0, 0.0],
                [8.0, 3.0],
                [4.5, 3.0],
                [4.5, 6.0],
                [0.0, 6.0],
            ],
            origin: [2.3, 1.7],
            heading: 0.3,
        }
    }

    /// Nearest hit along a ray from `origin` in room direction `a` (rad).
    pub fn raycast(&self, a: f64) -> Option<f64> {
        let (dx, dy) = (a.cos(), a.sin());
        let [ox, oy] = self.origin;
        let n = self.vertices.len();
        let mut best: Option<f64> = None;
        for i in 0..n {
            let [ax, ay] = self.vertices[i];
            let [bx, by] = self.vertices[(i + 1) % n];
            let (ex, ey) = (bx - ax, by - ay);
            let den = dx * ey - dy * ex;
            if den.abs() < 1e-12 {
                continue;
            }
            let (wx, wy) = (ax - ox, ay - oy);
            let t = (wx * ey - wy * ex) / den;
            let u = (wx * dy - wy * dx) / den;
            if t > 1e-9 && (-1e-12..=1.0 + 1e-12).contains(&u) && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
        best
    }
}

impl WorldSource for PolygonRoom {
    fn range(&mut self, _t: f64, angle_ccw: f64) -> Option<f64> {
        self.raycast(self.heading + angle_ccw)
    }
}

/// One scan mode the emulated device offers.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatedMode {
    /// Name.
    pub name: String,
    /// Microseconds per sample.
    pub us_per_sample: f64,
    /// Max distance (m).
    pub max_distance_m: f64,
    /// Answer type: 0x81, 0x82, 0x84 or 0x85.
    pub answer_type: u8,
}

/// Byte-stream faults, applied to measurement bytes (and to answers if
/// `on_answers`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    /// Probability per byte of inserting a random garbage byte before it.
    pub garbage: f64,
    /// Probability per byte of dropping it.
    pub drop: f64,
    /// Probability per byte of starting a corruption burst (each byte of the
    /// burst gets random bits flipped).
    pub corrupt: f64,
    /// Bytes per corruption burst (1 = independent byte errors).
    pub burst_len: usize,
    /// Every `stall_every`, stop sending for `stall_for` (the samples of the
    /// stall are lost, as when a device hiccups).
    pub stall_every: Option<Duration>,
    /// Stall length.
    pub stall_for: Duration,
    /// Also corrupt request answers.
    pub on_answers: bool,
    /// Fraction of measurement packets never sent (seeded), as when the
    /// device's output buffer overflows behind a starved reader.
    pub drop_packets: f64,
    /// Fraction of measurement packets sent with one byte after the header
    /// changed (seeded): the checksum fails.
    pub corrupt_packets: f64,
    /// Every `writer_pause_every`, the writer stops for `writer_pause_for`
    /// while the device keeps measuring: the backlog then goes out in one
    /// burst (a device or adapter falling behind).
    pub writer_pause_every: Option<Duration>,
    /// Writer pause length.
    pub writer_pause_for: Duration,
}

impl Faults {
    /// Corrupts `fraction` of the bytes, in bursts of `burst_len`.
    pub fn corrupted_fraction(fraction: f64, burst_len: usize) -> Self {
        let burst_len = burst_len.max(1);
        Self {
            corrupt: fraction / burst_len as f64,
            burst_len,
            ..Self::default()
        }
    }
}

/// Counters of what the emulator did (shared with the handle).
#[derive(Debug, Default)]
pub struct EmulatorCounters {
    /// Bytes written to the pty.
    pub bytes_out: AtomicU64,
    /// Bytes corrupted by fault injection.
    pub bytes_corrupted: AtomicU64,
    /// Bytes dropped by fault injection or a full pty buffer.
    pub bytes_dropped: AtomicU64,
    /// Samples generated (whatever happened to their bytes).
    pub samples: AtomicU64,
    /// Packets generated.
    pub packets: AtomicU64,
    /// Requests received.
    pub requests: AtomicU64,
    /// Scan starts.
    pub scans_started: AtomicU64,
    /// Packets dropped whole by [`Faults::drop_packets`].
    pub packets_dropped: AtomicU64,
    /// Packets corrupted by [`Faults::corrupt_packets`].
    pub packets_corrupted: AtomicU64,
    /// The truth stream, while recording ([`Emulator::record_truth`]).
    pub truth: Mutex<Option<Vec<TruthSample>>>,
}

/// One sample as the device generated it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// CLOCK_MONOTONIC ns at which the sample was measured.
    pub t_ns: u64,
    /// Its clockwise angle, q16 degrees in [0, 360 << 16): the angle the
    /// format's fixed-point arithmetic gives it (interpolated from the
    /// packet's and the next packet's start angles, minus the ultra format's
    /// optical compensation).
    pub angle_cw_q16: i64,
    /// The range it carries, mm, as encoded (0 = no return).
    pub range_mm: f64,
    /// Whether its packet went out ([`Faults::drop_packets`] keeps it).
    pub sent: bool,
    /// Whether its packet was corrupted on purpose.
    pub corrupted: bool,
}

impl TruthSample {
    /// The counter-clockwise angle (REP 103), radians in [0, 2pi).
    pub fn angle_ccw_rad(&self) -> f64 {
        let cw = self.angle_cw_q16.rem_euclid(360 << 16) as f64 / 65536.0;
        ((360.0 - cw) % 360.0).to_radians()
    }
}

/// Configuration of the emulated device.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceConfig {
    /// GET_INFO answer.
    pub info: DeviceInfo,
    /// Health at power-up.
    pub health: Health,
    /// Whether health Error survives RESET (a permanent fault).
    pub persistent_fault: bool,
    /// Scan modes (ids are the indices).
    pub modes: Vec<EmulatedMode>,
    /// Typical mode id.
    pub typical_mode: u16,
    /// Rotation frequency at the device's reference PWM (Hz).
    pub rotation_hz: f64,
    /// The PWM at which `rotation_hz` holds (reported as DESIRED_ROT_FREQ
    /// pwm_ref; 660, the default of the SDK 1.x and of `[rplidar] motor_pwm`).
    pub pwm_ref: u16,
    /// The line rate; output is garbled when the host's pty rate differs.
    pub baud: u32,
    /// Whether to check the host's rate at all.
    pub check_baud: bool,
    /// Seed for faults.
    pub seed: u64,
}

impl DeviceConfig {
    /// An A3M1 (model 0x31, firmware 1.29, hardware 6) with the five modes
    /// seen on real units: Standard (0x81), Express (0x82), Boost,
    /// Sensitivity, Stability (0x84); typical Sensitivity; 10 Hz, so 1600
    /// samples per revolution in Boost/Sensitivity.
    pub fn a3() -> Self {
        let m = |name: &str, us: f64, ty: u8| EmulatedMode {
            name: name.into(),
            us_per_sample: us,
            max_distance_m: 25.0,
            answer_type: ty,
        };
        Self {
            info: DeviceInfo {
                model: 0x31,
                firmware_major: 1,
                firmware_minor: 29,
                hardware: 6,
                serial: *b"LAYOUTD-EMU-A3M1",
            },
            health: Health {
                status: HealthStatus::Good,
                error_code: 0,
            },
            persistent_fault: false,
            modes: vec![
                m("Standard", 250.0, ans::MEASUREMENT),
                m("Express", 125.0, ans::CAPSULED),
                m("Boost", 62.5, ans::CAPSULED_ULTRA),
                m("Sensitivity", 62.5, ans::CAPSULED_ULTRA),
                m("Stability", 100.0, ans::CAPSULED_ULTRA),
            ],
            typical_mode: 3,
            rotation_hz: 10.0,
            pwm_ref: 660,
            baud: 256_000,
            check_baud: true,
            seed: 1,
        }
    }

    /// The A3 with an extra "DenseBoost" mode (0x85, id 5) so every decoder
    /// can be exercised end to end.
    pub fn a3_with_dense() -> Self {
        let mut c = Self::a3();
        c.modes.push(EmulatedMode {
            name: "DenseBoost".into(),
            us_per_sample: 62.5,
            max_distance_m: 25.0,
            answer_type: ans::DENSE_CAPSULED,
        });
        c
    }
}

/// Angle arithmetic shared with the decoders: one sample of the stream.
#[derive(Debug, Clone, Copy)]
struct GenSample {
    /// Distance in mm (0 = none).
    dist_mm: u32,
}

struct Stream {
    mode_id: usize,
    answer_type: u8,
    us_per_sample: f64,
    t0: Instant,
    /// Next sample index to generate.
    next_sample: u64,
    /// Index of the next packet.
    packet: u64,
    /// First packet carries S = 1.
    first: bool,
    /// Ultra: the encoded next capsule's first-cabin distance is needed; we
    /// generate one capsule ahead.
    lookahead: Option<(u64, Vec<GenSample>, u16)>,
    started_motor_wait: bool,
}

/// The emulated device without I/O.
pub struct DeviceModel {
    cfg: DeviceConfig,
    world: Box<dyn WorldSource>,
    health: Health,
    pwm: u16,
    stream: Option<Stream>,
    input: Vec<u8>,
    epoch: Instant,
    /// CLOCK_MONOTONIC ns at `epoch`.
    epoch_ns: u64,
    counters: Arc<EmulatorCounters>,
    packet_rng: ChaCha8Rng,
    /// (drop, corrupt) fractions of packets.
    packet_faults: (f64, f64),
}

impl DeviceModel {
    /// A powered-up device (motor stopped, idle).
    pub fn new(
        cfg: DeviceConfig,
        world: Box<dyn WorldSource>,
        counters: Arc<EmulatorCounters>,
    ) -> Self {
        let health = cfg.health;
        let seed = cfg.seed;
        Self {
            cfg,
            world,
            health,
            pwm: 0,
            stream: None,
            input: Vec::new(),
            epoch: Instant::now(),
            epoch_ns: monotonic_ns(),
            counters,
            packet_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_CAB5),
            packet_faults: (0.0, 0.0),
        }
    }

    /// Sets the fractions of measurement packets dropped whole and corrupted.
    pub fn set_packet_faults(&mut self, drop: f64, corrupt: f64) {
        let f = |x: f64| {
            if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                0.0
            }
        };
        self.packet_faults = (f(drop), f(corrupt));
    }

    /// CLOCK_MONOTONIC ns of an instant.
    fn mono_ns(&self, t: Instant) -> u64 {
        match t.checked_duration_since(self.epoch) {
            Some(d) => self.epoch_ns + d.as_nanos() as u64,
            None => self
                .epoch_ns
                .saturating_sub(self.epoch.duration_since(t).as_nanos() as u64),
        }
    }

    /// Whether a scan stream is active.
    pub fn scanning(&self) -> bool {
        self.stream.is_some()
    }

    /// Rotation frequency at the current PWM.
    fn rotation_hz(&self) -> f64 {
        if self.cfg.pwm_ref == 0 {
            return self.cfg.rotation_hz;
        }
        self.cfg.rotation_hz * self.pwm as f64 / self.cfg.pwm_ref as f64
    }

    /// Handles host bytes; appends answers to `out` (unfaulted: they are
    /// single packets the host waits for).
    pub fn on_input(&mut self, data: &[u8], now: Instant, out: &mut Vec<u8>) {
        self.input.extend_from_slice(data);
        loop {
            match Request::decode(&self.input) {
                Ok(Some((req, n))) => {
                    self.input.drain(..n);
                    self.counters.requests.fetch_add(1, Ordering::Relaxed);
                    self.handle(req, now, out);
                }
                Ok(None) => break,
                Err((_, n)) => {
                    self.input.drain(..n.min(self.input.len()));
                }
            }
        }
    }

    fn single(out: &mut Vec<u8>, data_type: u8, payload: &[u8]) {
        out.extend_from_slice(
            &Descriptor {
                len: payload.len() as u32,
                mode: SendMode::Single,
                data_type,
            }
            .encode(),
        );
        out.extend_from_slice(payload);
    }

    fn handle(&mut self, req: Request, now: Instant, out: &mut Vec<u8>) {
        // Any request ends a scan (docs/design.md §3.1).
        self.stream = None;
        match req {
            Request::Stop => {}
            Request::Reset => {
                self.pwm = 0;
                if !self.cfg.persistent_fault {
                    self.health = Health {
                        status: HealthStatus::Good,
                        error_code: 0,
                    };
                }
                let i = &self.cfg.info;
                out.extend_from_slice(
                    format!(
                        "RP LIDAR System.\r\nFirmware Ver {}.{:02} - rc0, HW Ver {}\r\nModel: {:02X}\r\n",
                        i.firmware_major, i.firmware_minor, i.hardware, i.model
                    )
                    .as_bytes(),
                );
            }
            Request::GetInfo => Self::single(out, ans::DEVINFO, &self.cfg.info.encode()),
            Request::GetHealth => Self::single(out, ans::DEVHEALTH, &self.health.encode()),
            Request::GetSampleRate => {
                let us = |t: u8| {
                    self.cfg
                        .modes
                        .iter()
                        .find(|m| m.answer_type == t)
                        .map(|m| m.us_per_sample.round() as u16)
                        .unwrap_or(0)
                };
                let mut p = us(ans::MEASUREMENT).to_le_bytes().to_vec();
                p.extend_from_slice(&us(ans::CAPSULED).to_le_bytes());
                Self::single(out, ans::SAMPLE_RATE, &p);
            }
            Request::GetAccBoardFlag => Self::single(out, ans::ACC_BOARD_FLAG, &1u32.to_le_bytes()),
            Request::SetMotorPwm(p) => self.pwm = p.min(1023),
            Request::HqMotorSpeed(_) => {}
            Request::GetLidarConf { conf_type, mode } => {
                let m = mode.and_then(|id| self.cfg.modes.get(id as usize));
                let value: Option<Vec<u8>> = match conf_type {
                    conf::SCAN_MODE_COUNT => {
                        Some((self.cfg.modes.len() as u16).to_le_bytes().to_vec())
                    }
                    conf::SCAN_MODE_TYPICAL => Some(self.cfg.typical_mode.to_le_bytes().to_vec()),
                    conf::DESIRED_ROT_FREQ => {
                        let mut v = ((self.cfg.rotation_hz * 60.0) as u16)
                            .to_le_bytes()
                            .to_vec();
                        v.extend_from_slice(&self.cfg.pwm_ref.to_le_bytes());
                        Some(v)
                    }
                    conf::SCAN_MODE_US_PER_SAMPLE => m.map(|m| {
                        ((m.us_per_sample * 256.0).round() as u32)
                            .to_le_bytes()
                            .to_vec()
                    }),
                    conf::SCAN_MODE_MAX_DISTANCE => m.map(|m| {
                        ((m.max_distance_m * 256.0).round() as u32)
                            .to_le_bytes()
                            .to_vec()
                    }),
                    conf::SCAN_MODE_ANS_TYPE => m.map(|m| vec![m.answer_type]),
                    conf::SCAN_MODE_NAME => m.map(|m| {
                        let mut v = m.name.as_bytes().to_vec();
                        v.resize(v.len().max(16), 0);
                        v
                    }),
                    _ => None,
                };
                // Unknown types are answered with an empty value after the echo.
                let value = value.unwrap_or_default();
                Self::single(
                    out,
                    ans::GET_LIDAR_CONF,
                    &encode_conf_answer(conf_type, &value),
                );
            }
            Request::Scan | Request::ForceScan | Request::ExpressScan { .. } => {
                let id = match req {
                    Request::ExpressScan { mode, .. } => mode as usize,
                    _ => self
                        .cfg
                        .modes
                        .iter()
                        .position(|m| m.answer_type == ans::MEASUREMENT)
                        .unwrap_or(0),
                };
                let Some(mode) = self.cfg.modes.get(id).cloned() else {
                    return;
                };
                // Express with a standard-format mode id still answers 0x81.
                let Some(len) = Descriptor::measurement_len(mode.answer_type) else {
                    return;
                };
                if self.health.status == HealthStatus::Error {
                    return; // Protection Stop: refuses to scan.
                }
                out.extend_from_slice(
                    &Descriptor {
                        len,
                        mode: SendMode::Multiple,
                        data_type: mode.answer_type,
                    }
                    .encode(),
                );
                self.counters.scans_started.fetch_add(1, Ordering::Relaxed);
                let force = matches!(req, Request::ForceScan);
                self.stream = Some(Stream {
                    mode_id: id,
                    answer_type: mode.answer_type,
                    us_per_sample: mode.us_per_sample,
                    t0: now,
                    next_sample: 0,
                    packet: 0,
                    first: true,
                    lookahead: None,
                    started_motor_wait: !force,
                });
            }
        }
    }

    /// Samples per packet of a format.
    fn per_packet(answer_type: u8) -> usize {
        match answer_type {
            ans::MEASUREMENT => 1,
            ans::CAPSULED => 32,
            ans::CAPSULED_ULTRA => 96,
            _ => 40,
        }
    }

    /// Raw (encoder) start angle of sample `n`, q6, as the device would report it.
    fn start_q6(&self, us: f64, n: u64) -> u16 {
        let deg_per_sample = 360.0 * self.rotation_hz() * us / 1e6;
        let a = (n as f64 * deg_per_sample * 64.0).round() as i64;
        a.rem_euclid(FULL_Q6) as u16
    }

    fn range_mm(&mut self, t: f64, angle_cw_q16: i64, max_m: f64) -> u32 {
        let cw = angle_cw_q16 as f64 / 65536.0;
        let ccw = (-cw).to_radians();
        match self.world.range(t, ccw) {
            Some(r) if r.is_finite() && r > 0.0 && r <= max_m => (r * 1000.0).round() as u32,
            _ => 0,
        }
    }

    /// Generates the packets whose samples are due by `now`.
    pub fn poll(&mut self, now: Instant, out: &mut Vec<u8>) {
        let Some(st) = self.stream.as_ref() else {
            return;
        };
        if st.started_motor_wait && self.pwm == 0 {
            // SCAN waits for a stable motor: nothing until the host spins it.
            if let Some(s) = self.stream.as_mut() {
                s.t0 = now;
            }
            return;
        }
        let per = Self::per_packet(st.answer_type);
        let us = st.us_per_sample;
        let elapsed_us = now.saturating_duration_since(st.t0).as_secs_f64() * 1e6;
        // A packet is sent once all its samples were measured, and its last
        // byte leaves the UART one packet's transfer time (10 bits a byte)
        // later: the pty has no line rate, so the emulator keeps it.
        let transfer_us = Descriptor::measurement_len(st.answer_type).unwrap_or(5) as f64 * 10.0
            / self.cfg.baud.max(1) as f64
            * 1e6;
        let due = ((elapsed_us - transfer_us).max(0.0) / us) as u64;
        let t0_ns = self.mono_ns(st.t0);
        loop {
            let st = self.stream.as_ref().expect("checked");
            let first_sample = st.packet * per as u64;
            // Ultra and the other capsule formats need the next capsule's start
            // angle; the device knows it, the emulator computes it.
            if first_sample + per as u64 > due {
                break;
            }
            let answer_type = st.answer_type;
            let packet = st.packet;
            let restart = st.first;
            let mode_max = self.cfg.modes[st.mode_id].max_distance_m;
            let t = now.saturating_duration_since(self.epoch).as_secs_f64();
            let start = out.len();
            let truth = match answer_type {
                ans::MEASUREMENT => self.gen_standard(packet, us, mode_max, t, out),
                ans::CAPSULED => self.gen_express(packet, restart, us, mode_max, t, out),
                ans::CAPSULED_ULTRA => self.gen_ultra(packet, restart, us, mode_max, t, out),
                _ => self.gen_dense(packet, restart, us, mode_max, t, out),
            };
            let (drop_p, corrupt_p) = self.packet_faults;
            let mut sent = true;
            let mut corrupted = false;
            if drop_p > 0.0 && self.packet_rng.random_bool(drop_p) {
                out.truncate(start);
                sent = false;
                self.counters
                    .packets_dropped
                    .fetch_add(1, Ordering::Relaxed);
            } else if corrupt_p > 0.0 && self.packet_rng.random_bool(corrupt_p) {
                // One byte after the sync/checksum header: the checksum (XOR)
                // fails whatever bits change.
                let len = out.len() - start;
                if len > 2 {
                    let i = start + self.packet_rng.random_range(2..len);
                    let flip: u8 = self.packet_rng.random_range(1..=255);
                    out[i] ^= flip;
                    corrupted = true;
                    self.counters
                        .packets_corrupted
                        .fetch_add(1, Ordering::Relaxed);
                }
            }
            if let Ok(mut guard) = self.counters.truth.lock() {
                if let Some(v) = guard.as_mut() {
                    let first = packet * per as u64;
                    v.extend(truth.iter().enumerate().map(|(k, &(a, r))| TruthSample {
                        t_ns: t0_ns + ((first + k as u64) as f64 * us * 1e3) as u64,
                        angle_cw_q16: a.rem_euclid(360 << 16),
                        range_mm: r,
                        sent,
                        corrupted,
                    }));
                }
            }
            self.counters.packets.fetch_add(1, Ordering::Relaxed);
            self.counters
                .samples
                .fetch_add(per as u64, Ordering::Relaxed);
            let st = self.stream.as_mut().expect("checked");
            st.packet += 1;
            st.next_sample = st.packet * per as u64;
            st.first = false;
        }
    }

    /// Skips the samples due by `now` without sending them (a stall).
    pub fn skip_until(&mut self, now: Instant) {
        if let Some(st) = self.stream.as_mut() {
            let per = Self::per_packet(st.answer_type) as u64;
            let due = (now.saturating_duration_since(st.t0).as_secs_f64() * 1e6 / st.us_per_sample)
                as u64;
            st.packet = st.packet.max(due / per);
            st.lookahead = None;
        }
    }

    fn gen_standard(
        &mut self,
        n: u64,
        us: f64,
        max_m: f64,
        t: f64,
        out: &mut Vec<u8>,
    ) -> Vec<(i64, f64)> {
        let a = self.start_q6(us, n);
        let prev = if n == 0 {
            None
        } else {
            Some(self.start_q6(us, n - 1))
        };
        let sync = prev.is_some_and(|p| a < p) || n == 0;
        let d = self.range_mm(t, (a as i64) << 10, max_m);
        let q2 = (d * 4).min(u16::MAX as u32) as u16;
        let q = if q2 > 0 { 47 } else { 0 };
        out.extend_from_slice(&encode_standard_node(a, q2, q, sync));
        vec![((a as i64) << 10, q2 as f64 / 4.0)]
    }

    fn header(len: usize, start_q6: u16, restart: bool) -> Vec<u8> {
        let mut c = vec![0u8; len];
        let w = start_q6 | if restart { 0x8000 } else { 0 };
        c[2..4].copy_from_slice(&w.to_le_bytes());
        c
    }

    /// Raw angles (q16) of a capsule's samples, as the decoder computes them.
    fn raw_angles(cur_q6: u16, next_q6: u16, samples: usize) -> Vec<i64> {
        let cur_q8 = (cur_q6 as i64) << 2;
        let delta_q8 = (((next_q6 as i64) << 2) - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = match samples {
            32 => delta_q8 << 3,
            96 => (delta_q8 << 3) / 3,
            _ => (delta_q8 << 8) / 40,
        };
        (0..samples as i64)
            .map(|k| (cur_q8 << 8) + k * inc_q16)
            .collect()
    }

    fn gen_express(
        &mut self,
        p: u64,
        restart: bool,
        us: f64,
        max_m: f64,
        t: f64,
        out: &mut Vec<u8>,
    ) -> Vec<(i64, f64)> {
        let cur = self.start_q6(us, p * 32);
        let next = self.start_q6(us, (p + 1) * 32);
        let raws = Self::raw_angles(cur, next, 32);
        let mut c = Self::header(84, cur, restart);
        let mut truth = Vec::with_capacity(32);
        for cabin in 0..16 {
            let o = 4 + cabin * 5;
            for s in 0..2 {
                // d-theta 0: the sample is measured at its raw angle.
                let raw = raws[cabin * 2 + s];
                let d = self.range_mm(t, raw, max_m).min(16383);
                let w = (d << 2) as u16;
                c[o + 2 * s..o + 2 * s + 2].copy_from_slice(&w.to_le_bytes());
                truth.push((raw, d as f64));
            }
        }
        seal_capsule(&mut c);
        out.extend_from_slice(&c);
        truth
    }

    fn gen_dense(
        &mut self,
        p: u64,
        restart: bool,
        us: f64,
        max_m: f64,
        t: f64,
        out: &mut Vec<u8>,
    ) -> Vec<(i64, f64)> {
        let cur = self.start_q6(us, p * 40);
        let next = self.start_q6(us, (p + 1) * 40);
        let raws = Self::raw_angles(cur, next, 40);
        let mut c = Self::header(84, cur, restart);
        let mut truth = Vec::with_capacity(40);
        for (k, raw) in raws.iter().enumerate() {
            let d = self.range_mm(t, *raw, max_m).min(u16::MAX as u32) as u16;
            c[4 + 2 * k..6 + 2 * k].copy_from_slice(&d.to_le_bytes());
            truth.push((*raw, d as f64));
        }
        seal_capsule(&mut c);
        out.extend_from_slice(&c);
        truth
    }

    /// The distance a sample at raw angle `raw_q16` measures: the ray goes
    /// out at raw - comp(d) (the optical model), so iterate on d.
    fn ultra_sample(&mut self, t: f64, raw_q16: i64, max_m: f64) -> u32 {
        let mut d = self.range_mm(t, raw_q16 - ultra_compensation_q16(0), max_m);
        for _ in 0..4 {
            // Use the distance as the decoder will see it (quantised).
            let dq = varbitscale_decode(varbitscale_encode(d).0).0;
            let nd = self.range_mm(t, raw_q16 - ultra_compensation_q16(dq), max_m);
            if nd == d {
                break;
            }
            d = nd;
        }
        d.min(28656)
    }

    fn ultra_capsule_samples(
        &mut self,
        p: u64,
        us: f64,
        max_m: f64,
        t: f64,
    ) -> (Vec<GenSample>, u16) {
        if let Some((lp, s, q)) = self.stream.as_mut().and_then(|s| s.lookahead.take()) {
            if lp == p {
                return (s, q);
            }
        }
        let cur = self.start_q6(us, p * 96);
        let next = self.start_q6(us, (p + 1) * 96);
        let raws = Self::raw_angles(cur, next, 96);
        let s = raws
            .iter()
            .map(|&r| GenSample {
                dist_mm: self.ultra_sample(t, r, max_m),
            })
            .collect();
        (s, cur)
    }

    fn gen_ultra(
        &mut self,
        p: u64,
        restart: bool,
        us: f64,
        max_m: f64,
        t: f64,
        out: &mut Vec<u8>,
    ) -> Vec<(i64, f64)> {
        let (samples, cur) = self.ultra_capsule_samples(p, us, max_m, t);
        let (next_samples, next_q6) = self.ultra_capsule_samples(p + 1, us, max_m, t);
        let next_major = varbitscale_encode(next_samples[0].dist_mm).0;
        if let Some(s) = self.stream.as_mut() {
            s.lookahead = Some((p + 1, next_samples, next_q6));
        }
        let raws = Self::raw_angles(cur, next_q6, 96);
        let mut truth = Vec::with_capacity(96);
        // The distances the host decodes, and the compensated angle each
        // gives (docs/design.md §3.3): what the device sent.
        let mut push = |k: usize, d: u32| {
            truth.push((raws[k] - ultra_compensation_q16(d), d as f64));
        };
        let mut c = Self::header(132, cur, restart);
        let majors: Vec<u32> = (0..32)
            .map(|j| varbitscale_encode(samples[3 * j].dist_mm).0)
            .collect();
        for j in 0..32 {
            let major = majors[j];
            let nmajor = if j == 31 { next_major } else { majors[j + 1] };
            let (mj, lj) = varbitscale_decode(major);
            let (mn, ln) = varbitscale_decode(nmajor);
            let (base1, lvl1) = if mj == 0 && mn != 0 {
                (mn, ln)
            } else {
                (mj, lj)
            };
            let p1 = encode_predict(samples[3 * j + 1].dist_mm, base1, lvl1);
            let p2 = encode_predict(samples[3 * j + 2].dist_mm, mn, ln);
            let word = (major & 0xFFF) | ((p1 & 0x3FF) << 12) | ((p2 & 0x3FF) << 22);
            c[4 + 4 * j..8 + 4 * j].copy_from_slice(&word.to_le_bytes());
            push(3 * j, mj);
            push(3 * j + 1, predicted(p1, base1, lvl1));
            push(3 * j + 2, predicted(p2, mn, ln));
        }
        seal_capsule(&mut c);
        out.extend_from_slice(&c);
        truth
    }
}

/// The distance a 10-bit predicted offset stands for (0 for the invalid
/// codes), as the device means it.
fn predicted(code: u32, base: u32, lvl: u32) -> u32 {
    let p = (((code & 0x3FF) << 22) as i32) >> 22;
    if p == 511 || p == -512 {
        return 0;
    }
    let v = p as i64 * (1i64 << lvl) + base as i64;
    v.max(0) as u32
}

/// Encodes a predicted distance as a 10-bit offset from `base` at scale
/// `lvl`; unrepresentable or absent distances become the invalid code 0x1FF.
fn encode_predict(d: u32, base: u32, lvl: u32) -> u32 {
    const INVALID: u32 = 0x1FF;
    if d == 0 {
        return INVALID;
    }
    let step = 1i64 << lvl;
    let diff = d as i64 - base as i64;
    let p = (diff as f64 / step as f64).round() as i64;
    if !(-511..=510).contains(&p) || p * step + (base as i64) <= 0 {
        return INVALID;
    }
    (p as i32 as u32) & 0x3FF
}

/// Applies [`Faults`] to outgoing bytes.
pub struct FaultInjector {
    faults: Faults,
    rng: ChaCha8Rng,
    burst_left: usize,
}

impl FaultInjector {
    /// An injector with a seed.
    pub fn new(faults: Faults, seed: u64) -> Self {
        Self {
            faults,
            rng: ChaCha8Rng::seed_from_u64(seed),
            burst_left: 0,
        }
    }

    /// Replaces the fault settings.
    pub fn set(&mut self, faults: Faults) {
        self.faults = faults;
        self.burst_left = 0;
    }

    /// The current settings.
    pub fn faults(&self) -> &Faults {
        &self.faults
    }

    /// Returns the faulted bytes; counts into `counters`.
    pub fn apply(&mut self, data: &[u8], counters: &EmulatorCounters) -> Vec<u8> {
        let f = &self.faults;
        if f.garbage == 0.0 && f.drop == 0.0 && f.corrupt == 0.0 && self.burst_left == 0 {
            return data.to_vec();
        }
        let mut out = Vec::with_capacity(data.len() + 8);
        for &b in data {
            if f.garbage > 0.0 && self.rng.random_bool(f.garbage.min(1.0)) {
                out.push(self.rng.random());
            }
            if f.drop > 0.0 && self.rng.random_bool(f.drop.min(1.0)) {
                counters.bytes_dropped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            if self.burst_left == 0 && f.corrupt > 0.0 && self.rng.random_bool(f.corrupt.min(1.0)) {
                self.burst_left = f.burst_len.max(1);
            }
            if self.burst_left > 0 {
                self.burst_left -= 1;
                let flip: u8 = self.rng.random_range(1..=255);
                counters.bytes_corrupted.fetch_add(1, Ordering::Relaxed);
                out.push(b ^ flip);
            } else {
                out.push(b);
            }
        }
        out
    }
}

/// Errors of the pty emulator.
#[derive(Debug, Error)]
pub enum EmulatorError {
    /// openpty or a termios call failed.
    #[error("pseudo-terminal: {0}")]
    Pty(#[from] nix::Error),
    /// Symlink handling failed.
    #[error("symlink {path}: {source}")]
    Link {
        /// Link path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Thread spawn failed.
    #[error("spawning the emulator thread: {0}")]
    Thread(#[source] std::io::Error),
}

struct Pty {
    master: OwnedFd,
    slave: OwnedFd,
    path: PathBuf,
}

fn open_pty() -> Result<Pty, EmulatorError> {
    use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
    let r = nix::pty::openpty(None, None)?;
    let mut t = tcgetattr(&r.slave)?;
    cfmakeraw(&mut t);
    tcsetattr(&r.slave, SetArg::TCSANOW, &t)?;
    let path = nix::unistd::ttyname(&r.slave)?;
    let flags = nix::fcntl::fcntl(r.master.as_raw_fd(), nix::fcntl::FcntlArg::F_GETFL)?;
    let mut flags = nix::fcntl::OFlag::from_bits_truncate(flags);
    flags.insert(nix::fcntl::OFlag::O_NONBLOCK);
    nix::fcntl::fcntl(r.master.as_raw_fd(), nix::fcntl::FcntlArg::F_SETFL(flags))?;
    Ok(Pty {
        master: r.master,
        slave: r.slave,
        path,
    })
}

/// The host's line rate on the pty (termios2 `c_ospeed`), if readable.
fn host_baud(slave: &OwnedFd) -> Option<u32> {
    // SAFETY: TCGETS2 fills a termios2 we own; the fd is a valid open tty.
    unsafe {
        let mut t2: libc::termios2 = std::mem::zeroed();
        if libc::ioctl(slave.as_raw_fd(), libc::TCGETS2, &mut t2) == 0 {
            Some(t2.c_ospeed)
        } else {
            None
        }
    }
}

struct Shared {
    stop: AtomicBool,
    /// Requested connection state (false = unplugged).
    plugged: AtomicBool,
    faults: Mutex<Option<Faults>>,
    path: Mutex<PathBuf>,
    counters: Arc<EmulatorCounters>,
    /// Pty generation, +1 per (re)connect.
    generation: AtomicU64,
}

/// An emulated RPLIDAR on a pseudo-terminal, running in a thread until
/// dropped or [`Emulator::shutdown`].
pub struct Emulator {
    shared: Arc<Shared>,
    link: Option<PathBuf>,
    thread: Option<JoinHandle<()>>,
}

impl Emulator {
    /// Starts a device on a new pty. With `link`, a symlink there points to
    /// the pty (replaced if it exists) and [`Emulator::path`] returns it.
    pub fn spawn(
        cfg: DeviceConfig,
        world: Box<dyn WorldSource>,
        faults: Faults,
        link: Option<&Path>,
    ) -> Result<Self, EmulatorError> {
        let counters = Arc::new(EmulatorCounters::default());
        let pty = open_pty()?;
        if let Some(l) = link {
            make_link(&pty.path, l)?;
        }
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            plugged: AtomicBool::new(true),
            faults: Mutex::new(None),
            path: Mutex::new(pty.path.clone()),
            counters: counters.clone(),
            generation: AtomicU64::new(1),
        });
        let seed = cfg.seed;
        let model = DeviceModel::new(cfg, world, counters);
        let sh = shared.clone();
        let link_path = link.map(Path::to_path_buf);
        let lp = link_path.clone();
        let thread = std::thread::Builder::new()
            .name("rplidar-emulator".into())
            .spawn(move || run(sh, model, pty, FaultInjector::new(faults, seed), lp))
            .map_err(EmulatorError::Thread)?;
        Ok(Self {
            shared,
            link: link_path,
            thread: Some(thread),
        })
    }

    /// The path a driver opens: the symlink if one was given, else the pty.
    pub fn path(&self) -> PathBuf {
        self.link.clone().unwrap_or_else(|| self.pty_path())
    }

    /// The current pty's own path (/dev/pts/N).
    pub fn pty_path(&self) -> PathBuf {
        self.shared
            .path
            .lock()
            .map(|p| p.clone())
            .unwrap_or_default()
    }

    /// Counters.
    pub fn counters(&self) -> &EmulatorCounters {
        &self.shared.counters
    }

    /// Starts recording the truth stream (every sample generated from now
    /// on), discarding what was recorded before.
    pub fn record_truth(&self) {
        if let Ok(mut t) = self.shared.counters.truth.lock() {
            *t = Some(Vec::new());
        }
    }

    /// The truth recorded since the last call (recording continues).
    pub fn take_truth(&self) -> Vec<TruthSample> {
        match self.shared.counters.truth.lock() {
            Ok(mut t) => t.as_mut().map(std::mem::take).unwrap_or_default(),
            Err(_) => Vec::new(),
        }
    }

    /// Replaces the fault settings (takes effect at the next write).
    pub fn set_faults(&self, faults: Faults) {
        if let Ok(mut f) = self.shared.faults.lock() {
            *f = Some(faults);
        }
    }

    /// Unplugs: closes the pty (the driver's reads fail) and removes the symlink.
    pub fn disconnect(&self) {
        self.shared.plugged.store(false, Ordering::SeqCst);
    }

    /// Replugs: a new pty, the symlink recreated to it.
    pub fn reconnect(&self) {
        self.shared.plugged.store(true, Ordering::SeqCst);
    }

    /// Number of ptys opened so far (1 + replugs that completed).
    pub fn generation(&self) -> u64 {
        self.shared.generation.load(Ordering::SeqCst)
    }

    /// Stops the thread and removes the symlink.
    pub fn shutdown(mut self) {
        self.stop_thread();
    }

    fn stop_thread(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(l) = &self.link {
            let _ = std::fs::remove_file(l);
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

fn make_link(target: &Path, link: &Path) -> Result<(), EmulatorError> {
    let tmp = link.with_extension(format!("tmp{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp).map_err(|source| EmulatorError::Link {
        path: tmp.clone(),
        source,
    })?;
    // Atomic replacement, as udev does.
    std::fs::rename(&tmp, link).map_err(|source| EmulatorError::Link {
        path: link.to_path_buf(),
        source,
    })
}

fn write_nonblocking(fd: &OwnedFd, data: &[u8]) -> usize {
    let mut off = 0;
    while off < data.len() {
        match nix::unistd::write(fd, &data[off..]) {
            Ok(0) => break,
            Ok(n) => off += n,
            Err(nix::errno::Errno::EINTR) => continue,
            Err(_) => break, // EAGAIN: buffer full; EIO: no reader. Bytes are lost.
        }
    }
    off
}

/// Garbles bytes as a UART at the wrong rate would (deterministic mapping:
/// the host sees bytes, never the frames it expects).
fn garble(data: &[u8]) -> Vec<u8> {
    data.iter()
        .enumerate()
        .filter(|(i, _)| i % 3 != 2)
        .map(|(i, b)| b.rotate_left(3) ^ 0x5A ^ (i as u8).wrapping_mul(31) | 0x80)
        .collect()
}

fn run(
    sh: Arc<Shared>,
    mut model: DeviceModel,
    pty: Pty,
    mut inj: FaultInjector,
    link: Option<PathBuf>,
) {
    let mut pty = Some(pty);
    let mut stall_next = inj.faults().stall_every.map(|d| Instant::now() + d);
    let mut stalled_until: Option<Instant> = None;
    let mut pause_next = inj.faults().writer_pause_every.map(|d| Instant::now() + d);
    let mut paused_until: Option<Instant> = None;
    model.set_packet_faults(inj.faults().drop_packets, inj.faults().corrupt_packets);
    let mut answers = Vec::new();
    let mut stream = Vec::new();
    let mut buf = [0u8; 1024];
    while !sh.stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        if let Ok(mut f) = sh.faults.lock() {
            if let Some(nf) = f.take() {
                stall_next = nf.stall_every.map(|d| now + d);
                pause_next = nf.writer_pause_every.map(|d| now + d);
                paused_until = None;
                model.set_packet_faults(nf.drop_packets, nf.corrupt_packets);
                inj.set(nf);
            }
        }
        let plugged = sh.plugged.load(Ordering::SeqCst);
        match (plugged, pty.is_some()) {
            (false, true) => {
                // Unplug: the device loses power too.
                pty = None;
                if let Some(l) = &link {
                    let _ = std::fs::remove_file(l);
                }
                let cfg = model.cfg.clone();
                let counters = model.counters.clone();
                let (epoch, epoch_ns) = (model.epoch, model.epoch_ns);
                let faults = model.packet_faults;
                let world = std::mem::replace(&mut model.world, Box::new(PolygonRoom::l_shaped()));
                model = DeviceModel::new(cfg, world, counters);
                model.epoch = epoch;
                model.epoch_ns = epoch_ns;
                model.packet_faults = faults;
            }
            (true, false) => match open_pty() {
                Ok(p) => {
                    if let Some(l) = &link {
                        if let Err(e) = make_link(&p.path, l) {
                            tracing::warn!("emulator: {e}");
                        }
                    }
                    if let Ok(mut path) = sh.path.lock() {
                        *path = p.path.clone();
                    }
                    sh.generation.fetch_add(1, Ordering::SeqCst);
                    pty = Some(p);
                }
                Err(e) => tracing::warn!("emulator: reopening a pty failed: {e}"),
            },
            _ => {}
        }
        let Some(p) = pty.as_ref() else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        // Host bytes.
        let baud_ok =
            !model.cfg.check_baud || host_baud(&p.slave).is_none_or(|b| b == model.cfg.baud);
        loop {
            match nix::unistd::read(p.master.as_raw_fd(), &mut buf) {
                Ok(0) => break,
                // At a wrong rate the host's bytes would reach the device
                // garbled too; the emulator still obeys them (the pty cannot
                // garble that direction) but garbles everything it sends, which
                // is what the host sees of a rate mismatch.
                Ok(n) => model.on_input(&buf[..n], now, &mut answers),
                Err(_) => break,
            }
        }
        // Stalls.
        if let (Some(next), None) = (stall_next, stalled_until) {
            if now >= next {
                stalled_until = Some(now + inj.faults().stall_for);
            }
        }
        if let Some(until) = stalled_until {
            if now >= until {
                stalled_until = None;
                model.skip_until(now);
                stall_next = inj.faults().stall_every.map(|d| now + d);
            }
        }
        if stalled_until.is_none() {
            model.poll(now, &mut stream);
        }
        // Writer pauses: the device keeps measuring, its output waits.
        if let (Some(next), None) = (pause_next, paused_until) {
            if now >= next {
                paused_until = Some(now + inj.faults().writer_pause_for);
            }
        }
        if let Some(until) = paused_until {
            if now >= until {
                paused_until = None;
                pause_next = inj.faults().writer_pause_every.map(|d| now + d);
            }
        }
        let writer_paused = paused_until.is_some();
        let c = &sh.counters;
        for (bytes, faulted, is_stream) in [
            (&mut answers, inj.faults().on_answers, false),
            (&mut stream, true, true),
        ] {
            if bytes.is_empty() || (is_stream && writer_paused) {
                continue;
            }
            let mut data = if faulted {
                inj.apply(bytes, c)
            } else {
                bytes.clone()
            };
            bytes.clear();
            if !baud_ok {
                data = garble(&data);
            }
            let n = write_nonblocking(&p.master, &data);
            c.bytes_out.fetch_add(n as u64, Ordering::Relaxed);
            c.bytes_dropped
                .fetch_add((data.len() - n) as u64, Ordering::Relaxed);
        }
        if !baud_ok && model.scanning() {
            // Keep a wrong-rate host seeing a stream of noise.
            let _ = write_nonblocking(&p.master, &garble(b"\xA5\x5A\x84\x00\x00\x40\x84"));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layoutd_drivers::rplidar::decode::{decoder_for, Event, Node};

    fn decode_all(answer_type: u8, us: f64, bytes: &[u8]) -> Vec<Node> {
        let mut d = decoder_for(answer_type, us).unwrap();
        let mut ev = Vec::new();
        d.push(bytes, &mut ev);
        ev.into_iter()
            .filter_map(|e| match e {
                Event::Node(n) => Some(n),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn predict_encoding() {
        assert_eq!(encode_predict(0, 100, 0), 0x1FF);
        assert_eq!(encode_predict(105, 100, 0), 5);
        assert_eq!(
            encode_predict(97, 100, 0) as i32,
            (-3i32 as u32 & 0x3FF) as i32
        );
        assert_eq!(encode_predict(100 + 600, 100, 0), 0x1FF);
    }

    #[test]
    fn model_answers_and_streams_every_format() {
        let counters = Arc::new(EmulatorCounters::default());
        let mut m = DeviceModel::new(
            DeviceConfig::a3_with_dense(),
            Box::new(PolygonRoom::l_shaped()),
            counters,
        );
        let t0 = Instant::now();
        let mut out = Vec::new();
        m.on_input(&Request::GetInfo.encode().unwrap(), t0, &mut out);
        assert_eq!(&out[..7], &[0xA5, 0x5A, 0x14, 0, 0, 0, 0x04]);
        assert_eq!(DeviceInfo::parse(&out[7..]).unwrap().model, 0x31);
        out.clear();
        m.on_input(&Request::SetMotorPwm(600).encode().unwrap(), t0, &mut out);
        assert!(out.is_empty());
        for (id, ty, us) in [
            (0u8, 0x81u8, 250.0),
            (1, 0x82, 125.0),
            (3, 0x84, 62.5),
            (5, 0x85, 62.5),
        ] {
            out.clear();
            let req = if ty == 0x81 {
                Request::Scan
            } else {
                Request::ExpressScan {
                    mode: id,
                    flags: 0,
                    param: 0,
                }
            };
            m.on_input(&req.encode().unwrap(), t0, &mut out);
            assert_eq!(out[6], ty);
            out.clear();
            m.poll(t0 + Duration::from_millis(250), &mut out);
            let nodes = decode_all(ty, us, &out);
            // 250 ms at 10 Hz: 2.5 revolutions of samples (minus the last
            // packet, and minus what is still on the line: a packet goes out
            // one transfer time at 256000 baud after its last sample).
            let len = Descriptor::measurement_len(ty).unwrap_or(5) as f64;
            let expect = ((250_000.0 - len * 10.0 / 256_000.0 * 1e6) / us) as usize;
            assert!(
                nodes.len() + 3 * 96 >= expect && nodes.len() <= expect,
                "{ty:x}: {}",
                nodes.len()
            );
            let room = PolygonRoom::l_shaped();
            for n in &nodes {
                assert!(n.dist_q2 > 0);
                let truth = room
                    .raycast(room.heading + n.angle_ccw_rad() as f64)
                    .unwrap()
                    * 1000.0;
                let tol = match ty {
                    0x84 => 16.0 + truth * 0.01,
                    _ => 2.0 + truth * 0.01,
                };
                assert!(
                    (n.dist_mm() - truth).abs() < tol,
                    "{ty:x} {} vs {truth}",
                    n.dist_mm()
                );
            }
            let syncs = nodes.iter().filter(|n| n.sync).count();
            assert!((2..=3).contains(&syncs), "{ty:x}: {syncs} syncs");
        }
    }
}
