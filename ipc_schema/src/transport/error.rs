//! Errors of the transport. iceoryx2 reports typed error codes and writes the
//! readable reason only to its debug log; these errors carry the reason
//! themselves (the service name, what was required, what exists).

use std::fmt;
use std::path::PathBuf;

/// A peer speaks another schema version (or another type under the same
/// service name). Names both sides so the user knows which one to upgrade.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaMismatch {
    /// The service name.
    pub service: String,
    /// This process's schema version.
    pub ours: u32,
    /// The version the existing service was created with (`None`: the
    /// service has no schema attribute, e.g. created by a foreign tool).
    pub theirs: Option<String>,
    /// This process's type names (user header / payload).
    pub our_types: String,
    /// The existing service's type names, when readable.
    pub their_types: Option<String>,
}

impl fmt::Display for SchemaMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let theirs = match &self.theirs {
            Some(v) => format!("schema version {v}"),
            None => "no layoutd schema version".to_string(),
        };
        write!(
            f,
            "schema mismatch on service \"{}\": it was created by a peer with {theirs}",
            self.service
        )?;
        if let Some(t) = &self.their_types {
            write!(f, " (types {t})")?;
        }
        if self.theirs.as_deref() == Some(self.ours.to_string().as_str()) {
            write!(
                f,
                ", and this process uses the same schema version {} but other types ({}); run every layoutd process from the same build",
                self.ours, self.our_types
            )
        } else {
            write!(
                f,
                ", but this process uses schema version {} (types {}); run every layoutd process from the same build",
                self.ours, self.our_types
            )
        }
    }
}

/// Everything that can go wrong in the transport.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The iceoryx2 config file could not be loaded.
    #[error("cannot load the iceoryx2 config {path}: {reason}")]
    Config {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A name is not a valid iceoryx2 node or service name.
    #[error("invalid iceoryx2 {what} name {name:?}: {reason}")]
    Name {
        /// "node" or "service".
        what: &'static str,
        /// The name.
        name: String,
        /// Why.
        reason: String,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node {name:?}: {reason}")]
    Node {
        /// Node name.
        name: String,
        /// Why.
        reason: String,
    },
    /// The peer speaks another schema.
    #[error("{0}")]
    SchemaMismatch(Box<SchemaMismatch>),
    /// The service exists with settings this process cannot use.
    #[error("service \"{service}\" ({pattern}) is incompatible: {reason}")]
    IncompatibleService {
        /// Service name.
        service: String,
        /// Messaging pattern.
        pattern: &'static str,
        /// What differs, with the existing and the required values.
        reason: String,
    },
    /// The service does not exist (opened without creating).
    #[error("service \"{service}\" ({pattern}) does not exist: is its publisher running under this root?")]
    DoesNotExist {
        /// Service name.
        service: String,
        /// Messaging pattern.
        pattern: &'static str,
    },
    /// Opening or creating the service failed for another reason.
    #[error("cannot open or create service \"{service}\" ({pattern}): {reason}")]
    Service {
        /// Service name.
        service: String,
        /// Messaging pattern.
        pattern: &'static str,
        /// Why.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener, client, server) could not be created.
    #[error("cannot create the {port} on \"{service}\": {reason}")]
    Port {
        /// Service name.
        service: String,
        /// Port kind.
        port: &'static str,
        /// Why.
        reason: String,
    },
    /// A slice larger than the publisher's preallocated maximum was requested.
    #[error("cannot loan {requested} elements on \"{service}\": the publisher was created for at most {max}")]
    TooLarge {
        /// Service name.
        service: String,
        /// Requested elements.
        requested: usize,
        /// Publisher maximum.
        max: usize,
    },
    /// A loan failed (all chunks in use: subscribers hold too many samples).
    #[error("cannot loan a sample on \"{service}\": {reason}")]
    Loan {
        /// Service name.
        service: String,
        /// Why.
        reason: String,
    },
    /// Sending failed.
    #[error("cannot send on \"{service}\": {reason}")]
    Send {
        /// Service name.
        service: String,
        /// Why.
        reason: String,
    },
    /// Receiving failed.
    #[error("cannot receive on \"{service}\": {reason}")]
    Receive {
        /// Service name.
        service: String,
        /// Why.
        reason: String,
    },
    /// Waiting for events failed.
    #[error("cannot wait for events: {reason}")]
    Wait {
        /// Why.
        reason: String,
    },
    /// Listing services or nodes failed.
    #[error("cannot list iceoryx2 {what}: {reason}")]
    List {
        /// "services" or "nodes".
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// No control response arrived in time.
    #[error(
        "no response on \"{service}\" within {timeout_ms} ms (is layoutd running under this root?)"
    )]
    ControlTimeout {
        /// Service name.
        service: String,
        /// Timeout.
        timeout_ms: u64,
    },
    /// A signal interrupted a blocking call.
    #[error("interrupted by a signal")]
    Interrupted,
}
