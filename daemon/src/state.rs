//! Persistence of the daemon's state: written atomically, restored as a prior.
//!
//! A state file is JSON with a header that names its format and version. It is
//! written to a temporary file in the same directory, fsynced, renamed over the
//! old one and the directory fsynced, so a crash at any point leaves either the
//! old or the new file, never a torn one. A file that cannot be trusted (corrupt,
//! foreign, another version) is reported and moved aside with a timestamped
//! suffix: never trusted, never deleted.

use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The format tag every layoutd state file carries.
pub const STATE_FORMAT: &str = "layoutd-state";
/// The version of the state file layout.
pub const STATE_VERSION: u32 = 1;

/// Errors writing a state file.
#[derive(Debug, Error)]
pub enum SaveError {
    /// The state could not be serialised.
    #[error("cannot serialise the state: {0}")]
    Serialise(#[from] serde_json::Error),
    /// A file system operation failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// What loading a state file found.
#[derive(Debug)]
pub enum LoadOutcome<T> {
    /// No state file: a first start.
    Missing,
    /// A trusted state.
    Loaded(T),
    /// The file could not be trusted and was moved to `moved_to`.
    SetAside {
        /// Why it was not trusted.
        reason: String,
        /// Where it is now (`None` if even the move failed; it stays in place).
        moved_to: Option<PathBuf>,
    },
}

#[derive(Serialize, Deserialize)]
struct Envelope<T> {
    format: String,
    version: u32,
    saved_unix_ms: u64,
    state: T,
}

fn io<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> SaveError + 'a {
    move |source| SaveError::Io {
        op,
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `state` to `path` atomically (temp file, fsync, rename, fsync dir).
pub fn save_atomic<T: Serialize>(path: &Path, state: &T) -> Result<(), SaveError> {
    let saved_unix_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    let bytes = serde_json::to_vec_pretty(&Envelope {
        format: STATE_FORMAT.to_string(),
        version: STATE_VERSION,
        saved_unix_ms,
        state,
    })?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(io("create directory", dir))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "state".to_string());
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    {
        let mut f = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(io("create", &tmp))?;
        f.write_all(&bytes).map_err(io("write", &tmp))?;
        f.sync_all().map_err(io("fsync", &tmp))?;
    }
    fs::rename(&tmp, path).map_err(io("rename into place", path))?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io("fsync directory", dir))?;
    Ok(())
}

/// Loads a state file; anything untrustworthy is set aside, not deleted.
pub fn load<T: DeserializeOwned>(path: &Path) -> LoadOutcome<T> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return LoadOutcome::Missing,
        Err(e) => {
            return LoadOutcome::SetAside {
                reason: format!("cannot read {}: {e}", path.display()),
                moved_to: None,
            }
        }
    };
    let reason = match check(&bytes) {
        Ok(state) => return LoadOutcome::Loaded(state),
        Err(r) => r,
    };
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let mut aside = path.as_os_str().to_owned();
    aside.push(format!(".rejected-{stamp}"));
    let aside = PathBuf::from(aside);
    let moved_to = fs::rename(path, &aside).ok().map(|_| aside);
    LoadOutcome::SetAside { reason, moved_to }
}

fn check<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let v: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| format!("not valid JSON: {e}"))?;
    let format = v.get("format").and_then(|f| f.as_str());
    if format != Some(STATE_FORMAT) {
        return Err(format!(
            "foreign file: format is {format:?}, expected \"{STATE_FORMAT}\""
        ));
    }
    let version = v.get("version").and_then(|f| f.as_u64());
    if version != Some(u64::from(STATE_VERSION)) {
        return Err(format!(
            "state version {version:?}, this build reads version {STATE_VERSION}"
        ));
    }
    let env: Envelope<T> =
        serde_json::from_value(v).map_err(|e| format!("state does not match the schema: {e}"))?;
    Ok(env.state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Serialize, Deserialize, PartialEq)]
    struct S {
        d: f64,
        epoch: u64,
    }

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("layoutd-state-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).expect("tmp dir");
        d
    }

    #[test]
    fn round_trip() {
        let d = tmpdir("rt");
        let p = d.join("state.json");
        assert!(matches!(load::<S>(&p), LoadOutcome::Missing));
        save_atomic(&p, &S { d: 0.5, epoch: 3 }).expect("save");
        match load::<S>(&p) {
            LoadOutcome::Loaded(s) => assert_eq!(s, S { d: 0.5, epoch: 3 }),
            other => panic!("unexpected {other:?}"),
        }
        // No temp file is left behind.
        let n = fs::read_dir(&d).expect("dir").count();
        assert_eq!(n, 1);
    }

    #[test]
    fn corrupt_file_is_set_aside_not_deleted() {
        let d = tmpdir("corrupt");
        let p = d.join("state.json");
        fs::write(&p, b"{\"format\": \"layoutd-state\", \"vers").expect("write");
        match load::<S>(&p) {
            LoadOutcome::SetAside { reason, moved_to } => {
                assert!(reason.contains("not valid JSON"), "{reason}");
                let m = moved_to.expect("moved");
                assert_eq!(
                    fs::read(&m).expect("kept"),
                    b"{\"format\": \"layoutd-state\", \"vers"
                );
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(!p.exists());
    }

    #[test]
    fn foreign_and_other_version_are_refused() {
        let d = tmpdir("foreign");
        let p = d.join("state.json");
        fs::write(&p, br#"{"format":"something-else","version":1,"state":{}}"#).expect("w");
        match load::<S>(&p) {
            LoadOutcome::SetAside { reason, .. } => assert!(reason.contains("foreign"), "{reason}"),
            other => panic!("unexpected {other:?}"),
        }
        fs::write(
            &p,
            br#"{"format":"layoutd-state","version":9,"saved_unix_ms":0,"state":{"d":1,"epoch":1}}"#,
        )
        .expect("w");
        match load::<S>(&p) {
            LoadOutcome::SetAside { reason, .. } => assert!(reason.contains("version"), "{reason}"),
            other => panic!("unexpected {other:?}"),
        }
    }
}
