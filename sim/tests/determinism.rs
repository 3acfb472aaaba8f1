//! The same seed gives byte-identical datasets and streams.

mod common;

use common::{box_room, scratch, POSES};
use layoutd_sim::{write_dataset, Scenario, Simulator};
use std::path::Path;

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["", "images", "lidar", "segmentGT"] {
        let d = dir.join(sub);
        let mut names: Vec<_> = std::fs::read_dir(&d)
            .expect("dir")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.is_file())
            .collect();
        names.sort();
        for p in names {
            out.push((
                p.strip_prefix(dir).expect("inside").display().to_string(),
                std::fs::read(&p).expect("read"),
            ));
        }
    }
    out
}

fn noisy() -> String {
    // Default (noisy) LiDAR and camera with textures.
    box_room(
        "height_m = 0.3\nsamples_per_rev = 800",
        "height_m = 0.9\ntilt_deg = 12.0",
        POSES,
    )
    .replace(
        "kind = \"paint\", brightness = 0.2, contrast = 0.0, variation = 0.0",
        "kind = \"tiles\", brightness = 0.5",
    )
}

#[test]
fn same_seed_same_bytes() {
    let sc = Scenario::from_toml_str("noisy", &noisy()).expect("valid");
    let (a, b) = (scratch("det-a"), scratch("det-b"));
    let sa = write_dataset(&sc, &a).expect("writes");
    write_dataset(&sc, &b).expect("writes");
    assert_eq!(sa.keyframes, 3);
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), fb.len());
    assert!(fa.len() >= 3 * 3 + 4, "{} files", fa.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs");
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn streams_do_not_depend_on_call_order_but_on_the_seed() {
    let sc = Scenario::from_toml_str("noisy", &noisy()).expect("valid");
    let s1 = Simulator::new(sc.clone()).expect("builds");
    let s2 = Simulator::new(sc.clone()).expect("builds");
    let k = s1.keyframes().to_vec();
    let a = (s1.scan_at(k[2].scan_start_ns), s1.frame_at(k[1].frame_ns));
    let _ = s2.scan_at(k[0].scan_start_ns);
    let b = (s2.scan_at(k[2].scan_start_ns), s2.frame_at(k[1].frame_ns));
    assert_eq!(a, b);
    let mut other = sc;
    other.spec.seed += 1;
    let s3 = Simulator::new(other).expect("builds");
    assert_ne!(
        s3.scan_at(k[2].scan_start_ns),
        a.0,
        "noise must follow the seed"
    );
}
