//! A robot carried elsewhere while localised in a restored map
//! (docs/design.md §10.4), on the simulator's L-shaped `room`: its map is
//! built the way the daemon's engine builds it and restored into the
//! daemon's `MapKeeper`, which localises at a first pose. Then the robot is
//! carried 50 times to a random pose inside the room (seeded); the session
//! odometry does not see a carry, and after it the robot turns in place for
//! three keyframes. Each keyframe is checked before its pose would be
//! published and observed after, as the engine thread does. Checked: within
//! three keyframes of a carry the published pose is `localized` within
//! 5 cm / 1 deg in at least 95 % of the carries, and no published pose is a
//! confident wrong localisation (`localized` while more than 0.3 m or
//! 5 deg off) in any.

use layoutd::daemon::map::MapKeeper;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_fusion::lidar::filter::filter_scan;
use layoutd_fusion::map::SavedMap;
use layoutd_ipc::LocalizationState;
use layoutd_sim::probe::{mapped, scan_from, start_poses};
use layoutd_sim::{Scenario, Simulator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A turn in place by 0.4 rad as the odometry measures it (1 cm and
/// 0.3 deg of noise).
fn turn(rng: &mut ChaCha8Rng) -> Se2 {
    let mut u = || (rng.random::<f64>() - 0.5) * 2.0;
    Se2::new(0.01 * u(), 0.01 * u(), 0.4 + 0.3f64.to_radians() * u())
}

#[test]
fn a_carried_robot_is_found_again_never_guessed() {
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("sim");
    let params = EngineParams::new(sim.intrinsics());
    let mut saved = SavedMap::new(0x5eed);
    saved.walls = mapped(&sim)
        .into_iter()
        .enumerate()
        .map(|(i, s)| (i as u32 + 1, s))
        .collect();
    let mut keeper = MapKeeper::new(Some(saved));
    let map_from_world = sim.world_from_map().inverse();
    let mut rng = ChaCha8Rng::seed_from_u64(40);
    let poses = start_poses(&sim, 51, 41, 0.4);
    let mut odom = Se2::identity();
    let (mut found_in, mut wrong) = (Vec::new(), 0usize);
    for (c, start) in poses.iter().enumerate() {
        // Carried to `start` (the first: where the robot wakes up).
        let mut truth = *start;
        let mut found = None;
        for k in 0..3 {
            if k > 0 {
                odom = odom.compose(&turn(&mut rng));
                truth = truth.compose(&Se2::new(0.0, 0.0, 0.4));
            }
            let points = filter_scan(&scan_from(&sim, &truth, &mut rng), &params.filter);
            keeper.check(odom, &points);
            if keeper.frame().localization == LocalizationState::Localized {
                let t = keeper.world_transform(false).expect("localised");
                let published = t.compose(&odom);
                let want = map_from_world.compose(&truth);
                let e = (
                    (published.x - want.x).hypot(published.y - want.y),
                    wrap_angle(published.theta - want.theta).abs(),
                );
                if e.0 > 0.3 || e.1 > 5f64.to_radians() {
                    eprintln!("carry {c} keyframe {k}: localized {e:?} off");
                    wrong += 1;
                } else if found.is_none() && e.0 <= 0.05 && e.1 <= 1f64.to_radians() {
                    found = Some(k);
                }
            }
            keeper.observe(odom, &points, true);
        }
        if c > 0 {
            found_in.push(found);
        }
    }
    let good = found_in.iter().filter(|f| f.is_some()).count();
    let at = |k| found_in.iter().filter(|f| **f == Some(k)).count();
    eprintln!(
        "carried 50 times: found within 3 keyframes {good} (at the carry's keyframe {}, \
         the next {}, the third {}); confident wrong poses {wrong}",
        at(0),
        at(1),
        at(2)
    );
    assert_eq!(wrong, 0, "confident wrong localisations");
    assert!(good >= 48, "only {good} of 50 carries found again");
}
