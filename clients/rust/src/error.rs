//! The errors of each operation. The cases a user must tell apart have
//! variants of their own, each saying what was used (config, root, iceoryx2
//! root path) so that the message alone is enough to act on: the service is
//! missing (nothing publishes under that root at that path: which services
//! are there), present but silent, out of reach (another user's files:
//! iceoryx2 grants access to the owner only), or of another schema version.

use layoutd_ipc::transport::diagnose::list_names;
use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

pub use layoutd_ipc::transport::{IpcError, SchemaMismatch};

/// Nothing publishes on a service under the root at the iceoryx2 root path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoService {
    /// The full service name (`ROOT/pose`).
    pub service: String,
    /// The service root.
    pub root: String,
    /// The iceoryx2 root path the services were looked for under.
    pub iceoryx2_root: String,
    /// Services under the root that another process is attached to.
    pub under_root: Vec<String>,
    /// Services under other roots at the same path.
    pub elsewhere: Vec<String>,
    /// Where the config came from (`--config FILE`, `$LAYOUTD_CONFIG=...`).
    pub config_source: String,
}

impl fmt::Display for NoService {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.under_root.is_empty() {
            write!(
                f,
                "no layoutd under root {:?} at {}; services there: {}",
                self.root,
                self.iceoryx2_root,
                list_names(&self.elsewhere)
            )?;
        } else {
            write!(
                f,
                "no publisher on {} under root {:?} at {}; services under the root: {}",
                self.service,
                self.root,
                self.iceoryx2_root,
                list_names(&self.under_root)
            )?;
        }
        write!(f, " (config: {})", self.config_source)
    }
}

/// A publisher is attached to the service but nothing arrived in time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoMessages {
    /// The full service name.
    pub service: String,
    /// Publishers attached.
    pub publishers: usize,
    /// How long the receive waited.
    pub waited: Duration,
}

impl fmt::Display for NoMessages {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "service {} has {} publisher(s), no messages yet (waited {:.3} s)",
            self.service,
            self.publishers,
            self.waited.as_secs_f64()
        )
    }
}

/// iceoryx2's files under the root path belong to another user.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PermissionDenied {
    /// One file (or folder) this user cannot use.
    pub file: PathBuf,
    /// Its owner.
    pub owner: u32,
    /// This process' effective uid.
    pub me: u32,
    /// What iceoryx2 reported, when it reported something.
    pub reason: Option<String>,
}

impl fmt::Display for PermissionDenied {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "permission denied: {} belongs to uid {} and this is uid {}; iceoryx2 grants access to the owner only: run this program as the user that runs layoutd (or as root)",
            self.file.display(),
            self.owner,
            self.me
        )?;
        if let Some(r) = &self.reason {
            write!(f, " ({r})")?;
        }
        Ok(())
    }
}

/// [`crate::Client::connect`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// The layoutd config could not be read or is invalid.
    #[error("{}: {reason}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// Why (with line and key).
        reason: String,
    },
    /// Another user's iceoryx2 files are in the way.
    #[error("{0}")]
    PermissionDenied(PermissionDenied),
    /// The services under the root speak another schema version.
    #[error("{0}")]
    SchemaMismatch(Box<SchemaMismatch>),
    /// Anything else of iceoryx2 (a bad root name, the node).
    #[error("{source} (config: {config_source})")]
    Ipc {
        /// The transport's error.
        source: IpcError,
        /// Where the config came from.
        config_source: String,
    },
}

/// Opening a subscriber failed.
#[derive(Debug, thiserror::Error)]
pub enum SubscribeError {
    /// Another user's iceoryx2 files are in the way.
    #[error("{0}")]
    PermissionDenied(PermissionDenied),
    /// The service was created with another schema version or other types.
    #[error("{0}")]
    SchemaMismatch(Box<SchemaMismatch>),
    /// Anything else of iceoryx2.
    #[error(transparent)]
    Ipc(IpcError),
}

/// Receiving (or waiting for a publisher) failed or timed out.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// Nothing publishes on the service (yet).
    #[error("{0}")]
    NoService(Box<NoService>),
    /// A publisher is there, nothing arrived in time.
    #[error("{0}")]
    NoMessagesYet(NoMessages),
    /// Another user's iceoryx2 files are in the way.
    #[error("{0}")]
    PermissionDenied(PermissionDenied),
    /// A signal interrupted the wait.
    #[error("interrupted by a signal")]
    Interrupted,
    /// Anything else of iceoryx2.
    #[error(transparent)]
    Ipc(IpcError),
}

/// A request over the control service (status, realign) failed.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// No daemon serves the control service.
    #[error("{0}")]
    NoService(Box<NoService>),
    /// A daemon serves it but did not answer in time.
    #[error("no answer on {service} within {:.3} s (layoutd busy or stopping?)", timeout.as_secs_f64())]
    NoAnswer {
        /// The control service name.
        service: String,
        /// How long the request waited.
        timeout: Duration,
    },
    /// The daemon answered that the command failed.
    #[error("layoutd refused {command}: {message} (result {result})")]
    Refused {
        /// "status" or "realign".
        command: &'static str,
        /// The response's result code.
        result: u32,
        /// The daemon's message.
        message: String,
    },
    /// Another user's iceoryx2 files are in the way.
    #[error("{0}")]
    PermissionDenied(PermissionDenied),
    /// The control service speaks another schema version.
    #[error("{0}")]
    SchemaMismatch(Box<SchemaMismatch>),
    /// A signal interrupted the wait.
    #[error("interrupted by a signal")]
    Interrupted,
    /// Anything else of iceoryx2.
    #[error(transparent)]
    Ipc(IpcError),
}
