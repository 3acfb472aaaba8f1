//! How honest the alignment's usability gate is (docs/design.md §6.8): the engine over
//! simulator scenarios (as `tests/bump_pipeline.rs` runs it), comparing per
//! keyframe the best hypothesis with the truth.
//!
//! Prints per scenario: keyframes, usable keyframes, the share of usable
//! keyframes whose true error lies inside the reported 3 sigma (all three
//! of rotation, position, height), false-valid keyframes (usable while more
//! than 1 deg, 6 cm or 3 cm off, or of the wrong handedness; counted from
//! the second keyframe after a knock), the first usable keyframe and the
//! first usable keyframe after each knock.
//!
//! `cargo run --release -p layoutd-sim --example gate_coverage -- [--keyframes N]
//! [--daemon-keyframes] [--verbose] SCENARIO...` (a built-in name or a TOML
//! path, e.g. `sim/tests/scenarios/steep_mount.toml`).

#[path = "../tests/common/engine_run.rs"]
mod engine_run;

use engine_run::{alignment_error, run_engine_selecting, sim_params};
use layoutd_fusion::align::AlignmentState;
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;

/// False-valid bounds: rotation (deg), position (m), height (m).
const FALSE_VALID: [f64; 3] = [1.0, 0.06, 0.03];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut keyframes = None;
    let mut daemon = false;
    let mut verbose = false;
    let mut names = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--keyframes" => keyframes = it.next().and_then(|v| v.parse().ok()),
            "--daemon-keyframes" => daemon = true,
            "--verbose" => verbose = true,
            other => names.push(other.to_string()),
        }
    }
    if names.is_empty() {
        eprintln!(
            "usage: gate_coverage [--keyframes N] [--daemon-keyframes] [--verbose] SCENARIO..."
        );
        std::process::exit(2);
    }
    println!(
        "scenario | keyframes | usable | inside 3 sigma | false-valid | first usable | usable after knocks"
    );
    for name in names {
        let mut scenario = match Scenario::resolve(&name) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{name}: {e}");
                std::process::exit(1);
            }
        };
        if keyframes.is_some() {
            scenario.spec.trajectory.max_keyframes = keyframes;
        }
        let knocks: Vec<usize> = scenario
            .spec
            .bumps
            .iter()
            .filter_map(|b| b.at_keyframe)
            .collect();
        let mirrored = scenario.spec.lidar.mirrored;
        let sim = Simulator::new(scenario).expect("simulator");
        let params = sim_params(&sim);
        let select = daemon.then_some((0.15, 0.2));
        let (mut n, mut usable, mut inside, mut false_valid) = (0usize, 0usize, 0usize, 0usize);
        let mut first_usable = None;
        let mut after: Vec<Option<usize>> = vec![None; knocks.len()];
        run_engine_selecting(&sim, params, false, select, |s| {
            n += 1;
            let num = s.keyframe.number;
            let st = &s.output.status;
            let err = st.best.as_ref().map(|h| alignment_error(h, s.truth));
            let wrong_hand = st.best.as_ref().is_some_and(|h| h.mirrored != mirrored);
            if verbose {
                let e = err.map_or("-".to_string(), |e| {
                    format!(
                        "{:.3} deg {:.2} cm {:.2} mm",
                        e[0],
                        e[1] * 100.0,
                        e[2] * 1000.0
                    )
                });
                let sg = st.sigma3.map_or("-".to_string(), |u| {
                    format!(
                        "{:.3} deg {:.2} cm {:.2} mm (s2 {:.2})",
                        u.rotation.to_degrees(),
                        u.position * 100.0,
                        u.height * 1000.0,
                        u.variance_factor
                    )
                });
                println!(
                    "  {num:3} {:11} {:?} turns {} err {e} | 3sigma {sg}",
                    format!("{:?}", st.state),
                    st.confirm_reason,
                    st.distinct_turns
                );
            }
            if !st.usable {
                return;
            }
            debug_assert_eq!(st.state, AlignmentState::Tracking);
            if first_usable.is_none() {
                first_usable = Some(num);
            }
            for (k, &at) in knocks.iter().enumerate() {
                let next = knocks.get(k + 1).copied().unwrap_or(usize::MAX);
                if num >= at && num < next && after[k].is_none() {
                    // A usable keyframe of the new mount's hypothesis.
                    if err.is_some_and(|e| e[0] < FALSE_VALID[0]) {
                        after[k] = Some(num - at + 1);
                    }
                }
            }
            usable += 1;
            let (Some(e), Some(u)) = (err, st.sigma3) else {
                return;
            };
            if e[0] <= u.rotation.to_degrees() && e[1] <= u.position && e[2] <= u.height {
                inside += 1;
            }
            let grace = knocks.contains(&num);
            let off = wrong_hand || e.iter().zip(FALSE_VALID).any(|(v, t)| *v > t);
            if off && !grace {
                false_valid += 1;
                println!(
                    "  FALSE VALID at keyframe {num}: {:.3} deg {:.2} cm {:.2} mm",
                    e[0],
                    e[1] * 100.0,
                    e[2] * 1000.0
                );
            }
        });
        let share = if usable > 0 {
            100.0 * inside as f64 / usable as f64
        } else {
            f64::NAN
        };
        let after: Vec<String> = knocks
            .iter()
            .zip(&after)
            .map(|(at, a)| format!("kf {at}: {}", a.map_or("never".into(), |v| format!("+{v}"))))
            .collect();
        println!(
            "{name} | {n} | {usable} | {inside} ({share:.1} %) | {false_valid} | {} | {}",
            first_usable.map_or("never".into(), |v| v.to_string()),
            after.join(", ")
        );
    }
}
