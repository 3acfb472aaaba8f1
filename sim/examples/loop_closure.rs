//! The loop-closure measurement (docs/design.md §8.4): the soak loop driven
//! `--laps` times (10) with the LiDAR's angle scale error `--scale` (a
//! turn-gain bias), with and without loop closure in the same run, at
//! `--width` pixels (640); `--twin` drives the two identical rooms instead.
//! `cargo run --release -p layoutd-sim --example loop_closure [--laps N]
//! [--scale E] [--width W] [--twin]`. The shorter, asserted runs are
//! `sim/tests/loop_closure.rs` (the same code).

#[path = "../tests/loop_closure.rs"]
mod loops;

fn main() {
    let mut laps = 10;
    let mut scale = 0.004;
    let mut width = 640;
    let mut twin = false;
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
            other => {
                eprintln!(
                    "unknown argument {other}; usage: loop_closure [--laps N] [--scale E] [--width W] [--twin]"
                );
                std::process::exit(2);
            }
        }
    }
    let t = std::time::Instant::now();
    let r = if twin {
        loops::run("twin_rooms", loops::TWIN_ROOMS, 1, scale, width)
    } else {
        loops::run("soak_loop", loops::SOAK_LOOP, laps, scale, width)
    };
    loops::report(&r);
    println!("({:.1} s)", t.elapsed().as_secs_f64());
}
