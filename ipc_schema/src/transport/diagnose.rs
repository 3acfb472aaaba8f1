//! Why nothing answers on a service: it is missing ("no layoutd under root
//! R at P"), present but silent (other processes attached, no messages yet),
//! or out of reach (another user's files: iceoryx2 grants access to the
//! owner only). Shared by `layoutctl` and the client library, which word
//! the finding each for their users.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;

use super::{list_nodes, list_service_names, list_services};

/// What stands between a process and a service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finding {
    /// Files under the iceoryx2 root path that this user cannot read.
    Permission {
        /// One such file.
        file: PathBuf,
        /// Its owner.
        owner: u32,
        /// This process' effective uid.
        me: u32,
    },
    /// No service of that name with another process attached.
    Missing {
        /// The services under the root with another process attached.
        under_root: Vec<String>,
        /// Every service name there, any other root (a few).
        elsewhere: Vec<String>,
    },
    /// The service exists with other processes attached; nothing arrived.
    Silent {
        /// Other processes attached (pids).
        peers: Vec<i32>,
    },
}

/// The first file (`depth` levels deep at most) under `dir` that this user
/// cannot read (a folder: cannot read or write), with its owner. iceoryx2
/// makes its files owner-only, so a file of another user is the reason its
/// services cannot be opened.
pub fn unreadable(dir: &Path, depth: u32) -> Option<(PathBuf, u32)> {
    let entries = std::fs::read_dir(dir).ok()?;
    for e in entries.flatten() {
        let path = e.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let Ok(c) = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()) else {
            continue;
        };
        // A folder must also be writable: iceoryx2 creates its node's
        // files in the root path's folders.
        let mode = if meta.is_dir() {
            libc::R_OK | libc::W_OK | libc::X_OK
        } else {
            libc::R_OK
        };
        // SAFETY: access(2) on a NUL-terminated path.
        if unsafe { libc::access(c.as_ptr(), mode) } != 0 {
            return Some((path, meta.uid()));
        }
        if meta.is_dir() && depth > 0 {
            if let Some(found) = unreadable(&path, depth - 1) {
                return Some(found);
            }
        }
    }
    None
}

/// A permission problem under the config's iceoryx2 root path, if any:
/// iceoryx2's own refusal to list nodes, else the first unreadable file.
pub fn permission_problem(config: &Config) -> Option<Finding> {
    let root_path = PathBuf::from(config.global.root_path().to_string());
    // iceoryx2 itself says so when it lists nodes it cannot open.
    let denied = list_nodes(config)
        .err()
        .filter(|e| e.to_string().contains("Permission"))
        .and_then(|_| std::fs::metadata(&root_path).ok())
        .map(|m| (root_path.clone(), m.uid()));
    denied
        .or_else(|| unreadable(&root_path, 3))
        .map(|(file, owner)| Finding::Permission {
            file,
            owner,
            // SAFETY: geteuid(2) cannot fail.
            me: unsafe { libc::geteuid() },
        })
}

/// Looks at `service` (a full service name) under `root` of an iceoryx2
/// config (`None`: the config could not be loaded; then the service reads
/// as missing). Processes other than this one count as peers.
pub fn find(config: Option<&Config>, root: &str, service: &str) -> Finding {
    let me = std::process::id() as i32;
    let under_root = config
        .and_then(|c| list_services(c, root).ok())
        .unwrap_or_default();
    let mut peers: Vec<i32> = under_root
        .iter()
        .filter(|s| s.name == service)
        .flat_map(|s| s.nodes.iter().map(|n| n.pid))
        .filter(|&p| p != me)
        .collect();
    if !peers.is_empty() {
        peers.sort_unstable();
        peers.dedup();
        return Finding::Silent { peers };
    }
    // Not visible: another user's (owner-only) files hide their services.
    if let Some(found) = config.and_then(permission_problem) {
        return found;
    }
    let mut names: Vec<String> = under_root
        .iter()
        .filter(|s| s.nodes.iter().any(|n| n.pid != me))
        .map(|s| s.name.clone())
        .collect();
    names.dedup();
    let prefix = format!("{root}/");
    let elsewhere = config
        .and_then(|c| list_service_names(c).ok())
        .unwrap_or_default()
        .into_iter()
        .filter(|n| !n.starts_with(&prefix))
        .collect();
    Finding::Missing {
        under_root: names,
        elsewhere,
    }
}

/// Service names for a message: the first eight, then how many in all
/// ("none" when empty).
pub fn list_names(names: &[String]) -> String {
    const SHOWN: usize = 8;
    if names.is_empty() {
        return "none".into();
    }
    let mut s = names
        .iter()
        .take(SHOWN)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > SHOWN {
        s.push_str(&format!(", ... ({} in all)", names.len()));
    }
    s
}
