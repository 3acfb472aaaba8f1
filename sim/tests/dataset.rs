//! A written dataset reads back with the paper-format parsers and its truth
//! is consistent.

mod common;

use common::{box_room, scratch, CLEAN_CAMERA, CLEAN_LIDAR};
use layoutd_dataset::{parse_floorplan, parse_poses, parse_scan};
use layoutd_sim::{write_dataset, Scenario, Simulator};

const BUMPED: &str =
    "poses = [[2.0, 2.0, 0.0], [2.2, 2.0, 10.0], [2.4, 2.1, 20.0], [2.6, 2.2, 25.0]]";

#[test]
fn layout_parses_and_truth_matches() {
    let text = format!(
        "{}\n[[bumps]]\nat_keyframe = 3\ntilt_deg = 3.0\nyaw_deg = -2.0\n",
        box_room(CLEAN_LIDAR, CLEAN_CAMERA, BUMPED)
    );
    let sc = Scenario::from_toml_str("bumped", &text).expect("valid");
    let out = scratch("dataset");
    let summary = write_dataset(&sc, &out).expect("writes");
    assert_eq!(summary.keyframes, 4);
    assert_eq!(summary.epochs, 2);
    let read = |p: &str| std::fs::read_to_string(out.join(p)).expect(p);
    let poses: Vec<layoutd_fusion::geometry::Se2> = parse_poses("pose.txt", &read("pose.txt"))
        .expect("poses parse")
        .into_iter()
        .map(Into::into)
        .collect();
    assert_eq!(poses.len(), 4);
    assert_eq!((poses[0].x, poses[0].y, poses[0].theta), (0.0, 0.0, 0.0));
    assert!((poses[1].x - 0.2).abs() < 1e-6 && (poses[1].theta - 10f64.to_radians()).abs() < 1e-6);
    let plan: Vec<layoutd_fusion::geometry::Segment2> =
        parse_floorplan("floorPlan.txt", &read("floorPlan.txt"))
            .expect("plan parses")
            .into_iter()
            .map(Into::into)
            .collect();
    assert_eq!(plan.len(), 4);
    for n in 1..=4 {
        let scan = parse_scan("scan", &read(&format!("lidar/{n}.txt"))).expect("scan parses");
        assert_eq!(scan.len(), 720);
        // Scan points, mapped by pose.txt, lie on floorPlan.txt's walls (same map frame).
        for r in scan.iter().step_by(17) {
            let q = poses[n - 1].apply(r.point());
            let d = plan
                .iter()
                .map(|w| w.distance_to(q))
                .fold(f64::INFINITY, f64::min);
            assert!(d < 1e-3, "scan {n}: point {q} is {d} m off the plan");
        }
        for f in [
            format!("images/undist{n}.png"),
            format!("segmentGT/gt{n}.png"),
        ] {
            let img = image::open(out.join(&f)).expect("image").to_luma8();
            assert_eq!(img.dimensions(), (480, 270), "{f}");
        }
    }
    let truth: serde_json::Value = serde_json::from_str(&read("truth.json")).expect("json");
    assert_eq!(truth["format"], "layoutd-sim-truth");
    let kfs = truth["keyframes"].as_array().expect("keyframes");
    assert_eq!(kfs.len(), 4);
    assert_eq!(kfs[1]["epoch"], 0);
    assert_eq!(kfs[2]["epoch"], 1);
    let tilt = |k: &serde_json::Value| {
        k["extrinsic"]["t_lidar_cam"]["rotation"][2][2]
            .as_f64()
            .expect("number")
    };
    assert!(
        (tilt(&kfs[1]) - tilt(&kfs[2])).abs() > 1e-3,
        "the bump changes the extrinsic"
    );
    assert_eq!(kfs[0]["extrinsic"]["camera_height_d"], 1.0);
    assert_eq!(truth["walls"].as_array().expect("walls").len(), 4);
    assert_eq!(truth["corners"].as_array().expect("corners").len(), 4);
    assert_eq!(truth["lidar"]["mirrored"], false);
    // Per-sample timestamps: start + i * period, one revolution.
    let sp = kfs[0]["sample_period_ns"].as_f64().expect("period");
    assert!((sp * 720.0 - 1e8).abs() < 1.0);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn builtins_build_with_expected_sizes() {
    for (name, min, max) in [
        ("room", 60, 150),
        ("cluttered", 50, 150),
        ("corridor", 200, 300),
        ("corridor_doors", 200, 300),
        ("lowtexture", 60, 150),
        ("bump", 60, 150),
        ("mirrored", 40, 150),
    ] {
        let s = Simulator::new(Scenario::builtin(name).expect("builtin")).expect("builds");
        let n = s.keyframes().len();
        assert!((min..=max).contains(&n), "{name}: {n} keyframes");
        if name == "bump" {
            assert_eq!(s.mount_epochs().len(), 2);
            let t = s.mount_epochs()[1].0;
            assert!(s.keyframes()[48].frame_ns < t && t < s.keyframes()[49].frame_ns);
        }
    }
}
