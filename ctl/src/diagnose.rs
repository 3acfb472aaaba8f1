//! Why nothing answers: which config, root and iceoryx2 root path layoutctl
//! used, and whether the service is missing ("no layoutd under root R at
//! P"), present but silent ("service exists, no messages yet"), or out of
//! reach (another user's files: iceoryx2 grants access to the owner only).

use layoutd_ipc::transport::diagnose::list_names;
use layoutd_ipc::transport::load_iceoryx2_config;

use super::Target;

pub use layoutd_ipc::transport::diagnose::Finding;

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

/// Looks at `service` (a full service name) under the target
/// ([`layoutd_ipc::transport::diagnose::find`]).
pub fn find(target: &Target, service: &str) -> Finding {
    let config = load_iceoryx2_config(target.iceoryx2_config.as_deref()).ok();
    layoutd_ipc::transport::diagnose::find(config.as_ref(), &target.root, service)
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
            list_names(&elsewhere)
        ),
        Finding::Missing { under_root, .. } => format!(
            "no service {service} under root {:?} at {}; services under the root: {}",
            target.root,
            iceoryx2_root(target),
            list_names(&under_root)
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
