//! Where the alignment's height and yaw bias after the `bump` scenario's
//! knock comes from: the engine over the scenario (as
//! `tests/bump_pipeline.rs` runs it), printing per keyframe the vision's
//! vertical against the camera's true vertical (this frame's own estimate,
//! the accumulated direction the aligner is fed, and the best hypothesis'
//! `R_g`), and the best hypothesis' errors (signed yaw and height, position).
//!
//! Vertical errors are in degrees, as the angle to the truth and as its
//! components along the camera's x (roll) and z (pitch) axes.
//!
//! `cargo run --release -p layoutd-sim --example bump_bias -- [--keyframes N]
//! [--true-poses] [--vertical-only] [--no-roll] [--raw-motion] [--no-planar]
//! [--no-hold] [--daemon-keyframes] [--verdicts] [--tracks [--gate PX] [--stride N]
//! [--verbose]] [--quiet]`
//! - `--true-poses`: the simulator's LiDAR poses instead of the odometry's;
//! - `--vertical-only`: each frame's vertical from the vertical segments
//!   alone (`VpParams::joint = false`);
//! - `--no-roll`: the bump without its roll;
//! - `--raw-motion`: the aligner fed the odometry's motion, not the fused one
//!   (`PlanarParams::fused_motion_to_aligner = false`);
//! - `--no-planar`: no fused localisation at all (`PlanarParams::enabled`);
//! - `--no-hold`: the camera's floor motion only from a usable alignment
//!   (`PlanarParams::hold_alignment_keyframes = 0`);
//! - `--daemon-keyframes`: only the scans the daemon's odometry makes
//!   keyframes (0.15 m / 0.2 rad), as `daemon/tests/bump_process.rs` runs;
//! - `--verdicts`: per keyframe, the numbers the best hypothesis was
//!   assessed on (floor inliers, floor turn and `w` against the prediction,
//!   epipolar inlier ratio; `AlignmentStatus::best_pair`);
//! - `--tracks`: no engine; per pair, the floor motion fitted as the aligner
//!   fits it under the *true* alignment against the true above-view motion,
//!   with the fixed gates alone and on the floor-labelled tracks alone
//!   (`--gate` the last gate, `--stride` pairs N keyframes apart, `--verbose`
//!   the non-floor inliers).
//!
//! About 13 s (release).

#[path = "../tests/common/engine_run.rs"]
mod engine_run;

use engine_run::{r_g_vertical, run_engine_selecting, signed_error, sim_params, true_vertical};
use layoutd_fusion::align::extrinsic::rot2;
use layoutd_fusion::align::motion_cue::{fit_floor_motion, fit_floor_motion_adaptive, FloorMotion};
use layoutd_fusion::align::AlignmentState;
use layoutd_fusion::align::{Hypothesis, Track};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_fusion::lidar::motion_between;
use layoutd_fusion::vision::topdown::{floor_homography, TopDown as TopDownG};
use layoutd_fusion::vision::{FrontEnd, GrayView};
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;
use nalgebra::{Matrix2, Point2, Vector2, Vector3};

/// Angle (deg) and its camera-x / camera-z components (deg) of an estimated
/// vertical against the true one.
fn vertical_error(est: &Vector3<f64>, truth: &Vector3<f64>) -> (f64, f64, f64) {
    let e = if est.dot(truth) < 0.0 { -est } else { *est };
    let d = e.normalize() - truth.normalize();
    (
        e.angle(truth).to_degrees(),
        d.x.to_degrees(),
        d.z.to_degrees(),
    )
}

fn fmt_v(v: Option<(f64, f64, f64)>) -> String {
    v.map(|(a, x, z)| format!("{a:5.2} ({x:+5.2},{z:+5.2})"))
        .unwrap_or_else(|| format!("{:>19}", "-"))
}

#[derive(Default)]
struct Mean {
    n: usize,
    sum: f64,
}

impl Mean {
    fn add(&mut self, v: f64) {
        self.n += 1;
        self.sum += v;
    }
    fn get(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n as f64
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |f: &str| args.iter().any(|a| a == f);
    let keyframes = args
        .iter()
        .position(|a| a == "--keyframes")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(62usize);
    let mut scenario = Scenario::builtin("bump").expect("built-in scenario");
    scenario.spec.trajectory.max_keyframes = Some(keyframes);
    if flag("--no-roll") {
        for b in &mut scenario.spec.bumps {
            b.roll_deg = 0.0;
        }
    }
    let bump = scenario
        .spec
        .bumps
        .first()
        .and_then(|b| b.at_keyframe)
        .unwrap_or(usize::MAX);
    let sim = Simulator::new(scenario).expect("simulator");
    let mut params = sim_params(&sim);
    if flag("--vertical-only") {
        params.vision.vp.joint = false;
    }
    if flag("--raw-motion") {
        params.planar.fused_motion_to_aligner = false;
    }
    if flag("--no-planar") {
        params.planar.enabled = false;
    }
    if flag("--no-hold") {
        params.planar.hold_alignment_keyframes = 0;
    }
    // A second front end fed the same frames holds the same accumulator as
    // the engine's (the engine does not expose its own) and gives each
    // frame's own estimate.
    let mut front = FrontEnd::new(params.intrinsics, params.vision.clone());
    if flag("--tracks") {
        let gate = args
            .iter()
            .position(|a| a == "--gate")
            .and_then(|i| args.get(i + 1))
            .and_then(|s| s.parse().ok());
        track_analysis(&sim, &params, bump, gate);
        return;
    }
    let quiet = flag("--quiet");
    let verdicts = flag("--verdicts");
    let mut prev_pose: Option<Se2> = None;
    if !quiet {
        println!(
            "kf     state   ep | vertical err deg (x, z): frame / accumulated / hypothesis R_g \
             | yaw deg | d mm | pos cm | sd of d, yaw (motion cues)"
        );
    }
    // Means over tracking keyframes, before / after the bump.
    let mut stats: [[Mean; 5]; 2] = Default::default();
    let mut last = String::new();
    // The daemon's keyframe selection (0.15 m / 0.2 rad, its defaults).
    let select = flag("--daemon-keyframes").then_some((0.15, 0.2));
    run_engine_selecting(&sim, params, flag("--true-poses"), select, |s| {
        let (w, h) = (s.frame.width as usize, s.frame.height as usize);
        let image = GrayView::new(&s.frame.pixels, w, h, w).expect("gray frame");
        let frame = front.process(&image).expect("frame");
        let truth_v = true_vertical(s.truth);
        let own = frame
            .vertical_estimate
            .as_ref()
            .map(|e| vertical_error(&e.direction, &truth_v));
        let acc = front.vertical().map(|v| vertical_error(&v, &truth_v));
        let st = &s.output.status;
        let hyp = st
            .best
            .as_ref()
            .map(|b| vertical_error(&r_g_vertical(&b.r_g), &truth_v));
        let err = st.best.as_ref().map(|b| signed_error(b, s.truth));
        // Standard deviations of the best's height (mm) and heading (deg)
        // from its motion-cue normal equations (weights are 1/m^2, so their
        // inverse is the covariance of (a, b, o_x, o_y)).
        let sigma = st.best.as_ref().and_then(|b| {
            let ev = s.engine.state().alignment_evidence?;
            let cov = ev.normal.n.try_inverse()?;
            let ab = b.similarity_ab();
            let u = ab / ab.norm();
            let v = Vector2::new(-u.y, u.x);
            let c = cov.fixed_view::<2, 2>(0, 0).into_owned();
            let var_d = u.dot(&(c * u));
            let var_phi = v.dot(&(c * v)) / ab.norm_squared();
            Some((
                var_d.sqrt() * 1000.0,
                var_phi.sqrt().to_degrees(),
                ev.normal.pairs,
            ))
        });
        let n = s.keyframe.number;
        if st.state == AlignmentState::Tracking {
            let post = usize::from(n >= bump);
            let m = &mut stats[post];
            if let Some((yaw, p, d)) = err {
                m[0].add(yaw);
                m[1].add(d);
                m[2].add(p[0].hypot(p[1]));
            }
            if let Some(a) = acc {
                m[3].add(a.0);
            }
            if let Some(a) = hyp {
                m[4].add(a.0);
            }
        }
        let e = err
            .map(|(yaw, p, d)| {
                format!(
                    "{yaw:+6.2} | {:+6.1} | {:5.2}",
                    d * 1000.0,
                    p[0].hypot(p[1]) * 100.0
                )
            })
            .unwrap_or_else(|| "-".into());
        let line = format!(
            "{n:3}{} {:10} {} | {} / {} / {} | {e} | {}  ({} frames, {} changes){}",
            if n == bump { "*" } else { " " },
            format!("{:?}", st.state),
            st.epoch,
            fmt_v(own),
            fmt_v(acc),
            fmt_v(hyp),
            sigma
                .map(|(d, p, n)| format!("sd {d:4.1} mm {p:4.2} deg, {n} pairs"))
                .unwrap_or_default(),
            front.accumulator().frames(),
            front.accumulator().changes(),
            match s.engine.planar_step() {
                Some(p) if p.visual_used => format!(
                    ", visual motion fused (chi2 {:.1})",
                    p.disagreement_chi2.unwrap_or(f64::NAN)
                ),
                _ => String::new(),
            },
        );
        if !quiet {
            println!("{line}");
            if verdicts {
                let truth = prev_pose.map(|p| motion_between(&p, &s.keyframe.pose));
                if let (Some(v), Some(t)) = (&st.best_pair, truth) {
                    println!(
                        "      lidar motion ({:+.4}, {:+.4}, {:+.3} deg), \
                         true ({:+.4}, {:+.4}, {:+.3} deg)",
                        v.motion[0],
                        v.motion[1],
                        v.motion[2].to_degrees(),
                        t.x,
                        t.y,
                        t.theta.to_degrees()
                    );
                }
                if let Some(v) = &st.best_pair {
                    println!(
                        "      best on pair {}: rot {:5.2} deg, trans {:5.3} m, {} tracks, \
                         floor {}/{} usable (turn diff {:+.3} deg, w err {:.3} of |w| {:.4}), \
                         floor {}, epipolar ratio {:.3}{}",
                        v.index,
                        v.rotation.to_degrees(),
                        v.translation,
                        v.tracks,
                        v.floor_inliers,
                        v.floor_usable,
                        v.floor_turn_diff.to_degrees(),
                        v.floor_w_error,
                        v.predicted_w,
                        if v.floor_ok { "ok" } else { "FAIL" },
                        v.epipolar_ratio,
                        if v.floor_retried {
                            format!(
                                ", floor refitted at the final gate (loose fit {} inliers, \
                                 turn diff {:+.3} deg, w err {:.3})",
                                v.loose_floor.0,
                                v.loose_floor.1.to_degrees(),
                                v.loose_floor.2
                            )
                        } else {
                            String::new()
                        }
                    );
                }
            }
        }
        last = line;
        prev_pose = Some(s.keyframe.pose);
    });
    if quiet {
        println!("{last}");
    }
    for (name, m) in ["before", "after"].iter().zip(&stats) {
        println!(
            "tracking {name} the bump ({} keyframes): mean yaw {:+.3} deg, d {:+.2} mm, \
             position {:.2} cm, accumulated vertical {:.3} deg, hypothesis vertical {:.3} deg",
            m[0].n,
            m[0].get(),
            m[1].get() * 1000.0,
            m[2].get() * 100.0,
            m[3].get(),
            m[4].get()
        );
    }
}

/// The true alignment at a keyframe as a hypothesis (`R_g` from the true
/// vertical, as the vision builds it).
fn true_hypothesis(truth: &layoutd_sim::Extrinsic, k: &Intrinsics) -> (Hypothesis, TopDownG) {
    let td = TopDownG::from_vertical(k, &true_vertical(truth)).expect("vertical");
    let r_wc = *truth.t_lidar_cam.rotation.to_rotation_matrix().matrix();
    let m = r_wc * td.r_g.transpose();
    let t = truth.t_lidar_cam.translation.vector;
    let h = Hypothesis {
        d: truth.camera_height,
        phi: m[(1, 0)].atan2(m[(0, 0)]),
        o: Vector2::new(t.x, t.y),
        mirrored: false,
        r_g: td.r_g,
    };
    (h, td)
}

/// Per pair: KLT tracks (with the true floor homography as the prior), the
/// floor motion fitted as `align::ransac::assess` fits it, under the true
/// alignment, against the true above-view motion; and which of the final
/// inliers the simulator's labels say are not floor.
fn track_analysis(
    sim: &Simulator,
    params: &layoutd_fusion::engine::EngineParams,
    bump: usize,
    gate: Option<f64>,
) {
    let verbose_tracks = std::env::args().any(|a| a == "--verbose");
    let k = params.intrinsics;
    let mut front = FrontEnd::new(k, params.vision.clone());
    let g = gate.unwrap_or(params.align.floor_gate_px);
    let gates = [(8.0 * g).max(25.0), 3.0 * g, g];
    let mut prev: Option<(layoutd_fusion::vision::Frame, Se2, usize, Vec<u8>)> = None;
    // Sums of the scale error (|w| / |w_true| - 1) and the heading error
    // (deg), before / after the bump: all inliers, floor-labelled only.
    let mut sums: [[Mean; 6]; 2] = Default::default();
    println!(
        "kf | tracks inliers non-floor | scale err % (all / floor only) | heading err deg (all / floor only)"
    );
    let stride = std::env::args()
        .skip_while(|a| a != "--stride")
        .nth(1)
        .and_then(|s| s.parse::<usize>().ok())
        .unwrap_or(1)
        .max(1);
    for kf in sim.keyframes().iter().step_by(stride) {
        let frame_img = sim.frame_at(kf.frame_ns);
        let (w, h) = (frame_img.width as usize, frame_img.height as usize);
        let image = GrayView::new(&frame_img.pixels, w, h, w).expect("gray frame");
        let frame = front.process(&image).expect("frame");
        let pose = sim.map_pose_at(kf.scan_start_ns);
        let truth = sim.extrinsic_at(kf.frame_ns);
        let labels = sim.labels_at(kf.frame_ns).data;
        if let Some((pf, ppose, pepoch, plabels)) = &prev {
            if *pepoch == truth.epoch {
                let (hyp, td) = true_hypothesis(&truth, &k);
                let motion = motion_between(ppose, &pose);
                let dm = Matrix2::new(1.0, 0.0, 0.0, -1.0);
                let prior = floor_homography(
                    &td,
                    &motion.rotation(),
                    &motion.translation(),
                    hyp.d,
                    &(rot2(hyp.phi) * dm),
                    &hyp.o,
                );
                let tracks: Vec<Track> = front
                    .track(pf, &frame, prior.as_ref())
                    .iter()
                    .filter(|t| t.is_ok())
                    .map(|t| {
                        (
                            Point2::new(f64::from(t.p_i.x), f64::from(t.p_i.y)),
                            Point2::new(f64::from(t.p_j.x), f64::from(t.p_j.y)),
                        )
                    })
                    .collect();
                let atd = hyp.topdown(&k);
                let w_true = hyp.predicted_w(&motion);
                let floor_label = |p: &Point2<f64>| {
                    let (x, y) = (p.x.round() as usize, p.y.round() as usize);
                    x < w && y < h && plabels[y * w + x] == layoutd_fusion::render::FLOOR
                };
                // As the aligner fits it (`assess`), and with the fixed gates
                // alone (as it did before the adaptive rounds).
                let fit_all =
                    fit_floor_motion_adaptive(&atd, &tracks, motion.theta, w_true, &gates);
                let fit_fixed = fit_floor_motion(&atd, &tracks, motion.theta, w_true, &gates);
                let floor_tracks: Vec<Track> = tracks
                    .iter()
                    .filter(|t| floor_label(&t.0))
                    .copied()
                    .collect();
                let fit_floor = fit_floor_motion(&atd, &floor_tracks, motion.theta, w_true, &gates);
                if let (Some(fa), Some(ff), Some(fx)) = (fit_all, fit_floor, fit_fixed) {
                    // Inliers of the final gate that are not floor.
                    let r = rot2(fa.theta);
                    let non_floor = tracks
                        .iter()
                        .filter(|t| {
                            let e = atd
                                .to_q(&t.0)
                                .and_then(|q| atd.to_px(&(r * q + fa.w)))
                                .map(|pj| (pj - t.1).norm());
                            e.is_some_and(|e| e < g) && !floor_label(&t.0)
                        })
                        .count();
                    if verbose_tracks {
                        // The non-floor inliers: their pixel position, above-view
                        // distance, transfer error under the true motion, and
                        // their q-space residual along / across w_true.
                        let rt = rot2(motion.theta);
                        for t in tracks.iter().filter(|t| !floor_label(&t.0)) {
                            let (Some(qi), Some(qj)) = (atd.to_q(&t.0), atd.to_q(&t.1)) else {
                                continue;
                            };
                            let Some(pj) = atd.to_px(&(r * qi + fa.w)) else {
                                continue;
                            };
                            if (pj - t.1).norm() >= g {
                                continue;
                            }
                            let e_true = atd
                                .to_px(&(rt * qi + w_true))
                                .map(|p| (p - t.1).norm())
                                .unwrap_or(f64::NAN);
                            let res = qj - rt * qi - w_true;
                            let u = w_true.normalize();
                            println!(
                                "      non-floor px ({:6.1},{:6.1}) |q| {:.2} e_true {:.2} px, dq along {:+.4} across {:+.4}",
                                t.0.x, t.0.y, qi.norm(), e_true, res.dot(&u), u.x * res.y - u.y * res.x
                            );
                        }
                    }
                    let scale = |f: &FloorMotion| (f.w.norm() / w_true.norm() - 1.0) * 100.0;
                    let head = |f: &FloorMotion| {
                        wrap_angle(f.w.y.atan2(f.w.x) - w_true.y.atan2(w_true.x)).to_degrees()
                    };
                    let post = usize::from(kf.number >= bump);
                    let m = &mut sums[post];
                    m[0].add(scale(&fa));
                    m[1].add(scale(&ff));
                    m[2].add(head(&fa));
                    m[3].add(head(&ff));
                    m[4].add(scale(&fx));
                    m[5].add(head(&fx));
                    println!(
                        "{:3} | {:5} {:5} {:4} | {:+6.2} / {:+6.2} | {:+6.3} / {:+6.3}  (|w| {:.3}, turn {:+.1} deg)",
                        kf.number,
                        tracks.len(),
                        fa.inliers,
                        non_floor,
                        scale(&fa),
                        scale(&ff),
                        head(&fa),
                        head(&ff),
                        w_true.norm(),
                        motion.theta.to_degrees()
                    );
                }
            }
        }
        prev = Some((frame, pose, truth.epoch, labels));
    }
    for (name, m) in ["before", "after"].iter().zip(&sums) {
        println!(
            "{name} the bump ({} pairs): scale err {:+.2} % (fixed gates {:+.2} %, floor only {:+.2} %), \
             heading err {:+.3} deg (fixed gates {:+.3}, floor only {:+.3})",
            m[0].n,
            m[0].get(),
            m[4].get(),
            m[1].get(),
            m[2].get(),
            m[5].get(),
            m[3].get()
        );
    }
}
