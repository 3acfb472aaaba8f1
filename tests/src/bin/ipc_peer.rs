//! Helper process for the IPC tests and the latency bench.
//!
//! - `ipc-peer peer ROOT`: opens an [`Ipc`] (cleaning dead nodes), prints
//!   `READY pid=<pid> cleaned=<pids>`, then executes stdin commands:
//!   `frame W H SEED SEQ`, `scan N SEED SEQ`, `pose SEQ`, each answered by
//!   `SENT <topic> <seq> <fnv1a64> <subscribers>`. Exits at EOF.
//! - `ipc-peer foreign ROOT attr|type`: creates the scan service as a peer of
//!   another schema would (attribute `layoutd.schema = 3` with v3 types, or
//!   attribute 2, ours, with a v3 header type), prints `READY`, holds it until EOF.
//! - `ipc-peer pong ROOT SIZE`: latency responder; sleeps in a WaitSet on the
//!   frame service, answers each ping with an alignment message carrying the
//!   one-way latency (ns) measured from the ping's CLOCK_MONOTONIC stamp.
//! - `ipc-peer serve ROOT N`: a control server answering N requests (status
//!   with keyframe_id = request count, message naming the command), then exits.

use std::io::BufRead;
use std::process::ExitCode;

use anyhow::{bail, Context};
use iceoryx2::prelude::*;
use layoutd_ipc::transport::{
    FrameGeometry, FramePublisher, Ipc, IpcOptions, SCHEMA_ATTRIBUTE_KEY,
};
use layoutd_ipc::{
    fnv1a64, monotonic_now_ns, service_name, AlignedPose, AlignmentStatus, FrameHeader,
    LidarSample, ScanHeader, Topic, FOURCC_GREY, SCHEMA_VERSION,
};
use layoutd_tests::{pattern_bytes, pattern_scan, sample_bytes};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let r = match args.first().map(String::as_str) {
        Some("peer") if args.len() == 2 => peer(&args[1]),
        Some("foreign") if args.len() == 3 => foreign(&args[1], &args[2]),
        Some("pong") if args.len() == 3 => pong(&args[1], &args[2]),
        Some("serve") if args.len() == 3 => serve(&args[1], &args[2]),
        _ => Err(anyhow::anyhow!(
            "usage: ipc-peer peer ROOT | foreign ROOT attr|type | pong ROOT SIZE"
        )),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ipc-peer: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn num<T: std::str::FromStr>(s: Option<&str>, what: &str) -> anyhow::Result<T> {
    s.and_then(|s| s.parse().ok())
        .with_context(|| format!("bad or missing {what}"))
}

fn peer(root: &str) -> anyhow::Result<()> {
    let ipc = Ipc::open_with(root, &IpcOptions::new("ipc-peer"))?;
    let cleaned: Vec<String> = ipc
        .cleanup_report()
        .cleaned
        .iter()
        .map(|(_, pid)| pid.to_string())
        .collect();
    let scans = ipc.scan_publisher()?;
    let poses = ipc.pose_publisher()?;
    // Ready only once the services exist.
    println!(
        "READY pid={} cleaned={}",
        std::process::id(),
        cleaned.join(",")
    );
    let mut frames: Option<(FrameGeometry, FramePublisher)> = None;
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut w = line.split_whitespace();
        match w.next() {
            Some("frame") => {
                let width: u32 = num(w.next(), "width")?;
                let height: u32 = num(w.next(), "height")?;
                let seed: u64 = num(w.next(), "seed")?;
                let seq: u64 = num(w.next(), "seq")?;
                let g = FrameGeometry {
                    width,
                    height,
                    bytes_per_pixel: 1,
                };
                if frames.as_ref().is_none_or(|(fg, _)| *fg != g) {
                    drop(frames.take()); // release the old data segment first
                    frames = Some((g, ipc.frame_publisher(g)?));
                }
                let Some((_, publisher)) = frames.as_ref() else {
                    bail!("no frame publisher")
                };
                let pixels = pattern_bytes(seed, g.frame_bytes());
                let mut loan = publisher.loan(pixels.len())?;
                *loan.header_mut() = FrameHeader {
                    schema_version: SCHEMA_VERSION,
                    device_id: 0,
                    sequence: seq,
                    stamp_ns: monotonic_now_ns(),
                    width,
                    height,
                    stride: width,
                    fourcc: FOURCC_GREY,
                    dropped_frames: 0,
                    payload_len: pixels.len() as u64,
                };
                let n = loan.write_from_slice(&pixels).send()?;
                println!("SENT frame {seq} {:016x} {n}", fnv1a64(&pixels));
            }
            Some("scan") => {
                let count: usize = num(w.next(), "count")?;
                let seed: u64 = num(w.next(), "seed")?;
                let seq: u64 = num(w.next(), "seq")?;
                let samples = pattern_scan(seed, count);
                let now = monotonic_now_ns();
                let header = ScanHeader {
                    schema_version: SCHEMA_VERSION,
                    device_id: 0,
                    sequence: seq,
                    stamp_start_ns: now.saturating_sub(100_000_000),
                    stamp_end_ns: now,
                    sample_count: count as u32,
                    scan_mode: layoutd_ipc::ScanMode::Boost as u32,
                    lost_samples: 0,
                    _reserved: 0,
                };
                let n = scans.publish_copy(&header, &samples)?;
                println!(
                    "SENT scan {seq} {:016x} {n}",
                    fnv1a64(&sample_bytes(&samples))
                );
            }
            Some("pose") => {
                let seq: u64 = num(w.next(), "seq")?;
                let pose = AlignedPose {
                    schema_version: SCHEMA_VERSION,
                    keyframe_id: seq,
                    stamp_ns: monotonic_now_ns(),
                    lidar_pose: [seq as f64 * 0.1, 0.5, 0.25],
                    ..Default::default()
                };
                let n = poses.publish(&pose)?;
                println!("SENT pose {seq} 0 {n}");
            }
            Some(other) => bail!("unknown command {other:?}"),
            None => {}
        }
    }
    Ok(())
}

/// A v3 scan header: same layout as v2, another type name.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[type_name("layoutd.v3.ScanHeader")]
struct ScanHeaderV2 {
    words: [u64; 6],
}

/// A v3 sample: same layout as v2, another type name.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[type_name("layoutd.v3.LidarSample")]
struct LidarSampleV2 {
    words: [u32; 4],
}

fn foreign(root: &str, mode: &str) -> anyhow::Result<()> {
    const _: () = assert!(size_of::<ScanHeaderV2>() == size_of::<ScanHeader>());
    const _: () = assert!(size_of::<LidarSampleV2>() == size_of::<LidarSample>());
    let node = NodeBuilder::new()
        .name(&NodeName::new("foreign-peer")?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    let name = ServiceName::new(&service_name(root, Topic::Scan))?;
    let version = if mode == "attr" { "3" } else { "2" };
    let attrs = AttributeSpecifier::new()
        .define(&SCHEMA_ATTRIBUTE_KEY.try_into()?, &version.try_into()?)?;
    let builder = node.service_builder(&name);
    let _service: Box<dyn std::any::Any> = match mode {
        "attr" => Box::new(
            builder
                .publish_subscribe::<[LidarSampleV2]>()
                .user_header::<ScanHeaderV2>()
                .create_with_attributes(&attrs)?,
        ),
        "type" => Box::new(
            builder
                .publish_subscribe::<[LidarSample]>()
                .user_header::<ScanHeaderV2>()
                .create_with_attributes(&attrs)?,
        ),
        other => bail!("mode {other:?}: attr or type"),
    };
    println!("READY");
    // Hold the service until the test closes stdin.
    for line in std::io::stdin().lock().lines() {
        line?;
    }
    Ok(())
}

fn pong(root: &str, size: &str) -> anyhow::Result<()> {
    let size: u32 = size.parse().context("size")?;
    let ipc = Ipc::open_with(root, &IpcOptions::new("ipc-peer-pong"))?;
    let pings = ipc.frame_subscriber()?;
    let pongs = ipc.alignment_publisher()?;
    let waitset = ipc.waitset()?;
    let guard = waitset.attach_notification(pings.listener())?;
    println!("READY size={size}");
    let mut quit = false;
    let mut error: Option<anyhow::Error> = None;
    while !quit && error.is_none() {
        waitset.wait_and_process_once(|id| {
            if !id.has_event_from(&guard) {
                return CallbackProgression::Continue;
            }
            let r: anyhow::Result<()> = (|| {
                pings.take_announcements()?;
                while let Some(ping) = pings.receive()? {
                    let received = monotonic_now_ns();
                    let h = *ping.user_header();
                    drop(ping);
                    if h.sequence == u64::MAX {
                        quit = true;
                        return Ok(());
                    }
                    let status = AlignmentStatus {
                        keyframe_id: h.sequence,
                        stamp_ns: received.saturating_sub(h.stamp_ns),
                        ..Default::default()
                    };
                    pongs.publish(&status)?;
                }
                Ok(())
            })();
            if let Err(e) = r {
                error = Some(e);
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        })?;
    }
    match error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn serve(root: &str, n: &str) -> anyhow::Result<()> {
    use layoutd_ipc::{ControlCommand, ControlResponse, CONTROL_OK, CONTROL_UNKNOWN_COMMAND};
    let n: usize = n.parse().context("N")?;
    let ipc = Ipc::open_with(root, &IpcOptions::new("ipc-peer-serve"))?;
    let server = ipc.control_server()?;
    println!("READY");
    let mut answered = 0;
    while answered < n {
        server.wait(std::time::Duration::from_secs(30))?;
        answered += server.serve_pending(|req| {
            let status = AlignmentStatus {
                keyframe_id: answered as u64 + 1,
                ..Default::default()
            };
            match ControlCommand::from_code(req.command) {
                Some(c) => {
                    ControlResponse::new(req.request_id, CONTROL_OK, status, &format!("{c:?} done"))
                }
                None => {
                    ControlResponse::new(req.request_id, CONTROL_UNKNOWN_COMMAND, status, "unknown")
                }
            }
        })?;
    }
    Ok(())
}
