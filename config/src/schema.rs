//! The set of keys each table accepts, derived from the defaults so that it
//! cannot drift from the structs, and the unknown-key check built on it.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use toml::de::{DeTable, DeValue};

use crate::document::join_path;
use crate::suggest::closest;
use crate::Config;

/// Keys that have no default (their `Option` is `None` by default), so the
/// serialized defaults do not show them.
const OPTIONAL_KEYS: &[&str] = &["ipc.iceoryx2_config", "replay.dataset"];

/// A table's known keys.
#[derive(Debug, Default)]
pub(crate) struct Tree {
    pub keys: BTreeMap<String, Node>,
}

/// A known key: a value or a sub-table.
#[derive(Debug)]
pub(crate) enum Node {
    Leaf,
    Table(Tree),
}

fn from_table(t: &toml::Table) -> Tree {
    let keys = t
        .iter()
        .map(|(k, v)| {
            let node = match v {
                toml::Value::Table(sub) => Node::Table(from_table(sub)),
                _ => Node::Leaf,
            };
            (k.clone(), node)
        })
        .collect();
    Tree { keys }
}

/// The schema of [`Config`].
pub(crate) fn schema() -> &'static Tree {
    static SCHEMA: OnceLock<Tree> = OnceLock::new();
    SCHEMA.get_or_init(|| {
        let defaults = toml::Table::try_from(Config::default())
            .expect("the default config serializes to a TOML table");
        let mut tree = from_table(&defaults);
        for key in OPTIONAL_KEYS {
            let mut t = &mut tree;
            let mut parts = key.split('.').peekable();
            while let Some(p) = parts.next() {
                if parts.peek().is_none() {
                    t.keys.insert(p.to_string(), Node::Leaf);
                } else {
                    let node = t
                        .keys
                        .entry(p.to_string())
                        .or_insert_with(|| Node::Table(Tree::default()));
                    match node {
                        Node::Table(sub) => t = sub,
                        Node::Leaf => unreachable!("optional key {key} under a value"),
                    }
                }
            }
        }
        tree
    })
}

/// Every key path a config file may contain (tables excluded), sorted.
pub fn known_keys() -> Vec<String> {
    fn walk(t: &Tree, prefix: &mut Vec<String>, out: &mut Vec<String>) {
        for (k, n) in &t.keys {
            prefix.push(k.clone());
            match n {
                Node::Leaf => out.push(join_path(prefix)),
                Node::Table(sub) => walk(sub, prefix, out),
            }
            prefix.pop();
        }
    }
    let mut out = Vec::new();
    walk(schema(), &mut Vec::new(), &mut out);
    out.sort();
    out
}

/// An unknown key (or a table where a value belongs, or the reverse),
/// found before deserializing so that every one of them is reported.
#[derive(Debug)]
pub(crate) struct Stray {
    pub segments: Vec<String>,
    pub start: usize,
    pub kind: StrayKind,
}

#[derive(Debug)]
pub(crate) enum StrayKind {
    /// Not a key of its table; the full path of a likely intended key.
    Unknown {
        suggestion: Option<String>,
        message: String,
    },
    /// A known sub-table given as a plain value.
    NotATable { found: &'static str },
}

/// Finds the unknown keys of `doc` and removes them from it.
pub(crate) fn strip_strays(doc: &mut DeTable<'_>) -> Vec<Stray> {
    let mut out = Vec::new();
    walk_strays(doc, schema(), &mut Vec::new(), &mut out);
    out
}

fn walk_strays(
    table: &mut DeTable<'_>,
    tree: &Tree,
    prefix: &mut Vec<String>,
    out: &mut Vec<Stray>,
) {
    let names: Vec<String> = table.keys().map(|k| k.get_ref().to_string()).collect();
    for name in names {
        let Some((key, value)) = table.get_key_value(name.as_str()) else {
            continue;
        };
        let key_start = key.span().start;
        let value_start = value.span().start;
        prefix.push(name.clone());
        let remove = match tree.keys.get(&name) {
            None => {
                let (suggestion, message) =
                    describe_unknown(&name, tree, &prefix[..prefix.len() - 1]);
                let is_table = matches!(value.get_ref(), DeValue::Table(_));
                out.push(Stray {
                    segments: prefix.clone(),
                    start: if is_table {
                        value_start.min(key_start)
                    } else {
                        key_start
                    },
                    kind: StrayKind::Unknown {
                        suggestion,
                        message,
                    },
                });
                true
            }
            Some(Node::Table(sub)) => {
                if let Some(DeValue::Table(_)) = table.get(name.as_str()).map(|v| v.get_ref()) {
                    if let Some(DeValue::Table(t)) =
                        table.get_mut(name.as_str()).map(|v| v.get_mut())
                    {
                        walk_strays(t, sub, prefix, out);
                    }
                    false
                } else {
                    let found = value.get_ref().type_str();
                    out.push(Stray {
                        segments: prefix.clone(),
                        start: key_start,
                        kind: StrayKind::NotATable { found },
                    });
                    true
                }
            }
            Some(Node::Leaf) => false,
        };
        prefix.pop();
        if remove {
            table.remove(name.as_str());
        }
    }
}

/// The suggestion (full key path) and message for an unknown key `name` in
/// the table at `table_path`.
fn describe_unknown(name: &str, tree: &Tree, table_path: &[String]) -> (Option<String>, String) {
    let full = |k: &str| {
        let mut p = table_path.to_vec();
        p.push(k.to_string());
        join_path(&p)
    };
    if let Some(near) = closest(name, tree.keys.keys().map(String::as_str)) {
        return (
            Some(full(near)),
            format!("unknown key; did you mean `{near}`?"),
        );
    }
    // The right name in the wrong table (`distance_m` directly in [daemon]).
    let mut elsewhere = Vec::new();
    find_named(schema(), name, &mut Vec::new(), &mut elsewhere);
    elsewhere.sort_by_key(|p| (p.len(), p.clone()));
    let here = join_path(table_path);
    let table_desc = if table_path.is_empty() {
        "the top level".to_string()
    } else {
        format!("[{here}]")
    };
    if let Some(path) = elsewhere.into_iter().next() {
        let parent = path
            .rsplit_once('.')
            .map_or("the top level".to_string(), |(p, _)| format!("[{p}]"));
        return (
            Some(path.clone()),
            format!("unknown key in {table_desc}; did you mean `{path}` (it belongs in {parent})?"),
        );
    }
    let known = tree
        .keys
        .keys()
        .map(|k| format!("`{k}`"))
        .collect::<Vec<_>>()
        .join(", ");
    (None, format!("unknown key; {table_desc} has {known}"))
}

fn find_named(tree: &Tree, name: &str, prefix: &mut Vec<String>, out: &mut Vec<String>) {
    for (k, n) in &tree.keys {
        prefix.push(k.clone());
        if k.eq_ignore_ascii_case(&name.replace('-', "_")) {
            out.push(join_path(prefix));
        }
        if let Node::Table(sub) = n {
            find_named(sub, name, prefix, out);
        }
        prefix.pop();
    }
}
