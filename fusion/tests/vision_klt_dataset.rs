//! Forward-backward KLT track counts on the paper's consecutive keyframes
//! (every 10th / 5th pair here). Reference: OpenCV goodFeaturesToTrack (1000
//! corners) + calcOpticalFlowPyrLK (21x21, 3 levels), over all pairs a median
//! of 318 tracks (10th percentile 103) on the non-cluttered scene and 117
//! (46) on the cluttered one.

mod vision_common;

use layoutd_fusion::vision::corners::{self, CornerParams};
use layoutd_fusion::vision::klt::{self, KltParams};
use layoutd_fusion::vision::pyramid::Pyramid;

#[test]
fn dataset_track_counts_beat_the_reference() {
    let Some(root) = vision_common::dataset_dir() else {
        return;
    };
    let kp = KltParams::default();
    let cp = CornerParams::default();
    for (scene, ref_median) in [("noncluttered-scene", 318.0), ("cluttered-scene", 117.0)] {
        let dir = root.join(scene);
        let n = vision_common::image_count(&dir);
        if n < 2 {
            println!("skipped: no images in {}", dir.display());
            continue;
        }
        let mut counts = Vec::new();
        let step = if n > 100 { 10 } else { 5 };
        for i in (1..n).step_by(step) {
            let a = vision_common::load_gray(&dir, i).expect("readable image");
            let b = vision_common::load_gray(&dir, i + 1).expect("readable image");
            let pa = Pyramid::build(&a.view(), kp.levels);
            let pb = Pyramid::build(&b.view(), kp.levels);
            let pts = corners::detect(&pa, &cp);
            let tracks = klt::track(&pa, &pb, &pts, None, &kp);
            // Every passing track closes its round trip within the threshold.
            assert!(tracks
                .iter()
                .filter(|t| t.is_ok())
                .all(|t| t.fb_error <= kp.fb_threshold));
            counts.push(tracks.iter().filter(|t| t.is_ok()).count() as f64);
        }
        let med = vision_common::median(&counts);
        println!(
            "{scene}: {} pairs (every {step}th), median {med} tracks passing the 1 px forward-backward check (OpenCV reference {ref_median})",
            counts.len()
        );
        assert!(med >= ref_median, "{scene}: median {med} < {ref_median}");
    }
}
