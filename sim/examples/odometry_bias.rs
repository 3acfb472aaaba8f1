//! Measures the LiDAR odometry's relative-motion error against the
//! simulator's truth, keyframe to keyframe (the turn bias of docs/design.md §5.1: "the odometry
//! underestimates simulated turns by about 2 %").
//!
//! The keyframe scans are fed as the offline runner and the daemon feed them
//! (`ScanTracker`: filter, then scan-to-local-map ICP) under several scan
//! sources and odometry settings, to tell the simulator's LiDAR model from
//! the registration:
//! - `pipeline`: the scenario's LiDAR, through the dataset text and
//!   `parse_scan` (what every test and the daemon see);
//! - `noise-free`: the same with range/angle noise, dropouts and mixed pixels
//!   off (still through the text);
//! - `ideal`: noise off and the samples handed over in f64, no text;
//! - `exact`: returns recomputed by `exact_range` from the true pose at the
//!   reported angles (the analytic truth the model perturbs).
//!
//! For each it prints the turn gain (least-squares slope of the estimated
//! against the true keyframe-to-keyframe rotation: 1 is unbiased, 0.98 is
//! "2 % short"), the rotation error over turning steps as a fraction of the
//! turn, the translation error in the earlier keyframe's robot frame
//! (forward / lateral), the end-to-end drift, and the median ICP RMSE and
//! pose information the engine receives. The variants change one odometry
//! setting each; `nearest-pt residual` is the ICP as it was before the turn bias's
//! fix (residuals through the nearest map point: 2.4 % short of every turn
//! on `room`).
//!
//! With `--verbose` it also prints each keyframe step's errors and the
//! across-track error over spans of keyframes (`spans`).
//!
//! `cargo run --release -p layoutd-sim --example odometry_bias [--scenario NAME|FILE.toml]
//! [--keyframes N] [--verbose] [--only SOURCE] [--variant SUBSTRING]`
//! (about 5 s for `room`).

use layoutd_dataset::{parse_scan, Return};
use layoutd_fusion::engine::{EngineParams, ScanTracker};
use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_sim::lidar::{exact_range, Scan};
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Source {
    Pipeline,
    NoiseFree,
    Ideal,
    Exact,
}

impl Source {
    fn name(self) -> &'static str {
        match self {
            Source::Pipeline => "pipeline",
            Source::NoiseFree => "noise-free",
            Source::Ideal => "ideal",
            Source::Exact => "exact",
        }
    }
}

/// One odometry configuration to compare.
struct Variant {
    name: &'static str,
    tweak: fn(&mut EngineParams),
}

const VARIANTS: &[Variant] = &[
    Variant {
        name: "default",
        tweak: |_| {},
    },
    Variant {
        name: "nearest-pt residual",
        tweak: |p| p.odometry.icp.line_residual = false,
    },
    Variant {
        name: "per-point normals",
        tweak: |p| p.odometry.icp.per_point_normals = true,
    },
    Variant {
        name: "map = last keyframe",
        tweak: |p| p.odometry.local_map_keyframes = 1,
    },
    Variant {
        name: "tolerances / 100",
        tweak: |p| {
            p.odometry.icp.translation_tolerance *= 0.01;
            p.odometry.icp.rotation_tolerance *= 0.01;
            p.odometry.icp.max_iterations = 200;
        },
    },
    Variant {
        name: "keyframe thresh. 0",
        tweak: |p| {
            p.odometry.keyframe_distance = 0.0;
            p.odometry.keyframe_angle = 0.0;
        },
    },
    Variant {
        name: "min_range 0.2",
        tweak: |p| p.filter.min_range = 0.2,
    },
];

struct Summary {
    rmse_mm: f64,
    info: [f64; 2],
    gain: f64,
    rot_frac_mean: f64,
    rot_err_deg_rms: f64,
    fwd_mm: [f64; 2],
    lat_mm: [f64; 2],
    fwd_per_rad_mm: f64,
    end_drift: [f64; 3],
    failures: usize,
}

fn scans(sim: &Simulator, src: Source) -> Vec<Vec<Return>> {
    sim.keyframes()
        .iter()
        .map(|kf| {
            let scan: Scan = sim.scan_at(kf.scan_start_ns);
            match src {
                Source::Pipeline | Source::NoiseFree => {
                    parse_scan("sim", &scan.to_dataset_text()).expect("simulated scan parses")
                }
                Source::Ideal => scan
                    .samples
                    .iter()
                    .map(|s| Return {
                        angle: s.angle,
                        range: s.range,
                        quality: s.quality,
                    })
                    .collect(),
                Source::Exact => {
                    let pose = sim.lidar_pose_at(kf.scan_start_ns);
                    scan.samples
                        .iter()
                        .map(|s| {
                            let r = exact_range(sim.world(), &pose, s.angle).unwrap_or(0.0);
                            Return {
                                angle: s.angle,
                                range: r,
                                quality: if r > 0.0 { 188 } else { 0 },
                            }
                        })
                        .collect()
                }
            }
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The error across the direction of travel of the motion over spans of 1,
/// 2, 5 and 10 keyframes, and the lag-1 correlation of the keyframe steps'
/// lateral errors `lat`: a step's motion is the difference of two keyframe
/// poses, so where the poses' own errors dominate consecutive steps'
/// errors correlate at about -0.5 and a span's error hardly grows with its
/// length (docs/design.md §6.8).
fn spans(est: &[Option<Se2>], truth: &[Se2], lat: &[f64]) {
    for span in [1usize, 2, 5, 10] {
        let (mut sq, mut len, mut dir, mut n, mut nd) = (0.0, 0.0, 0.0, 0usize, 0usize);
        for k in span..est.len().min(truth.len()) {
            let (Some(a), Some(b)) = (est[k - span], est[k]) else {
                continue;
            };
            let e = a.inverse().compose(&b);
            let t = truth[k - span].inverse().compose(&truth[k]);
            let tn = t.x.hypot(t.y);
            if tn < 1e-9 {
                continue;
            }
            let across = ((e.x - t.x) * (-t.y) + (e.y - t.y) * t.x) / tn;
            sq += across * across;
            len += tn;
            n += 1;
            if tn > 0.02 {
                dir += (across / tn).powi(2);
                nd += 1;
            }
        }
        let n1 = n.max(1) as f64;
        println!(
            "    span {span:2} kf: across-track error rms {:.2} mm over {:.0} mm on average, \
             direction rms {:.3} deg",
            (sq / n1).sqrt() * 1e3,
            len / n1 * 1e3,
            (dir / nd.max(1) as f64).sqrt().to_degrees()
        );
    }
    let m = lat.len().max(1) as f64;
    let mu = lat.iter().sum::<f64>() / m;
    let c0: f64 = lat.iter().map(|x| (x - mu).powi(2)).sum();
    let c1: f64 = lat.windows(2).map(|w| (w[0] - mu) * (w[1] - mu)).sum();
    println!(
        "    lag-1 correlation of the steps' lateral errors: {:.2}",
        c1 / c0.max(1e-300)
    );
}

fn evaluate(sim: &Simulator, returns: &[Vec<Return>], variant: &Variant, verbose: bool) -> Summary {
    let mut params = EngineParams::new(sim.intrinsics());
    (variant.tweak)(&mut params);
    let mut tracker = ScanTracker::new(&params);
    let mirrored = sim.scenario().spec.lidar.mirrored;
    let truth: Vec<Se2> = sim
        .keyframes()
        .iter()
        .map(|kf| sim.map_pose_at(kf.scan_start_ns))
        .collect();
    let mut est: Vec<Option<Se2>> = Vec::with_capacity(returns.len());
    let mut failures = 0;
    let (mut rmses, mut info_xy, mut info_th) = (Vec::new(), Vec::new(), Vec::new());
    for r in returns {
        match tracker.track(r) {
            Ok(mut t) => {
                if mirrored {
                    // The device frame of an upside-down LiDAR is the
                    // physical one mirrored in y.
                    let p = t.update.pose;
                    t.update.pose = Se2::new(p.x, -p.y, -p.theta);
                }
                if t.update.rmse > 0.0 {
                    rmses.push(t.update.rmse);
                    let i = &t.update.pose_information;
                    info_xy.push((i[(0, 0)] + i[(1, 1)]) / 2.0);
                    info_th.push(i[(2, 2)]);
                }
                est.push(Some(t.update.pose))
            }
            Err(_) => {
                failures += 1;
                est.push(None);
            }
        }
    }
    let (mut se, mut st) = (0.0, 0.0);
    let mut fracs = Vec::new();
    let mut rot2 = 0.0;
    let mut n = 0usize;
    let (mut fwd, mut lat) = (Vec::new(), Vec::new());
    let (mut fr, mut rr) = (0.0, 0.0);
    if verbose {
        println!("    kf  true turn deg  est-true deg  frac     fwd mm   lat mm");
    }
    for k in 1..returns.len() {
        let (Some(a), Some(b)) = (est[k - 1], est[k]) else {
            continue;
        };
        let e = a.inverse().compose(&b);
        let t = truth[k - 1].inverse().compose(&truth[k]);
        let (et, tt) = (wrap_angle(e.theta), wrap_angle(t.theta));
        se += et * tt;
        st += tt * tt;
        let dth = et - tt;
        rot2 += dth * dth;
        n += 1;
        // Translation error in the earlier keyframe's (true) robot frame.
        let (dx, dy) = (e.x - t.x, e.y - t.y);
        fwd.push(dx);
        lat.push(dy);
        // Forward error against |turn|: least-squares slope through 0.
        fr += dx * tt.abs();
        rr += tt * tt;
        let frac = if tt.abs() > 2f64.to_radians() {
            fracs.push(dth / tt);
            format!("{:+.4}", dth / tt)
        } else {
            "   -   ".into()
        };
        if verbose {
            println!(
                "   {k:3}  {:+10.3}  {:+12.4}  {frac}  {:+8.2} {:+8.2}",
                tt.to_degrees(),
                dth.to_degrees(),
                dx * 1e3,
                dy * 1e3
            );
        }
    }
    if verbose {
        spans(&est, &truth, &lat);
    }
    let last = est.iter().rposition(Option::is_some).unwrap_or(0);
    let end = match est[last] {
        Some(p) => {
            let d = truth[last].inverse().compose(&p);
            [
                (d.x * d.x + d.y * d.y).sqrt(),
                wrap_angle(d.theta).to_degrees(),
                last as f64,
            ]
        }
        None => [f64::NAN; 3],
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    Summary {
        rmse_mm: median(&mut rmses) * 1e3,
        info: [median(&mut info_xy), median(&mut info_th)],
        gain: se / st.max(1e-300),
        rot_frac_mean: mean(&fracs),
        rot_err_deg_rms: (rot2 / n.max(1) as f64).sqrt().to_degrees(),
        fwd_mm: [mean(&fwd) * 1e3, rms(&fwd) * 1e3],
        lat_mm: [mean(&lat) * 1e3, rms(&lat) * 1e3],
        fwd_per_rad_mm: fr / rr.max(1e-300) * 1e3,
        end_drift: end,
        failures,
    }
}

fn main() {
    let mut name = String::from("room");
    let mut keyframes: Option<usize> = None;
    let mut verbose = false;
    let mut only: Option<String> = None;
    let mut variant_filter: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--scenario" => name = args.next().unwrap_or(name),
            "--keyframes" => keyframes = args.next().and_then(|s| s.parse().ok()),
            "--verbose" => verbose = true,
            "--only" => only = args.next(),
            "--variant" => variant_filter = args.next(),
            other => {
                eprintln!(
                    "unknown argument {other}; usage: odometry_bias [--scenario NAME] \
                     [--keyframes N] [--verbose] [--only SOURCE] [--variant SUBSTRING]"
                );
                std::process::exit(2);
            }
        }
    }
    println!(
        "source       variant               gain     rot frac  rot rms deg  fwd mean/rms mm  \
         lat mean/rms mm  fwd/|turn| mm/rad  end drift m / deg (kf)  fail  ICP rmse, information"
    );
    for src in [
        Source::Pipeline,
        Source::NoiseFree,
        Source::Ideal,
        Source::Exact,
    ] {
        if only.as_deref().is_some_and(|o| o != src.name()) {
            continue;
        }
        let mut scenario = if name.ends_with(".toml") {
            Scenario::from_toml_file(std::path::Path::new(&name)).expect("scenario file")
        } else {
            Scenario::builtin(&name).expect("built-in scenario")
        };
        if keyframes.is_some() {
            scenario.spec.trajectory.max_keyframes = keyframes;
        }
        if src != Source::Pipeline {
            let l = &mut scenario.spec.lidar;
            l.range_sigma_m = 0.0;
            l.range_sigma_rel = 0.0;
            l.dropout_prob = 0.0;
            l.mixed_pixel_prob = 0.0;
            l.angle_sigma_deg = 0.0;
        }
        let sim = Simulator::new(scenario).expect("simulator");
        let returns = scans(&sim, src);
        for v in VARIANTS {
            if variant_filter
                .as_deref()
                .is_some_and(|f| !v.name.contains(f))
            {
                continue;
            }
            if verbose {
                println!("  {} / {}:", src.name(), v.name);
            }
            let s = evaluate(&sim, &returns, v, verbose);
            println!(
                "{:12} {:20} {:7.4}  {:+8.4}  {:10.4}   {:+6.2} / {:5.2}   {:+6.2} / {:5.2}   \
                 {:+8.2}          {:.4} / {:+.3} ({})   {}   rmse {:.2} mm, info xy {:.3e} th {:.3e}",
                src.name(),
                v.name,
                s.gain,
                s.rot_frac_mean,
                s.rot_err_deg_rms,
                s.fwd_mm[0],
                s.fwd_mm[1],
                s.lat_mm[0],
                s.lat_mm[1],
                s.fwd_per_rad_mm,
                s.end_drift[0],
                s.end_drift[1],
                s.end_drift[2],
                s.failures,
                s.rmse_mm,
                s.info[0],
                s.info[1]
            );
        }
    }
}
