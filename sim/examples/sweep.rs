//! The alignment sweep (docs/design.md §9.4): random worlds and mounts through the
//! offline engine, one table over all draws (`layoutd_sim::sweep`).
//!
//! `cargo run --release -p layoutd-sim --example sweep -- [--n 100] [--seed 1]
//! [--out out/sweep] [--width 1920] [--supersample 1] [--keyframes 100]
//! [--only K] [--quiet]`
//! - `--n`: draws; `--seed`: the sweep's seed;
//! - `--out`: writes `draw-NNNN.toml` (replay with `layoutctl sim --scenario`),
//!   `draw-NNNN.keyframes.jsonl`, `draws.jsonl`, `summary.json`, `table.txt`;
//! - `--width`: image width (the paper's camera scaled, 16:9);
//! - `--keyframes`: the path is cut after this many keyframes;
//! - `--only K`: run draw K of the sweep alone (its files keep the index K);
//! - `--scenario NAME|FILE`: one scenario (a built-in, or a draw's
//!   `draw-NNNN.toml`) through the same engine loop and scoring, with a line
//!   per keyframe;
//! - `--generate-only`: draw the worlds and print what they are, run nothing;
//! - `--quiet`: no line per draw on stderr.
//!
//! `make sweep N=100 SEED=1 OUT=out/sweep` runs it in release.

use layoutd_sim::sweep::{self, SweepOptions};
use std::process::ExitCode;

fn value<T: std::str::FromStr>(args: &[String], i: usize, name: &str) -> Result<T, String> {
    let v = args
        .get(i + 1)
        .ok_or_else(|| format!("{name} needs a value"))?;
    v.parse()
        .map_err(|_| format!("{name}: `{v}` is not a valid value"))
}

fn main() -> ExitCode {
    // `RUST_LOG=layoutd_fusion=debug` shows the engine's reasoning on stderr.
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut n = 100usize;
    let mut seed = 1u64;
    let mut only: Option<usize> = None;
    let mut scenario: Option<String> = None;
    let mut generate_only = false;
    let mut opts = SweepOptions {
        progress: true,
        ..SweepOptions::default()
    };
    let mut i = 0;
    while i < args.len() {
        let r = match args[i].as_str() {
            "--n" => value(&args, i, "--n").map(|v| n = v),
            "--seed" => value(&args, i, "--seed").map(|v| seed = v),
            "--out" => value::<String>(&args, i, "--out").map(|v| opts.out = Some(v.into())),
            "--width" => value(&args, i, "--width").map(|v| opts.generate.image_width = v),
            "--supersample" => {
                value(&args, i, "--supersample").map(|v| opts.generate.supersample = v)
            }
            "--keyframes" => {
                value(&args, i, "--keyframes").map(|v| opts.generate.max_keyframes = v)
            }
            "--only" => value(&args, i, "--only").map(|v| only = Some(v)),
            "--scenario" => value::<String>(&args, i, "--scenario").map(|v| scenario = Some(v)),
            "--generate-only" => {
                generate_only = true;
                i += 1;
                continue;
            }
            "--quiet" => {
                opts.progress = false;
                i += 1;
                continue;
            }
            other => Err(format!("unknown argument `{other}`")),
        };
        if let Err(e) = r {
            eprintln!("sweep: {e}");
            return ExitCode::from(2);
        }
        i += 2;
    }
    if opts.generate.image_width < 64 || opts.generate.image_width > 3840 {
        eprintln!("sweep: --width must be in 64..=3840");
        return ExitCode::from(2);
    }
    if generate_only {
        for k in 0..n {
            match sweep::draw(sweep::draw_seed(seed, k), k, &opts.generate) {
                Ok(d) => println!("draw {k} seed {}: {:?}", d.seed, d.facts),
                Err(e) => {
                    eprintln!("sweep: draw {k}: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
        return ExitCode::SUCCESS;
    }
    if let Some(name) = scenario {
        return replay(&name, &opts);
    }
    let result = match only {
        None => sweep::run(n, seed, &opts),
        Some(k) => sweep::run_one(k, seed, &opts),
    };
    match result {
        Ok(report) => {
            print!("{}", report.table());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("sweep: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `--scenario`: one scenario, its keyframes and its score.
fn replay(name: &str, opts: &SweepOptions) -> ExitCode {
    let scenario = match layoutd_sim::Scenario::resolve(name) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("sweep: {e}");
            return ExitCode::FAILURE;
        }
    };
    match sweep::run_scenario(scenario, opts) {
        Ok(r) => {
            for k in &r.rows {
                println!(
                    "kf {:3} truth epoch {} {:12} epoch {:2} usable {:5} hand {:?} err {} 3sigma {} tracks {}",
                    k.index,
                    k.truth_epoch,
                    k.state,
                    k.epoch,
                    k.usable,
                    k.handedness_right,
                    k.error.map_or("-".into(), |e| format!(
                        "{:.2} deg / {:.1} cm / {:.1} cm",
                        e[0],
                        100.0 * e[1],
                        100.0 * e[2]
                    )),
                    k.sigma3.map_or("-".into(), |e| format!(
                        "{:.2} deg / {:.1} cm / {:.1} cm",
                        e[0],
                        100.0 * e[1],
                        100.0 * e[2]
                    )),
                    k.tracks
                );
            }
            println!("{}", sweep::describe(&r));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("sweep: {e}");
            ExitCode::FAILURE
        }
    }
}
