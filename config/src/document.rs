//! The parsed TOML document with its spans: which key sits where, so that
//! any problem found later (by serde or by validation) can be given a line
//! and column, and offending keys can be taken out to look for more problems.

use std::ops::Range;

use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::error::Location;

/// A key path as written in messages: segments joined by `.`, quoted when
/// they are not bare TOML keys.
pub(crate) fn join_path(segments: &[String]) -> String {
    segments
        .iter()
        .map(|s| {
            let bare = !s.is_empty()
                && s.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
            if bare {
                s.clone()
            } else {
                crate::check::quote(s)
            }
        })
        .collect::<Vec<_>>()
        .join(".")
}

/// One key of the document.
#[derive(Debug, Clone)]
pub(crate) struct Entry {
    /// Raw key segments from the root.
    pub segments: Vec<String>,
    /// [`join_path`] of `segments`.
    pub path: String,
    /// Span of the key (its last segment).
    pub key_span: Range<usize>,
    /// Span of the value; for a `[table]` its header, for an inline table the braces.
    pub value_span: Range<usize>,
    /// TOML type of the value ("string", "integer", "table", ...).
    pub type_str: &'static str,
}

impl Entry {
    /// Where to point at this key: the key itself, or the header of a table.
    pub fn start(&self) -> usize {
        if self.type_str == "table" {
            self.value_span.start.min(self.key_span.start)
        } else {
            self.key_span.start
        }
    }
}

/// Every key of a document, with its spans.
#[derive(Debug, Clone, Default)]
pub(crate) struct KeyIndex {
    entries: Vec<Entry>,
}

impl KeyIndex {
    pub fn build(doc: &DeTable<'_>) -> Self {
        let mut index = KeyIndex::default();
        index.add(doc, &mut Vec::new());
        index
    }

    fn add(&mut self, table: &DeTable<'_>, prefix: &mut Vec<String>) {
        for (k, v) in table.iter() {
            prefix.push(k.get_ref().to_string());
            self.entries.push(Entry {
                segments: prefix.clone(),
                path: join_path(prefix),
                key_span: k.span(),
                value_span: v.span(),
                type_str: v.get_ref().type_str(),
            });
            if let DeValue::Table(t) = v.get_ref() {
                self.add(t, prefix);
            }
            prefix.pop();
        }
    }

    /// The entry for exactly this path.
    pub fn get(&self, path: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.path == path)
    }

    /// The entry for `path`, or for its nearest ancestor present in the file.
    pub fn locate(&self, path: &str) -> Option<&Entry> {
        let mut p = path;
        loop {
            if let Some(e) = self.get(p) {
                return Some(e);
            }
            p = &p[..p.rfind('.')?];
        }
    }

    /// The innermost entry whose key or value span holds byte `offset`.
    pub fn at(&self, offset: usize) -> Option<&Entry> {
        let holds = |r: &Range<usize>| {
            r.start <= offset && (offset < r.end || r.is_empty() && offset == r.start)
        };
        self.entries
            .iter()
            .filter_map(|e| {
                let size = [&e.key_span, &e.value_span]
                    .into_iter()
                    .filter(|r| holds(r))
                    .map(|r| r.len())
                    .min()?;
                Some((size, e))
            })
            .min_by_key(|(size, _)| *size)
            .map(|(_, e)| e)
    }
}

/// Removes the key at `segments` from the document; false if absent.
pub(crate) fn remove(doc: &mut Spanned<DeTable<'_>>, segments: &[String]) -> bool {
    let Some((last, parents)) = segments.split_last() else {
        return false;
    };
    let mut table: &mut DeTable<'_> = doc.get_mut();
    for seg in parents {
        match table.get_mut(seg.as_str()).map(|v| v.get_mut()) {
            Some(DeValue::Table(t)) => table = t,
            _ => return false,
        }
    }
    table.remove(last.as_str()).is_some()
}

/// The source text of a span, shortened for a message.
pub(crate) fn snippet(text: &str, span: &Range<usize>) -> Option<String> {
    let s = text.get(span.clone())?.trim();
    if s.is_empty() {
        return None;
    }
    let first_line = s.lines().next().unwrap_or(s);
    const MAX: usize = 60;
    if first_line.chars().count() > MAX || first_line.len() < s.len() {
        let cut: String = first_line.chars().take(MAX).collect();
        Some(format!("{cut}..."))
    } else {
        Some(first_line.to_string())
    }
}

/// The location of a byte offset.
pub(crate) fn location(text: &str, offset: usize) -> Location {
    Location::of_offset(text, offset)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_remove() {
        let text =
            "[daemon]\nstate_dir = \"/x\"\n[daemon.keyframe]\ndistance_m = 0.01\n\"odd.key\" = 1\n";
        let mut doc = DeTable::parse(text).expect("valid TOML");
        let index = KeyIndex::build(doc.get_ref());
        let e = index.get("daemon.keyframe.distance_m").expect("indexed");
        assert_eq!(location(text, e.start()), Location { line: 4, column: 1 });
        assert_eq!(snippet(text, &e.value_span).as_deref(), Some("0.01"));
        let t = index.get("daemon.keyframe").expect("indexed");
        assert_eq!(location(text, t.start()), Location { line: 3, column: 1 });
        assert!(index.get("daemon.keyframe.\"odd.key\"").is_some());
        let off = text.find("0.01").expect("present") + 1;
        assert_eq!(
            index.at(off).map(|e| e.path.as_str()),
            Some("daemon.keyframe.distance_m")
        );
        assert_eq!(
            index
                .locate("daemon.keyframe.rotation_rad")
                .map(|e| e.path.as_str()),
            Some("daemon.keyframe")
        );
        assert!(index.locate("camera.width").is_none());
        assert!(remove(
            &mut doc,
            &["daemon".into(), "keyframe".into(), "distance_m".into()]
        ));
        assert!(!remove(
            &mut doc,
            &["daemon".into(), "keyframe".into(), "distance_m".into()]
        ));
        assert!(KeyIndex::build(doc.get_ref())
            .get("daemon.keyframe.distance_m")
            .is_none());
    }
}
