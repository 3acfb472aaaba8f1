//! The fused localisation's corridor measurement (docs/design.md §8) over the whole 50 m at full resolution:
//! LiDAR-only against fused drift along the axis and the reconstructed
//! corridor length (the span of the walls across the axis: end wall to end
//! wall). `cargo run --release -p layoutd-sim --example corridor_drift
//! [--scenario NAME] [--keyframes N] [--half]` (`--scenario room` for the
//! non-degradation check on a well-constrained scene); the shorter, asserted run is
//! `sim/tests/corridor_drift.rs` (the same code).

#[path = "../tests/corridor_drift.rs"]
mod corridor;

fn main() {
    let mut keyframes = None;
    let mut half = false;
    let mut scenario = String::from("corridor");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--keyframes" => keyframes = args.next().and_then(|s| s.parse().ok()),
            "--half" => half = true,
            "--scenario" => scenario = args.next().unwrap_or(scenario),
            other => {
                eprintln!(
                    "unknown argument {other}; usage: corridor_drift [--scenario NAME] [--keyframes N] [--half]"
                );
                std::process::exit(2);
            }
        }
    }
    let t = std::time::Instant::now();
    let c = corridor::compare_scenario(&scenario, keyframes, half, true);
    corridor::report(&c);
    println!("({:.1} s)", t.elapsed().as_secs_f64());
}
