//! One process per role: exclusive, kernel-released instance locks.
//!
//! A second `layoutd` on the same service root, or a second driver on the
//! same serial device or publishing the same root's scan (frame) service,
//! would run beside the first and interleave its messages. Each such role
//! takes an [`InstanceLock`] at start: an `flock(LOCK_EX | LOCK_NB)` on a
//! lock file that holds the holder's pid as text. The kernel releases an
//! `flock` when its last file descriptor closes, so a process that dies in
//! any way (SIGKILL included) never blocks its own restart, and a lock file
//! left behind is harmless: it is the lock, not the file's presence, that
//! counts. Nothing rests on permissions (the tests run as root).
//!
//! Lock files live next to what they guard: in the daemon's state directory,
//! under the iceoryx2 root path (one per service root and role, see
//! [`root_lock_path`]), and in `/run/lock` for a device ([`device_lock_path`]).

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// Taking an instance lock failed.
#[derive(Debug, Error)]
pub enum LockError {
    /// Another live process holds it.
    #[error("{what} is already taken by pid {} (lock {}); stop that process first", pid.map_or_else(|| "?".to_string(), |p| p.to_string()), path.display())]
    Held {
        /// What the lock guards ("service root layoutd", "device /dev/ttyUSB0").
        what: String,
        /// The lock file.
        path: PathBuf,
        /// The holder's pid as it wrote it (None when unreadable).
        pid: Option<u32>,
    },
    /// The iceoryx2 config (whose root path holds the root locks) is bad.
    #[error("{0}")]
    Config(String),
    /// The lock file cannot be created or locked.
    #[error("cannot take the lock for {what} at {}: {source}", path.display())]
    Io {
        /// What the lock guards.
        what: String,
        /// The lock file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// A held lock: released when dropped or when the process ends.
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
    path: PathBuf,
}

impl InstanceLock {
    /// Takes the lock at `path` (its folder created if missing), guarding
    /// `what` (named in the error when another process holds it), and
    /// writes this process' pid into it.
    pub fn acquire(path: &Path, what: &str) -> Result<InstanceLock, LockError> {
        let io = |source| LockError::Io {
            what: what.to_string(),
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        // Not truncated on open: until the lock is ours the pid in it is
        // the holder's, which the error reports.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io)?;
        // SAFETY: flock(2) on a descriptor this function owns.
        let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut text = String::new();
                let pid = file
                    .read_to_string(&mut text)
                    .ok()
                    .and_then(|_| text.trim().parse().ok());
                return Err(LockError::Held {
                    what: what.to_string(),
                    path: path.to_path_buf(),
                    pid,
                });
            }
            return Err(io(err));
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(InstanceLock {
            _file: file,
            path: path.to_path_buf(),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// `name` as one file-name component: ASCII letters, digits, `.`, `-` kept,
/// everything else (`/` of nested roots and device paths included) as
/// `_XX` hex, so distinct names never share a lock file.
fn file_component(name: &str) -> String {
    let mut s = String::with_capacity(name.len());
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || b == b'.' || b == b'-' {
            s.push(b as char);
        } else {
            s.push_str(&format!("_{b:02X}"));
        }
    }
    s
}

/// The lock of `role` (`daemon`, `scan`, `frame`) for service root `root`
/// under the iceoryx2 root path `iceoryx2_root` (its config's
/// `global.root-path`): two iceoryx2 roots are two separate worlds, so the
/// same service root in each is a different lock.
pub fn root_lock_path(iceoryx2_root: &Path, root: &str, role: &str) -> PathBuf {
    iceoryx2_root
        .join("layoutd-locks")
        .join(format!("{}.{role}.lock", file_component(root)))
}

/// The lock of a serial device, keyed by its canonical path (so a
/// `/dev/serial/by-id/...` link and the node it names are one lock).
pub fn device_lock_path(device: &Path) -> PathBuf {
    let canonical = device
        .canonicalize()
        .unwrap_or_else(|_| device.to_path_buf());
    let dir = Path::new("/run/lock");
    let dir = if dir.is_dir() {
        dir.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    dir.join(format!(
        "layoutd-device-{}.lock",
        file_component(&canonical.to_string_lossy())
    ))
}

/// The iceoryx2 root path (`global.root-path`) of the iceoryx2 config file
/// `iceoryx2_config` (iceoryx2's defaults without one).
pub fn iceoryx2_root_path(iceoryx2_config: Option<&Path>) -> Result<PathBuf, LockError> {
    let config = crate::transport::load_iceoryx2_config(iceoryx2_config)
        .map_err(|e| LockError::Config(e.to_string()))?;
    Ok(PathBuf::from(config.global.root_path().to_string()))
}

/// The locks of a process that owns `roles` (`daemon`, `scan`, `frame`) of
/// service root `root` and, for a driver, `device`: all or none (a refusal
/// releases what was taken before it).
pub fn take_instance_locks(
    iceoryx2_config: Option<&Path>,
    root: &str,
    roles: &[&str],
    device: Option<&Path>,
) -> Result<Vec<InstanceLock>, LockError> {
    let iox = iceoryx2_root_path(iceoryx2_config)?;
    let mut held = Vec::new();
    for role in roles {
        let what = match *role {
            "daemon" => format!("service root {root:?} (a layoutd runs on it)"),
            other => format!("the {other} service of root {root:?} (a driver publishes it)"),
        };
        held.push(InstanceLock::acquire(
            &root_lock_path(&iox, root, role),
            &what,
        )?);
    }
    if let Some(dev) = device {
        held.push(InstanceLock::acquire(
            &device_lock_path(dev),
            &format!("device {} (a driver reads it)", dev.display()),
        )?);
    }
    Ok(held)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(test: &str) -> PathBuf {
        std::env::temp_dir().join(format!("layoutd-lock-{test}-{}", std::process::id()))
    }

    #[test]
    fn second_taker_is_refused_with_the_holders_pid_and_drop_releases() {
        let path = dir("second").join("x.lock");
        let first = InstanceLock::acquire(&path, "service root r").expect("first");
        // flock locks belong to the open file description: a second open in
        // the same process conflicts as another process' would.
        let e = InstanceLock::acquire(&path, "service root r").expect_err("second");
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!(
                "service root r is already taken by pid {}",
                std::process::id()
            )),
            "{msg}"
        );
        drop(first);
        let again = InstanceLock::acquire(&path, "service root r").expect("after release");
        assert_eq!(
            std::fs::read_to_string(again.path()).expect("pid").trim(),
            std::process::id().to_string()
        );
        let _ = std::fs::remove_dir_all(path.parent().expect("dir"));
    }

    #[test]
    fn names_map_to_distinct_files() {
        let a = root_lock_path(Path::new("/tmp/iox"), "a/b", "daemon");
        let b = root_lock_path(Path::new("/tmp/iox"), "a_2Fb", "daemon");
        assert_ne!(a, b);
        assert_eq!(a, Path::new("/tmp/iox/layoutd-locks/a_2Fb.daemon.lock"));
    }
}
