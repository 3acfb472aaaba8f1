//! Publish-to-receive latency between two processes for 64 B, 64 KiB, 2 MiB
//! and 4 MiB payloads, woken the way the daemon is: the receiver sleeps in a
//! WaitSet on the topic's event service (no busy loop).
//!
//! The bench process loans a frame of the payload size, writes only its
//! header (sequence + CLOCK_MONOTONIC stamp: zero-copy means the payload is
//! written in place by its producer and never copied, so its size must not
//! matter) and sends it; the `ipc-peer pong` process wakes, measures the
//! one-way latency from the stamp and answers on the alignment service; the
//! bench process wakes from its own WaitSet on the answer.
//!
//! Criterion times the round trip / 2; the one-way latencies measured by the
//! receiver are collected per message and printed as median / p99 at the end.
//!
//! Run: `cargo bench -p layoutd-tests --bench ipc_latency`

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use iceoryx2::prelude::*;
use layoutd_ipc::transport::{AlignmentSubscriber, FrameGeometry, FramePublisher, Ipc, IpcOptions};
use layoutd_ipc::{monotonic_now_ns, FrameHeader, FOURCC_GREY, SCHEMA_VERSION};
use layoutd_tests::{unique_root, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_ipc-peer");
const SIZES: [(usize, &str); 4] = [
    (64, "64B"),
    (64 << 10, "64KiB"),
    (2 << 20, "2MiB"),
    (4 << 20, "4MiB"),
];

struct Link {
    publisher: FramePublisher,
    pongs: AlignmentSubscriber,
    waitset: WaitSet<ipc::Service>,
    size: usize,
    seq: u64,
    one_way_ns: Vec<u64>,
    half_rtt_ns: Vec<u64>,
}

impl Link {
    /// One ping-pong; returns the round trip.
    fn round_trip(&mut self) -> Duration {
        self.seq += 1;
        let seq = self.seq;
        let start = Instant::now();
        self.ping(seq);
        let guard = self
            .waitset
            .attach_notification(self.pongs.listener())
            .expect("attach");
        let mut one_way = None;
        while one_way.is_none() {
            self.waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&guard) {
                            self.pongs.take_announcements().expect("announcements");
                            while let Some(p) = self.pongs.receive().expect("receive") {
                                if p.payload().keyframe_id == seq {
                                    one_way = Some(p.payload().stamp_ns);
                                }
                            }
                        }
                        CallbackProgression::Continue
                    },
                    Duration::from_secs(2),
                )
                .expect("wait");
            assert!(
                start.elapsed() < Duration::from_secs(2),
                "no pong for ping {seq}"
            );
        }
        let rtt = start.elapsed();
        self.one_way_ns.push(one_way.unwrap_or_default());
        self.half_rtt_ns.push(rtt.as_nanos() as u64 / 2);
        rtt
    }

    fn ping(&self, seq: u64) {
        let mut loan = self.publisher.loan(self.size).expect("loan");
        *loan.header_mut() = FrameHeader {
            schema_version: SCHEMA_VERSION,
            sequence: seq,
            stamp_ns: monotonic_now_ns(),
            width: self.size as u32,
            height: 1,
            stride: self.size as u32,
            fourcc: FOURCC_GREY,
            payload_len: self.size as u64,
            ..Default::default()
        };
        // SAFETY: only the header is written, on purpose (the payload is the
        // producer's business and is never copied); the chunk is shared
        // memory holding zeros or an earlier ping, and the receiver reads
        // only the header.
        let sample = unsafe { loan.assume_init() };
        sample.send().expect("send");
    }
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1e3
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("ipc_publish_to_receive");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    let mut summary = Vec::new();
    for (size, label) in SIZES {
        let root = unique_root(&format!("bench-{label}"));
        let ipc = Ipc::open_with(&root, &IpcOptions::new("ipc-latency-bench")).expect("ipc");
        let publisher = ipc
            .frame_publisher(FrameGeometry {
                width: size as u32,
                height: 1,
                bytes_per_pixel: 1,
            })
            .expect("frame publisher");
        let pongs = ipc.alignment_subscriber().expect("pong subscriber");
        let waitset = ipc.waitset().expect("waitset");
        let mut peer =
            Peer::spawn("pong", PEER, &["pong", &root, &size.to_string()]).expect("spawn pong");
        peer.expect("READY", Duration::from_secs(10))
            .expect("pong ready");
        let mut link = Link {
            publisher,
            pongs,
            waitset,
            size,
            seq: 0,
            one_way_ns: Vec::new(),
            half_rtt_ns: Vec::new(),
        };
        for _ in 0..200 {
            link.round_trip();
        }
        link.one_way_ns.clear();
        link.half_rtt_ns.clear();
        group.bench_function(label, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    total += link.round_trip() / 2;
                }
                total
            })
        });
        link.seq = u64::MAX - 1;
        link.ping(u64::MAX);
        let _ = peer.finish(Duration::from_secs(5));
        let mut ow = std::mem::take(&mut link.one_way_ns);
        let mut hr = std::mem::take(&mut link.half_rtt_ns);
        ow.sort_unstable();
        hr.sort_unstable();
        summary.push((
            label,
            ow.len(),
            percentile(&ow, 0.5),
            percentile(&ow, 0.99),
            percentile(&hr, 0.5),
            percentile(&hr, 0.99),
        ));
    }
    group.finish();
    println!("\npublish-to-receive latency, WaitSet wake-up, two processes (us):");
    println!(
        "{:>6} {:>8} {:>12} {:>12} {:>14} {:>14}",
        "size", "msgs", "one-way p50", "one-way p99", "rtt/2 p50", "rtt/2 p99"
    );
    for (label, n, a, b, c2, d) in &summary {
        println!("{label:>6} {n:>8} {a:>12.1} {b:>12.1} {c2:>14.1} {d:>14.1}");
    }
    if let (Some(first), Some(last)) = (summary.first(), summary.last()) {
        println!("4MiB / 64B one-way median ratio: {:.2}", last.2 / first.2);
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
