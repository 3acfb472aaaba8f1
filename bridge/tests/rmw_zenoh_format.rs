//! The bridge's names against the published ones: the RIHS01 type hashes it
//! computes from the message definitions against the hashes ROS 2 Jazzy's
//! rosidl generates for the same types, and its key expressions and
//! liveliness tokens against the examples of rmw_zenoh's own design
//! document (ros2/rmw_zenoh, docs/design.md, "Topic and Service name mapping
//! to Zenoh key expressions" and "Graph Cache").

use layoutd_bridge::idl::{dds_type_name, type_hash};
use layoutd_bridge::keys::{qualify, topic_key, NodeInfo, Qos};
use layoutd_bridge::msgs::{self, RosMessage};

/// (type, expected hash, where the expected value is published).
const PUBLISHED: &[(&str, &str, &str)] = &[
    (
        "std_msgs/msg/String",
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        "ros2/rmw_zenoh docs/design.md, the `chatter` key expression example",
    ),
    (
        "builtin_interfaces/msg/Time",
        "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
        "hpmicro/hpm_sdk middleware/microros/kilted/include/builtin_interfaces/builtin_interfaces/msg/detail/time__description.c (rosidl_generator_c output)",
    ),
    (
        "std_msgs/msg/Header",
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
        "hpmicro/hpm_sdk middleware/microros/kilted/include/std_msgs/std_msgs/msg/detail/header__description.c; ZettaScaleLabs/ros-z crates/ros-z-codegen/tests/hash_regression.rs (Jazzy)",
    ),
    (
        "sensor_msgs/msg/LaserScan",
        "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
        "hpmicro/hpm_sdk middleware/microros/kilted/include/sensor_msgs/sensor_msgs/msg/detail/laser_scan__description.c",
    ),
    (
        "nav_msgs/msg/Odometry",
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
        "hpmicro/hpm_sdk .../nav_msgs/nav_msgs/msg/detail/odometry__description.c; ZettaScaleLabs/ros-z crates/ros-z-codegen/tests/hash_regression.rs (Jazzy)",
    ),
    (
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
        "hpmicro/hpm_sdk .../geometry_msgs/geometry_msgs/msg/detail/pose_with_covariance_stamped__description.c",
    ),
    (
        "tf2_msgs/msg/TFMessage",
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
        "rosbags 0.11 (PyPI) Stores.ROS2_JAZZY hash_rihs01; the same hash in `@ros2_lv/.../%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f0...` tokens captured from Jazzy's static_transform_publisher in public test fixtures",
    ),
    (
        "nav_msgs/msg/OccupancyGrid",
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
        "hpmicro/hpm_sdk .../nav_msgs/nav_msgs/msg/detail/occupancy_grid__description.c",
    ),
    (
        "visualization_msgs/msg/MarkerArray",
        "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
        "hpmicro/hpm_sdk .../visualization_msgs/visualization_msgs/msg/detail/marker_array__description.c; micro-ROS/micro_ros_arduino src/visualization_msgs/msg/detail/marker_array__struct.h",
    ),
    (
        "visualization_msgs/msg/Marker",
        "RIHS01_45b13ccf791f225962bf74e746f9644518855d783a6f42ba0cc14fde2b4f3ce0",
        "hpmicro/hpm_sdk .../visualization_msgs/visualization_msgs/msg/detail/marker__description.c",
    ),
    (
        "diagnostic_msgs/msg/DiagnosticArray",
        "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
        "hpmicro/hpm_sdk .../diagnostic_msgs/diagnostic_msgs/msg/detail/diagnostic_array__description.c",
    ),
    (
        "sensor_msgs/msg/PointCloud2",
        "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
        "hpmicro/hpm_sdk .../sensor_msgs/sensor_msgs/msg/detail/point_cloud2__description.c",
    ),
    (
        "sensor_msgs/msg/CompressedImage",
        "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
        "hpmicro/hpm_sdk .../sensor_msgs/sensor_msgs/msg/detail/compressed_image__description.c",
    ),
];

// hpm_sdk's generated files are for Kilted; these types' definitions are the
// same in Jazzy (rosbags' Jazzy store hashes them to the same values, see
// bridge/tests/python/decode_samples.py).

#[test]
fn computed_type_hashes_match_the_published_ones() {
    let mut wrong = Vec::new();
    for (ty, expected, source) in PUBLISHED {
        let got = type_hash(ty).unwrap_or_else(|e| panic!("{ty}: {e}"));
        if got != *expected {
            wrong.push(format!(
                "{ty}: computed {got}, published {expected} ({source})"
            ));
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}

#[test]
fn every_published_type_has_a_checked_hash() {
    for ty in [
        msgs::LaserScan::TYPE_NAME,
        msgs::PointCloud2::TYPE_NAME,
        msgs::Odometry::TYPE_NAME,
        msgs::PoseWithCovarianceStamped::TYPE_NAME,
        msgs::TFMessage::TYPE_NAME,
        msgs::OccupancyGrid::TYPE_NAME,
        msgs::MarkerArray::TYPE_NAME,
        msgs::DiagnosticArray::TYPE_NAME,
        msgs::CompressedImage::TYPE_NAME,
    ] {
        assert!(
            PUBLISHED.iter().any(|(t, _, _)| *t == ty),
            "{ty} is published by the bridge but its hash is not checked"
        );
    }
}

const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";

#[test]
fn topic_keys_match_the_design_documents_examples() {
    let dds = dds_type_name("std_msgs/msg/String");
    let hash = type_hash("std_msgs/msg/String").unwrap();
    // `chatter` topic (with ROS_DOMAIN_ID=0 by default).
    assert_eq!(
        topic_key(0, &qualify("", "chatter"), &dds, &hash),
        format!("0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}")
    );
    // `chatter` topic, using `/robot1` as a namespace.
    assert_eq!(
        topic_key(0, &qualify("robot1", "chatter"), &dds, &hash),
        format!("0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}")
    );
}

#[test]
fn liveliness_tokens_match_the_design_documents_examples() {
    let listener = NodeInfo {
        domain_id: 2,
        session_id: "aac3178e146ba6f1fc6e6a4085e77f21".into(),
        node_id: 0,
        namespace: String::new(),
        name: "listener".into(),
        enclave: String::new(),
    };
    assert_eq!(
        listener.node_token(),
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    );
    let talker = NodeInfo {
        session_id: "8b20917502ee955ac4476e0266340d5c".into(),
        name: "talker".into(),
        ..listener
    };
    let dds = dds_type_name("std_msgs/msg/String");
    let hash = type_hash("std_msgs/msg/String").unwrap();
    // The talker's publisher: depth 7 (demo_nodes_cpp's talker), the rest default.
    let qos = Qos {
        depth: 7,
        ..Qos::DEFAULT
    };
    assert_eq!(
        talker.publisher_token(10, &qualify("", "chatter"), &dds, &hash, &qos),
        format!(
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/\
             std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
        )
    );
    // The listener's subscription token has the same shape with `MS` and
    // depth 10: the bridge's default QoS writes the same QoS part.
    assert_eq!(Qos::DEFAULT.to_keyexpr(), "::,10:,:,:,,");
}

#[test]
fn namespaced_and_transient_local_tokens() {
    let node = NodeInfo {
        domain_id: 0,
        session_id: "1234abcd".into(),
        node_id: 0,
        namespace: "robot1".into(),
        name: "layoutd_bridge".into(),
        enclave: String::new(),
    };
    assert_eq!(
        node.node_token(),
        "@ros2_lv/0/1234abcd/0/0/NN/%/%robot1/layoutd_bridge"
    );
    let ty = msgs::TFMessage::TYPE_NAME;
    let token = node.publisher_token(
        5,
        &qualify("robot1", "tf_static"),
        &dds_type_name(ty),
        &type_hash(ty).unwrap(),
        &Qos::STATIC,
    );
    assert_eq!(
        token,
        "@ros2_lv/0/1234abcd/0/5/MP/%/%robot1/layoutd_bridge/%robot1%tf_static/\
         tf2_msgs::msg::dds_::TFMessage_/\
         RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/:1:,1:,:,:,,"
    );
}
