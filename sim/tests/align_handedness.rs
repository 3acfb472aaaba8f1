//! The alignment decides the LiDAR's handedness from the data (docs/design.md §6.7):
//! on simulated data whose truth is known — the `room` scenario (upright
//! LiDAR) and `mirrored` (the same rig with the LiDAR upside down) — the
//! engine, fed exactly as the offline runner and the daemon feed it, finds
//! the true handedness and an extrinsic near the truth within the first
//! keyframes (docs/design.md §9.3: 0.3 deg, 2 cm, 1 cm). The simulator was written independently of the alignment, so
//! this checks the alignment's frame conventions against a second model of
//! the physics, not against its own synthetic generator.

use layoutd_dataset::parse_scan;
use layoutd_fusion::align::HandednessMode;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::pipeline::{FrameRef, Pipeline, PoseSource, Selection};
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;

/// Keyframes simulated per scenario (keeps the test within a few seconds).
const KEYFRAMES: usize = 8;

struct Outcome {
    mirrored: Option<bool>,
    rotation_deg: f64,
    position_m: f64,
    height_m: f64,
}

fn run(name: &str, mode: HandednessMode) -> Outcome {
    let mut scenario = Scenario::builtin(name).expect("built-in scenario");
    scenario.spec.trajectory.max_keyframes = Some(KEYFRAMES);
    let sim = Simulator::new(scenario).expect("simulator");
    let k = sim.intrinsics();
    let mut params = EngineParams::new(k);
    params.segmentation_size = None;
    params.align.handedness = mode;
    let mut pipeline = Pipeline::new(params, None, Selection::EveryScan);
    for kf in sim.keyframes() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = parse_scan(name, &text).expect("simulated scan parses");
        let frame = sim.frame_at(kf.frame_ns);
        let image = FrameRef {
            pixels: &frame.pixels,
            width: frame.width,
            height: frame.height,
        };
        let report = pipeline
            .push(&returns, kf.frame_ns, Some(image), false)
            .expect("scan registers")
            .expect("every scan is a keyframe");
        assert_eq!(report.pose.source, PoseSource::Fused, "keyframe");
    }
    let Some(h) = pipeline.keyframes().alignment().cloned() else {
        return Outcome {
            mirrored: None,
            rotation_deg: f64::NAN,
            position_m: f64::NAN,
            height_m: f64::NAN,
        };
    };
    // Truth: T_lidar_cam in the physical LiDAR frame; ours is the LiDAR frame
    // un-mirrored, which is the physical frame for either mount.
    let last = sim.keyframes().last().expect("keyframes");
    let ext = sim.extrinsic_at(last.frame_ns);
    let t = ext.t_lidar_cam;
    let ours = h.camera_pose_in_lidar();
    let rot = (t.rotation.inverse() * ours.rotation).angle().to_degrees();
    let pos = (t.translation.vector.xy() - ours.translation.vector.xy()).norm();
    let height = (ours.translation.vector.z - sim.scenario().spec.camera.height_m).abs();
    Outcome {
        mirrored: Some(h.mirrored),
        rotation_deg: rot,
        position_m: pos,
        height_m: height,
    }
}

fn check(name: &str, truth_mirrored: bool) {
    let o = run(name, HandednessMode::Auto);
    eprintln!(
        "{name}: mirrored {:?}, rotation {:.3} deg, position {:.4} m, height {:.4} m",
        o.mirrored, o.rotation_deg, o.position_m, o.height_m
    );
    assert_eq!(o.mirrored, Some(truth_mirrored), "{name}: handedness");
    assert!(o.rotation_deg < 0.3, "{name}: rotation {}", o.rotation_deg);
    assert!(o.position_m < 0.02, "{name}: position {}", o.position_m);
    assert!(o.height_m < 0.01, "{name}: height {}", o.height_m);
    // Forcing the wrong handedness finds nothing that explains the data.
    let wrong = if truth_mirrored {
        HandednessMode::Upright
    } else {
        HandednessMode::Mirrored
    };
    let w = run(name, wrong);
    assert_eq!(
        w.mirrored, None,
        "{name}: the wrong handedness was accepted"
    );
}

#[test]
fn upright_lidar_is_found_upright() {
    check("room", false);
}

#[test]
fn upside_down_lidar_is_found_mirrored() {
    check("mirrored", true);
}
