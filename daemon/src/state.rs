//! Persistence of the daemon's state: written atomically, restored as a prior.
//!
//! A state file is JSON with a header that names its format and version. It is
//! written to a temporary file in the same directory, fsynced, renamed over the
//! old one and the directory fsynced, so a crash at any point leaves either the
//! old or the new file, never a torn one. A file that cannot be trusted (corrupt,
//! foreign, another version) is reported and moved aside with a timestamped
//! suffix: never trusted, never deleted.
//!
//! # Versions
//! - 1: `state` = `{alignment, epoch, walls, keyframes}`.
//! - 2: adds `state.alignment_evidence`, the motion-cue
//!   evidence the alignment was fitted on (`{normal: {n, b, pairs},
//!   r_g_count}`: the 4x4 information matrix `n` = sum A^T W A, column-major,
//!   and the vector `b` = sum A^T W t of the normal equations in
//!   `x = (d cos phi, d sin phi, o_x, o_y)`, over `pairs` keyframe pairs;
//!   see `layoutd_fusion::align::similarity::MotionCueNormal`), or null.
//! - 3 (this build writes): adds `state.map`, the map that survives
//!   restarts ([`layoutd_fusion::map::SavedMap`]), or null: `map_id` (16 hex
//!   digits), `mirrored` (the handedness when saved, or null), `walls` (every
//!   wall of the wall map, `[id, {a, b}]`), `plan_walls`, `corners`, `region`
//!   (the floor plan), `keyframes` (`{x, y, theta}` LiDAR poses, at most
//!   [`layoutd_fusion::map::MAX_SAVED_KEYFRAMES`], thinned beyond) and
//!   `keyframes_seen`; all in the map frame *as measured* (the LiDAR frame
//!   of the map's first keyframe, not un-mirrored). The map is what the
//!   daemon relocalises in at start; `state.walls` keeps its version 2
//!   meaning (the engine's walls, the restored ones until an alignment is
//!   confirmed).
//!
//! This build reads versions 1 to 3. A version 1 or 2 file is accepted
//! without the fields it lacks (version 1: the alignment is restored as a
//! bare prior; both: no map to relocalise in; logged). Any other version is
//! refused and set aside with the versions this build reads (a newer
//! build's file is never half-read). An older build refuses a version 3
//! file the same way.

use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The format tag every layoutd state file carries.
pub const STATE_FORMAT: &str = "layoutd-state";
/// The version of the state file layout this build writes.
pub const STATE_VERSION: u32 = 3;
/// The oldest version this build still reads (see the module docs).
pub const OLDEST_STATE_VERSION: u32 = 1;

/// Checks on a loaded state beyond its JSON schema (values in their
/// domains); the error names the key and what is wrong with it.
pub trait Validate {
    /// What is wrong with a state that must not be trusted; its text names
    /// the key below `state.` (e.g. `alignment.d: ...`).
    type Error: std::error::Error + Send + Sync + 'static;
    /// `Err(reason)` when the state must not be trusted.
    fn validate(&self) -> Result<(), Self::Error>;
}

impl Validate for layoutd_fusion::engine::EngineState {
    type Error = layoutd_fusion::engine::StateError;
    fn validate(&self) -> Result<(), Self::Error> {
        layoutd_fusion::engine::EngineState::validate(self)
    }
}

/// What the daemon persists: the engine's state (the alignment and its
/// walls, flattened into `state` as in versions 1 and 2) and, from version
/// 3, the map that survives restarts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DaemonState {
    /// The engine's state.
    #[serde(flatten)]
    pub engine: layoutd_fusion::engine::EngineState,
    /// The map (`null` in a file that has none; absent before version 3).
    #[serde(default)]
    pub map: Option<layoutd_fusion::map::SavedMap>,
}

impl Validate for DaemonState {
    type Error = layoutd_fusion::engine::StateError;
    fn validate(&self) -> Result<(), Self::Error> {
        self.engine.validate()?;
        match &self.map {
            Some(m) => m.validate(),
            None => Ok(()),
        }
    }
}

/// Why a state file was not trusted (and set aside).
#[derive(Debug, Error)]
pub enum Untrusted {
    /// The file exists but could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The state file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not JSON at all.
    #[error("not valid JSON: {0}")]
    Json(serde_json::Error),
    /// JSON, but not a layoutd state file.
    #[error("foreign file: format is {0:?}, expected \"{STATE_FORMAT}\"")]
    Foreign(Option<String>),
    /// A state file of a version this build does not read.
    #[error(
        "state version {}: this build reads versions {OLDEST_STATE_VERSION} to {STATE_VERSION}",
        .0.map_or_else(|| "missing or not a number".to_string(), |n| n.to_string())
    )]
    Version(Option<u64>),
    /// The envelope or the state does not have the expected shape (serde
    /// says what and where).
    #[error("state does not match the schema: {0}")]
    Schema(serde_json::Error),
    /// A value outside its domain ([`Validate`]).
    #[error("state.{0}")]
    Invalid(Box<dyn std::error::Error + Send + Sync>),
    /// A value this run finds implausible (`load_checked`'s check).
    #[error("implausible state.{0}")]
    Implausible(Box<dyn std::error::Error + Send + Sync>),
}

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
        reason: Untrusted,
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
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> LoadOutcome<T> {
    load_checked(path, |_| Ok::<(), std::convert::Infallible>(()))
}

/// [`load`], with `plausible` checking the state against what this run
/// knows (the mount's plausible ranges, the map's extent): a state it
/// refuses is set aside like a corrupt one, with its reason (its text
/// names the key below `state.`).
pub fn load_checked<T: DeserializeOwned + Validate, E>(
    path: &Path,
    plausible: impl FnOnce(&T) -> Result<(), E>,
) -> LoadOutcome<T>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return LoadOutcome::Missing,
        Err(e) => {
            return LoadOutcome::SetAside {
                reason: Untrusted::Read {
                    path: path.to_path_buf(),
                    source: e,
                },
                moved_to: None,
            }
        }
    };
    let reason = match check(&bytes).and_then(|s: T| {
        plausible(&s)
            .map(|()| s)
            .map_err(|e| Untrusted::Implausible(Box::new(e)))
    }) {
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

fn check<T: DeserializeOwned + Validate>(bytes: &[u8]) -> Result<T, Untrusted> {
    let v: serde_json::Value = serde_json::from_slice(bytes).map_err(Untrusted::Json)?;
    let format = v.get("format").and_then(|f| f.as_str());
    if format != Some(STATE_FORMAT) {
        return Err(Untrusted::Foreign(format.map(str::to_string)));
    }
    let version = v.get("version").and_then(|f| f.as_u64());
    let readable = u64::from(OLDEST_STATE_VERSION)..=u64::from(STATE_VERSION);
    match version {
        Some(n) if readable.contains(&n) => {
            if n < u64::from(STATE_VERSION) {
                tracing::info!(
                    version = n,
                    current = STATE_VERSION,
                    "state file of an older version: read without the fields it lacks \
                     (version 1: no alignment evidence, the alignment is a bare prior; \
                     versions 1 and 2: no map to relocalise in)"
                );
            }
        }
        _ => return Err(Untrusted::Version(version)),
    }
    // From the bytes, not the parsed value, so a schema error says where
    // (line and column) as well as what (serde names the field or the type).
    let env: Envelope<T> = serde_json::from_slice(bytes).map_err(Untrusted::Schema)?;
    env.state
        .validate()
        .map_err(|e| Untrusted::Invalid(Box::new(e)))?;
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

    #[derive(Debug, Error)]
    #[error("d: must be positive, got {0}")]
    struct NotPositive(f64);

    impl Validate for S {
        type Error = NotPositive;
        fn validate(&self) -> Result<(), NotPositive> {
            if self.d > 0.0 {
                Ok(())
            } else {
                Err(NotPositive(self.d))
            }
        }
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
                assert!(reason.to_string().contains("not valid JSON"), "{reason}");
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

    /// A version 1 engine state (before the evidence was saved).
    const V1: &str = r#"{"format":"layoutd-state","version":1,"saved_unix_ms":0,"state":{
        "alignment":{"d":0.9,"phi":-1.57,"o":[0.08,0.0],"mirrored":false,
                     "r_g":[1.0,0.0,0.0, 0.0,1.0,0.0, 0.0,0.0,1.0]},
        "epoch":3,"walls":[[1,{"a":[0.0,0.0],"b":[1.0,0.0]}]],"keyframes":40}}"#;

    #[test]
    fn engine_state_of_version_1_is_read_without_evidence() {
        use layoutd_fusion::engine::EngineState;
        let d = tmpdir("v1");
        let p = d.join("state.json");
        fs::write(&p, V1).expect("w");
        let s = match load::<EngineState>(&p) {
            LoadOutcome::Loaded(s) => s,
            other => panic!("unexpected {other:?}"),
        };
        assert_eq!(s.epoch, 3);
        assert!(s.alignment.is_some() && s.alignment_evidence.is_none());
        // Saved again, it is version 3.
        save_atomic(&p, &s).expect("save");
        let v: serde_json::Value = serde_json::from_slice(&fs::read(&p).expect("r")).expect("json");
        assert_eq!(v["version"], 3);
        assert!(v["state"]["alignment_evidence"].is_null());
    }

    #[test]
    fn engine_state_errors_name_the_key() {
        use layoutd_fusion::engine::EngineState;
        let d = tmpdir("keys");
        let p = d.join("state.json");
        let reason = |text: &str| {
            fs::write(&p, text).expect("w");
            match load::<EngineState>(&p) {
                LoadOutcome::SetAside { reason, .. } => reason.to_string(),
                other => panic!("unexpected {other:?}"),
            }
        };
        let v2 = V1.replace("\"version\":1", "\"version\":2");
        // Evidence whose information matrix is not symmetric.
        let bad = v2.replace(
            "\"epoch\":3",
            "\"alignment_evidence\":{\"normal\":{\"n\":[1,2,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1],\
             \"b\":[0,0,0,0],\"pairs\":2},\"r_g_count\":1},\"epoch\":3",
        );
        let r = reason(&bad);
        assert!(
            r.contains("state.alignment_evidence: normal.n: not symmetric"),
            "{r}"
        );
        // A wrong length: serde says what, and where.
        let bad = v2.replace(
            "\"epoch\":3",
            "\"alignment_evidence\":{\"normal\":{\"n\":[1,0,0],\"b\":[0,0,0,0],\"pairs\":2},\
             \"r_g_count\":1},\"epoch\":3",
        );
        let r = reason(&bad);
        assert!(
            r.contains("does not match the schema") && r.contains("line"),
            "{r}"
        );
        // A negative camera height.
        let r = reason(&v2.replace("\"d\":0.9", "\"d\":-0.9"));
        assert!(r.contains("state.alignment.d"), "{r}");
        // Not a rotation.
        let r = reason(&v2.replace("[1.0,0.0,0.0, 0.0,1.0,0.0", "[2.0,0.0,0.0, 0.0,1.0,0.0"));
        assert!(r.contains("state.alignment.r_g: not a rotation"), "{r}");
        // A version from a newer build.
        let r = reason(&V1.replace("\"version\":1", "\"version\":4"));
        assert!(
            r.contains("state version 4: this build reads versions 1 to 3"),
            "{r}"
        );
    }

    #[test]
    fn foreign_and_other_version_are_refused() {
        let d = tmpdir("foreign");
        let p = d.join("state.json");
        fs::write(&p, br#"{"format":"something-else","version":1,"state":{}}"#).expect("w");
        match load::<S>(&p) {
            LoadOutcome::SetAside { reason, .. } => {
                assert!(reason.to_string().contains("foreign"), "{reason}")
            }
            other => panic!("unexpected {other:?}"),
        }
        fs::write(
            &p,
            br#"{"format":"layoutd-state","version":9,"saved_unix_ms":0,"state":{"d":1,"epoch":1}}"#,
        )
        .expect("w");
        match load::<S>(&p) {
            LoadOutcome::SetAside { reason, .. } => {
                assert!(reason.to_string().contains("version"), "{reason}")
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn version_3_keeps_the_map_and_older_versions_have_none() {
        use layoutd_fusion::geometry::{Se2, Segment2};
        use layoutd_fusion::map::SavedMap;
        use nalgebra::Point2;
        let d = tmpdir("v3");
        let p = d.join("state.json");
        // Versions 1 and 2 read as the daemon's state, without a map.
        for v in [1, 2] {
            fs::write(&p, V1.replace("\"version\":1", &format!("\"version\":{v}"))).expect("w");
            match load::<DaemonState>(&p) {
                LoadOutcome::Loaded(s) => {
                    assert_eq!(s.engine.epoch, 3);
                    assert!(s.map.is_none());
                }
                other => panic!("version {v}: unexpected {other:?}"),
            }
        }
        let mut map = SavedMap::new(0x1234_5678_9abc_def0);
        map.mirrored = Some(true);
        map.walls = vec![(
            1,
            Segment2::new(Point2::new(0.0, 0.0), Point2::new(4.0, 0.0)),
        )];
        map.region = vec![
            Point2::new(0.0, 0.0),
            Point2::new(4.0, 0.0),
            Point2::new(4.0, 3.0),
        ];
        map.push_keyframe(Se2::new(1.0, 1.0, 0.5));
        let state = DaemonState {
            engine: Default::default(),
            map: Some(map),
        };
        save_atomic(&p, &state).expect("save");
        let text = fs::read_to_string(&p).expect("r");
        let v: serde_json::Value = serde_json::from_str(&text).expect("json");
        assert_eq!(v["version"], 3);
        assert_eq!(v["state"]["map"]["map_id"], "123456789abcdef0");
        // The engine's keys stay where versions 1 and 2 had them.
        assert!(v["state"]["walls"].is_array() && v["state"]["epoch"].is_u64());
        match load::<DaemonState>(&p) {
            LoadOutcome::Loaded(s) => assert_eq!(s, state),
            other => panic!("unexpected {other:?}"),
        }
        // A bad value in the map names its key; the file is set aside.
        let bad = text.replace("\"theta\": 0.5", "\"theta\": 7.5");
        assert_ne!(bad, text);
        fs::write(&p, &bad).expect("w");
        match load::<DaemonState>(&p) {
            LoadOutcome::SetAside { reason, moved_to } => {
                let r = reason.to_string();
                assert!(r.contains("state.map.keyframes[0].theta"), "{r}");
                assert_eq!(fs::read_to_string(moved_to.expect("kept")).expect("r"), bad);
            }
            other => panic!("unexpected {other:?}"),
        }
        let bad = text.replace("123456789abcdef0", "12345");
        fs::write(&p, &bad).expect("w");
        match load::<DaemonState>(&p) {
            LoadOutcome::SetAside { reason, .. } => {
                let r = reason.to_string();
                assert!(
                    r.contains("map_id \"12345\": expected 16 hex digits") && r.contains("line"),
                    "{r}"
                );
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}
