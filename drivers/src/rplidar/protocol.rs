//! The RPLIDAR request/response protocol, without any I/O: request encoding
//! with checksums, response descriptors, and the INFO, HEALTH, SAMPLERATE,
//! LIDAR_CONF and ACC_BOARD_FLAG answers (docs/design.md §3.1, §3.2).
//!
//! Everything here is pure so it can be tested against the protocol documentation's golden
//! vectors and reused by the emulator (which encodes what the driver decodes).

use thiserror::Error;

/// Start flag of every request.
pub const REQUEST_SYNC: u8 = 0xA5;
/// First descriptor sync byte.
pub const DESCRIPTOR_SYNC1: u8 = 0xA5;
/// Second descriptor sync byte.
pub const DESCRIPTOR_SYNC2: u8 = 0x5A;
/// Bytes in a response descriptor.
pub const DESCRIPTOR_LEN: usize = 7;
/// Largest payload a request can carry (its size field is one byte).
pub const MAX_REQUEST_PAYLOAD: usize = 255;
/// Largest SET_MOTOR_PWM duty value.
pub const MAX_MOTOR_PWM: u16 = 1023;
/// The PWM the SDK 2.x and rplidar_ros fall back to (about 10 Hz on an A3).
pub const DEFAULT_MOTOR_PWM: u16 = 600;

/// Command codes (docs/design.md §3.1).
pub mod cmd {
    /// Leave scanning, laser off. No answer.
    pub const STOP: u8 = 0x25;
    /// Reboot the core. No answer (an ASCII banner follows).
    pub const RESET: u8 = 0x40;
    /// Standard scan (0x81 nodes).
    pub const SCAN: u8 = 0x20;
    /// Scan without the rotation check.
    pub const FORCE_SCAN: u8 = 0x21;
    /// Express scan in a numbered mode.
    pub const EXPRESS_SCAN: u8 = 0x82;
    /// Device info.
    pub const GET_INFO: u8 = 0x50;
    /// Device health.
    pub const GET_HEALTH: u8 = 0x52;
    /// Sample durations (old firmware).
    pub const GET_SAMPLERATE: u8 = 0x59;
    /// Configuration query (scan modes).
    pub const GET_LIDAR_CONF: u8 = 0x84;
    /// Motor PWM through the adapter board (A2/A3).
    pub const SET_MOTOR_PWM: u8 = 0xF0;
    /// Adapter board capabilities.
    pub const GET_ACC_BOARD_FLAG: u8 = 0xFF;
    /// Motor speed in rpm (ToF models).
    pub const HQ_MOTOR_SPEED_CTRL: u8 = 0xA8;
}

/// Answer types of the descriptor's last byte (docs/design.md §3.1).
pub mod ans {
    /// GET_INFO answer.
    pub const DEVINFO: u8 = 0x04;
    /// GET_HEALTH answer.
    pub const DEVHEALTH: u8 = 0x06;
    /// GET_SAMPLERATE answer.
    pub const SAMPLE_RATE: u8 = 0x15;
    /// GET_LIDAR_CONF answer.
    pub const GET_LIDAR_CONF: u8 = 0x20;
    /// Standard measurement nodes.
    pub const MEASUREMENT: u8 = 0x81;
    /// Legacy express capsules.
    pub const CAPSULED: u8 = 0x82;
    /// HQ capsules (not an A-series format).
    pub const HQ: u8 = 0x83;
    /// Ultra capsules (A3 Boost/Sensitivity/Stability).
    pub const CAPSULED_ULTRA: u8 = 0x84;
    /// Dense capsules.
    pub const DENSE_CAPSULED: u8 = 0x85;
    /// Ultra-dense capsules (not decoded here).
    pub const ULTRA_DENSE_CAPSULED: u8 = 0x86;
    /// GET_ACC_BOARD_FLAG answer.
    pub const ACC_BOARD_FLAG: u8 = 0xFF;
}

/// GET_LIDAR_CONF types (docs/design.md §3.2).
pub mod conf {
    /// u16 rpm, u16 pwm_ref.
    pub const DESIRED_ROT_FREQ: u32 = 0x01;
    /// u16 number of scan modes.
    pub const SCAN_MODE_COUNT: u32 = 0x70;
    /// u32 Q8 microseconds per sample (per mode).
    pub const SCAN_MODE_US_PER_SAMPLE: u32 = 0x71;
    /// u32 Q8 metres (per mode).
    pub const SCAN_MODE_MAX_DISTANCE: u32 = 0x74;
    /// u8 answer type (per mode).
    pub const SCAN_MODE_ANS_TYPE: u32 = 0x75;
    /// u16 recommended mode id.
    pub const SCAN_MODE_TYPICAL: u32 = 0x7C;
    /// NUL-padded ASCII name (per mode).
    pub const SCAN_MODE_NAME: u32 = 0x7F;

    /// Whether a conf type takes the u16 mode id after the type.
    pub fn is_per_mode(conf_type: u32) -> bool {
        matches!(
            conf_type,
            SCAN_MODE_US_PER_SAMPLE | SCAN_MODE_MAX_DISTANCE | SCAN_MODE_ANS_TYPE | SCAN_MODE_NAME
        )
    }
}

/// Errors of request encoding.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum EncodeError {
    /// The payload does not fit the one-byte size field.
    #[error("request payload of {0} bytes exceeds 255")]
    PayloadTooLong(usize),
    /// A payload was given to a command without bit 7 (the device would not read it).
    #[error("command 0x{0:02X} cannot carry a payload (bit 7 clear)")]
    PayloadOnPlainCommand(u8),
    /// PWM above 1023.
    #[error("motor PWM {0} exceeds 1023")]
    PwmOutOfRange(u16),
}

/// Encodes a raw request. Codes with bit 7 set always carry size and checksum
/// (SDK 2.1 rule); the checksum is the XOR of every preceding byte.
pub fn encode_raw(command: u8, payload: &[u8]) -> Result<Vec<u8>, EncodeError> {
    if command & 0x80 == 0 {
        if !payload.is_empty() {
            return Err(EncodeError::PayloadOnPlainCommand(command));
        }
        return Ok(vec![REQUEST_SYNC, command]);
    }
    if payload.len() > MAX_REQUEST_PAYLOAD {
        return Err(EncodeError::PayloadTooLong(payload.len()));
    }
    let mut out = Vec::with_capacity(4 + payload.len());
    out.extend_from_slice(&[REQUEST_SYNC, command, payload.len() as u8]);
    out.extend_from_slice(payload);
    let cs = out.iter().fold(0u8, |a, b| a ^ b);
    out.push(cs);
    Ok(out)
}

/// A request the driver (or a test) sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// STOP.
    Stop,
    /// RESET.
    Reset,
    /// SCAN (standard nodes).
    Scan,
    /// FORCE_SCAN.
    ForceScan,
    /// GET_INFO.
    GetInfo,
    /// GET_HEALTH.
    GetHealth,
    /// GET_SAMPLERATE.
    GetSampleRate,
    /// EXPRESS_SCAN in the device-local mode id (GET_LIDAR_CONF numbering).
    ExpressScan {
        /// Mode id.
        mode: u8,
        /// Working flags (0 by default).
        flags: u16,
        /// Parameter (0).
        param: u16,
    },
    /// GET_LIDAR_CONF of a type, with the mode id for per-mode types.
    GetLidarConf {
        /// `conf::*` type.
        conf_type: u32,
        /// Mode id for per-mode types.
        mode: Option<u16>,
    },
    /// SET_MOTOR_PWM (0 stops).
    SetMotorPwm(u16),
    /// GET_ACC_BOARD_FLAG.
    GetAccBoardFlag,
    /// HQ_MOTOR_SPEED_CTRL in rpm.
    HqMotorSpeed(u16),
}

impl Request {
    /// The command code.
    pub fn code(&self) -> u8 {
        match self {
            Request::Stop => cmd::STOP,
            Request::Reset => cmd::RESET,
            Request::Scan => cmd::SCAN,
            Request::ForceScan => cmd::FORCE_SCAN,
            Request::GetInfo => cmd::GET_INFO,
            Request::GetHealth => cmd::GET_HEALTH,
            Request::GetSampleRate => cmd::GET_SAMPLERATE,
            Request::ExpressScan { .. } => cmd::EXPRESS_SCAN,
            Request::GetLidarConf { .. } => cmd::GET_LIDAR_CONF,
            Request::SetMotorPwm(_) => cmd::SET_MOTOR_PWM,
            Request::GetAccBoardFlag => cmd::GET_ACC_BOARD_FLAG,
            Request::HqMotorSpeed(_) => cmd::HQ_MOTOR_SPEED_CTRL,
        }
    }

    /// The payload bytes.
    pub fn payload(&self) -> Vec<u8> {
        match self {
            Request::ExpressScan { mode, flags, param } => {
                let mut p = vec![*mode];
                p.extend_from_slice(&flags.to_le_bytes());
                p.extend_from_slice(&param.to_le_bytes());
                p
            }
            Request::GetLidarConf { conf_type, mode } => {
                let mut p = conf_type.to_le_bytes().to_vec();
                if let Some(m) = mode {
                    p.extend_from_slice(&m.to_le_bytes());
                }
                p
            }
            Request::SetMotorPwm(v) | Request::HqMotorSpeed(v) => v.to_le_bytes().to_vec(),
            Request::GetAccBoardFlag => vec![0, 0, 0, 0],
            _ => Vec::new(),
        }
    }

    /// Encodes the request as it goes on the wire.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        if let Request::SetMotorPwm(v) = self {
            if *v > MAX_MOTOR_PWM {
                return Err(EncodeError::PwmOutOfRange(*v));
            }
        }
        encode_raw(self.code(), &self.payload())
    }

    /// The answer type a well-behaved device replies with, if any.
    pub fn expected_answer(&self) -> Option<u8> {
        match self {
            Request::GetInfo => Some(ans::DEVINFO),
            Request::GetHealth => Some(ans::DEVHEALTH),
            Request::GetSampleRate => Some(ans::SAMPLE_RATE),
            Request::GetLidarConf { .. } => Some(ans::GET_LIDAR_CONF),
            Request::GetAccBoardFlag => Some(ans::ACC_BOARD_FLAG),
            Request::Scan | Request::ForceScan => Some(ans::MEASUREMENT),
            // The answer type of an express scan depends on the mode.
            _ => None,
        }
    }

    /// Decodes one request from the start of `buf` (used by the emulator).
    /// Returns the request and the bytes consumed, `Ok(None)` when more bytes
    /// are needed, or an error with the bytes to skip.
    pub fn decode(buf: &[u8]) -> Result<Option<(Request, usize)>, (RequestDecodeError, usize)> {
        let Some(&first) = buf.first() else {
            return Ok(None);
        };
        if first != REQUEST_SYNC {
            return Err((RequestDecodeError::NoSync(first), 1));
        }
        let Some(&code) = buf.get(1) else {
            return Ok(None);
        };
        let (payload, used) = if code & 0x80 != 0 {
            let Some(&n) = buf.get(2) else {
                return Ok(None);
            };
            let n = n as usize;
            if buf.len() < 4 + n {
                return Ok(None);
            }
            let cs = buf[..3 + n].iter().fold(0u8, |a, b| a ^ b);
            if cs != buf[3 + n] {
                return Err((RequestDecodeError::Checksum, 1));
            }
            (&buf[3..3 + n], 4 + n)
        } else {
            (&buf[..0], 2)
        };
        let u16_at = |o: usize| -> u16 {
            u16::from_le_bytes([
                payload.get(o).copied().unwrap_or(0),
                payload.get(o + 1).copied().unwrap_or(0),
            ])
        };
        let req = match code {
            cmd::STOP => Request::Stop,
            cmd::RESET => Request::Reset,
            cmd::SCAN => Request::Scan,
            cmd::FORCE_SCAN => Request::ForceScan,
            cmd::GET_INFO => Request::GetInfo,
            cmd::GET_HEALTH => Request::GetHealth,
            cmd::GET_SAMPLERATE => Request::GetSampleRate,
            cmd::EXPRESS_SCAN => Request::ExpressScan {
                mode: payload.first().copied().unwrap_or(0),
                flags: u16_at(1),
                param: u16_at(3),
            },
            cmd::GET_LIDAR_CONF => {
                if payload.len() < 4 {
                    return Err((RequestDecodeError::ShortPayload(code), used));
                }
                let conf_type =
                    u32::from_le_bytes([payload[0], payload[1], payload[2], payload[3]]);
                let mode = (payload.len() >= 6).then(|| u16_at(4));
                Request::GetLidarConf { conf_type, mode }
            }
            cmd::SET_MOTOR_PWM => Request::SetMotorPwm(u16_at(0)),
            cmd::GET_ACC_BOARD_FLAG => Request::GetAccBoardFlag,
            cmd::HQ_MOTOR_SPEED_CTRL => Request::HqMotorSpeed(u16_at(0)),
            other => return Err((RequestDecodeError::UnknownCommand(other), used)),
        };
        Ok(Some((req, used)))
    }
}

/// Why the emulator could not decode a request.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum RequestDecodeError {
    /// A byte other than 0xA5 where a request should start.
    #[error("byte 0x{0:02X} is not a request start")]
    NoSync(u8),
    /// The XOR checksum does not match.
    #[error("request checksum mismatch")]
    Checksum,
    /// The payload is too short for the command.
    #[error("payload too short for command 0x{0:02X}")]
    ShortPayload(u8),
    /// A command code the emulator does not know.
    #[error("unknown command 0x{0:02X}")]
    UnknownCommand(u8),
}

/// Send mode of a descriptor (bits 30-31).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SendMode {
    /// One data packet follows.
    Single,
    /// Packets of the length repeat until the next request.
    Multiple,
}

/// A response descriptor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Descriptor {
    /// Bytes in each data packet.
    pub len: u32,
    /// Single or multiple responses.
    pub mode: SendMode,
    /// Answer type (`ans::*`).
    pub data_type: u8,
}

/// Errors about a descriptor.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum DescriptorError {
    /// Send mode 2 or 3 (reserved).
    #[error("reserved send mode {0} in descriptor")]
    ReservedMode(u8),
    /// The descriptor's answer type is not the one the request expects.
    #[error("expected answer type 0x{expected:02X}, got 0x{got:02X}")]
    UnexpectedType {
        /// Expected type.
        expected: u8,
        /// Received type.
        got: u8,
    },
    /// The length does not match what the answer type needs.
    #[error(
        "answer type 0x{data_type:02X} needs {expected} bytes per packet, descriptor says {got}"
    )]
    BadLength {
        /// Type.
        data_type: u8,
        /// Needed length.
        expected: u32,
        /// Received length.
        got: u32,
    },
}

impl Descriptor {
    /// Parses the 7 descriptor bytes (sync included).
    pub fn parse(b: &[u8; DESCRIPTOR_LEN]) -> Result<Option<Self>, DescriptorError> {
        if b[0] != DESCRIPTOR_SYNC1 || b[1] != DESCRIPTOR_SYNC2 {
            return Ok(None);
        }
        let word = u32::from_le_bytes([b[2], b[3], b[4], b[5]]);
        let mode = match (word >> 30) as u8 {
            0 => SendMode::Single,
            1 => SendMode::Multiple,
            m => return Err(DescriptorError::ReservedMode(m)),
        };
        Ok(Some(Self {
            len: word & 0x3FFF_FFFF,
            mode,
            data_type: b[6],
        }))
    }

    /// Encodes the descriptor (used by the emulator).
    pub fn encode(&self) -> [u8; DESCRIPTOR_LEN] {
        let mode = match self.mode {
            SendMode::Single => 0u32,
            SendMode::Multiple => 1u32,
        };
        let w = (self.len & 0x3FFF_FFFF) | (mode << 30);
        let l = w.to_le_bytes();
        [
            DESCRIPTOR_SYNC1,
            DESCRIPTOR_SYNC2,
            l[0],
            l[1],
            l[2],
            l[3],
            self.data_type,
        ]
    }

    /// The packet length a measurement answer type needs, if it is one.
    pub fn measurement_len(data_type: u8) -> Option<u32> {
        match data_type {
            ans::MEASUREMENT => Some(5),
            ans::CAPSULED | ans::DENSE_CAPSULED => Some(84),
            ans::CAPSULED_ULTRA => Some(132),
            ans::ULTRA_DENSE_CAPSULED => Some(170),
            _ => None,
        }
    }

    /// Checks type and, for measurement and fixed-size answers, the length.
    pub fn check(&self, expected_type: Option<u8>) -> Result<(), DescriptorError> {
        if let Some(e) = expected_type {
            if e != self.data_type {
                return Err(DescriptorError::UnexpectedType {
                    expected: e,
                    got: self.data_type,
                });
            }
        }
        let fixed = match self.data_type {
            ans::DEVINFO => Some(20),
            ans::DEVHEALTH => Some(3),
            ans::SAMPLE_RATE => Some(4),
            t => Self::measurement_len(t),
        };
        if let Some(expected) = fixed {
            if self.len != expected {
                return Err(DescriptorError::BadLength {
                    data_type: self.data_type,
                    expected,
                    got: self.len,
                });
            }
        }
        Ok(())
    }
}

/// Incremental descriptor hunter: scans for `A5 5A`, going back to hunting
/// for `A5` on a mismatch (so leading garbage, a lone `A5`, `A5 A5 5A` and the
/// reset banner are all skipped).
#[derive(Debug, Default, Clone)]
pub struct DescriptorHunter {
    buf: [u8; DESCRIPTOR_LEN],
    have: usize,
    skipped: u64,
}

impl DescriptorHunter {
    /// A fresh hunter.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes skipped while hunting.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Feeds bytes; returns the descriptor (or its error) and how many bytes
    /// of `data` were consumed. Bytes after the descriptor are left to the caller.
    pub fn feed(&mut self, data: &[u8]) -> (usize, Option<Result<Descriptor, DescriptorError>>) {
        for (i, &b) in data.iter().enumerate() {
            match self.have {
                0 => {
                    if b == DESCRIPTOR_SYNC1 {
                        self.buf[0] = b;
                        self.have = 1;
                    } else {
                        self.skipped += 1;
                    }
                }
                1 => {
                    if b == DESCRIPTOR_SYNC2 {
                        self.buf[1] = b;
                        self.have = 2;
                    } else if b == DESCRIPTOR_SYNC1 {
                        self.skipped += 1;
                    } else {
                        self.skipped += 2;
                        self.have = 0;
                    }
                }
                n => {
                    self.buf[n] = b;
                    self.have += 1;
                    if self.have == DESCRIPTOR_LEN {
                        self.have = 0;
                        let r = Descriptor::parse(&self.buf)
                            .map(|d| d.expect("sync bytes were checked while hunting"));
                        return (i + 1, Some(r));
                    }
                }
            }
        }
        (data.len(), None)
    }
}

/// Errors decoding an answer payload.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum AnswerError {
    /// Fewer bytes than the answer needs.
    #[error("answer too short: need {need} bytes, got {got}")]
    TooShort {
        /// Needed.
        need: usize,
        /// Received.
        got: usize,
    },
    /// GET_LIDAR_CONF echoed another type.
    #[error("conf answer echoes type 0x{got:X}, requested 0x{requested:X}")]
    ConfEcho {
        /// Requested type.
        requested: u32,
        /// Echoed type.
        got: u32,
    },
    /// A health status other than 0..=2.
    #[error("unknown health status {0}")]
    UnknownHealth(u8),
}

fn need(b: &[u8], n: usize) -> Result<(), AnswerError> {
    if b.len() < n {
        Err(AnswerError::TooShort {
            need: n,
            got: b.len(),
        })
    } else {
        Ok(())
    }
}

/// GET_INFO answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Model byte (high nibble series, low nibble sub-model).
    pub model: u8,
    /// Firmware major.
    pub firmware_major: u8,
    /// Firmware minor.
    pub firmware_minor: u8,
    /// Hardware version.
    pub hardware: u8,
    /// 128-bit serial number, as sent.
    pub serial: [u8; 16],
}

impl DeviceInfo {
    /// Parses the 20-byte answer.
    pub fn parse(b: &[u8]) -> Result<Self, AnswerError> {
        need(b, 20)?;
        let mut serial = [0u8; 16];
        serial.copy_from_slice(&b[4..20]);
        Ok(Self {
            model: b[0],
            firmware_minor: b[1],
            firmware_major: b[2],
            hardware: b[3],
            serial,
        })
    }

    /// Encodes the answer (emulator).
    pub fn encode(&self) -> [u8; 20] {
        let mut out = [0u8; 20];
        out[0] = self.model;
        out[1] = self.firmware_minor;
        out[2] = self.firmware_major;
        out[3] = self.hardware;
        out[4..].copy_from_slice(&self.serial);
        out
    }

    /// Firmware as the u16 the SDK compares (major << 8 | minor).
    pub fn firmware(&self) -> u16 {
        ((self.firmware_major as u16) << 8) | self.firmware_minor as u16
    }

    /// "1.29"-style firmware string (minor printed in decimal, two digits).
    pub fn firmware_string(&self) -> String {
        format!("{}.{:02}", self.firmware_major, self.firmware_minor)
    }

    /// Serial number as hex, byte 4 first (the SDK's order).
    pub fn serial_hex(&self) -> String {
        self.serial.iter().map(|b| format!("{b:02X}")).collect()
    }

    /// Whether the firmware has EXPRESS_SCAN and GET_SAMPLERATE (>= 1.17).
    pub fn has_express(&self) -> bool {
        self.firmware() >= 0x0111
    }

    /// Whether the firmware has the GET_LIDAR_CONF family (>= 1.24, or any
    /// new-design model).
    pub fn has_lidar_conf(&self) -> bool {
        self.firmware() >= 0x0118 || (self.model >> 4) >= 4
    }
}

/// Health status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HealthStatus {
    /// Good.
    Good,
    /// Warning: still works.
    Warning,
    /// Error: Protection Stop, only RESET gets out.
    Error,
}

/// GET_HEALTH answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// Status.
    pub status: HealthStatus,
    /// Undocumented error code (u16 LE).
    pub error_code: u16,
}

impl Health {
    /// Parses the 3-byte answer.
    pub fn parse(b: &[u8]) -> Result<Self, AnswerError> {
        need(b, 3)?;
        let status = match b[0] {
            0 => HealthStatus::Good,
            1 => HealthStatus::Warning,
            2 => HealthStatus::Error,
            s => return Err(AnswerError::UnknownHealth(s)),
        };
        Ok(Self {
            status,
            error_code: u16::from_le_bytes([b[1], b[2]]),
        })
    }

    /// Encodes the answer (emulator).
    pub fn encode(&self) -> [u8; 3] {
        let s = match self.status {
            HealthStatus::Good => 0,
            HealthStatus::Warning => 1,
            HealthStatus::Error => 2,
        };
        let e = self.error_code.to_le_bytes();
        [s, e[0], e[1]]
    }
}

/// GET_SAMPLERATE answer: microseconds per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleRate {
    /// Standard (SCAN) mode.
    pub standard_us: u16,
    /// Legacy express mode.
    pub express_us: u16,
}

impl SampleRate {
    /// Parses the 4-byte answer.
    pub fn parse(b: &[u8]) -> Result<Self, AnswerError> {
        need(b, 4)?;
        Ok(Self {
            standard_us: u16::from_le_bytes([b[0], b[1]]),
            express_us: u16::from_le_bytes([b[2], b[3]]),
        })
    }
}

/// Splits a GET_LIDAR_CONF answer into its value bytes after checking the
/// type echo.
pub fn conf_value(requested: u32, answer: &[u8]) -> Result<&[u8], AnswerError> {
    need(answer, 4)?;
    let got = u32::from_le_bytes([answer[0], answer[1], answer[2], answer[3]]);
    if got != requested {
        return Err(AnswerError::ConfEcho { requested, got });
    }
    Ok(&answer[4..])
}

/// A u16 conf value.
pub fn conf_u16(requested: u32, answer: &[u8]) -> Result<u16, AnswerError> {
    let v = conf_value(requested, answer)?;
    need(v, 2)?;
    Ok(u16::from_le_bytes([v[0], v[1]]))
}

/// A u32 conf value.
pub fn conf_u32(requested: u32, answer: &[u8]) -> Result<u32, AnswerError> {
    let v = conf_value(requested, answer)?;
    need(v, 4)?;
    Ok(u32::from_le_bytes([v[0], v[1], v[2], v[3]]))
}

/// A u8 conf value.
pub fn conf_u8(requested: u32, answer: &[u8]) -> Result<u8, AnswerError> {
    let v = conf_value(requested, answer)?;
    need(v, 1)?;
    Ok(v[0])
}

/// A NUL-padded ASCII conf value, trimmed.
pub fn conf_string(requested: u32, answer: &[u8]) -> Result<String, AnswerError> {
    let v = conf_value(requested, answer)?;
    let end = v.iter().position(|&b| b == 0).unwrap_or(v.len());
    Ok(String::from_utf8_lossy(&v[..end]).trim().to_string())
}

/// Converts a Q8 value (us per sample, metres) to a float.
pub fn q8(v: u32) -> f64 {
    v as f64 / 256.0
}

/// Encodes a conf answer: type echo + value (emulator).
pub fn encode_conf_answer(conf_type: u32, value: &[u8]) -> Vec<u8> {
    let mut out = conf_type.to_le_bytes().to_vec();
    out.extend_from_slice(value);
    out
}

/// One scan mode as the device enumerates it.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanModeInfo {
    /// Device-local id (the EXPRESS_SCAN working_mode).
    pub id: u16,
    /// Name ("Standard", "Express", "Boost", "Sensitivity", "Stability", ...).
    pub name: String,
    /// Microseconds per sample.
    pub us_per_sample: f64,
    /// Maximum distance, metres.
    pub max_distance_m: f64,
    /// Answer type of its measurements (`ans::*`).
    pub answer_type: u8,
}

impl ScanModeInfo {
    /// The request that starts this mode: SCAN for standard nodes, EXPRESS_SCAN
    /// with the mode id otherwise (docs/design.md §3.2).
    pub fn start_request(&self) -> Request {
        if self.answer_type == ans::MEASUREMENT {
            Request::Scan
        } else {
            Request::ExpressScan {
                mode: self.id as u8,
                flags: 0,
                param: 0,
            }
        }
    }

    /// Samples per second.
    pub fn sample_rate_hz(&self) -> f64 {
        if self.us_per_sample > 0.0 {
            1e6 / self.us_per_sample
        } else {
            0.0
        }
    }
}

/// GET_ACC_BOARD_FLAG bit 0: PWM motor control available.
pub const ACC_BOARD_FLAG_MOTOR_PWM: u32 = 1;

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).unwrap())
            .collect()
    }

    #[test]
    fn golden_requests() {
        let v = |r: Request| r.encode().unwrap();
        assert_eq!(v(Request::Stop), hex("A5 25"));
        assert_eq!(v(Request::Reset), hex("A5 40"));
        assert_eq!(v(Request::Scan), hex("A5 20"));
        assert_eq!(v(Request::ForceScan), hex("A5 21"));
        assert_eq!(v(Request::GetInfo), hex("A5 50"));
        assert_eq!(v(Request::GetHealth), hex("A5 52"));
        assert_eq!(v(Request::GetSampleRate), hex("A5 59"));
        let cs = [0x22, 0x23, 0x20, 0x21, 0x26, 0x27];
        for m in 0..6u8 {
            let mut want = hex("A5 82 05 00 00 00 00 00");
            want[3] = m;
            want.push(cs[m as usize]);
            assert_eq!(
                v(Request::ExpressScan {
                    mode: m,
                    flags: 0,
                    param: 0
                }),
                want
            );
        }
        let gc = |t, m| {
            v(Request::GetLidarConf {
                conf_type: t,
                mode: m,
            })
        };
        assert_eq!(
            gc(conf::SCAN_MODE_COUNT, None),
            hex("A5 84 04 70 00 00 00 55")
        );
        assert_eq!(
            gc(conf::SCAN_MODE_TYPICAL, None),
            hex("A5 84 04 7C 00 00 00 59")
        );
        assert_eq!(
            gc(conf::SCAN_MODE_US_PER_SAMPLE, Some(3)),
            hex("A5 84 06 71 00 00 00 03 00 55")
        );
        assert_eq!(
            gc(conf::SCAN_MODE_MAX_DISTANCE, Some(3)),
            hex("A5 84 06 74 00 00 00 03 00 50")
        );
        assert_eq!(
            gc(conf::SCAN_MODE_ANS_TYPE, Some(3)),
            hex("A5 84 06 75 00 00 00 03 00 51")
        );
        assert_eq!(
            gc(conf::SCAN_MODE_NAME, Some(3)),
            hex("A5 84 06 7F 00 00 00 03 00 5B")
        );
        assert_eq!(
            gc(conf::DESIRED_ROT_FREQ, None),
            hex("A5 84 04 01 00 00 00 24")
        );
        assert_eq!(v(Request::SetMotorPwm(660)), hex("A5 F0 02 94 02 C1"));
        assert_eq!(v(Request::SetMotorPwm(600)), hex("A5 F0 02 58 02 0D"));
        assert_eq!(v(Request::SetMotorPwm(0)), hex("A5 F0 02 00 00 57"));
        assert_eq!(v(Request::GetAccBoardFlag), hex("A5 FF 04 00 00 00 00 5E"));
        assert_eq!(v(Request::HqMotorSpeed(600)), hex("A5 A8 02 58 02 55"));
    }

    #[test]
    fn encode_rules() {
        assert_eq!(
            encode_raw(0x25, &[1]),
            Err(EncodeError::PayloadOnPlainCommand(0x25))
        );
        assert_eq!(
            encode_raw(0x84, &[0; 256]),
            Err(EncodeError::PayloadTooLong(256))
        );
        assert_eq!(encode_raw(0x84, &[]).unwrap(), vec![0xA5, 0x84, 0x00, 0x21]);
        assert_eq!(
            Request::SetMotorPwm(1024).encode(),
            Err(EncodeError::PwmOutOfRange(1024))
        );
    }

    #[test]
    fn requests_round_trip() {
        let reqs = [
            Request::Stop,
            Request::GetInfo,
            Request::ExpressScan {
                mode: 3,
                flags: 0,
                param: 0,
            },
            Request::GetLidarConf {
                conf_type: conf::SCAN_MODE_NAME,
                mode: Some(2),
            },
            Request::GetLidarConf {
                conf_type: conf::SCAN_MODE_COUNT,
                mode: None,
            },
            Request::SetMotorPwm(600),
        ];
        let mut stream = vec![0x00, 0x13];
        for r in &reqs {
            stream.extend(r.encode().unwrap());
        }
        let mut got = Vec::new();
        let mut pos = 0;
        while pos < stream.len() {
            match Request::decode(&stream[pos..]) {
                Ok(Some((r, n))) => {
                    got.push(r);
                    pos += n;
                }
                Ok(None) => break,
                Err((_, n)) => pos += n,
            }
        }
        assert_eq!(got, reqs);
        // Incomplete input asks for more.
        assert_eq!(Request::decode(&[0xA5, 0x84, 0x04, 0x70]), Ok(None));
    }

    #[test]
    fn descriptors() {
        let d = Descriptor::parse(&[0xA5, 0x5A, 0x05, 0, 0, 0x40, 0x81])
            .unwrap()
            .unwrap();
        assert_eq!(
            d,
            Descriptor {
                len: 5,
                mode: SendMode::Multiple,
                data_type: 0x81
            }
        );
        assert_eq!(d.encode(), [0xA5, 0x5A, 0x05, 0, 0, 0x40, 0x81]);
        let d = Descriptor::parse(&[0xA5, 0x5A, 0x14, 0, 0, 0, 0x04])
            .unwrap()
            .unwrap();
        assert_eq!(d.mode, SendMode::Single);
        assert_eq!(d.len, 20);
        assert!(d.check(Some(ans::DEVINFO)).is_ok());
        assert!(matches!(
            d.check(Some(ans::DEVHEALTH)),
            Err(DescriptorError::UnexpectedType { .. })
        ));
        assert_eq!(
            Descriptor::parse(&[0xA5, 0x5A, 0x05, 0, 0, 0x80, 0x81]),
            Err(DescriptorError::ReservedMode(2))
        );
        assert_eq!(
            Descriptor::parse(&[0xA5, 0x5A, 0x05, 0, 0, 0xC0, 0x81]),
            Err(DescriptorError::ReservedMode(3))
        );
        let bad = Descriptor {
            len: 84,
            mode: SendMode::Multiple,
            data_type: ans::CAPSULED_ULTRA,
        };
        assert!(matches!(
            bad.check(None),
            Err(DescriptorError::BadLength { .. })
        ));
        let ultra = Descriptor::parse(&[0xA5, 0x5A, 0x84, 0, 0, 0x40, 0x84])
            .unwrap()
            .unwrap();
        assert!(ultra.check(None).is_ok());
    }

    #[test]
    fn hunter_skips_garbage_any_chunking() {
        let mut stream = b"RP LIDAR System.\r\nFirmware Ver 1.25 - rc2, HW Ver 5\r\n".to_vec();
        stream.extend_from_slice(&[0xA5, 0xA5, 0x13, 0xA5]);
        stream.extend_from_slice(&[0xA5, 0xA5, 0x5A, 0x14, 0, 0, 0, 0x04, 0xEE]);
        for chunk in [1usize, 2, 3, 7, 1000] {
            let mut h = DescriptorHunter::new();
            let mut found = None;
            let mut consumed_total = 0;
            for c in stream.chunks(chunk) {
                let (n, d) = h.feed(c);
                consumed_total += n;
                if let Some(d) = d {
                    found = Some(d.unwrap());
                    break;
                }
            }
            let d = found.expect("descriptor found");
            assert_eq!(d.len, 20);
            assert_eq!(d.data_type, 4);
            assert_eq!(consumed_total, stream.len() - 1, "chunk {chunk}");
        }
    }

    #[test]
    fn answers() {
        let mut b = vec![0x31, 0x1D, 0x01, 0x06];
        b.extend(0u8..16);
        let i = DeviceInfo::parse(&b).unwrap();
        assert_eq!(i.firmware_string(), "1.29");
        assert_eq!(i.firmware(), 0x011D);
        assert_eq!(i.hardware, 6);
        assert_eq!(i.serial_hex(), "000102030405060708090A0B0C0D0E0F");
        assert!(i.has_lidar_conf() && i.has_express());
        assert_eq!(i.encode().to_vec(), b);
        assert!(matches!(
            DeviceInfo::parse(&b[..19]),
            Err(AnswerError::TooShort { need: 20, got: 19 })
        ));
        let h = Health::parse(&[2, 0x04, 0x01]).unwrap();
        assert_eq!(h.status, HealthStatus::Error);
        assert_eq!(h.error_code, 0x0104);
        assert_eq!(h.encode(), [2, 4, 1]);
        assert_eq!(
            Health::parse(&[3, 0, 0]),
            Err(AnswerError::UnknownHealth(3))
        );
        let s = SampleRate::parse(&[0xFA, 0x00, 0x7E, 0x00]).unwrap();
        assert_eq!((s.standard_us, s.express_us), (250, 126));
        // Conf: echo check, Q8, names.
        let a = encode_conf_answer(conf::SCAN_MODE_US_PER_SAMPLE, &64000u32.to_le_bytes());
        assert_eq!(
            q8(conf_u32(conf::SCAN_MODE_US_PER_SAMPLE, &a).unwrap()),
            250.0
        );
        assert!(matches!(
            conf_u32(conf::SCAN_MODE_MAX_DISTANCE, &a),
            Err(AnswerError::ConfEcho { .. })
        ));
        let short = encode_conf_answer(conf::SCAN_MODE_COUNT, &[5]);
        assert!(matches!(
            conf_u16(conf::SCAN_MODE_COUNT, &short),
            Err(AnswerError::TooShort { .. })
        ));
        let n = encode_conf_answer(conf::SCAN_MODE_NAME, b"Sensitivity\0\0\0\0\0");
        assert_eq!(
            conf_string(conf::SCAN_MODE_NAME, &n).unwrap(),
            "Sensitivity"
        );
        assert_eq!(
            conf_u8(
                conf::SCAN_MODE_ANS_TYPE,
                &encode_conf_answer(conf::SCAN_MODE_ANS_TYPE, &[0x84])
            )
            .unwrap(),
            0x84
        );
    }
}
