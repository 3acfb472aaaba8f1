//! rmw_zenoh's naming of ROS 2 entities on Zenoh, for ROS 2 Jazzy (rmw_zenoh
//! `docs/design.md`, "Topic and Service name mapping to Zenoh key
//! expressions" and "Graph Cache"), so that a ROS 2 node on `rmw_zenoh_cpp`
//! sees the bridge's publishers as ordinary topics:
//!
//! - data: `<domain_id>/<fully qualified topic without its leading slash>/<DDS type name>/<type hash>`,
//!   e.g. `0/robot1/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_64c1...`;
//! - a node's liveliness token:
//!   `@ros2_lv/<domain_id>/<session id>/<node id>/<node id>/NN/<enclave>/<namespace>/<node name>`;
//! - a publisher's:
//!   `@ros2_lv/<domain_id>/<session id>/<node id>/<entity id>/MP/<enclave>/<namespace>/<node name>/<topic>/<DDS type name>/<type hash>/<qos>`,
//!
//! where names are *mangled* (`/` -> `%`), an empty enclave or namespace is
//! `%`, and the QoS is rmw_zenoh's compact form
//! `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>`
//! in which every value equal to rmw_zenoh's default (reliable, volatile,
//! keep-last, depth 42, infinite durations, automatic liveliness) is left
//! empty; the numbers are `rmw/types.h`'s enum values.

use std::fmt;

/// The prefix of every ROS 2 liveliness token (a Zenoh hermetic namespace:
/// `*` and `**` never match it).
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// What went wrong naming an entity.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// A ROS name that is not one (REP/design "Topic and Service Names").
    #[error("{what} {name:?}: {why}")]
    Invalid {
        /// "namespace", "topic" or "node name".
        what: &'static str,
        /// The name given.
        name: String,
        /// Why it is refused.
        why: &'static str,
    },
}

/// Checks one ROS name token (`robot1`, `scan`, `image/compressed`): ASCII
/// letters, digits and `_`, separated by single `/`, not starting with a digit,
/// no leading or trailing `/`. These are also the characters a Zenoh key may
/// carry without escaping.
pub fn check_relative_name(what: &'static str, name: &str) -> Result<(), NameError> {
    let bad = |why| NameError::Invalid {
        what,
        name: name.to_string(),
        why,
    };
    if name.is_empty() {
        return Err(bad("must not be empty"));
    }
    for token in name.split('/') {
        let Some(first) = token.chars().next() else {
            return Err(bad("has an empty part (a leading, trailing or double `/`)"));
        };
        if first.is_ascii_digit() {
            return Err(bad("a part starts with a digit"));
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(bad("may hold only ASCII letters, digits, `_` and `/`"));
        }
    }
    Ok(())
}

/// `/` -> `%`, as rmw_zenoh's `mangle_name`.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// ROS 2 QoS reliability (`rmw_qos_reliability_policy_e`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// 1.
    Reliable = 1,
    /// 2.
    BestEffort = 2,
}

/// ROS 2 QoS durability (`rmw_qos_durability_policy_e`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// 1: late joiners get the last `depth` samples (`/tf_static`, maps).
    TransientLocal = 1,
    /// 2.
    Volatile = 2,
}

/// ROS 2 QoS history (`rmw_qos_history_policy_e`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    /// 1.
    KeepLast = 1,
    /// 2.
    KeepAll = 2,
}

/// The QoS of a publisher, as far as the bridge sets it (deadline, lifespan
/// and liveliness stay at their defaults).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// History.
    pub history: History,
    /// History depth.
    pub depth: u32,
}

impl Qos {
    /// rclcpp's `SystemDefaultsQoS`-like default of a sensor stream: reliable,
    /// volatile, keep last 10 (`ros2 topic pub`'s and `demo_nodes_cpp`'s).
    pub const DEFAULT: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        history: History::KeepLast,
        depth: 10,
    };

    /// A service's QoS (`rmw_qos_profile_services_default`): reliable,
    /// volatile, keep last 10.
    pub const SERVICES: Qos = Qos::DEFAULT;

    /// `/tf_static`'s QoS (tf2's `StaticBroadcasterQoS`): transient local, keep last 1.
    pub const STATIC: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::TransientLocal,
        history: History::KeepLast,
        depth: 1,
    };

    /// rmw_zenoh's default (`QoS::default_qos`): the values left empty in a token.
    const RMW_ZENOH_DEFAULT: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        history: History::KeepLast,
        depth: 42,
    };

    /// The token form (rmw_zenoh's `qos_to_keyexpr`).
    pub fn to_keyexpr(&self) -> String {
        let d = Qos::RMW_ZENOH_DEFAULT;
        let field = |differs: bool, v: u32| {
            if differs {
                v.to_string()
            } else {
                String::new()
            }
        };
        format!(
            "{}:{}:{},{}:,:,:,,",
            field(self.reliability != d.reliability, self.reliability as u32),
            field(self.durability != d.durability, self.durability as u32),
            field(self.history != d.history, self.history as u32),
            field(self.depth != d.depth, self.depth),
        )
    }
}

/// A fully qualified ROS name from a namespace (`""` for none, or
/// `robot1`) and a relative name (`scan`): `/robot1/scan`.
pub fn qualify(namespace: &str, name: &str) -> String {
    if namespace.is_empty() {
        format!("/{name}")
    } else {
        format!("/{namespace}/{name}")
    }
}

/// A topic key expression: `<domain>/<fqn without leading />/<dds type>/<hash>`.
pub fn topic_key(domain_id: u32, fq_topic: &str, dds_type: &str, type_hash: &str) -> String {
    format!(
        "{domain_id}/{}/{dds_type}/{type_hash}",
        fq_topic.trim_start_matches('/')
    )
}

/// The node the bridge appears as in the ROS graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The Zenoh session id (lower-case hex, as `ZenohId`'s `Display`).
    pub session_id: String,
    /// Id of the node within the session.
    pub node_id: u32,
    /// Namespace without slashes at its ends (`robot1`), or `""`.
    pub namespace: String,
    /// Node name.
    pub name: String,
    /// SROS enclave, `""` when none.
    pub enclave: String,
}

fn mangled_or_percent(s: &str) -> String {
    let q = if s.is_empty() || s == "/" {
        String::new()
    } else if s.starts_with('/') {
        s.to_string()
    } else {
        format!("/{s}")
    };
    if q.is_empty() {
        "%".to_string()
    } else {
        mangle(&q)
    }
}

impl NodeInfo {
    /// The node's `NN` liveliness token.
    pub fn node_token(&self) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{}/NN/{}/{}/{}",
            self.domain_id,
            self.session_id,
            self.node_id,
            self.node_id,
            mangled_or_percent(&self.enclave),
            mangled_or_percent(&self.namespace),
            mangle(&self.name),
        )
    }

    /// The `MP` liveliness token of publisher `entity_id` on `fq_topic`.
    pub fn publisher_token(
        &self,
        entity_id: u32,
        fq_topic: &str,
        dds_type: &str,
        type_hash: &str,
        qos: &Qos,
    ) -> String {
        self.entity_token("MP", entity_id, fq_topic, dds_type, type_hash, qos)
    }

    /// The `SS` liveliness token of service server `entity_id` on
    /// `fq_service` (`dds_type` is the service's, `pkg::srv::dds_::Type_`,
    /// and `type_hash` the service type's hash; `qos` the services' default).
    pub fn service_token(
        &self,
        entity_id: u32,
        fq_service: &str,
        dds_type: &str,
        type_hash: &str,
        qos: &Qos,
    ) -> String {
        self.entity_token("SS", entity_id, fq_service, dds_type, type_hash, qos)
    }

    /// The fully qualified name of the node's private name `~/name`:
    /// `/<namespace>/<node>/name`.
    pub fn private_name(&self, name: &str) -> String {
        qualify(&self.namespace, &format!("{}/{name}", self.name))
    }

    fn entity_token(
        &self,
        kind: &str,
        entity_id: u32,
        fq_name: &str,
        dds_type: &str,
        type_hash: &str,
        qos: &Qos,
    ) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{kind}/{}/{}/{}/{}/{dds_type}/{type_hash}/{}",
            self.domain_id,
            self.session_id,
            self.node_id,
            mangled_or_percent(&self.enclave),
            mangled_or_percent(&self.namespace),
            mangle(&self.name),
            mangle(fq_name),
            qos.to_keyexpr(),
        )
    }
}

/// A publisher's global id, 16 bytes: rmw_zenoh derives it from a hash of the
/// liveliness token; any stable 16 bytes unique to the publisher serve (it is
/// only compared), so the bridge takes the first half of the token's SHA-256.
pub fn gid(token: &str) -> [u8; 16] {
    use sha2::{Digest, Sha256};
    let d = Sha256::digest(token.as_bytes());
    let mut g = [0u8; 16];
    g.copy_from_slice(&d[..16]);
    g
}

/// The attachment rmw_zenoh sends with every sample ("Publishers" in its
/// design document), with every service request and with every reply
/// ("Service Clients" / "Service Servers"): sequence number (i64 LE), source
/// timestamp (Unix ns, i64 LE), the GID's length (one byte, 16) and the GID,
/// the layout of zenoh's serializer for (i64, i64, [u8; 16]). A reply
/// carries the request's sequence number and client GID (so the client
/// matches it to its request) and the server's send time.
pub fn attachment(sequence: i64, unix_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut a = [0u8; 33];
    a[..8].copy_from_slice(&sequence.to_le_bytes());
    a[8..16].copy_from_slice(&unix_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

/// An attachment read back: (sequence, Unix ns, GID).
pub fn parse_attachment(bytes: &[u8]) -> Option<(i64, i64, [u8; 16])> {
    if bytes.len() != 33 || bytes[16] != 16 {
        return None;
    }
    let seq = i64::from_le_bytes(bytes[..8].try_into().ok()?);
    let ts = i64::from_le_bytes(bytes[8..16].try_into().ok()?);
    let gid = bytes[17..].try_into().ok()?;
    Some((seq, ts, gid))
}

impl fmt::Display for Qos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_keyexpr())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_checked() {
        assert!(check_relative_name("topic", "image/compressed").is_ok());
        for bad in ["", "/scan", "scan/", "a//b", "1robot", "rob-ot", "a b"] {
            assert!(check_relative_name("topic", bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn qos_forms() {
        assert_eq!(Qos::DEFAULT.to_keyexpr(), "::,10:,:,:,,");
        assert_eq!(Qos::STATIC.to_keyexpr(), ":1:,1:,:,:,,");
    }

    #[test]
    fn attachment_round_trip() {
        let g = gid("x");
        let a = attachment(7, -3, &g);
        assert_eq!(parse_attachment(&a), Some((7, -3, g)));
        assert_eq!(parse_attachment(&a[..32]), None);
    }
}
