//! The documentation stays true to the repository (docs/design.md §12):
//!
//! - every repository file that a code comment or a Markdown document names
//!   by path (`fusion/src/lidar/icp.rs`, `docs/results.md`, a path relative
//!   to the citing file's crate, a Markdown link) exists; placeholders in
//!   capitals (`sim/scenarios/NAME.toml`) are not paths;
//! - every `docs/design.md §N` / `§N.M` citation, and every section reference
//!   inside docs/, names a section heading that exists;
//! - no comment cites the old architecture note (`DESIGN.md`), "doc
//!   section N" or an issue number (there is no tracker in the repository);
//! - README.md has at most 200 lines.
//!
//! The checks are plain functions over text, so the second half of this file
//! also shows that each one reports a violation.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

/// Longest README, in lines.
const README_MAX_LINES: usize = 200;

/// Extensions of the files whose comments (code) or text (Markdown) are read.
const SCANNED: &[&str] = &["rs", "md", "toml", "sh", "py", "c", "h"];

/// Extensions that make a token a file path.
const PATH_EXTENSIONS: &[&str] = &[
    "rs", "md", "toml", "sh", "py", "c", "h", "svg", "png", "json", "conf", "service", "target",
    "txt", "csv", "lock",
];

/// Folders never scanned nor cited: build output, git, run outputs.
const SKIPPED_DIRS: &[&str] = &["target", ".git", "out"];

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The repository's top-level folders (what a cited path may start with).
fn top_folders(root: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for entry in fs::read_dir(root).expect("read the repository root") {
        let entry = entry.expect("a directory entry");
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if is_dir && !SKIPPED_DIRS.contains(&name.as_str()) {
            out.insert(name);
        }
    }
    out
}

/// Every scanned file under `root`, symlinks not followed.
fn scanned_files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let mut entries: Vec<_> = fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("read {}: {e}", dir.display()))
            .map(|e| e.expect("a directory entry"))
            .collect();
        entries.sort_by_key(|e| e.file_name());
        for entry in entries {
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            let ty = entry.file_type().expect("a file type");
            if ty.is_dir() {
                if !SKIPPED_DIRS.contains(&name.as_str()) {
                    stack.push(path);
                }
            } else if ty.is_file() && (name == "Makefile" || SCANNED.contains(&extension(&name))) {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

fn extension(name: &str) -> &str {
    name.rsplit_once('.').map_or("", |(_, e)| e)
}

/// What of a file is prose: all of a Markdown file; the comments of code
/// (`//` in Rust and C, `#` in TOML, shell, Python and the Makefile), as
/// (line number, text) pairs.
fn prose(path: &Path, text: &str) -> Vec<(usize, String)> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = extension(&name);
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let at = match ext {
            "md" => Some(0),
            "rs" | "c" | "h" => line
                .find("//")
                .or_else(|| line.trim_start().starts_with('*').then_some(0)),
            _ => line.find('#'),
        };
        let part = at.map(|at| &line[at..]);
        if let Some(p) = part {
            out.push((i + 1, p.to_string()));
        }
    }
    out
}

/// A segment in capitals (`NAME.toml`, `OUT`, `SCENE_DIR`) stands for a
/// name the reader chooses.
fn is_placeholder(segment: &str) -> bool {
    let stem = segment.split('.').next().unwrap_or_default();
    !matches!(stem, "README" | "CHANGELOG" | "LICENSE")
        && stem.len() >= 2
        && stem.chars().all(|c| c.is_ascii_uppercase() || c == '_')
}

fn is_path_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '/' | '-')
}

/// File paths under the repository's top folders in one line of prose:
/// tokens of path characters whose first segment is a top folder and whose
/// last segment has a known extension. A token that follows `/` or `.`
/// (`../shared/...`, a URL's path) is not one.
fn cited_paths(line: &str, tops: &BTreeSet<String>) -> Vec<String> {
    let mut out = Vec::new();
    for token in line.split(|c: char| !is_path_char(c)) {
        let token = token.trim_end_matches(['.', '/', '-']);
        let Some((first, _)) = token.split_once('/') else {
            continue;
        };
        if !tops.contains(first) {
            continue;
        }
        let last = token.rsplit('/').next().unwrap_or_default();
        if PATH_EXTENSIONS.contains(&extension(last))
            && !last.starts_with('.')
            && !token.split('/').any(is_placeholder)
        {
            out.push(token.to_string());
        }
    }
    out
}

/// Relative targets of Markdown links and images: `](target)`, `src="target"`.
fn markdown_links(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (open, close) in [("](", ')'), ("src=\"", '"')] {
        let mut rest = line;
        while let Some(at) = rest.find(open) {
            rest = &rest[at + open.len()..];
            let Some(end) = rest.find(close) else { break };
            let target = rest[..end].split('#').next().unwrap_or_default();
            if !target.is_empty() && !target.contains("://") && !target.starts_with("mailto:") {
                out.push(target.to_string());
            }
            rest = &rest[end..];
        }
    }
    out
}

/// The crate folder of a file: its nearest ancestor holding a Cargo.toml.
fn crate_dir(root: &Path, file: &Path) -> PathBuf {
    let mut dir = file.parent();
    while let Some(d) = dir {
        if d.join("Cargo.toml").is_file() || d == root {
            return d.to_path_buf();
        }
        dir = d.parent();
    }
    root.to_path_buf()
}

/// A cited path exists relative to the repository root, to the citing
/// file's crate, or to the citing file's folder.
fn exists(root: &Path, file: &Path, cited: &str) -> bool {
    let crate_dir = crate_dir(root, file);
    let here = file.parent().unwrap_or(root);
    [root, crate_dir.as_path(), here]
        .iter()
        .any(|base| base.join(cited).exists())
}

/// Section numbers (`5`, `5.3`) of a Markdown document's numbered headings
/// (`## 5. Alignment`, `### 5.3 Recursive RANSAC`).
fn sections(markdown: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in markdown.lines() {
        let Some(rest) = line.strip_prefix('#') else {
            continue;
        };
        let rest = rest.trim_start_matches('#');
        let Some(rest) = rest.strip_prefix(' ') else {
            continue;
        };
        let number: String = rest
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        let number = number.trim_end_matches('.');
        if !number.is_empty() {
            out.insert(number.to_string());
        }
    }
    out
}

/// Which document a `§` refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Doc {
    Design,
    Results,
}

/// The `§N[.M]` references of one line, with the document each names: the
/// last of `design.md` / `results.md` written before it on the line, else
/// `default` (the document itself inside docs/, design.md elsewhere).
fn section_refs(line: &str, default: Doc) -> Vec<(Doc, String)> {
    let mut out = Vec::new();
    for (at, _) in line.match_indices('§') {
        let before = &line[..at];
        let design = before.rfind("design.md");
        let results = before.rfind("results.md");
        let doc = match (design, results) {
            (Some(d), Some(r)) if r > d => Doc::Results,
            (Some(_), _) => Doc::Design,
            (None, Some(_)) => Doc::Results,
            (None, None) => default,
        };
        let number: String = line[at + '§'.len_utf8()..]
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        let number = number.trim_end_matches('.');
        if !number.is_empty() {
            out.push((doc, number.to_string()));
        }
    }
    out
}

/// Citations no comment may make: the old note, its "doc section N" and
/// "steps", and issue numbers.
fn forbidden(line: &str) -> Option<&'static str> {
    let lower = line.to_ascii_lowercase();
    if line.contains("DESIGN.md") || line.contains("DESIGN step") {
        return Some("cites DESIGN.md (not in the repository): cite docs/design.md §N");
    }
    if lower.contains("doc section") || lower.contains("doc §") || lower.contains("see the doc") {
        return Some("cites \"the doc\" by section: cite docs/design.md §N");
    }
    let mut rest = lower.as_str();
    while let Some(at) = rest.find("issue ") {
        let after = &rest[at + "issue ".len()..];
        if after.starts_with(|c: char| c.is_ascii_digit()) {
            return Some("cites an issue number (no tracker in the repository)");
        }
        rest = after;
    }
    None
}

/// Every problem of the repository at `root`, one line each.
fn problems(root: &Path) -> Vec<String> {
    let tops = top_folders(root);
    let read = |p: &Path| fs::read_to_string(p).unwrap_or_default();
    let design = sections(&read(&root.join("docs/design.md")));
    let results = sections(&read(&root.join("docs/results.md")));
    let mut out = Vec::new();
    for file in scanned_files(root) {
        let Ok(text) = fs::read_to_string(&file) else {
            continue;
        };
        let rel = file
            .strip_prefix(root)
            .unwrap_or(&file)
            .display()
            .to_string();
        let is_md = rel.ends_with(".md");
        let default = if rel == "docs/results.md" {
            Doc::Results
        } else {
            Doc::Design
        };
        // This file spells violations out on purpose, to test the checks.
        if rel == "tests/tests/docs.rs" {
            continue;
        }
        for (n, line) in prose(&file, &text) {
            for cited in cited_paths(&line, &tops) {
                if !exists(root, &file, &cited) {
                    out.push(format!("{rel}:{n}: cites `{cited}`, which does not exist"));
                }
            }
            if is_md {
                for target in markdown_links(&line) {
                    if !exists(root, &file, &target) {
                        out.push(format!(
                            "{rel}:{n}: links to `{target}`, which does not exist"
                        ));
                    }
                }
            }
            for (doc, number) in section_refs(&line, default) {
                let (set, name) = match doc {
                    Doc::Design => (&design, "docs/design.md"),
                    Doc::Results => (&results, "docs/results.md"),
                };
                if !set.contains(&number) {
                    out.push(format!(
                        "{rel}:{n}: cites {name} §{number}, which has no such section"
                    ));
                }
            }
            if let Some(why) = forbidden(&line) {
                out.push(format!("{rel}:{n}: {why}: {}", line.trim()));
            }
        }
    }
    let readme = read(&root.join("README.md"));
    let lines = readme.lines().count();
    if lines > README_MAX_LINES {
        out.push(format!(
            "README.md has {lines} lines, more than {README_MAX_LINES}"
        ));
    }
    out
}

#[test]
fn the_repository_cites_only_what_exists() {
    let root = repo_root();
    assert!(
        root.join("docs/design.md").is_file(),
        "docs/design.md is missing"
    );
    let found = problems(&root);
    assert!(
        found.is_empty(),
        "{} problem(s):\n{}",
        found.len(),
        found.join("\n")
    );
}

#[test]
fn design_and_results_have_numbered_sections() {
    let root = repo_root();
    let design = sections(&fs::read_to_string(root.join("docs/design.md")).expect("design.md"));
    let results = sections(&fs::read_to_string(root.join("docs/results.md")).expect("results.md"));
    for s in ["2.3", "5.1", "6.5", "9.1", "9.3"] {
        assert!(design.contains(s), "docs/design.md lacks §{s}: {design:?}");
    }
    assert!(
        results.contains("10"),
        "docs/results.md lacks its known gaps: {results:?}"
    );
}

// The checks themselves, on made-up text: each reports what it must.

#[test]
fn a_missing_path_is_reported_and_urls_and_shared_are_not_paths() {
    let tops: BTreeSet<String> = ["fusion", "docs"].iter().map(|s| s.to_string()).collect();
    assert_eq!(
        cited_paths(
            "/// see fusion/src/nothing_here.rs), and docs/design.md.",
            &tops
        ),
        ["fusion/src/nothing_here.rs", "docs/design.md"]
    );
    assert!(cited_paths(
        "// ../shared/fusion/x.rs and https://x.invalid/docs/a.md",
        &tops
    )
    .is_empty());
    assert!(cited_paths("// sim/scenarios/*.toml, fusion::lidar, docs/", &tops).is_empty());
    assert!(cited_paths("// docs/NAME.md, fusion/OUT/x.json", &tops).is_empty());
    assert_eq!(
        cited_paths("// fusion/README.md", &tops),
        ["fusion/README.md"]
    );
    let root = repo_root();
    let here = root.join("fusion/src/lib.rs");
    assert!(exists(&root, &here, "fusion/src/lidar/icp.rs"));
    assert!(exists(&root, &here, "tests/lidar_icp.rs"), "crate-relative");
    assert!(!exists(&root, &here, "fusion/src/nothing_here.rs"));
}

#[test]
fn section_references_name_their_document() {
    assert_eq!(
        section_refs(
            "(docs/design.md §6.2-§6.5; docs/results.md §4.1.)",
            Doc::Design
        ),
        [
            (Doc::Design, "6.2".to_string()),
            (Doc::Design, "6.5".to_string()),
            (Doc::Results, "4.1".to_string())
        ]
    );
    assert_eq!(
        section_refs("as in §3.", Doc::Results),
        [(Doc::Results, "3".to_string())]
    );
    let s = sections("# t\n## 5. Alignment\n### 5.3 Recursive RANSAC\n#### note\n");
    assert_eq!(s.into_iter().collect::<Vec<_>>(), ["5", "5.3"]);
}

#[test]
fn forbidden_citations_are_recognised() {
    assert!(forbidden("//! contract of DESIGN.md.").is_some());
    assert!(forbidden("// (DESIGN step 7)").is_some());
    assert!(forbidden("/// Command codes (doc §1.4).").is_some());
    assert!(forbidden("// within issue 7's tolerances").is_some());
    assert!(forbidden("// iceoryx2 issues #601, #1584").is_none());
    assert!(forbidden("// docs/design.md §9.3").is_none());
}

#[test]
fn markdown_links_are_read() {
    assert_eq!(
        markdown_links("[a](design.md#x) <img src=\"images/p.svg\"> [u](https://x.invalid)"),
        ["design.md", "images/p.svg"]
    );
}
