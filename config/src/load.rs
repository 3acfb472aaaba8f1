//! Reading a config: TOML syntax, unknown keys, types, then validation, each
//! problem located in the file. The checks go on after a problem wherever
//! they can, so one run reports everything that is wrong.

use std::path::Path;

use serde::Deserialize;
use toml::de::DeTable;

use crate::document::{join_path, location, remove, snippet, KeyIndex};
use crate::error::{ConfigError, ConfigErrors, ErrorKind};
use crate::schema::{strip_strays, StrayKind};
use crate::Config;

/// Rounds of "deserialize, take out the offending key, retry": each round
/// removes one key, so this bounds the number of type errors reported.
const MAX_TYPE_ERRORS: usize = 200;

struct Ctx<'a> {
    text: &'a str,
    source: &'a str,
}

impl Ctx<'_> {
    fn error(
        &self,
        at: Option<usize>,
        key: Option<String>,
        value: Option<String>,
        kind: ErrorKind,
        message: String,
    ) -> ConfigError {
        ConfigError {
            source_name: self.source.to_string(),
            location: at.map(|o| location(self.text, o)),
            key,
            value,
            kind,
            message,
            further: 0,
        }
    }
}

/// Parses and checks `text`; `source_name` names it in messages.
pub(crate) fn check_text(text: &str, source_name: &str) -> Result<Config, ConfigErrors> {
    let ctx = Ctx {
        text,
        source: source_name,
    };
    let mut errors = Vec::new();

    // 1. Syntax. The parser recovers, but what follows a syntax error is
    // guesswork, so stop here with the syntax errors (one per line).
    let (doc, syntax) = DeTable::parse_recoverable(text);
    if !syntax.is_empty() {
        let mut seen_lines = Vec::new();
        for e in syntax {
            let err = syntax_error(&ctx, &e);
            let line = err.location.map(|l| l.line);
            if !seen_lines.contains(&line) {
                seen_lines.push(line);
                errors.push(err);
            }
        }
        return Err(finish(errors));
    }
    let index = KeyIndex::build(doc.get_ref());

    // 2. Unknown keys, all of them, taken out of a working copy.
    let mut work = doc.clone();
    for stray in strip_strays(work.get_mut()) {
        let key = Some(join_path(&stray.segments));
        errors.push(match stray.kind {
            StrayKind::Unknown {
                suggestion,
                message,
            } => ctx.error(
                Some(stray.start),
                key,
                None,
                ErrorKind::UnknownKey { suggestion },
                message,
            ),
            StrayKind::NotATable { found } => ctx.error(
                Some(stray.start),
                key.clone(),
                index
                    .get(key.as_deref().unwrap_or_default())
                    .and_then(|e| snippet(text, &e.value_span)),
                ErrorKind::WrongType,
                format!("wrong type: expected a table, found {}", article(found)),
            ),
        });
    }

    // 3. Types and required keys, by serde; each offending key is taken out
    // (its default applies) and the rest deserialized again.
    let mut config = None;
    let mut removed: Vec<String> = Vec::new();
    for _ in 0..MAX_TYPE_ERRORS {
        match Config::deserialize(toml::de::Deserializer::from(work.clone())) {
            Ok(c) => {
                config = Some(c);
                break;
            }
            Err(e) => {
                let (err, culprit) = serde_error(&ctx, &index, &e);
                // A required key taken out for its wrong type is not also missing.
                let echo = err.kind == ErrorKind::MissingKey
                    && err.key.as_ref().is_some_and(|k| removed.contains(k));
                if let Some(k) = &err.key {
                    removed.push(k.clone());
                }
                if !echo {
                    errors.push(err);
                }
                match culprit {
                    Some(segments) if remove(&mut work, &segments) => {}
                    _ => break,
                }
            }
        }
    }

    // 4. Values, on what deserialized.
    if let Some(c) = &config {
        for v in c.violations() {
            let entry = index.locate(&v.key);
            errors.push(ctx.error(
                entry.map(|e| e.start()),
                Some(v.key),
                v.value,
                v.kind,
                v.message,
            ));
        }
    }

    match config {
        Some(c) if errors.is_empty() => Ok(c),
        _ => Err(finish(errors)),
    }
}

fn finish(errors: Vec<ConfigError>) -> ConfigErrors {
    let mut e = ConfigErrors { errors };
    e.sort();
    e
}

/// Reads and checks a file; relative paths in it are resolved against its
/// directory.
pub(crate) fn check_path(path: &Path) -> Result<Config, ConfigErrors> {
    let source = path.display().to_string();
    let io = |message: String| {
        ConfigErrors::single(ConfigError {
            source_name: source.clone(),
            location: None,
            key: None,
            value: None,
            kind: ErrorKind::Io,
            message,
            further: 0,
        })
    };
    let bytes = std::fs::read(path).map_err(|e| io(format!("cannot read the config file: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        io(format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ))
    })?;
    let mut config = check_text(&text, &source)?;
    if let Some(dir) = path.parent() {
        config.resolve_relative_paths(dir);
    }
    Ok(config)
}

fn syntax_error(ctx: &Ctx<'_>, e: &toml::de::Error) -> ConfigError {
    let start = e.span().map(|s| s.start);
    let message = e.message().trim().to_string();
    if message == "duplicate key" {
        let (key, first) = start
            .map(|s| duplicate_key_path(ctx.text, s))
            .unwrap_or_default();
        let mut message = "duplicate key: defined more than once".to_string();
        if let Some(line) = first {
            message = format!("duplicate key: already defined on line {line}");
        }
        return ctx.error(start, key, None, ErrorKind::DuplicateKey, message);
    }
    ctx.error(
        start,
        None,
        None,
        ErrorKind::Syntax,
        format!("TOML syntax error: {message}"),
    )
}

/// The full key path of a duplicate key at `offset`, and the line where it
/// was first defined, reconstructed from the text (the document did not
/// parse): the last table header before it, then the dotted key.
fn duplicate_key_path(text: &str, offset: usize) -> (Option<String>, Option<usize>) {
    if offset > text.len() || !text.is_char_boundary(offset) {
        return (None, None);
    }
    let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line_to_key_end = {
        let rest = &text[offset..];
        let end = rest
            .find(|c: char| c == '.' || c == '=' || c == ']' || c.is_whitespace())
            .unwrap_or(rest.len());
        &text[line_start..offset + end]
    };
    let in_header = line_to_key_end.trim_start().starts_with('[');
    let head = &text[line_start..offset];
    let own = match head.find('{') {
        // Inside an inline table (`queues = { scans = 1, scans = 2 }`): the
        // key before the brace, then the duplicate itself.
        Some(brace) if !in_header => {
            let mut own = split_key(&head[..brace]);
            own.extend(split_key(
                &text[offset..offset + (line_to_key_end.len() - head.len())],
            ));
            own
        }
        _ => split_key(line_to_key_end.trim_start().trim_start_matches('[')),
    };
    let mut segments = Vec::new();
    if !in_header {
        // The innermost header above this line.
        for line in text[..line_start].lines().rev() {
            let l = line.trim_start();
            if l.starts_with('[') {
                let inner = l.trim_start_matches('[');
                let inner = inner.split(']').next().unwrap_or_default();
                segments = split_key(inner);
                break;
            }
        }
    }
    segments.extend(own);
    if segments.is_empty() {
        return (None, None);
    }
    let path = join_path(&segments);
    // The first definition: parse the text before this line, where the key
    // was still unique.
    let first = DeTable::parse_recoverable(&text[..line_start]).0;
    let index = KeyIndex::build(first.get_ref());
    let first_line = index.get(&path).map(|e| location(text, e.start()).line);
    (Some(path), first_line)
}

/// Splits a dotted key (`a."b.c".d`) into its segments.
fn split_key(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quote: Option<char> = None;
    for c in s.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => cur.push(c),
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '.' => out.push(std::mem::take(&mut cur).trim().to_string()),
            None if c == '=' || c == ']' || c == '#' => break,
            None => cur.push(c),
        }
    }
    let last = cur.trim().to_string();
    if !last.is_empty() {
        out.push(last);
    }
    out.retain(|s| !s.is_empty());
    out
}

/// Turns a serde error into a located error, and says which key to take out
/// to go on.
fn serde_error(
    ctx: &Ctx<'_>,
    index: &KeyIndex,
    e: &toml::de::Error,
) -> (ConfigError, Option<Vec<String>>) {
    let msg = e.message().trim();
    let entry = e.span().and_then(|s| index.at(s.start));
    let at = entry.map(|en| en.start());
    let value = entry.and_then(|en| {
        if en.type_str == "table" {
            None
        } else {
            snippet(ctx.text, &en.value_span)
        }
    });
    let key = entry.map(|en| en.path.clone());
    let culprit = entry.map(|en| en.segments.clone());

    if let Some(field) = backticked(msg.strip_prefix("missing field ")) {
        let table = entry.map(|en| en.path.clone()).unwrap_or_default();
        let key = if table.is_empty() {
            field.clone()
        } else {
            format!("{table}.{field}")
        };
        let message = format!(
            "missing key: [{table}] must set `{field}` when it is present (or leave the whole table out for the defaults)"
        );
        return (
            ctx.error(at, Some(key), None, ErrorKind::MissingKey, message),
            culprit,
        );
    }
    if let Some(field) = backticked(msg.strip_prefix("unknown field ")) {
        // Normally caught earlier by the schema walk; kept as a fallback.
        return (
            ctx.error(
                at,
                key,
                None,
                ErrorKind::UnknownKey { suggestion: None },
                format!("unknown key `{field}`"),
            ),
            culprit,
        );
    }
    if let Some(rest) = msg.strip_prefix("invalid type: ") {
        let expected = rest.split_once(", expected ").map_or("", |(_, x)| x);
        let found = entry.map_or("another type", |en| en.type_str);
        let message = format!(
            "wrong type: expected {}, found {}",
            describe_expected(expected),
            article(found)
        );
        return (
            ctx.error(at, key, value, ErrorKind::WrongType, message),
            culprit,
        );
    }
    if let Some(rest) = msg.strip_prefix("invalid value: ") {
        let expected = rest.split_once(", expected ").map_or("", |(_, x)| x);
        // The key's documented range (what its validation allows) when it
        // has one, else the type's.
        let message = match (
            key.as_deref().and_then(|k| documented_range(k, expected)),
            integer_range(expected),
        ) {
            (Some(documented), _) => documented,
            (None, Some(range)) => format!("must be an integer within {range}"),
            (None, None) => format!("must be {}", describe_expected(expected)),
        };
        return (
            ctx.error(at, key, value, ErrorKind::OutOfRange, message),
            culprit,
        );
    }
    // Our own messages (enumerations): "must be one of ...".
    (
        ctx.error(at, key, value, ErrorKind::InvalidValue, msg.to_string()),
        culprit,
    )
}

/// The name between the first pair of backticks of `s`.
fn backticked(s: Option<&str>) -> Option<String> {
    let s = s?.strip_prefix('`')?;
    Some(s[..s.find('`')?].to_string())
}

/// What validation says about integer key `key` (e.g. `must be within
/// 1..=4096`), found by validating the defaults with the key set to its
/// type's largest, then smallest value: the documented range, taken from the
/// one place that enforces it so the two cannot drift. None when the key
/// takes its type's whole range.
fn documented_range(key: &str, expected: &str) -> Option<String> {
    let (lo, hi): (i64, i64) = match expected {
        "u8" => (0, u8::MAX.into()),
        "u16" => (0, u16::MAX.into()),
        "u32" => (0, u32::MAX.into()),
        "u64" | "usize" => (0, i64::MAX),
        _ => return None,
    };
    let segments: Vec<&str> = key.split('.').collect();
    let (last, tables) = segments.split_last()?;
    for probe in [hi, lo] {
        let mut root = toml::Table::try_from(Config::default()).ok()?;
        let mut t = &mut root;
        for seg in tables {
            t = t.get_mut(*seg)?.as_table_mut()?;
        }
        t.insert((*last).to_string(), toml::Value::Integer(probe));
        let Ok(cfg) = root.try_into::<Config>() else {
            continue;
        };
        if let Some(v) = cfg
            .violations()
            .into_iter()
            .find(|v| v.key == key && v.kind == ErrorKind::OutOfRange)
        {
            return Some(v.message);
        }
    }
    None
}

fn integer_range(expected: &str) -> Option<String> {
    Some(match expected {
        "u8" => format!("0..={}", u8::MAX),
        "u16" => format!("0..={}", u16::MAX),
        "u32" => format!("0..={}", u32::MAX),
        "u64" | "usize" => format!("0..={}", u64::MAX),
        "i64" => format!("{}..={}", i64::MIN, i64::MAX),
        _ => return None,
    })
}

fn describe_expected(expected: &str) -> String {
    match expected {
        "f32" | "f64" => "a number".into(),
        "u8" | "u16" | "u32" | "u64" | "usize" => "a non-negative integer".into(),
        "i8" | "i16" | "i32" | "i64" => "an integer".into(),
        "a boolean" => "a boolean (true or false)".into(),
        "a string" | "path string" | "a borrowed string" => "a string".into(),
        e if e.starts_with("struct ") => "a table".into(),
        "" => "another type".into(),
        e => e.into(),
    }
}

fn article(type_str: &str) -> String {
    match type_str {
        "integer" => "an integer".into(),
        "array" => "an array".into(),
        "another type" => "another type".into(),
        t => format!("a {t}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dotted_keys_split() {
        assert_eq!(split_key("a.b"), vec!["a", "b"]);
        assert_eq!(split_key(" a . \"b.c\" = 1"), vec!["a", "b.c"]);
        assert_eq!(split_key("daemon.keyframe]"), vec!["daemon", "keyframe"]);
    }

    #[test]
    fn duplicate_paths() {
        let t = "[daemon]\nx = 1\n[daemon.keyframe]\ndistance_m = 0.1\ndistance_m = 0.2\n";
        let off = t.rfind("distance_m").expect("present");
        assert_eq!(
            duplicate_key_path(t, off),
            (Some("daemon.keyframe.distance_m".into()), Some(4))
        );
        let t = "[daemon]\nqueues = { scans = 1, scans = 2 }\n";
        let off = t.rfind("scans").expect("present");
        assert_eq!(
            duplicate_key_path(t, off).0,
            Some("daemon.queues.scans".into())
        );
        let t = "[camera]\nwidth = 1\n[camera]\n";
        let off = t.rfind("camera").expect("present");
        assert_eq!(duplicate_key_path(t, off), (Some("camera".into()), Some(1)));
    }
}
