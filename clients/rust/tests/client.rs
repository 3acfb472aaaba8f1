//! The Rust API and the C ABI against real iceoryx2 services published in
//! this process by the transport layoutd's processes use: what is published
//! is received; a timeout tells a missing publisher from a silent one; a
//! foreign schema is refused at connect; a bad config names its file; a
//! scan cut to the caller's buffer says so. Each test has its own root.

use std::ffi::CStr;
use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::attribute::AttributeSpecifier;
use layoutd_client::ffi::*;
use layoutd_client::{
    AlignedPose, Client, ConnectError, LidarSample, ReceiveError, ScanHeader, SCHEMA_VERSION,
};
use layoutd_ipc::transport::{Ipc, IpcOptions, SCHEMA_ATTRIBUTE_KEY};

fn root(name: &str) -> String {
    format!("layoutd-client-test/{name}-{}", std::process::id())
}

fn client(root: &str) -> Client {
    Client::connect_to(root, None, "test").expect("connect")
}

fn publisher_ipc(root: &str) -> Ipc {
    Ipc::open_with(root, &IpcOptions::new("client-test-publisher")).expect("ipc")
}

fn pose(id: u64) -> AlignedPose {
    AlignedPose {
        schema_version: SCHEMA_VERSION,
        keyframe_id: id,
        lidar_pose: [1.0 + id as f64, -2.5, 0.25],
        mono_to_unix_ns: -42,
        ..Default::default()
    }
}

#[test]
fn receives_what_is_published_and_tells_silence_from_absence() {
    let root = root("receive");
    let c = client(&root);
    let poses = c.pose_subscriber().expect("pose subscriber");
    // Nobody publishes: the timeout says so, with the root and the path.
    match poses.receive(Duration::from_millis(20)) {
        Err(ReceiveError::NoService(n)) => {
            let text = n.to_string();
            assert!(text.contains(&format!("root {root:?}")), "{text}");
            assert!(text.contains("/tmp/iceoryx2"), "{text}");
        }
        other => panic!("expected NoService, got {other:?}"),
    }
    assert!(matches!(
        poses.wait_for_publisher(Duration::ZERO),
        Err(ReceiveError::NoService(_))
    ));

    let ipc = publisher_ipc(&root);
    let publisher = ipc.pose_publisher().expect("pose publisher");
    poses
        .wait_for_publisher(Duration::from_secs(10))
        .expect("the publisher is there");
    assert_eq!(poses.publishers(), 1);
    // A publisher that sent nothing: silent, not missing.
    match poses.receive(Duration::from_millis(20)) {
        Err(ReceiveError::NoMessagesYet(m)) => {
            assert_eq!(m.publishers, 1);
            assert!(m.to_string().contains("no messages yet"), "{m}");
        }
        other => panic!("expected NoMessagesYet, got {other:?}"),
    }
    for id in 0..3 {
        publisher.publish(&pose(id)).expect("publish");
    }
    for id in 0..3 {
        assert_eq!(
            poses.receive(Duration::from_secs(10)).expect("pose"),
            pose(id)
        );
    }
    assert_eq!(poses.try_receive().expect("try"), None);

    // The same through the C ABI.
    let mut h: *mut LayoutdClient = std::ptr::null_mut();
    let path = std::ffi::CString::new("/nonexistent/layoutd.toml").expect("cstring");
    // SAFETY: valid pointers.
    let rc = unsafe { layoutd_client_connect(path.as_ptr(), &mut h) };
    assert_eq!(rc, LAYOUTD_ERR_CONFIG);
    // SAFETY: the library's NUL-terminated error string.
    let err = unsafe { CStr::from_ptr(layoutd_last_error()) }.to_string_lossy();
    assert!(err.contains("/nonexistent/layoutd.toml"), "{err}");
    assert!(h.is_null(), "no client on failure");
}

#[test]
fn ffi_receives_and_cuts_scans_to_the_buffer() {
    let root = root("ffi");
    let dir = std::env::temp_dir().join(format!("layoutd-client-ffi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let config = dir.join("layoutd.toml");
    std::fs::write(&config, format!("[ipc]\nroot = \"{root}\"\n")).expect("config");
    let cpath = std::ffi::CString::new(config.to_string_lossy().as_bytes()).expect("cstring");
    let mut h: *mut LayoutdClient = std::ptr::null_mut();
    // SAFETY: valid pointers throughout; handles freed once.
    unsafe {
        assert_eq!(layoutd_client_connect(cpath.as_ptr(), &mut h), LAYOUTD_OK);
        assert_eq!(
            CStr::from_ptr(layoutd_client_root(h))
                .to_str()
                .expect("utf8"),
            root
        );
        let mut poses: *mut LayoutdPoseSubscriber = std::ptr::null_mut();
        let mut scans: *mut LayoutdScanSubscriber = std::ptr::null_mut();
        assert_eq!(layoutd_pose_subscriber_open(h, &mut poses), LAYOUTD_OK);
        assert_eq!(layoutd_scan_subscriber_open(h, &mut scans), LAYOUTD_OK);
        let mut p = AlignedPose::default();
        assert_eq!(
            layoutd_pose_receive(poses, 0, &mut p),
            LAYOUTD_ERR_NO_SERVICE
        );
        assert_eq!(
            layoutd_pose_receive(poses, 0, std::ptr::null_mut()),
            LAYOUTD_ERR_INVALID_ARGUMENT
        );
        assert_eq!(
            layoutd_client_status(h, 50, std::ptr::null_mut()),
            LAYOUTD_ERR_NO_SERVICE
        );

        let ipc = publisher_ipc(&root);
        let pp = ipc.pose_publisher().expect("pose publisher");
        let sp = ipc.scan_publisher().expect("scan publisher");
        assert_eq!(layoutd_scan_wait_for_publisher(scans, 10_000), LAYOUTD_OK);
        pp.publish(&pose(7)).expect("publish");
        assert_eq!(layoutd_pose_receive(poses, 10_000, &mut p), LAYOUTD_OK);
        assert_eq!(p, pose(7));
        let samples: Vec<LidarSample> = (0..100)
            .map(|i| LidarSample {
                angle_rad: i as f32 * 0.01,
                range_m: 1.0 + i as f32,
                ..Default::default()
            })
            .collect();
        let header = ScanHeader {
            schema_version: SCHEMA_VERSION,
            sequence: 5,
            sample_count: 100,
            ..Default::default()
        };
        for _ in 0..2 {
            sp.publish_copy(&header, &samples).expect("scan");
        }
        let mut hdr = ScanHeader::default();
        let mut buf = vec![LidarSample::default(); 100];
        let mut count = 0usize;
        assert_eq!(
            layoutd_scan_receive(scans, 10_000, &mut hdr, buf.as_mut_ptr(), 10, &mut count),
            LAYOUTD_ERR_TRUNCATED
        );
        assert_eq!((count, hdr), (100, header));
        assert_eq!(&buf[..10], &samples[..10]);
        assert_eq!(buf[10], LidarSample::default(), "nothing past the capacity");
        assert_eq!(
            layoutd_scan_receive(scans, 10_000, &mut hdr, buf.as_mut_ptr(), 100, &mut count),
            LAYOUTD_OK
        );
        assert_eq!((count, &buf), (100, &samples));
        layoutd_scan_subscriber_free(scans);
        layoutd_pose_subscriber_free(poses);
        layoutd_client_free(h);
        layoutd_client_free(std::ptr::null_mut());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn foreign_schema_is_refused_at_connect() {
    let root = root("schema");
    let node = NodeBuilder::new()
        .name(&NodeName::new("client-test-foreign").expect("name"))
        .config(&iceoryx2::config::Config::default())
        .create::<ipc::Service>()
        .expect("node");
    let name = ServiceName::new(&format!("{root}/pose")).expect("service name");
    let attrs = AttributeSpecifier::new()
        .define(
            &SCHEMA_ATTRIBUTE_KEY.try_into().expect("key"),
            &"1".try_into().expect("value"),
        )
        .expect("attribute");
    let _service = node
        .service_builder(&name)
        .publish_subscribe::<u64>()
        .create_with_attributes(&attrs)
        .expect("foreign service");
    match Client::connect_to(&root, None, "test") {
        Err(ConnectError::SchemaMismatch(m)) => {
            assert_eq!(m.theirs.as_deref(), Some("1"));
            let text = m.to_string();
            assert!(
                text.contains("schema version 1")
                    && text.contains(&format!("version {SCHEMA_VERSION}")),
                "{text}"
            );
        }
        other => panic!("expected SchemaMismatch, got {other:?}"),
    }
}

#[test]
fn config_root_and_errors_name_the_file() {
    let dir = std::env::temp_dir().join(format!("layoutd-client-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let good = dir.join("good.toml");
    let root = root("config");
    std::fs::write(&good, format!("[ipc]\nroot = \"{root}\"\n")).expect("write");
    let c = Client::connect(Some(&good)).expect("connect");
    assert_eq!(c.root(), root);
    assert_eq!(
        c.target().config_source,
        format!("{} (given to connect)", good.display())
    );
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[ipc]\nrot = \"x\"\n").expect("write");
    match Client::connect(Some(&bad)) {
        Err(e @ ConnectError::Config { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("bad.toml") && text.contains("ipc.rot"),
                "{text}"
            );
        }
        other => panic!("expected a config error, got {other:?}"),
    }
    let missing: PathBuf = dir.join("missing.toml");
    assert!(matches!(
        Client::connect(Some(&missing)),
        Err(ConnectError::Config { .. })
    ));
    let _ = std::fs::remove_dir_all(&dir);
}
