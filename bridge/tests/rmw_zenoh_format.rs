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
    // The service type of `~/status` and `~/realign`, its parts, and the
    // message its `_Event` refers to. REP-2011 hashes a service from a
    // description with `request_message`, `response_message` and
    // `event_message`; rmw_zenoh keys a service by that hash.
    (
        "std_srvs/srv/Trigger",
        "RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f",
        "hpmicro/hpm_sdk middleware/microros/kilted/include/std_srvs/std_srvs/srv/detail/trigger__description.c \
         (rosidl_generator_c output, std_srvs__srv__Trigger__get_type_hash); the same value as Jazzy's in \
         public rmw_zenoh service tests (`0/.../std_srvs::srv::dds_::Trigger_/RIHS01_eeff2cd6...` keys)",
    ),
    (
        "std_srvs/srv/Trigger_Request",
        "RIHS01_d010825374ce8918e72bfd826c82603e60f45419e932ea976f807b74a863a199",
        "hpmicro/hpm_sdk .../std_srvs/srv/detail/trigger__description.c (Trigger_Request)",
    ),
    (
        "std_srvs/srv/Trigger_Response",
        "RIHS01_2d946c21e2fc3f1e9ca6986a8191d85fcc70097a8bb7771a053564bc47009cdf",
        "hpmicro/hpm_sdk .../std_srvs/srv/detail/trigger__description.c (Trigger_Response)",
    ),
    (
        "std_srvs/srv/Trigger_Event",
        "RIHS01_ec4a1d26b0575e61906890342aba9523a2360e9845857c5590fa6e23bc39e1c2",
        "hpmicro/hpm_sdk .../std_srvs/srv/detail/trigger__description.c (Trigger_Event)",
    ),
    (
        "service_msgs/msg/ServiceEventInfo",
        "RIHS01_41bcbbe07a75c9b52bc96bfd5c24d7f0fc0a08c0cb7921b3373c5732345a6f45",
        "hpmicro/hpm_sdk .../std_srvs/srv/detail/trigger__description.c \
         (service_msgs__msg__ServiceEventInfo__EXPECTED_HASH); rosbags 0.11 hashes `char[16] client_gid` \
         as CHAR and gets another value, rosidl reads `char` as uint8",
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

#[test]
fn service_keys_and_tokens() {
    // rmw_zenoh (rmw_service_data.cpp): a service's key has the topic's
    // shape with the service's DDS type name (the response type's without
    // `Response_`) and the service type's hash; its token is `SS`.
    let node = NodeInfo {
        domain_id: 0,
        session_id: "1234abcd".into(),
        node_id: 0,
        namespace: "robot1".into(),
        name: "layoutd_bridge".into(),
        enclave: String::new(),
    };
    let ty = msgs::TRIGGER_SERVICE;
    let dds = dds_type_name(ty);
    assert_eq!(dds, "std_srvs::srv::dds_::Trigger_");
    let hash = type_hash(ty).unwrap();
    let name = node.private_name("realign");
    assert_eq!(name, "/robot1/layoutd_bridge/realign");
    assert_eq!(
        topic_key(0, &name, &dds, &hash),
        "0/robot1/layoutd_bridge/realign/std_srvs::srv::dds_::Trigger_/\
         RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f"
    );
    assert_eq!(
        node.service_token(12, &name, &dds, &hash, &Qos::SERVICES),
        "@ros2_lv/0/1234abcd/0/12/SS/%/%robot1/layoutd_bridge/%robot1%layoutd_bridge%realign/\
         std_srvs::srv::dds_::Trigger_/\
         RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f/::,10:,:,:,,"
    );
}

#[test]
fn trigger_messages_round_trip_in_cdr() {
    // The request rclcpp sends for Trigger: CDR_LE header and the placeholder byte.
    let req: msgs::TriggerRequest = msgs::decode(&[0, 1, 0, 0, 0]).unwrap();
    assert_eq!(req.structure_needs_at_least_one_member, 0);
    assert_eq!(msgs::encode(&req).unwrap(), [0, 1, 0, 0, 0]);
    let resp = msgs::TriggerResponse {
        success: true,
        message: "ok".into(),
    };
    // bool, 3 bytes of padding, u32 length 3, "ok\0".
    let bytes = msgs::encode(&resp).unwrap();
    assert_eq!(bytes, [0, 1, 0, 0, 1, 0, 0, 0, 3, 0, 0, 0, b'o', b'k', 0]);
    assert_eq!(msgs::decode::<msgs::TriggerResponse>(&bytes).unwrap(), resp);
    let err = msgs::decode::<msgs::TriggerRequest>(&[0, 1]).unwrap_err();
    assert!(err.to_string().contains("less than the 4-byte"), "{err}");
    let err = msgs::decode::<msgs::TriggerRequest>(&[0, 7, 0, 0, 0]).unwrap_err();
    assert!(err.to_string().contains("encapsulation"), "{err}");
}
