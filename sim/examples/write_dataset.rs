//! Writes a scenario as a dataset: `cargo run -p layoutd-sim --release
//! --example write_dataset -- NAME|FILE OUT_DIR` (what `layoutctl sim` will do).

use layoutd_sim::{write_dataset, Scenario};
use std::path::Path;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!(
            "usage: write_dataset NAME|FILE OUT_DIR (built-ins: {})",
            Scenario::builtin_names().join(", ")
        );
        std::process::exit(2);
    }
    let scenario = Scenario::resolve(&args[1])?;
    let t = Instant::now();
    let summary = write_dataset(&scenario, Path::new(&args[2]))?;
    println!(
        "{}: {} keyframes, {} mount epochs in {:.1} s -> {}",
        scenario.spec.name,
        summary.keyframes,
        summary.epochs,
        t.elapsed().as_secs_f64(),
        summary.out_dir.display()
    );
    Ok(())
}
