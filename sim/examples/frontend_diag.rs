//! Per-keyframe diagnosis of the vertical of one scenario: segments, the
//! vanishing point's estimate or error, the floor normal from the KLT
//! tracks, and the true error of each against the simulator's mount.
//! `cargo run --release -p layoutd-sim --example frontend_diag -- SCENARIO [N [WIDTH]]`
use layoutd_fusion::vision::floor_normal::floor_normal;
use layoutd_fusion::vision::frontend::{FrontEnd, FrontEndParams};
use layoutd_fusion::vision::klt::Track;
use layoutd_fusion::vision::turn_axis::{turn_axis, TurnAxisParams};
use layoutd_fusion::vision::vanishing::angle_deg;
use layoutd_fusion::vision::GrayView;
use layoutd_sim::{Scenario, Simulator};
use nalgebra::{Point2, Vector3};
use std::process::ExitCode;

/// The tracks that passed every check, as pixel pairs (keyframe i, j).
fn pixel_pairs(tracks: &[Track]) -> Vec<(Point2<f64>, Point2<f64>)> {
    tracks
        .iter()
        .filter(|t| t.is_ok())
        .map(|t| {
            (
                Point2::new(f64::from(t.p_i.x), f64::from(t.p_i.y)),
                Point2::new(f64::from(t.p_j.x), f64::from(t.p_j.y)),
            )
        })
        .collect()
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(name) = args.first() else {
        eprintln!("usage: frontend_diag SCENARIO [KEYFRAMES [WIDTH]]");
        return ExitCode::FAILURE;
    };
    let mut scenario = match Scenario::resolve(name) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("frontend_diag: {e}");
            return ExitCode::FAILURE;
        }
    };
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    // A third argument: the image width (the camera scaled, 16:9).
    if let Some(w) = args.get(2).and_then(|s| s.parse::<u32>().ok()) {
        scenario.spec.camera.scale_to(w, w * 9 / 16);
    }
    let sim = match Simulator::new(scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("frontend_diag: {e}");
            return ExitCode::FAILURE;
        }
    };
    let intr = sim.intrinsics();
    let params = FrontEndParams::default();
    let mut fe = FrontEnd::new(intr, params.clone());
    let mut prev = None;
    let mut prev_down: Option<Vector3<f64>> = None;
    let mut prev_pose: Option<nalgebra::Isometry3<f64>> = None;
    for (i, kf) in sim.keyframes().iter().enumerate().take(n) {
        let frame = sim.frame_at(kf.frame_ns);
        let (w, h) = (frame.width as usize, frame.height as usize);
        let Ok(img) = GrayView::new(&frame.pixels, w, h, w) else {
            eprintln!("frontend_diag: keyframe {i}: bad image");
            return ExitCode::FAILURE;
        };
        let Ok(f) = fe.process(&img) else {
            eprintln!("frontend_diag: keyframe {i}: size mismatch");
            return ExitCode::FAILURE;
        };
        let truth = sim.extrinsic_at(kf.frame_ns);
        let down = truth.t_lidar_cam.rotation.inverse() * Vector3::new(0.0, 0.0, -1.0);
        let err = |d: &Vector3<f64>| angle_deg(d, &down);
        let mut floor = String::from("-");
        if let Some(p) = &prev {
            let tracks = pixel_pairs(&fe.track(p, &f, None));
            floor = match floor_normal(&tracks, &intr, &params.floor) {
                Ok(e) => format!(
                    "{} tracks, {} inl, err {:.2} (prev {:.2}) sd {:.2}",
                    tracks.len(),
                    e.support,
                    err(&e.direction),
                    prev_down.map_or(f64::NAN, |d| angle_deg(&e.direction, &d)),
                    e.sd_deg
                ),
                Err(e) => format!("{} tracks: {e}", tracks.len()),
            };
            // The tracks against the truth: where the floor point seen at
            // p_i really is in frame j.
            if let Some(pi) = prev_pose {
                let pj = sim.t_world_cam_at(kf.frame_ns);
                let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
                let mut exact = Vec::new();
                let mut rows = [(0usize, 0.0f64, 0.0f64); 4];
                for (a, b) in &tracks {
                    let ray = pi.rotation * (intr.k_inv() * Vector3::new(a.x, a.y, 1.0));
                    let o = pi.translation.vector;
                    if ray.z.abs() < 1e-9 {
                        continue;
                    }
                    let lam = -o.z / ray.z;
                    if lam <= 0.0 {
                        continue;
                    }
                    let w = o + ray * lam;
                    let c = pj.inverse_transform_point(&nalgebra::Point3::from(w));
                    if c.z <= 0.0 {
                        continue;
                    }
                    let q = intr.k() * c.coords;
                    let t = Point2::new(q.x / q.z, q.y / q.z);
                    let (dx, dy) = (b.x - t.x, b.y - t.y);
                    if dx.hypot(dy) < 3.0 {
                        n += 1;
                        sx += dx;
                        sy += dy;
                        let band = ((a.y / f64::from(intr.height)) * 4.0).clamp(0.0, 3.0) as usize;
                        rows[band].0 += 1;
                        rows[band].1 += dx;
                        rows[band].2 += dy;
                        exact.push((*a, t));
                    }
                }
                let ex = floor_normal(&exact, &intr, &params.floor)
                    .map_or(f64::NAN, |e| err(&e.direction));
                floor += &format!(
                    " | truth: {n} floor tracks, mean residual ({:.2}, {:.2}) px, bands {:?}, exact-normal err {ex:.3}",
                    sx / n.max(1) as f64,
                    sy / n.max(1) as f64,
                    rows.iter().map(|(k, x, y)| (*k, (x / (*k).max(1) as f64 * 100.0).round() / 100.0, (y / (*k).max(1) as f64 * 100.0).round() / 100.0)).collect::<Vec<_>>()
                );
            }
            // The same pair tracked again with the true floor homography as
            // the prior: what the tracker gives where the prior is exact.
            if let Some(pi) = prev_pose {
                let pj = sim.t_world_cam_at(kf.frame_ns);
                let r_ji = pj.rotation.inverse() * pi.rotation;
                let t_ji = pj.rotation.inverse() * (pi.translation.vector - pj.translation.vector);
                let n_i = pi.rotation.inverse() * Vector3::new(0.0, 0.0, -1.0);
                let d_i = pi.translation.vector.z;
                let h_true = intr.k()
                    * (r_ji.to_rotation_matrix().matrix() + t_ji * n_i.transpose() / d_i)
                    * intr.k_inv();
                let with_truth = pixel_pairs(&fe.track(p, &f, Some(&h_true)));
                floor += &match floor_normal(&with_truth, &intr, &params.floor) {
                    Ok(e) => format!(
                        " | true prior: {} tracks, {} inl, err {:.2}",
                        with_truth.len(),
                        e.support,
                        err(&e.direction)
                    ),
                    Err(e) => format!(" | true prior: {} tracks: {e}", with_truth.len()),
                };
            }
            // The turn's axis, with the true turn as the LiDAR's.
            if let Some(pi) = prev_pose {
                let pj = sim.t_world_cam_at(kf.frame_ns);
                let turn = (pj.rotation.inverse() * pi.rotation).angle();
                floor += &match turn_axis(&tracks, &intr, turn, &TurnAxisParams::default()) {
                    Ok(a) => format!(
                        " | turn {:.1}: {} inl, err {:.3} sd {:.3}",
                        turn.to_degrees(),
                        a.vertical.support,
                        err(&a.vertical.direction),
                        a.vertical.sd_deg
                    ),
                    Err(e) => format!(" | turn: {e}"),
                };
            }
            let _ = fe.observe_floor_motion(&tracks);
        }
        println!(
            "kf {i:3} ep {} segs {:4} vert {:3} vp {} | floor {} | acc {} err {} se {} (floor acc {})",
            truth.epoch,
            f.segments.len(),
            f.vertical.len(),
            match (&f.vertical_estimate, &f.vertical_error) {
                (Some(e), _) => format!("err {:.2} {:?}", err(&e.direction), f.vp_update),
                (_, Some(e)) => format!("ERR {e}"),
                _ => "-".into(),
            },
            floor,
            fe.accumulator().frames(),
            fe.vertical().map_or("-".into(), |d| format!("{:.2}", err(&d))),
            fe.vertical_standard_error_deg().map_or("-".into(), |s| format!("{s:.3}")),
            fe.floor_accumulator()
                .direction()
                .map_or("-".into(), |d| format!("{:.2}", err(&d))),
        );
        prev = Some(f);
        prev_down = Some(down);
        prev_pose = Some(sim.t_world_cam_at(kf.frame_ns));
    }
    ExitCode::SUCCESS
}
