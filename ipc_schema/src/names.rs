//! Service names: every layoutd service lives under one configurable root.

/// The default root (`[ipc] root` in the config).
pub const DEFAULT_ROOT: &str = "layoutd";

/// The topics a subscriber can name (`layoutctl echo <topic>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// LiDAR revolutions ([`crate::ScanHeader`] + `[LidarSample]`).
    Scan,
    /// Camera frames ([`crate::FrameHeader`] + `[u8]`).
    Frame,
    /// Aligned poses ([`crate::AlignedPose`]).
    Pose,
    /// Floor plan ([`crate::Layout`]).
    Layout,
    /// Alignment status ([`crate::AlignmentStatus`]).
    Alignment,
    /// Segmentation labels ([`crate::LabelsHeader`] + `[u8]`).
    Labels,
}

impl Topic {
    /// Every publish-subscribe topic.
    pub const ALL: [Topic; 6] = [
        Topic::Scan,
        Topic::Frame,
        Topic::Pose,
        Topic::Layout,
        Topic::Alignment,
        Topic::Labels,
    ];

    /// The topic's name, the last part of its service name.
    pub fn as_str(self) -> &'static str {
        match self {
            Topic::Scan => "scan",
            Topic::Frame => "frame",
            Topic::Pose => "pose",
            Topic::Layout => "layout",
            Topic::Alignment => "alignment",
            Topic::Labels => "labels",
        }
    }

    /// Parses a topic name.
    pub fn parse(s: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.as_str() == s)
    }
}

/// The full service name of a topic under `root`, e.g. `layoutd/scan`. The
/// topic's wake-up event service uses the same name (iceoryx2 keys services by
/// name and messaging pattern).
pub fn service_name(root: &str, topic: Topic) -> String {
    format!("{root}/{}", topic.as_str())
}

/// The control request-response service under `root`.
pub fn control_service_name(root: &str) -> String {
    format!("{root}/control")
}

/// The map request-response service under `root` (`layoutctl map`,
/// `layoutctl localize`; [`crate::MapRequest`] / [`crate::MapResponse`]).
pub fn map_service_name(root: &str) -> String {
    format!("{root}/map")
}
