//! Two processes exchange a 1920x1080 frame and a 1600-sample scan over
//! iceoryx2; the bytes received equal the bytes sent.

use std::time::Duration;

use layoutd_ipc::transport::{Ipc, IpcOptions};
use layoutd_ipc::{fnv1a64, FOURCC_GREY};
use layoutd_tests::{pattern_bytes, pattern_scan, sample_bytes, unique_root, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_ipc-peer");
const T: Duration = Duration::from_secs(10);

#[test]
fn frame_and_scan_cross_processes_bit_exact() -> anyhow::Result<()> {
    let root = unique_root("exchange");
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-subscriber"))?;
    let frames = ipc.frame_subscriber()?;
    let scans = ipc.scan_subscriber()?;
    let mut peer = Peer::spawn("publisher", PEER, &["peer", &root])?;
    peer.expect("READY", T)?;

    // 1920x1080 GREY frame.
    peer.send("frame 1920 1080 42 7")?;
    let sent = peer.expect("SENT frame", T)?;
    let sample = frames
        .receive_timeout(T)?
        .expect("a frame within the deadline");
    let h = *sample.user_header();
    assert_eq!(
        (h.width, h.height, h.stride, h.fourcc, h.sequence),
        (1920, 1080, 1920, FOURCC_GREY, 7)
    );
    assert_eq!(h.payload_len, 1920 * 1080);
    let got = sample.payload();
    assert_eq!(got.len(), 1920 * 1080);
    let fnv = format!("{:016x}", fnv1a64(got));
    assert!(
        sent.contains(&fnv),
        "publisher's checksum {sent:?} vs received {fnv}"
    );
    assert!(
        got == pattern_bytes(42, 1920 * 1080).as_slice(),
        "frame bytes differ"
    );
    drop(sample);

    // 1600-sample scan.
    peer.send("scan 1600 9 3")?;
    let sent = peer.expect("SENT scan", T)?;
    let sample = scans
        .receive_timeout(T)?
        .expect("a scan within the deadline");
    assert_eq!(sample.user_header().sample_count, 1600);
    assert_eq!(sample.user_header().sequence, 3);
    assert_eq!(sample.payload(), pattern_scan(9, 1600).as_slice());
    let fnv = format!("{:016x}", fnv1a64(&sample_bytes(sample.payload())));
    assert!(
        sent.contains(&fnv),
        "publisher's checksum {sent:?} vs received {fnv}"
    );
    drop(sample);

    // Nothing else arrived.
    assert!(frames.receive()?.is_none() && scans.receive()?.is_none());
    assert!(peer.finish(T)?.success());
    Ok(())
}

#[test]
fn oversized_frame_is_refused_not_reallocated() -> anyhow::Result<()> {
    let root = unique_root("oversize");
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-publisher"))?;
    let g = layoutd_ipc::transport::FrameGeometry {
        width: 64,
        height: 48,
        bytes_per_pixel: 1,
    };
    let publisher = ipc.frame_publisher(g)?;
    assert_eq!(publisher.max_len(), 64 * 48);
    let err = publisher.loan(64 * 48 + 1).expect_err("too large");
    assert!(err.to_string().contains("at most 3072"), "{err}");
    Ok(())
}
