//! Global relocalisation in a saved map (`layoutd_fusion::map::reloc`) on
//! the simulator.
//!
//! The map is made the way the daemon makes it: the scenario's keyframe
//! scans through the pipeline's scan stage (filter + odometry), their wall
//! lines merged into a `WallMap` at the odometry's poses. Then the robot is
//! "restarted" at 50 random poses inside the room (seeded), turning in place
//! for up to three keyframes; each keyframe's scan is cast from the truth
//! pose with the scenario's range noise and dropouts, the keyframes put
//! together by an odometry with 1 cm / 0.3 deg of noise per step, and
//! relocalised. Checked: localised within 5 cm / 1 deg in at least 95 % of
//! the starts within three keyframes, and no confident wrong answer (more
//! than 0.3 m or 5 deg off while `Localized`) in any. In a rectangular room
//! every pose has a twin turned by 180 degrees: the answer must be
//! `Ambiguous` (or nothing), never `Localized`.

use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_fusion::lidar::filter::filter_scan;
use layoutd_fusion::map::reloc::{RelocOutcome, RelocParams, Relocaliser};
use layoutd_sim::probe::{mapped, scan_from, start_poses};
use layoutd_sim::{Scenario, Simulator};
use nalgebra::Point2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What happened to one restart.
#[derive(Debug, Clone, Copy)]
struct Attempt {
    /// Keyframes until the first `Localized` (1-based), if any.
    localised_at: Option<usize>,
    /// Error of the first `Localized` answer (m, rad).
    error: Option<(f64, f64)>,
    /// Largest error of any `Localized` answer over the three keyframes.
    worst: (f64, f64),
    /// Keyframes that answered `Ambiguous`.
    ambiguous: usize,
}

/// Restarts at `start` (world frame): up to three keyframes turning in
/// place by 0.4 rad, each relocalised with the scans so far.
fn restart(sim: &Simulator, reloc: &Relocaliser, start: &Se2, seed: u64) -> Attempt {
    let params = EngineParams::new(sim.intrinsics());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let map_from_world = sim.world_from_map().inverse();
    // Session frame: the first keyframe's LiDAR frame; odometry poses in it.
    let mut odom = Se2::identity();
    let mut kept: Vec<(Se2, Vec<Point2<f64>>)> = Vec::new();
    let mut out = Attempt {
        localised_at: None,
        error: None,
        worst: (0.0, 0.0),
        ambiguous: 0,
    };
    for k in 0..3 {
        let truth = start.compose(&Se2::new(0.0, 0.0, 0.4 * k as f64));
        if k > 0 {
            let step = Se2::new(
                0.01 * (rng.random::<f64>() - 0.5) * 2.0,
                0.01 * (rng.random::<f64>() - 0.5) * 2.0,
                0.4 + 0.3f64.to_radians() * (rng.random::<f64>() - 0.5) * 2.0,
            );
            odom = odom.compose(&step);
        }
        let returns = scan_from(sim, &truth, &mut rng);
        kept.push((odom, filter_scan(&returns, &params.filter)));
        // The keyframes so far in the current keyframe's frame.
        let inv = odom.inverse();
        let points: Vec<Point2<f64>> = kept
            .iter()
            .flat_map(|(p, pts)| {
                let t = inv.compose(p);
                pts.iter().map(move |q| t.apply(*q))
            })
            .collect();
        let want = map_from_world.compose(&truth);
        match reloc.localise(&points) {
            RelocOutcome::Localized(m) => {
                let e = (
                    (m.pose.x - want.x).hypot(m.pose.y - want.y),
                    wrap_angle(m.pose.theta - want.theta).abs(),
                );
                out.worst = (out.worst.0.max(e.0), out.worst.1.max(e.1));
                if out.localised_at.is_none() {
                    out.localised_at = Some(k + 1);
                    out.error = Some(e);
                }
            }
            RelocOutcome::Ambiguous { .. } => out.ambiguous += 1,
            RelocOutcome::NotFound { .. } => {}
        }
    }
    out
}

#[test]
fn an_asymmetric_room_relocalises_from_random_starts() {
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("sim");
    let walls = mapped(&sim);
    assert!(walls.len() >= 8, "{} walls mapped", walls.len());
    let reloc = Relocaliser::new(&walls, RelocParams::default());
    let starts = start_poses(&sim, 50, 20, 0.4);
    let mut good = 0;
    for (i, s) in starts.iter().enumerate() {
        let a = restart(&sim, &reloc, s, 1000 + i as u64);
        eprintln!("start {i} {s:?}: {a:?}");
        assert!(
            a.worst.0 <= 0.3 && a.worst.1 <= 5f64.to_radians(),
            "start {i} at {s:?}: a confident wrong localisation, {a:?}"
        );
        if a.error
            .is_some_and(|(d, th)| d <= 0.05 && th <= 1f64.to_radians())
        {
            good += 1;
        }
    }
    eprintln!("localised within 5 cm / 1 deg in 3 keyframes: {good} of 50");
    assert!(good >= 48, "only {good} of 50 starts localised");
}

const RECTANGLE: &str = r#"
name = "rectangle"
description = "a plain 6 x 4 m rectangle: every pose has a twin turned by 180 degrees"
seed = 3

[world]
wall_height_m = 2.5
floor = { kind = "tiles", brightness = 0.55, contrast = 0.35, scale_m = 0.4, variation = 0.15 }
wall_material = { kind = "paint", brightness = 0.7, contrast = 0.1, scale_m = 0.25, variation = 0.1 }

[[world.walls]]
points = [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]
closed = true

[trajectory]
waypoints = [[1.0, 1.0], [5.0, 1.0], [5.0, 3.0], [1.0, 3.0]]
turn_radius_m = 0.45
speed_mps = 0.3
keyframe_spacing_m = [0.10, 0.20]
dwell_s = 0.4

[lidar]
height_m = 0.3

[camera]
height_m = 0.9
offset_m = [0.08, 0.0]
tilt_deg = 15.0
"#;

#[test]
fn a_symmetric_room_is_ambiguous_never_a_guess() {
    let sim = Simulator::new(Scenario::from_toml_str("rectangle", RECTANGLE).expect("scenario"))
        .expect("sim");
    let walls = mapped(&sim);
    assert!(walls.len() >= 4, "{} walls mapped", walls.len());
    let reloc = Relocaliser::new(&walls, RelocParams::default());
    let mut ambiguous = 0;
    for (i, s) in start_poses(&sim, 20, 21, 0.4).iter().enumerate() {
        let a = restart(&sim, &reloc, s, 2000 + i as u64);
        assert!(
            a.localised_at.is_none(),
            "start {i} at {s:?}: a guess in a symmetric room, {a:?}"
        );
        ambiguous += usize::from(a.ambiguous > 0);
    }
    assert_eq!(ambiguous, 20, "the ambiguity is reported");
}
