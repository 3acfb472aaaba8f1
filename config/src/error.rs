//! What goes wrong in a config file, located in it.

use std::fmt;

/// A position in a config file, both 1-based; the column counts characters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Location {
    /// Line, from 1.
    pub line: usize,
    /// Column in characters, from 1.
    pub column: usize,
}

impl Location {
    /// The location of byte `offset` of `text` (clamped to the text).
    pub fn of_offset(text: &str, offset: usize) -> Location {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        Location { line, column }
    }
}

/// The kind of a [`ConfigError`], for callers that react to it (tests,
/// `layoutctl config check --json`).
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The file could not be read (missing, permissions, not UTF-8).
    Io,
    /// The text is not TOML.
    Syntax,
    /// A key (or table) is defined twice.
    DuplicateKey,
    /// A key that no process reads. `suggestion` is the full key path of the
    /// closest known key, when there is a likely one.
    UnknownKey {
        /// Full key path of the likely intended key.
        suggestion: Option<String>,
    },
    /// A value of the wrong TOML type (a string where a number belongs).
    WrongType,
    /// A required key is absent.
    MissingKey,
    /// A value that is not one of the allowed spellings or forms.
    InvalidValue,
    /// A number outside its allowed range.
    OutOfRange,
    /// Values that are each fine but contradict each other.
    Inconsistent,
}

/// One problem in a config, with where it is and what is allowed.
///
/// Displays as `FILE:LINE:COLUMN: KEY = VALUE: MESSAGE`, e.g.
/// `config/layoutd.toml:12:1: daemon.keyframe.distance_m = 0.01: must be within 0.05..=1.0 m`;
/// parts that do not apply are left out.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    /// The file name (as given), or the name passed to [`crate::from_str`].
    pub source_name: String,
    /// Where in the file; `None` for a key left at its default, an I/O error,
    /// or a config checked without a file ([`crate::Config::validate`]).
    pub location: Option<Location>,
    /// The dotted key path, e.g. `daemon.keyframe.distance_m`.
    pub key: Option<String>,
    /// The value, as TOML text (`0.01`, `"RGB3"`).
    pub value: Option<String>,
    /// What kind of problem.
    pub kind: ErrorKind,
    /// What is wrong and what is allowed.
    pub message: String,
    /// How many more problems the same check found (only set by the
    /// single-error entry points [`crate::load_file`] and [`crate::from_str`]).
    pub further: usize,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.source_name)?;
        if let Some(l) = self.location {
            write!(f, ":{}:{}", l.line, l.column)?;
        }
        f.write_str(": ")?;
        match (&self.key, &self.value) {
            (Some(k), Some(v)) => write!(f, "{k} = {}: ", shorten(v))?,
            (Some(k), None) => write!(f, "{k}: ")?,
            (None, _) => {}
        }
        f.write_str(&self.message)?;
        match self.further {
            0 => Ok(()),
            1 => write!(f, " (and 1 more problem)"),
            n => write!(f, " (and {n} more problems)"),
        }
    }
}

/// The longest value shown in an error, in characters.
const VALUE_SHOWN: usize = 60;

/// `v` as shown in an error: in full up to [`VALUE_SHOWN`] characters, else
/// its start, an ellipsis and its full length (a 1 MB value would drown the
/// message and the log).
fn shorten(v: &str) -> std::borrow::Cow<'_, str> {
    if v.chars().count() <= VALUE_SHOWN {
        return v.into();
    }
    let head: String = v.chars().take(VALUE_SHOWN).collect();
    format!("{head}... ({} bytes)", v.len()).into()
}

/// Every problem found in one config, in file order. Never empty when
/// returned as an error.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigErrors {
    /// The problems, sorted by location (unlocated ones last).
    pub errors: Vec<ConfigError>,
}

impl ConfigErrors {
    pub(crate) fn single(error: ConfigError) -> Self {
        ConfigErrors {
            errors: vec![error],
        }
    }

    /// How many problems.
    pub fn len(&self) -> usize {
        self.errors.len()
    }

    /// True if there are none (never, for a returned error).
    pub fn is_empty(&self) -> bool {
        self.errors.is_empty()
    }

    /// The problems in file order.
    pub fn iter(&self) -> std::slice::Iter<'_, ConfigError> {
        self.errors.iter()
    }

    /// The first problem, with [`ConfigError::further`] counting the rest.
    pub fn into_first(self) -> ConfigError {
        let further = self.errors.len().saturating_sub(1);
        let mut it = self.errors.into_iter();
        match it.next() {
            Some(mut e) => {
                e.further = further;
                e
            }
            None => ConfigError {
                source_name: String::new(),
                location: None,
                key: None,
                value: None,
                kind: ErrorKind::Inconsistent,
                message: "no problem was recorded".into(),
                further: 0,
            },
        }
    }

    pub(crate) fn sort(&mut self) {
        self.errors.sort_by(|a, b| {
            let ka = (a.location.is_none(), a.location, a.key.clone());
            let kb = (b.location.is_none(), b.location, b.key.clone());
            ka.cmp(&kb)
        });
        self.errors.dedup();
    }
}

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.errors.iter().enumerate() {
            if i > 0 {
                f.write_str("\n")?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl<'a> IntoIterator for &'a ConfigErrors {
    type Item = &'a ConfigError;
    type IntoIter = std::slice::Iter<'a, ConfigError>;
    fn into_iter(self) -> Self::IntoIter {
        self.errors.iter()
    }
}

impl IntoIterator for ConfigErrors {
    type Item = ConfigError;
    type IntoIter = std::vec::IntoIter<ConfigError>;
    fn into_iter(self) -> Self::IntoIter {
        self.errors.into_iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locations() {
        let t = "ab\ncdé\nf";
        assert_eq!(Location::of_offset(t, 0), Location { line: 1, column: 1 });
        assert_eq!(Location::of_offset(t, 3), Location { line: 2, column: 1 });
        assert_eq!(Location::of_offset(t, 7), Location { line: 2, column: 4 });
        assert_eq!(Location::of_offset(t, 8), Location { line: 3, column: 1 });
        assert_eq!(Location::of_offset(t, 99), Location { line: 3, column: 2 });
    }

    #[test]
    fn display() {
        let e = ConfigError {
            source_name: "config/layoutd.toml".into(),
            location: Some(Location {
                line: 12,
                column: 1,
            }),
            key: Some("daemon.keyframe.distance_m".into()),
            value: Some("0.01".into()),
            kind: ErrorKind::OutOfRange,
            message: "must be within 0.05..=1.0 m".into(),
            further: 0,
        };
        assert_eq!(
            e.to_string(),
            "config/layoutd.toml:12:1: daemon.keyframe.distance_m = 0.01: must be within 0.05..=1.0 m"
        );
        let mut two = ConfigErrors {
            errors: vec![e.clone(), e],
        };
        two.errors[1].location = None;
        assert_eq!(two.clone().into_first().further, 1);
        assert!(two.to_string().contains('\n'));
    }
}
