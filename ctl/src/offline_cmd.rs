//! `layoutctl run`, `layoutctl eval` and `layoutctl sim`: the offline side.

use anyhow::{Context, Result};
use layoutd::offline::{evaluate, run_dataset, RunOptions};
use std::path::PathBuf;
use std::process::ExitCode;

/// `layoutctl run --dataset DIR --out OUT`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Dataset folder in the paper's layout (or the simulator's output), or
    /// a recording (`.mcap`, from `layoutctl record`): run as the daemon
    /// ran it, with the recording's config (unless --config) and the state
    /// file the daemon had when the recording started.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output folder (the offline output contract).
    #[arg(long)]
    pub out: PathBuf,
    /// LiDAR handedness relative to the camera: auto, upright or mirrored
    /// (default: the config's daemon.alignment.handedness).
    #[arg(long)]
    pub handedness: Option<String>,
    /// Skip segmentation/*.png.
    #[arg(long)]
    pub no_segmentation: bool,
    /// Skip overlays/ and the calibration checks (calibration/).
    #[arg(long)]
    pub no_overlays: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Poses, map and floor plan from the LiDAR alone (overrides
    /// daemon.localization.fuse_camera), for comparison with the fused run.
    #[arg(long)]
    pub lidar_only: bool,
}

/// `layoutctl eval --dataset DIR --out OUT`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Dataset folder with ground truth (floorPlan.txt, segmentGT/, truth.json).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The output folder of `layoutctl run`.
    #[arg(long)]
    pub out: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `layoutctl sim --scenario NAME|FILE --out DIR`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// A built-in scenario name or a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `layoutctl run`.
pub fn run(config: Option<&PathBuf>, a: &RunArgs) -> Result<ExitCode> {
    let recording = layoutd::offline::is_recording(&a.dataset);
    let info = if recording {
        Some(layoutd::offline::recording_info(&a.dataset)?)
    } else {
        None
    };
    let mut cfg = match (config, info.as_ref().and_then(|i| i.config_text.as_ref())) {
        (Some(p), _) => layoutd_config::load_file(p).map_err(|e| anyhow::anyhow!("{e}"))?,
        (None, Some(text)) => {
            let name = format!("{} (its recorded config)", a.dataset.display());
            layoutd_config::from_str(text, &name).map_err(|e| anyhow::anyhow!("{e}"))?
        }
        (None, None) => layoutd_config::Config::default(),
    };
    if let Some(h) = &a.handedness {
        cfg.daemon.alignment.handedness = match h.as_str() {
            "auto" => layoutd_config::Handedness::Auto,
            "upright" => layoutd_config::Handedness::Upright,
            "mirrored" => layoutd_config::Handedness::Mirrored,
            other => anyhow::bail!("--handedness {other}: expected auto, upright or mirrored"),
        };
    }
    if a.lidar_only {
        cfg.daemon.localization.fuse_camera = false;
    }
    if let Some(info) = info {
        return run_recording(&cfg, &info, a);
    }
    let params = layoutd::daemon::convert::engine_params(&cfg, None);
    let opts = RunOptions {
        params,
        segmentation: !a.no_segmentation,
        overlays: !a.no_overlays,
        progress: !a.quiet,
    };
    let t = std::time::Instant::now();
    let s = run_dataset(&a.dataset, &a.out, &opts)?;
    eprintln!(
        "{} keyframes in {:.1} s -> {}{}",
        s.keyframes,
        t.elapsed().as_secs_f64(),
        s.out.display(),
        match s.skipped.len() {
            0 => String::new(),
            n => format!(" ({n} skipped)"),
        }
    );
    for k in &s.skipped {
        eprintln!("skipped: {k}");
    }
    Ok(ExitCode::SUCCESS)
}

/// `layoutctl run --dataset F.mcap`: the daemon's pipeline over a recording.
fn run_recording(
    cfg: &layoutd_config::Config,
    info: &layoutd::offline::RecordingInfo,
    a: &RunArgs,
) -> Result<ExitCode> {
    let prior = match &info.state_json {
        Some(json) => {
            std::fs::create_dir_all(&a.out)
                .with_context(|| format!("creating {}", a.out.display()))?;
            // The daemon's own loader and checks, on the recorded file.
            let path = a.out.join("start_state.json");
            std::fs::write(&path, json).with_context(|| format!("writing {}", path.display()))?;
            let align = layoutd::daemon::convert::engine_params(cfg, None).align;
            // The engine's part: the offline run on a recording does not
            // relocalise in a recorded map (its poses stay in the session frame).
            layoutd::daemon::restore_state(&path, &align).map(|s| s.engine)
        }
        None => None,
    };
    let t = std::time::Instant::now();
    let opts = layoutd::offline::RecordingRunOptions {
        config: cfg.clone(),
        prior,
        calibration_check: !a.no_overlays,
    };
    let s = layoutd::offline::run_recording(&a.dataset, &a.out, &opts)?;
    eprintln!(
        "{} keyframes ({} scans, {} frames, {} keyframes without a frame, {} calibration checks) in {:.1} s -> {}",
        s.keyframes,
        s.scans,
        s.frames,
        s.unpaired,
        s.calibration_checks,
        t.elapsed().as_secs_f64(),
        s.out.display()
    );
    if let layoutd_record::End::Truncated {
        at_byte, file_len, ..
    } = &s.end
    {
        eprintln!(
            "{}: cut after byte {at_byte} of {file_len}: ran on the complete chunks before it",
            a.dataset.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:.1} %", 100.0 * x))
        .unwrap_or_else(|| "-".into())
}

fn metres(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3} m")).unwrap_or_else(|| "-".into())
}

/// Runs `layoutctl eval`.
pub fn eval(a: &EvalArgs) -> Result<ExitCode> {
    let r = evaluate(&a.dataset, &a.out)?;
    std::fs::write(a.out.join("eval.json"), serde_json::to_string_pretty(&r)?)
        .with_context(|| format!("writing {}", a.out.join("eval.json").display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("metric                                   value");
    println!(
        "segmentation, planes ({:>3} frames)        {}",
        r.segmentation_frames,
        pct(r.segmentation_planes)
    );
    if r.segmentation_plane_regions.is_some() {
        println!(
            "segmentation, planes by GT region        {}",
            pct(r.segmentation_plane_regions)
        );
    }
    println!(
        "segmentation, floor/wall                 {}",
        pct(r.segmentation_floor_wall)
    );
    println!(
        "RMSE of wall intersections               {}",
        metres(r.corner_rmse_m)
    );
    println!(
        "F-score of floor area (GT extent)        {}",
        pct(r.f_score)
    );
    println!(
        "F-score of floor area (all explored)     {}",
        pct(r.f_score_unclipped)
    );
    if let Some(rot) = r.extrinsic_rotation_deg {
        println!("extrinsic rotation error                 {rot:.3} deg");
        println!(
            "extrinsic position error                 {}",
            metres(r.extrinsic_position_m)
        );
        println!(
            "camera height error                      {}",
            metres(r.extrinsic_height_m)
        );
    }
    if let Some(h) = r.handedness_correct {
        println!("handedness correct                       {h}");
    }
    if let Some(c) = &r.self_check {
        println!("self-check (no ground truth needed)");
        println!(
            "  walls                                  {} ({:.1} m)",
            c.walls, c.wall_length_m
        );
        println!(
            "  span along / across the principal axis {:.2} m / {:.2} m",
            c.span_along_m, c.span_across_m
        );
        println!(
            "  walls off their axis (RMS)             {:.2} deg ({:.1} % of the length on neither axis)",
            c.off_axis_rms_deg,
            100.0 * c.off_axis_share
        );
        println!("  wall lines of 5 m or more              {}", c.lines.len());
        println!(
            "  largest bow of a wall line             {}",
            metres(c.max_bow_m)
        );
        println!(
            "  largest spread of a corridor's width   {}",
            metres(c.max_width_spread_m)
        );
        println!(
            "  path length                            {}",
            metres(c.path_length_m)
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `layoutctl sim`.
pub fn sim(a: &SimArgs) -> Result<ExitCode> {
    let scenario =
        layoutd_sim::Scenario::resolve(&a.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let s = layoutd_sim::write_dataset(&scenario, &a.out).map_err(|e| anyhow::anyhow!("{e}"))?;
    eprintln!(
        "{}: {} keyframes, {} mount epochs -> {}",
        a.scenario,
        s.keyframes,
        s.epochs,
        s.out_dir.display()
    );
    Ok(ExitCode::SUCCESS)
}
