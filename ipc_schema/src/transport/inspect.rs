//! Listing live services and nodes (`layoutctl services`).

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;

use super::error::IpcError;
use super::schema_attribute;

/// Whether a node's process lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeLiveness {
    /// The process is alive.
    Alive,
    /// The process died without cleaning up (cleaned by the next process that
    /// opens an [`super::Ipc`]).
    Dead,
    /// Not accessible with this user's permissions.
    Inaccessible,
    /// Inconsistent resources.
    Undefined,
}

impl NodeLiveness {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            NodeLiveness::Alive => "alive",
            NodeLiveness::Dead => "dead",
            NodeLiveness::Inaccessible => "inaccessible",
            NodeLiveness::Undefined => "undefined",
        }
    }
}

/// One iceoryx2 node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's unique node id.
    pub id: String,
    /// Node name ("" when unreadable).
    pub name: String,
    /// Process id (-1 when unreadable).
    pub pid: i32,
    /// Executable file name.
    pub executable: String,
    /// Alive or dead.
    pub liveness: NodeLiveness,
}

/// One service under the root.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name.
    pub name: String,
    /// "publish-subscribe", "event", "request-response" or "blackboard".
    pub pattern: &'static str,
    /// Its `layoutd.schema` attribute.
    pub schema: Option<String>,
    /// Payload type names.
    pub types: Option<String>,
    /// Nodes attached to it.
    pub nodes: Vec<NodeInfo>,
}

fn node_info<S: Service>(state: &NodeState<S>) -> NodeInfo {
    let (liveness, details, id) = match state {
        NodeState::Alive(v) => (NodeLiveness::Alive, v.details().clone(), v.id().to_string()),
        NodeState::Dead(v) => (NodeLiveness::Dead, v.details().clone(), v.id().to_string()),
        NodeState::Inaccessible(id) => (NodeLiveness::Inaccessible, None, id.to_string()),
        NodeState::Undefined(id) => (NodeLiveness::Undefined, None, id.to_string()),
    };
    match details {
        Some(d) => NodeInfo {
            id,
            name: d.name().to_string(),
            pid: d.process_id().value(),
            executable: d.executable().to_string(),
            liveness,
        },
        None => NodeInfo {
            id,
            name: String::new(),
            pid: -1,
            executable: String::new(),
            liveness,
        },
    }
}

/// Services whose name starts with `root/`, sorted by name and pattern.
pub(crate) fn services<S: Service>(
    config: &Config,
    root: &str,
) -> Result<Vec<ServiceInfo>, IpcError> {
    let prefix = format!("{root}/");
    let mut out = Vec::new();
    S::list(config, |d| {
        let name = d.static_details.name().to_string();
        if name.starts_with(&prefix) {
            let (pattern, types) = match d.static_details.messaging_pattern() {
                StaticPattern::PublishSubscribe(p) => {
                    let t = p.message_type_details();
                    (
                        "publish-subscribe",
                        Some(format!(
                            "{} + {}",
                            t.user_header.type_name(),
                            t.payload.type_name()
                        )),
                    )
                }
                StaticPattern::Event(_) => ("event", None),
                StaticPattern::RequestResponse(r) => (
                    "request-response",
                    Some(format!(
                        "{} -> {}",
                        r.request_message_type_details().payload.type_name(),
                        r.response_message_type_details().payload.type_name()
                    )),
                ),
                _ => ("blackboard", None),
            };
            let nodes = d
                .dynamic_details
                .as_ref()
                .map(|dd| dd.nodes.iter().map(node_info).collect())
                .unwrap_or_default();
            out.push(ServiceInfo {
                name,
                pattern,
                schema: schema_attribute(&d.static_details),
                types,
                nodes,
            });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List {
        what: "services",
        reason: format!("{e:?}"),
    })?;
    out.sort_by(|a, b| (a.name.as_str(), a.pattern).cmp(&(b.name.as_str(), b.pattern)));
    Ok(out)
}

/// The names of every service of this config, whatever its root, sorted
/// and without repeats (a topic's publish-subscribe and event services share
/// a name).
pub(crate) fn service_names<S: Service>(config: &Config) -> Result<Vec<String>, IpcError> {
    let mut out = Vec::new();
    S::list(config, |d| {
        out.push(d.static_details.name().to_string());
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List {
        what: "services",
        reason: format!("{e:?}"),
    })?;
    out.sort();
    out.dedup();
    Ok(out)
}

/// Every node of this config.
pub(crate) fn nodes<S: Service>(config: &Config) -> Result<Vec<NodeInfo>, IpcError> {
    let mut out = Vec::new();
    Node::<S>::list(config, |state| {
        out.push(node_info(&state));
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List {
        what: "nodes",
        reason: format!("{e:?}"),
    })?;
    out.sort_by(|a, b| (a.name.as_str(), a.pid).cmp(&(b.name.as_str(), b.pid)));
    Ok(out)
}
