//! Renders frames, labels and scans of a scenario and prints wall-clock times
//! and on-CPU times (from /proc/thread-self/schedstat, so a busy shared machine
//! does not inflate them) per item (a quick check next to the criterion benches):
//! `cargo run -p layoutd-sim --release --example render_timing -- [NAME] [N]`.

use layoutd_sim::{Scenario, Simulator};
use std::time::Instant;

/// Nanoseconds this thread has run on a CPU (Linux), if readable.
fn cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn timed(n: usize, mut f: impl FnMut(usize)) -> (f64, f64) {
    let c0 = cpu_ns();
    let t = Instant::now();
    for i in 0..n {
        f(i);
    }
    let wall = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    let cpu = match (c0, cpu_ns()) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-6 / n as f64,
        _ => f64::NAN,
    };
    (wall, cpu)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("room", |s| s.as_str());
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10);
    let sim = Simulator::new(Scenario::resolve(name)?)?;
    let k = sim.keyframes();
    let pick = |i: usize| k[(i * 7 + k.len() / 3) % k.len()];
    let frame = timed(n, |i| {
        std::hint::black_box(sim.frame_at(pick(i).frame_ns));
    });
    let labels = timed(n, |i| {
        std::hint::black_box(sim.labels_at(pick(i).frame_ns));
    });
    let scan = timed(n * 10, |i| {
        std::hint::black_box(sim.scan_at(pick(i).scan_start_ns));
    });
    println!(
        "{name}: wall/cpu ms per item: frame {:.1}/{:.1}, labels {:.1}/{:.1}, revolution {:.3}/{:.3}",
        frame.0, frame.1, labels.0, labels.1, scan.0, scan.1
    );
    Ok(())
}
