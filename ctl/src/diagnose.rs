//! Why nothing answers: which config, root and iceoryx2 root path layoutctl
//! used, and whether the service is missing ("no layoutd under root R at
//! P"), present but silent ("service exists, no messages yet"), or out of
//! reach (another user's files: iceoryx2 grants access to the owner only).

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use layoutd_ipc::transport::{list_nodes, list_service_names, list_services, load_iceoryx2_config};

use super::Target;

/// What stands between layoutctl and a service.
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
        /// The services under the root (when the root has some).
        under_root: Vec<String>,
        /// Every service name there, any root (a few).
        elsewhere: Vec<String>,
    },
    /// The service exists with other processes attached; nothing arrived.
    Silent {
        /// Other processes attached (pids).
        peers: Vec<i32>,
    },
}

/// The iceoryx2 root path of the target's config (iceoryx2's default
/// without one), as text for messages.
pub fn iceoryx2_root(target: &Target) -> String {
    load_iceoryx2_config(target.iceoryx2_config.as_deref())
        .map(|c| c.global.root_path().to_string())
        .unwrap_or_else(|e| format!("? ({e})"))
}

/// "config C, root R, iceoryx2 root path P": what layoutctl used.
pub fn used(target: &Target) -> String {
    format!(
        "config: {}; root: {:?}; iceoryx2 root path: {}",
        target.config_source,
        target.root,
        iceoryx2_root(target)
    )
}

/// The first file (three levels deep at most) under `dir` that this user
/// cannot read (a folder: cannot read or write), with its owner. iceoryx2 makes its files owner-only, so a
/// file of another user is the reason its services cannot be opened.
fn unreadable(dir: &Path, depth: u32) -> Option<(PathBuf, u32)> {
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

/// Looks at `service` (a full service name) under the target.
pub fn find(target: &Target, service: &str) -> Finding {
    let config = load_iceoryx2_config(target.iceoryx2_config.as_deref()).ok();
    let me = std::process::id() as i32;
    let under_root = config
        .as_ref()
        .and_then(|c| list_services(c, &target.root).ok())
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
    if let Some(c) = &config {
        let root_path = PathBuf::from(c.global.root_path().to_string());
        // iceoryx2 itself says so when it lists nodes it cannot open.
        let denied = list_nodes(c)
            .err()
            .filter(|e| e.to_string().contains("Permission"))
            .and_then(|_| std::fs::metadata(&root_path).ok())
            .map(|m| (root_path.clone(), m.uid()));
        if let Some((file, owner)) = denied.or_else(|| unreadable(&root_path, 3)) {
            return Finding::Permission {
                file,
                owner,
                // SAFETY: geteuid(2) cannot fail.
                me: unsafe { libc::geteuid() },
            };
        }
    }
    let mut names: Vec<String> = under_root
        .iter()
        .filter(|s| s.nodes.iter().any(|n| n.pid != me))
        .map(|s| s.name.clone())
        .collect();
    names.dedup();
    let elsewhere = config
        .as_ref()
        .and_then(|c| list_service_names(c).ok())
        .unwrap_or_default()
        .into_iter()
        .filter(|n| !n.starts_with(&format!("{}/", target.root)))
        .collect();
    Finding::Missing {
        under_root: names,
        elsewhere,
    }
}

fn list(names: &[String]) -> String {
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

/// The finding in words, with what was used.
pub fn explain(target: &Target, service: &str) -> String {
    let why = match find(target, service) {
        Finding::Permission { file, owner, me } => format!(
            "permission denied: {} belongs to uid {owner} and this is uid {me}; iceoryx2 grants access to the owner only: run layoutctl as the user that runs layoutd (or as root)",
            file.display()
        ),
        Finding::Missing {
            under_root,
            elsewhere,
        } if under_root.is_empty() => format!(
            "no layoutd under root {:?} at {}; services there: {}",
            target.root,
            iceoryx2_root(target),
            list(&elsewhere)
        ),
        Finding::Missing { under_root, .. } => format!(
            "no service {service} under root {:?} at {}; services under the root: {}",
            target.root,
            iceoryx2_root(target),
            list(&under_root)
        ),
        Finding::Silent { peers } => format!(
            "service {service} exists (attached: pid {}), no messages yet",
            peers
                .iter()
                .map(i32::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    format!("{why} ({})", used(target))
}

/// An iceoryx2 node that could not be created, explained: iceoryx2 says
/// `InternalError` when another user's (owner-only) files are in the way.
pub fn open_error(target: &Target, e: impl std::fmt::Display) -> anyhow::Error {
    match find(target, "") {
        Finding::Permission { file, owner, me } => {
            anyhow::anyhow!(
                "{e}: permission denied: {} belongs to uid {owner} and this is uid {me}; iceoryx2 grants access to the owner only: run layoutctl as the user that runs layoutd (or as root) ({})",
                file.display(),
                used(target)
            )
        }
        _ => anyhow::anyhow!("{e} ({})", used(target)),
    }
}
