//! The validation rules' vocabulary: each rule names the key path, shows the
//! value and says what is allowed, in one consistent wording.

use std::fmt::Display;
use std::path::Path;

use crate::error::ErrorKind;

/// One broken rule, not yet located in a file.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Violation {
    pub key: String,
    pub value: Option<String>,
    pub kind: ErrorKind,
    pub message: String,
}

/// Formats a float so that whole numbers keep a decimal point (`1.0`, not
/// `1`), as they would be written in TOML.
pub(crate) fn fmt_f64(v: f64) -> String {
    if v == 0.0 {
        "0.0".into()
    } else if v.is_finite() && v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.1}")
    } else if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        }
    } else {
        format!("{v}")
    }
}

/// A string as a TOML basic string.
pub(crate) fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => out.push_str(&format!("\\u{:04X}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Collects violations under a key prefix (`daemon.keyframe`).
pub(crate) struct Checker<'a> {
    prefix: String,
    out: &'a mut Vec<Violation>,
}

impl<'a> Checker<'a> {
    pub fn new(out: &'a mut Vec<Violation>) -> Self {
        Checker {
            prefix: String::new(),
            out,
        }
    }

    /// A checker for the sub-table `name`.
    pub fn table(&mut self, name: &str) -> Checker<'_> {
        Checker {
            prefix: self.key(name),
            out: self.out,
        }
    }

    /// The full key path of `name` in this table.
    pub fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{}", self.prefix, name)
        }
    }

    /// Records a violation of `name` with its value shown as `value`.
    pub fn fail(
        &mut self,
        name: &str,
        value: Option<String>,
        kind: ErrorKind,
        message: impl Into<String>,
    ) {
        let key = self.key(name);
        self.out.push(Violation {
            key,
            value,
            kind,
            message: message.into(),
        });
    }

    /// `lo <= v <= hi`, finite; `unit` follows the range in the message.
    pub fn f64_in(&mut self, name: &str, v: f64, lo: f64, hi: f64, unit: &str) {
        if !(lo..=hi).contains(&v) {
            self.fail(
                name,
                Some(fmt_f64(v)),
                ErrorKind::OutOfRange,
                format!(
                    "must be within {}..={}{}",
                    fmt_f64(lo),
                    fmt_f64(hi),
                    unit_suffix(unit)
                ),
            );
        }
    }

    /// `0 < v <= hi`, finite.
    pub fn f64_positive(&mut self, name: &str, v: f64, hi: f64, unit: &str) {
        if !(v > 0.0 && v <= hi) {
            self.fail(
                name,
                Some(fmt_f64(v)),
                ErrorKind::OutOfRange,
                format!(
                    "must be greater than 0 and at most {}{}",
                    fmt_f64(hi),
                    unit_suffix(unit)
                ),
            );
        }
    }

    /// `lo <= v <= hi` for integers.
    pub fn int_in<T>(&mut self, name: &str, v: T, lo: T, hi: T, unit: &str)
    where
        T: PartialOrd + Display + Copy,
    {
        if v < lo || v > hi {
            self.fail(
                name,
                Some(v.to_string()),
                ErrorKind::OutOfRange,
                format!("must be within {lo}..={hi}{}", unit_suffix(unit)),
            );
        }
    }

    /// A non-empty path of at most `max_len` bytes without NUL.
    pub fn path(&mut self, name: &str, p: &Path, must_be_absolute: bool) {
        let text = p.to_string_lossy();
        let value = Some(quote(&text));
        if text.is_empty() {
            self.fail(name, value, ErrorKind::InvalidValue, "must not be empty");
        } else if text.contains('\0') {
            self.fail(
                name,
                value,
                ErrorKind::InvalidValue,
                "must not contain a NUL character",
            );
        } else if text.len() > MAX_PATH_BYTES {
            self.fail(
                name,
                value,
                ErrorKind::InvalidValue,
                format!(
                    "must be at most {MAX_PATH_BYTES} bytes long (iceoryx2 and Linux path limits)"
                ),
            );
        } else if must_be_absolute && !p.is_absolute() {
            self.fail(
                name,
                value,
                ErrorKind::InvalidValue,
                "must be an absolute path (starting with `/`)",
            );
        }
    }
}

/// The longest path accepted: iceoryx2 0.10 limits its paths to 255 bytes.
pub(crate) const MAX_PATH_BYTES: usize = 255;

fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_formatting() {
        assert_eq!(fmt_f64(1.0), "1.0");
        assert_eq!(fmt_f64(0.05), "0.05");
        assert_eq!(fmt_f64(-4.0), "-4.0");
        assert_eq!(fmt_f64(-0.0), "0.0");
        assert_eq!(fmt_f64(f64::NAN), "nan");
        assert_eq!(fmt_f64(f64::NEG_INFINITY), "-inf");
        assert_eq!(quote("a\"b"), "\"a\\\"b\"");
    }

    #[test]
    fn checker_messages() {
        let mut out = Vec::new();
        let mut c = Checker::new(&mut out);
        let mut k = c.table("daemon");
        let mut k = k.table("keyframe");
        k.f64_in("distance_m", 0.01, 0.05, 1.0, "m");
        k.f64_in("ok", 0.5, 0.05, 1.0, "m");
        k.f64_positive("speed", -1.0, 100.0, "");
        k.int_in("n", 0u32, 2, 32, "buffers");
        k.f64_in("nan", f64::NAN, 0.0, 1.0, "");
        assert_eq!(out.len(), 4);
        assert_eq!(out[0].key, "daemon.keyframe.distance_m");
        assert_eq!(out[0].value.as_deref(), Some("0.01"));
        assert_eq!(out[0].message, "must be within 0.05..=1.0 m");
        assert_eq!(out[1].message, "must be greater than 0 and at most 100.0");
        assert_eq!(out[2].message, "must be within 2..=32 buffers");
        assert_eq!(out[3].value.as_deref(), Some("nan"));
    }
}
