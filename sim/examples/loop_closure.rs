//! The loop-closure measurement (docs/design.md §8.4): the soak loop driven
//! `--laps` times (10) with the LiDAR's angle scale error `--scale` (a
//! turn-gain bias), with and without loop closure in the same run, at
//! `--width` pixels (640); `--twin` drives the two identical rooms instead;
//! `--max-keyframes N` bounds the pose graph (pruned beyond, 5000).
//! `cargo run --release -p layoutd-sim --example loop_closure [--laps N]
//! [--scale E] [--width W] [--twin] [--max-keyframes N]`. The shorter, asserted runs are
//! `sim/tests/loop_closure.rs` (the same code).

#[path = "../tests/loop_closure.rs"]
mod loops;

fn main() {
    let mut laps = 10;
    let mut scale = 0.004;
    let mut width = 640;
    let mut twin = false;
    let mut max_keyframes = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |what: &str| -> f64 {
            match args.next().and_then(|s| s.parse().ok()) {
                Some(v) => v,
                None => {
                    eprintln!("{a} needs a number ({what})");
                    std::process::exit(2);
                }
            }
        };
        match a.as_str() {
            "--laps" => laps = value("laps") as usize,
            "--scale" => scale = value("angle scale error"),
            "--width" => width = value("pixels") as u32,
            "--twin" => twin = true,
            "--max-keyframes" => max_keyframes = Some(value("nodes") as usize),
            other => {
                eprintln!(
                    "unknown argument {other}; usage: loop_closure [--laps N] [--scale E] [--width W] [--twin] [--max-keyframes N]"
                );
                std::process::exit(2);
            }
        }
    }
    let t = std::time::Instant::now();
    let tune = |p: &mut layoutd_fusion::engine::EngineParams| {
        if let Some(n) = max_keyframes {
            p.loops.max_keyframes = n;
        }
    };
    let r = if twin {
        loops::run_tuned("twin_rooms", loops::TWIN_ROOMS, 1, scale, width, tune)
    } else {
        loops::run_tuned("soak_loop", loops::SOAK_LOOP, laps, scale, width, tune)
    };
    loops::report(&r);
    println!("({:.1} s)", t.elapsed().as_secs_f64());
}
