//! A device session over a serial port: open, the connect sequence (docs/design.md §3.6),
//! streaming revolutions, and a supervisor that reconnects with backoff after
//! I/O errors (docs/design.md §3.6), so a USB unplug and replug is recovered without a
//! process restart by reopening the same path (a /dev/serial/by-id symlink on
//! a robot).
//!
//! Pseudo-terminals are first-class: DTR/RTS ioctls fail there with ENOTTY
//! and a vanished peer reads as EOF or BrokenPipe; neither is fatal.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use thiserror::Error;
use tracing::{debug, info, warn};

use super::decode::{decoder_for, DecodeStats, Decoder, Event, PacketMark};
use super::models::{ModelSpec, MotorControl, A3_BAUD, BAUD_FALLBACKS};
use super::protocol::{
    ans, conf, conf_string, conf_u16, conf_u32, conf_u8, q8, AnswerError, Descriptor,
    DescriptorError, DescriptorHunter, DeviceInfo, EncodeError, Health, HealthStatus, Request,
    SampleRate, ScanModeInfo, SendMode, ACC_BOARD_FLAG_MOTOR_PWM, DEFAULT_MOTOR_PWM,
};
use super::revolution::{Revolution, RevolutionAssembler};
use super::timestamp::{StampFilter, MAX_SLEW};

/// Which scan mode to start.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum ModeSelect {
    /// The device's typical (recommended) mode.
    #[default]
    Typical,
    /// A device-local mode id.
    Id(u16),
    /// A mode name, case-insensitive ("Sensitivity").
    Name(String),
}

impl std::str::FromStr for ModeSelect {
    type Err = std::convert::Infallible;
    /// "typical", a number (mode id) or a name.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        Ok(if t.is_empty() || t.eq_ignore_ascii_case("typical") {
            ModeSelect::Typical
        } else if let Ok(id) = t.parse::<u16>() {
            ModeSelect::Id(id)
        } else {
            ModeSelect::Name(t.to_string())
        })
    }
}

/// Timeouts of the session (docs/design.md §3.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// Reply to a request (SDK default 2 s).
    pub response: Duration,
    /// GET_INFO at connect (kept short so the baud fallback is quick).
    pub probe: Duration,
    /// First revolution after the scan command (motor spin-up: at least 3 s).
    pub first_revolution: Duration,
    /// Any later revolution.
    pub revolution: Duration,
    /// Read poll granularity (the port's read timeout).
    pub poll: Duration,
    /// Wait after STOP before flushing (SDK: 100 ms).
    pub after_stop: Duration,
    /// Wait after RESET for the banner before flushing.
    pub after_reset: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Self {
            response: Duration::from_secs(2),
            probe: Duration::from_millis(700),
            first_revolution: Duration::from_secs(4),
            revolution: Duration::from_secs(2),
            poll: Duration::from_millis(20),
            after_stop: Duration::from_millis(100),
            after_reset: Duration::from_millis(800),
        }
    }
}

/// What to connect to and how.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Serial device path (a stable symlink is best).
    pub port: PathBuf,
    /// Baud rate; `None` = the A3's 256000, then the fallback list.
    pub baud: Option<u32>,
    /// Other baud rates to try, in order, when GET_INFO gets no answer.
    pub baud_fallbacks: Vec<u32>,
    /// Scan mode.
    pub mode: ModeSelect,
    /// Motor PWM (A2/A3); `None` = the device's DESIRED_ROT_FREQ pwm_ref or 600.
    pub motor_pwm: Option<u16>,
    /// Timeouts.
    pub timeouts: Timeouts,
}

impl SessionConfig {
    /// Defaults for a port.
    pub fn new(port: impl Into<PathBuf>) -> Self {
        Self {
            port: port.into(),
            baud: None,
            baud_fallbacks: BAUD_FALLBACKS.to_vec(),
            mode: ModeSelect::Typical,
            motor_pwm: None,
            timeouts: Timeouts::default(),
        }
    }
}

/// Why the port could not be opened.
#[derive(Debug, Error)]
pub enum OpenError {
    /// EACCES: the user is not allowed on the device.
    #[error(
        "permission denied opening {path}: add the user to the 'dialout' group \
         (sudo usermod -aG dialout $USER, then log in again) or install a udev rule"
    )]
    PermissionDenied {
        /// Port.
        path: PathBuf,
    },
    /// The path does not exist (unplugged, or a wrong path).
    #[error("serial port {path} does not exist (unplugged?)")]
    NotFound {
        /// Port.
        path: PathBuf,
    },
    /// Another process holds the port.
    #[error("serial port {path} is busy (another process has it open)")]
    Busy {
        /// Port.
        path: PathBuf,
    },
    /// Anything else.
    #[error("cannot open serial port {path}: {source}")]
    Other {
        /// Port.
        path: PathBuf,
        /// Cause.
        #[source]
        source: serialport::Error,
    },
}

/// Errors of a session. Timeouts are distinct variants.
#[derive(Debug, Error)]
pub enum SessionError {
    /// Opening failed.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The peer went away (EOF, BrokenPipe, EIO: unplugged).
    #[error("serial device disconnected: {0}")]
    Disconnected(#[source] io::Error),
    /// Another I/O error on the port.
    #[error("serial I/O error: {0}")]
    Io(#[source] io::Error),
    /// No descriptor for a request in time.
    #[error("timeout: no response descriptor to {request} within {timeout:?} ({garbage} other bytes received)")]
    NoDescriptor {
        /// Request name.
        request: &'static str,
        /// Timeout.
        timeout: Duration,
        /// Bytes received that were not a matching descriptor.
        garbage: u64,
    },
    /// Descriptor came, payload did not.
    #[error("timeout: incomplete answer to {request} within {timeout:?}")]
    NoPayload {
        /// Request name.
        request: &'static str,
        /// Timeout.
        timeout: Duration,
    },
    /// Scanning, but no complete revolution in time.
    #[error("timeout: no complete revolution within {timeout:?} ({stats:?})")]
    NoRevolution {
        /// Timeout.
        timeout: Duration,
        /// Decoder counters at the time.
        stats: DecodeStats,
    },
    /// No GET_INFO answer at any tried rate, but bytes came: a wrong baud rate.
    #[error(
        "no valid response at baud {tried:?}: received {garbage} bytes of garbage. \
         This is what a wrong baud rate looks like (the A3 talks at 256000, A1/most A2 at 115200): \
         check --baud"
    )]
    WrongBaud {
        /// Rates tried.
        tried: Vec<u32>,
        /// Garbage bytes seen.
        garbage: u64,
    },
    /// No byte at all at any rate.
    #[error(
        "the device does not answer at baud {tried:?} (no bytes at all): check power, the cable, \
         the baud rate (--baud) and that {port} is the LiDAR"
    )]
    Silent {
        /// Rates tried.
        tried: Vec<u32>,
        /// Port.
        port: PathBuf,
    },
    /// Bad descriptor.
    #[error("bad descriptor: {0}")]
    Descriptor(#[from] DescriptorError),
    /// Bad answer payload.
    #[error("bad answer: {0}")]
    Answer(#[from] AnswerError),
    /// Request encoding failed (a bad configured value).
    #[error("bad request: {0}")]
    Encode(#[from] EncodeError),
    /// Health stays Error after RESET.
    #[error("hardware fault: health Error (code 0x{error_code:04X}) persists after RESET")]
    HardwareFault {
        /// Device error code.
        error_code: u16,
    },
    /// The configured mode does not exist.
    #[error("scan mode {wanted} not offered by the device (modes: {available})")]
    ModeNotFound {
        /// What was asked for.
        wanted: String,
        /// What exists.
        available: String,
    },
    /// The mode's answer type has no decoder.
    #[error("unsupported measurement format 0x{0:02X}")]
    UnsupportedFormat(u8),
}

impl SessionError {
    /// Timeouts (the device is there but did not deliver in time).
    pub fn is_timeout(&self) -> bool {
        matches!(
            self,
            SessionError::NoDescriptor { .. }
                | SessionError::NoPayload { .. }
                | SessionError::NoRevolution { .. }
        )
    }

    /// Errors that retrying cannot fix (configuration): the supervisor gives up.
    pub fn is_permanent(&self) -> bool {
        matches!(
            self,
            SessionError::Open(OpenError::PermissionDenied { .. })
                | SessionError::ModeNotFound { .. }
                | SessionError::UnsupportedFormat(_)
                | SessionError::Encode(_)
        )
    }

    /// The port path is absent: poll for it quickly.
    pub fn is_absent(&self) -> bool {
        matches!(self, SessionError::Open(OpenError::NotFound { .. }))
    }
}

fn classify_io(e: io::Error) -> SessionError {
    use io::ErrorKind as K;
    match e.kind() {
        K::BrokenPipe
        | K::UnexpectedEof
        | K::ConnectionReset
        | K::ConnectionAborted
        | K::NotConnected => SessionError::Disconnected(e),
        _ if e.raw_os_error() == Some(libc::EIO) || e.raw_os_error() == Some(libc::ENXIO) => {
            SessionError::Disconnected(e)
        }
        // serialport maps a poll error without errno to Other("I/O error").
        K::Other => SessionError::Disconnected(e),
        _ => SessionError::Io(e),
    }
}

/// The byte link under a session: a serial port, or anything that behaves like one.
pub trait Link: Read + Write + Send {
    /// Discards buffered input.
    fn clear_input(&mut self) -> io::Result<()>;
    /// Sets the DTR line (fails with ENOTTY on a pty).
    fn set_dtr(&mut self, level: bool) -> io::Result<()>;
    /// Changes the baud rate.
    fn set_baud(&mut self, baud: u32) -> io::Result<()>;
}

impl Link for Box<dyn serialport::SerialPort> {
    fn clear_input(&mut self) -> io::Result<()> {
        self.clear(serialport::ClearBuffer::Input)
            .map_err(io::Error::from)
    }
    fn set_dtr(&mut self, level: bool) -> io::Result<()> {
        self.write_data_terminal_ready(level)
            .map_err(io::Error::from)
    }
    fn set_baud(&mut self, baud: u32) -> io::Result<()> {
        self.set_baud_rate(baud).map_err(io::Error::from)
    }
}

/// Opens a serial port 8N1, no flow control, with a short read timeout.
pub fn open_port(
    path: &Path,
    baud: u32,
    poll: Duration,
) -> Result<Box<dyn serialport::SerialPort>, OpenError> {
    let p = path.to_string_lossy().into_owned();
    serialport::new(p, baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(poll)
        .dtr_on_open(false)
        .open()
        .map_err(|e| {
            let io_kind = match &e.kind {
                serialport::ErrorKind::Io(k) => Some(*k),
                _ => None,
            };
            let msg = e.description.to_lowercase();
            match (io_kind, e.kind) {
                (Some(io::ErrorKind::PermissionDenied), _) => {
                    OpenError::PermissionDenied { path: path.into() }
                }
                (Some(io::ErrorKind::NotFound), _) | (_, serialport::ErrorKind::NoDevice)
                    if !path.exists() =>
                {
                    OpenError::NotFound { path: path.into() }
                }
                _ if msg.contains("permission denied") => {
                    OpenError::PermissionDenied { path: path.into() }
                }
                _ if msg.contains("no such file") => OpenError::NotFound { path: path.into() },
                _ if msg.contains("busy") || msg.contains("temporarily unavailable") => {
                    OpenError::Busy { path: path.into() }
                }
                _ => OpenError::Other {
                    path: path.into(),
                    source: e,
                },
            }
        })
}

/// What the connect sequence learned.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceReport {
    /// GET_INFO.
    pub info: DeviceInfo,
    /// Model table entry.
    pub model: ModelSpec,
    /// GET_HEALTH (after a RESET if one was needed).
    pub health: Health,
    /// Whether a RESET was sent for a health error.
    pub was_reset: bool,
    /// Baud rate that answered.
    pub baud: u32,
    /// Scan modes (enumerated with GET_LIDAR_CONF, or synthesised on old firmware).
    pub modes: Vec<ScanModeInfo>,
    /// The typical mode id.
    pub typical_mode: u16,
    /// GET_SAMPLERATE (firmware >= 1.17).
    pub sample_rate: Option<SampleRate>,
}

impl DeviceReport {
    /// Human-readable lines (for `--probe` and the start-up log).
    pub fn describe(&self) -> String {
        let mut s = format!(
            "model: {} (0x{:02X})\nfirmware: {}\nhardware: {}\nserial: {}\nbaud: {}\nhealth: {:?} (error code 0x{:04X}){}\n",
            self.model.name(),
            self.info.model,
            self.info.firmware_string(),
            self.info.hardware,
            self.info.serial_hex(),
            self.baud,
            self.health.status,
            self.health.error_code,
            if self.was_reset { " after RESET" } else { "" }
        );
        if let Some(r) = self.sample_rate {
            s += &format!(
                "sample rate: standard {} us, express {} us\n",
                r.standard_us, r.express_us
            );
        }
        s += "scan modes:\n";
        for m in &self.modes {
            s += &format!(
                "  {} {:<12} {:>7.2} us/sample ({:>5.0} samples/s), max {:.1} m, answer 0x{:02X}{}\n",
                m.id,
                m.name,
                m.us_per_sample,
                m.sample_rate_hz(),
                m.max_distance_m,
                m.answer_type,
                if m.id == self.typical_mode { "  [typical]" } else { "" }
            );
        }
        s
    }
}

/// A revolution with its timing, as the session delivers it.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedRevolution {
    /// Nodes and losses.
    pub revolution: Revolution,
    /// CLOCK_MONOTONIC ns of the revolution's first sample slot: the
    /// device's acquisition time from the timestamp filter
    /// ([`super::timestamp`]), not the host's read time.
    pub stamp_start_ns: u64,
    /// Microseconds per sample: the device's sample period as the timestamp
    /// filter measures it on the host's clock (the mode's nominal period
    /// until it has measured it).
    pub us_per_sample: f64,
    /// The decoder's counters when the revolution completed.
    pub decode: DecodeStats,
}

impl TimedRevolution {
    /// CLOCK_MONOTONIC ns of the last sample.
    pub fn stamp_end_ns(&self) -> u64 {
        let last = self.revolution.nodes.last().map(|n| n.index).unwrap_or(0);
        self.stamp_start_ns + (last as f64 * self.us_per_sample * 1e3) as u64
    }
}

/// CLOCK_MONOTONIC now, in ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A device session. The type parameter `S` is where it is in the connect
/// sequence, so calls out of order do not compile: an [`Idle`] session (port
/// open) can only [`handshake`](Session::handshake), which gives a [`Ready`]
/// one (the device is identified: [`Session::report`]), which can
/// [`start_scan`](Session::start_scan) into a [`Scanning`] one
/// ([`Session::next_revolution`]); [`Session::stop`] goes back to `Ready`.
pub struct Session<L: Link = Box<dyn serialport::SerialPort>, S = Idle> {
    link: L,
    cfg: SessionConfig,
    rx: Vec<u8>,
    state: S,
}

/// Session state: the port is open, the device not yet identified.
#[derive(Debug)]
pub struct Idle;

/// Session state: the connect sequence ran; the device is known.
#[derive(Debug)]
pub struct Ready {
    report: DeviceReport,
}

/// Session state: a scan is streaming.
pub struct Scanning {
    report: DeviceReport,
    scan: ScanState,
}

struct ScanState {
    mode: ScanModeInfo,
    decoder: Box<dyn Decoder>,
    assembler: RevolutionAssembler,
    events: Vec<Event>,
    got_first: bool,
    /// Arrival times against the device's sample count.
    filter: StampFilter,
    marks: Vec<PacketMark>,
    /// Sample index and stamp of the last sample of the last revolution.
    last_end: Option<(u64, f64)>,
}

const BUF: usize = 4096;

impl Session {
    /// Opens the configured port at the configured (or default) rate.
    pub fn open(cfg: &SessionConfig) -> Result<Self, SessionError> {
        let baud = cfg.baud.unwrap_or(A3_BAUD);
        let port = open_port(&cfg.port, baud, cfg.timeouts.poll)?;
        Ok(Session::with_link(port, cfg.clone()))
    }

    /// Opens and runs the connect sequence.
    pub fn connect(
        cfg: &SessionConfig,
    ) -> Result<Session<Box<dyn serialport::SerialPort>, Ready>, SessionError> {
        Self::open(cfg)?.handshake()
    }
}

impl<L: Link> Session<L, Idle> {
    /// A session over an already open link.
    pub fn with_link(link: L, cfg: SessionConfig) -> Self {
        Self {
            link,
            cfg,
            rx: Vec::with_capacity(BUF),
            state: Idle,
        }
    }
}

impl<L: Link> Session<L, Ready> {
    /// What the connect sequence learned.
    pub fn report(&self) -> &DeviceReport {
        &self.state.report
    }

    /// STOP and motor off (best effort).
    pub fn stop(mut self) -> Result<Self, SessionError> {
        let motor = self.state.report.model.motor;
        self.stop_device(motor)?;
        Ok(self)
    }
}

impl<L: Link> Session<L, Scanning> {
    /// What the connect sequence learned.
    pub fn report(&self) -> &DeviceReport {
        &self.state.report
    }

    /// The active scan mode.
    pub fn mode(&self) -> &ScanModeInfo {
        &self.state.scan.mode
    }

    /// Decoder counters of the active scan.
    pub fn decode_stats(&self) -> DecodeStats {
        self.state.scan.decoder.stats()
    }

    /// STOP and motor off (best effort); the session is `Ready` again.
    pub fn stop(mut self) -> Result<Session<L, Ready>, SessionError> {
        let motor = self.state.report.model.motor;
        self.stop_device(motor)?;
        let report = self.state.report;
        Ok(Session {
            link: self.link,
            cfg: self.cfg,
            rx: self.rx,
            state: Ready { report },
        })
    }
}

impl<L: Link, S> Session<L, S> {
    /// Gives the link back.
    pub fn into_link(self) -> L {
        self.link
    }

    fn send(&mut self, req: &Request) -> Result<(), SessionError> {
        let bytes = req.encode()?;
        debug!(?req, "send");
        self.link.write_all(&bytes).map_err(classify_io)?;
        self.link.flush().map_err(classify_io)?;
        Ok(())
    }

    /// Reads what is available into `rx` (waits up to the poll timeout).
    /// Returns the bytes read; 0 on a timeout.
    fn fill(&mut self) -> Result<usize, SessionError> {
        let mut buf = [0u8; BUF];
        match self.link.read(&mut buf) {
            Ok(0) => Err(SessionError::Disconnected(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "end of file on the serial port",
            ))),
            Ok(n) => {
                self.rx.extend_from_slice(&buf[..n]);
                Ok(n)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(classify_io(e)),
        }
    }

    /// Reads and discards input until the line is quiet for `quiet` (bounded).
    fn drain(&mut self, quiet: Duration, max: Duration) -> Result<u64, SessionError> {
        let start = Instant::now();
        let mut last = Instant::now();
        let mut n = self.rx.len() as u64;
        self.rx.clear();
        while start.elapsed() < max {
            let got = self.fill()?;
            n += got as u64;
            self.rx.clear();
            if got > 0 {
                last = Instant::now();
            } else if last.elapsed() >= quiet {
                break;
            }
        }
        if let Err(e) = self.link.clear_input() {
            debug!("clear input: {e}");
        }
        Ok(n)
    }

    /// STOP, wait, and flush whatever a still-streaming device or a banner left.
    fn stop_and_flush(&mut self) -> Result<u64, SessionError> {
        self.send(&Request::Stop)?;
        std::thread::sleep(self.cfg.timeouts.after_stop);
        self.drain(Duration::from_millis(30), Duration::from_millis(500))
    }

    /// Sends a request and waits for its descriptor and (single) payload.
    /// Descriptors of other types (stale stream bytes that look like one) are skipped.
    fn query(
        &mut self,
        req: &Request,
        name: &'static str,
        timeout: Duration,
    ) -> Result<(Descriptor, Vec<u8>), SessionError> {
        self.rx.clear();
        self.send(req)?;
        let deadline = Instant::now() + timeout;
        let mut hunter = DescriptorHunter::new();
        let mut garbage = 0u64;
        let expected = req.expected_answer();
        let desc = loop {
            let (used, d) = hunter.feed(&self.rx);
            self.rx.drain(..used);
            match d {
                Some(Ok(d)) if expected.is_none_or(|e| e == d.data_type) => {
                    d.check(expected)?;
                    break d;
                }
                Some(_) => garbage += 7,
                None => {}
            }
            if Instant::now() >= deadline {
                return Err(SessionError::NoDescriptor {
                    request: name,
                    timeout,
                    garbage: garbage + hunter.skipped(),
                });
            }
            self.fill()?;
        };
        if desc.mode == SendMode::Multiple {
            return Ok((desc, Vec::new()));
        }
        let len = desc.len as usize;
        while self.rx.len() < len {
            if Instant::now() >= deadline {
                return Err(SessionError::NoPayload {
                    request: name,
                    timeout,
                });
            }
            self.fill()?;
        }
        let payload: Vec<u8> = self.rx.drain(..len).collect();
        Ok((desc, payload))
    }

    fn get_conf(&mut self, conf_type: u32, mode: Option<u16>) -> Result<Vec<u8>, SessionError> {
        let t = self.cfg.timeouts.response;
        let (_, p) = self.query(
            &Request::GetLidarConf { conf_type, mode },
            "GET_LIDAR_CONF",
            t,
        )?;
        Ok(p)
    }

    /// GET_INFO at the current rate with a retry; `Ok(None)` on timeouts.
    fn probe_info(&mut self) -> Result<(Option<DeviceInfo>, u64), SessionError> {
        let mut garbage = 0;
        for _ in 0..2 {
            match self.query(&Request::GetInfo, "GET_INFO", self.cfg.timeouts.probe) {
                Ok((_, p)) => return Ok((Some(DeviceInfo::parse(&p)?), garbage)),
                Err(SessionError::NoDescriptor { garbage: g, .. }) => garbage += g,
                Err(SessionError::NoPayload { .. }) => garbage += 1,
                Err(e) => return Err(e),
            }
        }
        Ok((None, garbage))
    }

    fn enumerate_modes(&mut self) -> Result<(Vec<ScanModeInfo>, u16), SessionError> {
        let count = conf_u16(
            conf::SCAN_MODE_COUNT,
            &self.get_conf(conf::SCAN_MODE_COUNT, None)?,
        )?;
        let typical = conf_u16(
            conf::SCAN_MODE_TYPICAL,
            &self.get_conf(conf::SCAN_MODE_TYPICAL, None)?,
        )?;
        let mut modes = Vec::new();
        for id in 0..count {
            let us = q8(conf_u32(
                conf::SCAN_MODE_US_PER_SAMPLE,
                &self.get_conf(conf::SCAN_MODE_US_PER_SAMPLE, Some(id))?,
            )?);
            let dist = q8(conf_u32(
                conf::SCAN_MODE_MAX_DISTANCE,
                &self.get_conf(conf::SCAN_MODE_MAX_DISTANCE, Some(id))?,
            )?);
            let ty = conf_u8(
                conf::SCAN_MODE_ANS_TYPE,
                &self.get_conf(conf::SCAN_MODE_ANS_TYPE, Some(id))?,
            )?;
            let name = conf_string(
                conf::SCAN_MODE_NAME,
                &self.get_conf(conf::SCAN_MODE_NAME, Some(id))?,
            )?;
            modes.push(ScanModeInfo {
                id,
                name,
                us_per_sample: us,
                max_distance_m: dist,
                answer_type: ty,
            });
        }
        Ok((modes, typical))
    }

    fn choose_mode(&self, r: &DeviceReport) -> Result<ScanModeInfo, SessionError> {
        let found = match &self.cfg.mode {
            ModeSelect::Typical => r
                .modes
                .iter()
                .find(|m| m.id == r.typical_mode)
                .or(r.modes.first()),
            ModeSelect::Id(id) => r.modes.iter().find(|m| m.id == *id),
            ModeSelect::Name(n) => r.modes.iter().find(|m| m.name.eq_ignore_ascii_case(n)),
        };
        found.cloned().ok_or_else(|| SessionError::ModeNotFound {
            wanted: format!("{:?}", self.cfg.mode),
            available: r
                .modes
                .iter()
                .map(|m| format!("{} {}", m.id, m.name))
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    fn start_motor(&mut self, motor: MotorControl, has_conf: bool) -> Result<(), SessionError> {
        match motor {
            MotorControl::Dtr => {
                if let Err(e) = self.link.set_dtr(false) {
                    debug!("DTR motor control failed: {e}");
                }
            }
            MotorControl::Pwm => {
                let flag = match self.query(
                    &Request::GetAccBoardFlag,
                    "GET_ACC_BOARD_FLAG",
                    Duration::from_millis(500),
                ) {
                    Ok((_, p)) if p.len() >= 4 => u32::from_le_bytes([p[0], p[1], p[2], p[3]]),
                    Ok(_) => 0,
                    Err(e) if e.is_timeout() => 0,
                    Err(e) => return Err(e),
                };
                if flag & ACC_BOARD_FLAG_MOTOR_PWM != 0 {
                    let pwm = match self.cfg.motor_pwm {
                        Some(p) => p,
                        None if has_conf => match self.get_conf(conf::DESIRED_ROT_FREQ, None) {
                            Ok(v) => {
                                match super::protocol::conf_value(conf::DESIRED_ROT_FREQ, &v) {
                                    Ok(b) if b.len() >= 4 => u16::from_le_bytes([b[2], b[3]]),
                                    _ => DEFAULT_MOTOR_PWM,
                                }
                            }
                            Err(e) if e.is_timeout() => DEFAULT_MOTOR_PWM,
                            Err(e) => return Err(e),
                        },
                        None => DEFAULT_MOTOR_PWM,
                    };
                    self.send(&Request::SetMotorPwm(pwm))?;
                    std::thread::sleep(Duration::from_millis(10));
                } else if let Err(e) = self.link.set_dtr(false) {
                    debug!("no PWM adapter; DTR motor control failed: {e}");
                }
            }
            MotorControl::Rpm => {
                let rpm = self.cfg.motor_pwm.unwrap_or(600);
                self.send(&Request::HqMotorSpeed(rpm))?;
            }
        }
        Ok(())
    }

    /// STOP and motor off (best effort).
    fn stop_device(&mut self, motor: MotorControl) -> Result<(), SessionError> {
        self.send(&Request::Stop)?;
        std::thread::sleep(Duration::from_millis(2));
        match motor {
            MotorControl::Pwm => self.send(&Request::SetMotorPwm(0))?,
            MotorControl::Rpm => self.send(&Request::HqMotorSpeed(0))?,
            MotorControl::Dtr => {
                if let Err(e) = self.link.set_dtr(true) {
                    debug!("DTR: {e}");
                }
            }
        }
        Ok(())
    }
}

impl<L: Link> Session<L, Idle> {
    /// The connect sequence (docs/design.md §3.6): DTR cleared, STOP + flush, GET_INFO
    /// (with the baud fallback), GET_HEALTH (RESET on Error), scan-mode
    /// enumeration. Does not start the motor or a scan.
    pub fn handshake(mut self) -> Result<Session<L, Ready>, SessionError> {
        if let Err(e) = self.link.set_dtr(false) {
            // ENOTTY on a pty; harmless on A2/A3.
            debug!("clearing DTR failed (not a real serial port?): {e}");
        }
        let first = self.cfg.baud.unwrap_or(A3_BAUD);
        let mut rates = vec![first];
        for &b in &self.cfg.baud_fallbacks {
            if !rates.contains(&b) {
                rates.push(b);
            }
        }
        let mut tried = Vec::new();
        let mut garbage = 0u64;
        let mut found = None;
        for &baud in &rates {
            if baud != first || !tried.is_empty() {
                self.link.set_baud(baud).map_err(classify_io)?;
            }
            tried.push(baud);
            garbage += self.stop_and_flush()?;
            let (info, g) = self.probe_info()?;
            garbage += g;
            if let Some(info) = info {
                if baud != first {
                    warn!(
                        configured = first,
                        answered = baud,
                        "the device answered at another baud rate"
                    );
                }
                found = Some((info, baud));
                break;
            }
        }
        let Some((info, baud)) = found else {
            return Err(if garbage > 0 {
                SessionError::WrongBaud { tried, garbage }
            } else {
                SessionError::Silent {
                    tried,
                    port: self.cfg.port.clone(),
                }
            });
        };
        let model = ModelSpec::from_model_byte(info.model);
        let t = self.cfg.timeouts.response;
        let mut health = Health::parse(&self.query(&Request::GetHealth, "GET_HEALTH", t)?.1)?;
        let mut was_reset = false;
        if health.status == HealthStatus::Error {
            warn!(
                code = health.error_code,
                "device in Protection Stop: sending RESET"
            );
            self.send(&Request::Reset)?;
            was_reset = true;
            std::thread::sleep(self.cfg.timeouts.after_reset);
            self.drain(Duration::from_millis(50), Duration::from_secs(1))?;
            health = Health::parse(&self.query(&Request::GetHealth, "GET_HEALTH", t)?.1)?;
            if health.status == HealthStatus::Error {
                return Err(SessionError::HardwareFault {
                    error_code: health.error_code,
                });
            }
        }
        if health.status == HealthStatus::Warning {
            warn!(code = health.error_code, "device health: Warning");
        }
        let sample_rate = if info.has_express() {
            match self.query(&Request::GetSampleRate, "GET_SAMPLERATE", t) {
                Ok((_, p)) => Some(SampleRate::parse(&p)?),
                Err(e) if e.is_timeout() => None,
                Err(e) => return Err(e),
            }
        } else {
            None
        };
        let (modes, typical_mode) = if info.has_lidar_conf() {
            self.enumerate_modes()?
        } else {
            // Old firmware: Standard, and Express from 1.17 (docs/design.md §3.2).
            let sr = sample_rate.unwrap_or(SampleRate {
                standard_us: 476,
                express_us: 0,
            });
            let mut m = vec![ScanModeInfo {
                id: 0,
                name: "Standard".into(),
                us_per_sample: sr.standard_us as f64,
                max_distance_m: 8.0,
                answer_type: ans::MEASUREMENT,
            }];
            if info.has_express() && sr.express_us > 0 {
                m.push(ScanModeInfo {
                    id: 0,
                    name: "Express".into(),
                    us_per_sample: sr.express_us as f64,
                    max_distance_m: 8.0,
                    answer_type: ans::CAPSULED,
                });
            }
            (m, 0)
        };
        let report = DeviceReport {
            info,
            model,
            health,
            was_reset,
            baud,
            modes,
            typical_mode,
            sample_rate,
        };
        Ok(Session {
            link: self.link,
            cfg: self.cfg,
            rx: self.rx,
            state: Ready { report },
        })
    }
}

impl<L: Link> Session<L, Ready> {
    /// Starts the motor and the configured scan; checks the descriptor.
    pub fn start_scan(mut self) -> Result<Session<L, Scanning>, SessionError> {
        let mode = self.choose_mode(&self.state.report)?;
        let mut decoder = decoder_for(mode.answer_type, mode.us_per_sample)
            .ok_or(SessionError::UnsupportedFormat(mode.answer_type))?;
        let mode_ns_per_sample = mode.us_per_sample * 1e3;
        let (motor, has_conf) = (
            self.state.report.model.motor,
            self.state.report.info.has_lidar_conf(),
        );
        self.start_motor(motor, has_conf)?;
        let req = mode.start_request();
        let (desc, _) = self.query(&req, "scan command", self.cfg.timeouts.response)?;
        if desc.data_type != mode.answer_type {
            return Err(DescriptorError::UnexpectedType {
                expected: mode.answer_type,
                got: desc.data_type,
            }
            .into());
        }
        desc.check(Some(mode.answer_type))?;
        decoder.reset();
        let baud = self.state.report.baud as f64;
        // The least time from a packet's first sample to the arrival of its
        // last byte: the packet's own acquisition (the device sends it once
        // all its samples are measured) plus its transfer at the line rate
        // (10 bits a byte, 8N1).
        let n = decoder.samples_per_packet() as f64;
        let transfer_ns = decoder.packet_len() as f64 * 10.0 / baud * 1e9;
        let latency_ns = transfer_ns + n * mode.us_per_sample * 1e3;
        info!(mode = %mode.name, id = mode.id, answer = format!("0x{:02X}", mode.answer_type), "scanning");
        let scan = ScanState {
            mode,
            decoder,
            assembler: RevolutionAssembler::new(),
            events: Vec::new(),
            got_first: false,
            filter: StampFilter::new(mode_ns_per_sample, latency_ns),
            marks: Vec::new(),
            last_end: None,
        };
        let rest = std::mem::take(&mut self.rx);
        let mut s = Session {
            link: self.link,
            cfg: self.cfg,
            rx: Vec::with_capacity(BUF),
            state: Scanning {
                report: self.state.report,
                scan,
            },
        };
        // Bytes after the descriptor are measurements.
        let t = monotonic_ns();
        let _ = s.feed(&rest, t);
        Ok(s)
    }
}

impl<L: Link> Session<L, Scanning> {
    /// Feeds measurement bytes; returns the first completed revolution, and
    /// keeps later ones queued in the assembler's event buffer.
    fn feed(&mut self, data: &[u8], arrival_ns: u64) -> Option<TimedRevolution> {
        let st = &mut self.state.scan;
        st.decoder.push(data, &mut st.events);
        st.decoder.take_marks(&mut st.marks);
        for m in st.marks.drain(..) {
            st.filter.observe(m.first_sample, m.epoch, arrival_ns);
        }
        let mut done = None;
        let mut consumed = 0;
        for (i, ev) in st.events.iter().enumerate() {
            if let Some(rev) = st.assembler.push(ev) {
                done = Some(rev);
                consumed = i + 1;
                break;
            }
            consumed = i + 1;
        }
        st.events.drain(..consumed);
        done.map(|revolution| {
            // The device's acquisition time of the revolution's first sample,
            // from the filter over every packet's arrival so far (the
            // revolution's own packets included).
            let nominal_us = st.mode.us_per_sample;
            let (start, us) = match st.filter.stamp(revolution.first_sample) {
                Some(t) => {
                    let period = st.filter.period_ns();
                    let last = revolution.nodes.last().map(|n| n.index).unwrap_or(0) as f64;
                    let first = revolution.first_sample;
                    // Stamps stay monotonic from sample to sample: when the
                    // filter's line came down (it found a less delayed
                    // packet), this revolution starts right after the last
                    // one and its samples are spaced up to MAX_SLEW closer,
                    // so that its end meets the line again.
                    let (start, per) = match st.last_end {
                        Some((li, le)) if first > li => {
                            let min_start = le + (first - li) as f64 * period * (1.0 - MAX_SLEW);
                            let t = t as f64;
                            if t >= min_start || last < 1.0 {
                                (t.max(min_start), period)
                            } else {
                                let target_end = t + last * period;
                                let per = ((target_end - min_start) / last)
                                    .clamp(period * (1.0 - MAX_SLEW), period);
                                (min_start, per)
                            }
                        }
                        _ => (t as f64, period),
                    };
                    st.last_end = Some((first + last as u64, start + last * per));
                    (start.max(0.0) as u64, per / 1e3)
                }
                // No packet observed (cannot happen once nodes were decoded):
                // back from this chunk's arrival.
                None => {
                    let span = revolution.span() as f64 * nominal_us * 1e3;
                    (arrival_ns.saturating_sub(span as u64), nominal_us)
                }
            };
            TimedRevolution {
                revolution,
                stamp_start_ns: start,
                us_per_sample: us,
                decode: st.decoder.stats(),
            }
        })
    }

    /// Waits for the next complete revolution.
    pub fn next_revolution(&mut self) -> Result<TimedRevolution, SessionError> {
        let timeout = if self.state.scan.got_first {
            self.cfg.timeouts.revolution
        } else {
            self.cfg.timeouts.first_revolution
        };
        let deadline = Instant::now() + timeout;
        // Revolutions already complete in the buffered events.
        if let Some(r) = self.feed(&[], monotonic_ns()) {
            return Ok(self.got(r));
        }
        loop {
            if Instant::now() >= deadline {
                let stats = self.decode_stats();
                return Err(SessionError::NoRevolution { timeout, stats });
            }
            let n = self.fill()?;
            if n == 0 {
                continue;
            }
            let t = monotonic_ns();
            let data = std::mem::take(&mut self.rx);
            if let Some(r) = self.feed(&data, t) {
                return Ok(self.got(r));
            }
        }
    }

    fn got(&mut self, r: TimedRevolution) -> TimedRevolution {
        self.state.scan.got_first = true;
        r
    }
}

/// Reconnect timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconnectPolicy {
    /// First wait after a failure.
    pub initial: Duration,
    /// Longest wait when the device answers but fails.
    pub max: Duration,
    /// Longest wait while the port path is absent (unplugged): opening a
    /// missing path is cheap, and a replug should be picked up quickly.
    pub max_when_absent: Duration,
}

impl Default for ReconnectPolicy {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(250),
            max: Duration::from_secs(5),
            max_when_absent: Duration::from_millis(500),
        }
    }
}

/// What the supervisor reports to its caller.
#[derive(Debug)]
pub enum SupervisorEvent<'a> {
    /// Connected and scanning (first connect or a reconnect).
    Connected {
        /// Device report.
        report: &'a DeviceReport,
        /// Mode scanning.
        mode: &'a ScanModeInfo,
        /// Connects so far, this one included.
        connects: u64,
    },
    /// A revolution.
    Revolution(&'a TimedRevolution, &'a ScanModeInfo),
    /// The session failed; the supervisor will retry after `retry_in`.
    Failed {
        /// Why.
        error: &'a SessionError,
        /// Wait before the next attempt.
        retry_in: Duration,
    },
}

/// Runs sessions until `stop` is set: connects, streams revolutions to `sink`,
/// and on any non-permanent error drops the port, waits with exponential
/// backoff and reconnects by the same path. Returns `Err` only for permanent
/// errors (permission, unknown mode). Health errors are answered by RESET
/// inside the connect sequence; revolution timeouts restart the session.
pub fn supervise(
    cfg: &SessionConfig,
    policy: ReconnectPolicy,
    stop: &AtomicBool,
    mut sink: impl FnMut(SupervisorEvent<'_>),
) -> Result<(), SessionError> {
    let mut delay = policy.initial;
    let mut connects = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let err = match run_once(cfg, stop, &mut connects, &mut sink, &mut delay, policy) {
            Ok(()) => return Ok(()),
            Err(e) => e,
        };
        if err.is_permanent() {
            return Err(err);
        }
        let cap = if err.is_absent() {
            policy.max_when_absent
        } else {
            policy.max
        };
        let wait = delay.min(cap);
        sink(SupervisorEvent::Failed {
            error: &err,
            retry_in: wait,
        });
        sleep_unless(stop, wait);
        delay = (delay * 2).min(policy.max);
    }
    Ok(())
}

fn run_once(
    cfg: &SessionConfig,
    stop: &AtomicBool,
    connects: &mut u64,
    sink: &mut impl FnMut(SupervisorEvent<'_>),
    delay: &mut Duration,
    policy: ReconnectPolicy,
) -> Result<(), SessionError> {
    let mut s = Session::connect(cfg)?.start_scan()?;
    *connects += 1;
    let mode = s.mode().clone();
    let report = s.report().clone();
    sink(SupervisorEvent::Connected {
        report: &report,
        mode: &mode,
        connects: *connects,
    });
    while !stop.load(Ordering::Relaxed) {
        let rev = s.next_revolution()?;
        *delay = policy.initial;
        sink(SupervisorEvent::Revolution(&rev, &mode));
    }
    if let Err(e) = s.stop() {
        debug!("stop at exit: {e}");
    }
    Ok(())
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let end = Instant::now() + d;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if now >= end {
            break;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}
