//! `[bridge]`: `layoutd-bridge`, which republishes layoutd's topics as ROS 2
//! messages over Zenoh, named as ROS 2's `rmw_zenoh` names them. Every key
//! takes effect at the bridge's start ([restart]).

use serde::{Deserialize, Serialize};

use crate::check::{quote, Checker};
use crate::error::ErrorKind;
use crate::strenum::string_enum;

/// Highest rate limit accepted, Hz.
pub const MAX_TOPIC_RATE_HZ: f64 = 1000.0;

string_enum! {
    /// How the bridge's Zenoh session joins the network.
    pub enum ZenohMode {
        /// A peer: talks to peers and routers directly (rmw_zenoh's nodes are
        /// peers that meet through a router at `tcp/localhost:7447`).
        Peer => "peer",
        /// A client: everything through one router it connects to.
        Client => "client",
        /// A router: the bridge is the Zenoh router that rmw_zenoh's nodes
        /// and base stations connect to (rmw_zenoh's `rmw_zenohd` listens on
        /// `tcp/[::]:7447`); it needs a `listen` endpoint.
        Router => "router",
    }
}

/// Longest wait for the daemon's answer to a service request, s.
pub const MAX_SERVICE_TIMEOUT_S: f64 = 60.0;

/// The daemon's control service as ROS 2 services of the bridge's node,
/// `std_srvs/srv/Trigger` each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeServices {
    /// `~/status`: the daemon's status, as `layoutctl status --json`
    /// prints it, in the response's `message`.
    pub status: bool,
    /// `~/realign`: drop the current alignment and search anew, as
    /// `layoutctl realign` does. Off: nobody on the network can ask for it.
    pub realign: bool,
    /// How long the bridge waits for the daemon's answer, 0.01..=60 s; a
    /// request not answered in time gets `success = false`.
    pub timeout_s: f64,
}

impl Default for BridgeServices {
    fn default() -> Self {
        BridgeServices {
            status: true,
            realign: true,
            timeout_s: 2.0,
        }
    }
}

string_enum! {
    /// What a LiDAR revolution becomes.
    pub enum ScanFormat {
        /// `sensor_msgs/LaserScan`, resampled to equal angle steps.
        LaserScan => "laserscan",
        /// `sensor_msgs/PointCloud2` (x, y, z, intensity as float32), every sample.
        PointCloud2 => "pointcloud2",
    }
}

/// One published ROS topic: on or off, and at most how often.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TopicConfig {
    /// Publish it.
    pub enabled: bool,
    /// At most this many messages per second, 0..=1000; 0: every message.
    pub max_rate_hz: f64,
}

impl TopicConfig {
    const fn on(max_rate_hz: f64) -> Self {
        TopicConfig {
            enabled: true,
            max_rate_hz,
        }
    }
}

impl Default for TopicConfig {
    fn default() -> Self {
        TopicConfig::on(0.0)
    }
}

/// The allow-list of topics, each under the robot's namespace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeTopics {
    /// `scan`: the LiDAR's revolutions (`ROOT/scan`).
    pub scan: TopicConfig,
    /// `odom`: `nav_msgs/Odometry` of the keyframe poses (`ROOT/pose`).
    pub odom: TopicConfig,
    /// `pose`: `geometry_msgs/PoseWithCovarianceStamped` of the keyframe poses.
    pub pose: TopicConfig,
    /// `tf`: map -> laser at every keyframe pose.
    pub tf: TopicConfig,
    /// `tf_static`: laser -> camera, the estimated extrinsic, once per
    /// alignment epoch (TRANSIENT_LOCAL).
    pub tf_static: TopicConfig,
    /// `map`: `nav_msgs/OccupancyGrid` of the floor region (`ROOT/layout`,
    /// TRANSIENT_LOCAL).
    pub map: TopicConfig,
    /// `walls`: `visualization_msgs/MarkerArray` of walls and corners.
    pub walls: TopicConfig,
    /// `diagnostics`: `diagnostic_msgs/DiagnosticArray` of the alignment
    /// status (`ROOT/alignment`) and the bridge's own counts.
    pub diagnostics: TopicConfig,
    /// `image/compressed`: camera frames, downscaled and JPEG-compressed
    /// (`ROOT/frame`). Off unless asked: frames are the heaviest stream.
    pub image: TopicConfig,
}

impl Default for BridgeTopics {
    fn default() -> Self {
        BridgeTopics {
            scan: TopicConfig::on(10.0),
            odom: TopicConfig::on(0.0),
            pose: TopicConfig::on(0.0),
            tf: TopicConfig::on(0.0),
            tf_static: TopicConfig::on(0.0),
            map: TopicConfig::on(1.0),
            walls: TopicConfig::on(1.0),
            diagnostics: TopicConfig::on(1.0),
            image: TopicConfig {
                enabled: false,
                max_rate_hz: 2.0,
            },
        }
    }
}

impl BridgeTopics {
    /// (name, settings) of every topic, in the file's order.
    pub fn all(&self) -> [(&'static str, TopicConfig); 9] {
        [
            ("scan", self.scan),
            ("odom", self.odom),
            ("pose", self.pose),
            ("tf", self.tf),
            ("tf_static", self.tf_static),
            ("map", self.map),
            ("walls", self.walls),
            ("diagnostics", self.diagnostics),
            ("image", self.image),
        ]
    }
}

/// TF frame names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeFrames {
    /// The map (layoutd's world frame).
    pub map: String,
    /// The LiDAR.
    pub laser: String,
    /// The camera (OpenCV axes: x right, y down, z forward).
    pub camera: String,
}

impl Default for BridgeFrames {
    fn default() -> Self {
        BridgeFrames {
            map: "map".into(),
            laser: "base_laser".into(),
            camera: "camera_optical".into(),
        }
    }
}

/// `[bridge]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeConfig {
    /// Zenoh mode.
    pub mode: ZenohMode,
    /// Zenoh endpoints to connect to (`tcp/192.168.1.2:7447`), retried
    /// until they answer and again whenever a link drops.
    pub connect: Vec<String>,
    /// Zenoh endpoints to listen on (`tcp/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// Join any Zenoh peer found by UDP multicast. Off: only `connect` and
    /// `listen` (and what their peers gossip).
    pub multicast_scouting: bool,
    /// `ROS_DOMAIN_ID`, 0..=232.
    pub domain_id: u32,
    /// The robot's name: the ROS namespace of every topic (`robot1/scan`);
    /// empty: no namespace.
    pub robot: String,
    /// The ROS node name the bridge appears as.
    pub node_name: String,
    /// Frame names.
    pub frames: BridgeFrames,
    /// What a scan becomes.
    pub scan_format: ScanFormat,
    /// Shortest and longest range written into a LaserScan, m.
    pub range_min_m: f64,
    /// See `range_min_m`.
    pub range_max_m: f64,
    /// Cell size of the floor-region map, 0.01..=1 m.
    pub map_resolution_m: f64,
    /// Frames are scaled by this before compression, 0.05..=1.
    pub image_scale: f64,
    /// JPEG quality, 1..=100.
    pub jpeg_quality: u32,
    /// The allow-list.
    pub topics: BridgeTopics,
    /// The control services.
    pub services: BridgeServices,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            mode: ZenohMode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            domain_id: 0,
            robot: String::new(),
            node_name: "layoutd_bridge".into(),
            frames: BridgeFrames::default(),
            scan_format: ScanFormat::LaserScan,
            range_min_m: 0.15,
            range_max_m: 25.0,
            map_resolution_m: 0.05,
            image_scale: 0.25,
            jpeg_quality: 75,
            topics: BridgeTopics::default(),
            services: BridgeServices::default(),
        }
    }
}

/// Why `name` is not a ROS name (relative, `/`-separated parts of ASCII
/// letters, digits and `_`, none starting with a digit), or None.
fn ros_name_problem(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        return Some("must not be empty");
    }
    for part in name.split('/') {
        match part.chars().next() {
            None => return Some("must not start or end with `/` nor hold `//`"),
            Some(c) if c.is_ascii_digit() => return Some("a part must not start with a digit"),
            _ => {}
        }
        if !part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Some("may hold only ASCII letters, digits, `_` and `/`");
        }
    }
    None
}

impl BridgeConfig {
    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        for (key, list) in [("connect", &self.connect), ("listen", &self.listen)] {
            for e in list {
                let ok = e
                    .split_once('/')
                    .is_some_and(|(proto, addr)| !proto.is_empty() && !addr.is_empty());
                if !ok || e.chars().any(char::is_whitespace) {
                    c.fail(
                        key,
                        Some(quote(e)),
                        ErrorKind::InvalidValue,
                        "must be a Zenoh endpoint `<protocol>/<address>`, e.g. \"tcp/192.168.1.2:7447\"",
                    );
                }
            }
        }
        match self.mode {
            ZenohMode::Router if self.listen.is_empty() => c.fail(
                "listen",
                Some("[]".into()),
                ErrorKind::Inconsistent,
                "mode = \"router\" needs an endpoint to listen on, e.g. [\"tcp/0.0.0.0:7447\"] \
                 (rmw_zenoh's nodes connect to tcp/localhost:7447)",
            ),
            ZenohMode::Client if self.connect.is_empty() && !self.multicast_scouting => c.fail(
                "connect",
                Some("[]".into()),
                ErrorKind::Inconsistent,
                "mode = \"client\" needs a router to connect to, e.g. [\"tcp/192.168.1.2:7447\"], \
                 or multicast_scouting = true to find one",
            ),
            _ => {}
        }
        c.int_in("domain_id", self.domain_id, 0, 232, "");
        if !self.robot.is_empty() {
            if let Some(why) = ros_name_problem(&self.robot) {
                c.fail(
                    "robot",
                    Some(quote(&self.robot)),
                    ErrorKind::InvalidValue,
                    why,
                );
            }
        }
        let node_problem = ros_name_problem(&self.node_name).or_else(|| {
            self.node_name
                .contains('/')
                .then_some("must be one name, without `/`")
        });
        if let Some(why) = node_problem {
            c.fail(
                "node_name",
                Some(quote(&self.node_name)),
                ErrorKind::InvalidValue,
                why,
            );
        }
        {
            let mut f = c.table("frames");
            for (key, v) in [
                ("map", &self.frames.map),
                ("laser", &self.frames.laser),
                ("camera", &self.frames.camera),
            ] {
                if let Some(why) = ros_name_problem(v) {
                    f.fail(key, Some(quote(v)), ErrorKind::InvalidValue, why);
                }
            }
        }
        c.f64_in("range_min_m", self.range_min_m, 0.0, 100.0, "m");
        c.f64_in("range_max_m", self.range_max_m, 0.0, 100.0, "m");
        if self.range_min_m >= self.range_max_m {
            c.fail(
                "range_max_m",
                Some(crate::check::fmt_f64(self.range_max_m)),
                ErrorKind::Inconsistent,
                format!(
                    "must be greater than range_min_m ({})",
                    crate::check::fmt_f64(self.range_min_m)
                ),
            );
        }
        c.f64_in("map_resolution_m", self.map_resolution_m, 0.01, 1.0, "m");
        c.f64_in("image_scale", self.image_scale, 0.05, 1.0, "");
        c.int_in("jpeg_quality", self.jpeg_quality, 1, 100, "");
        c.table("services").f64_in(
            "timeout_s",
            self.services.timeout_s,
            0.01,
            MAX_SERVICE_TIMEOUT_S,
            "s",
        );
        let mut t = c.table("topics");
        for (name, topic) in self.topics.all() {
            let mut k = t.table(name);
            k.f64_in(
                "max_rate_hz",
                topic.max_rate_hz,
                0.0,
                MAX_TOPIC_RATE_HZ,
                "Hz",
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_bad_values_are_named() {
        let mut out = Vec::new();
        BridgeConfig::default().check(&mut Checker::new(&mut out).table("bridge"));
        assert!(out.is_empty(), "{out:?}");

        let bad = BridgeConfig {
            connect: vec!["192.168.1.2:7447".into()],
            robot: "robot 1".into(),
            node_name: "a/b".into(),
            range_min_m: 30.0,
            ..Default::default()
        };
        let mut out = Vec::new();
        bad.check(&mut Checker::new(&mut out).table("bridge"));
        let keys: Vec<&str> = out.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "bridge.connect",
                "bridge.robot",
                "bridge.node_name",
                "bridge.range_max_m"
            ]
        );
        assert_eq!(out[0].value.as_deref(), Some("\"192.168.1.2:7447\""));
    }

    #[test]
    fn router_and_client_modes_need_their_endpoints() {
        let keys = |cfg: BridgeConfig| {
            let mut out = Vec::new();
            cfg.check(&mut Checker::new(&mut out).table("bridge"));
            out.into_iter()
                .map(|v| (v.key, v.message))
                .collect::<Vec<_>>()
        };
        let router = BridgeConfig {
            mode: ZenohMode::Router,
            ..Default::default()
        };
        let got = keys(router.clone());
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].0, "bridge.listen");
        assert!(got[0].1.contains("mode = \"router\""), "{}", got[0].1);
        let listening = BridgeConfig {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..router
        };
        assert!(keys(listening).is_empty());
        let client = BridgeConfig {
            mode: ZenohMode::Client,
            ..Default::default()
        };
        let got = keys(client.clone());
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].0, "bridge.connect");
        let scouting = BridgeConfig {
            multicast_scouting: true,
            ..client
        };
        assert!(keys(scouting).is_empty());
        let slow = BridgeConfig {
            services: BridgeServices {
                timeout_s: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        let got = keys(slow);
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].0, "bridge.services.timeout_s");
    }
}
