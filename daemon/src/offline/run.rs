//! Runs the engine over a dataset folder.
//!
//! Every scan of a dataset is a keyframe (the robot stopped there), so the
//! odometry's keyframe thresholds are set to zero. Offline the whole
//! sequence is known, so each keyframe's segmentation is rendered with the
//! final (most refined) hypothesis of the camera mount it was taken with.
//! A mount is a run of consecutive alignment epochs that each held for at
//! least [`MIN_HELD_KEYFRAMES`] keyframes and describe the same camera pose
//! on the robot (a support loss without a bump re-finds the same mount; a
//! bump gives a new one). A keyframe belongs to its own epoch's mount when
//! the alignment was usable there, else to the next mount (a keyframe while
//! searching or re-aligning after a bump was taken with the camera where
//! the next winner found it). A single-epoch run is rendered with the final
//! alignment throughout. The per-keyframe history of the online state is
//! kept in alignment.json. With the overlays, every
//! [`CALIBRATION_CHECK_EVERY`]-th keyframe also gets its calibration check,
//! `calibration/<stem>.png` ([`super::calibration_check`], as a run over a
//! recording writes them), drawn with the same alignment as its overlay.

use super::history::HistoryEntry;
use super::outputs;
use super::recording::CALIBRATION_CHECK_EVERY;
use anyhow::{bail, Context, Result};
use layoutd_dataset::{load_keyframe, Dataset};
use layoutd_fusion::align::extrinsic::unmirror_se2;
use layoutd_fusion::align::Hypothesis;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::pipeline::{FrameRef, LidarOnlyReason, Pipeline, PoseSource, Selection};
use layoutd_fusion::vision::GrayView;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of a run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Engine parameters (intrinsics, tuning).
    pub params: EngineParams,
    /// Write segmentation PNGs.
    pub segmentation: bool,
    /// Write overlay pictures (and beside every
    /// [`CALIBRATION_CHECK_EVERY`]-th the calibration check,
    /// `calibration/<stem>.png`, see [`super::calibration_check`]).
    pub overlays: bool,
    /// Print a progress bar on stderr.
    pub progress: bool,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Keyframes processed.
    pub keyframes: usize,
    /// Keyframes skipped (malformed files, failed registration).
    pub skipped: Vec<String>,
    /// Output folder.
    pub out: PathBuf,
}

pub(super) struct KeyframeRecord {
    pub scan: u64,
    pub stem: String,
    /// The keyframe's LiDAR pose in the map frame as measured (not un-mirrored).
    pub map_pose: Se2,
    /// Its alignment epoch.
    pub epoch: u64,
    /// What the alignment was at this keyframe.
    pub aligned: Aligned,
    /// Its LiDAR points (LiDAR frame, as the engine filtered them), for the
    /// calibration check.
    pub points: Vec<nalgebra::Point2<f64>>,
}

/// The alignment at a keyframe, for choosing what to render it with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Aligned {
    /// Usable: the epoch's hypothesis holds here.
    Usable,
    /// Not yet usable: the epoch's best may still be confirmed later.
    Pending,
    /// The epoch's hypothesis was usable before and lost its support here
    /// (a bump): the camera is where the next winner finds it.
    Stale,
}

/// An epoch that was usable for fewer keyframes than this is not a mount
/// to render with (a hypothesis that won and lost at once).
const MIN_HELD_KEYFRAMES: usize = 3;

/// Two epochs' hypotheses within these of each other (camera rotation in
/// deg, camera position in m, both on the robot) describe the same mount.
const SAME_MOUNT: (f64, f64) = (1.0, 0.05);

/// Each epoch's latest usable hypothesis and for how many keyframes it was
/// usable.
type Epochs = BTreeMap<u64, (Hypothesis, usize)>;

/// The hypothesis each held epoch is rendered with: the final one of its
/// mount (see the module doc).
fn mount_alignments(epochs: &Epochs, last_epoch: Option<u64>) -> BTreeMap<u64, Hypothesis> {
    let held: Vec<(u64, &Hypothesis)> = epochs
        .iter()
        .filter(|(e, (_, n))| *n >= MIN_HELD_KEYFRAMES || Some(**e) == last_epoch)
        .map(|(e, (h, _))| (*e, h))
        .collect();
    let same = |a: &Hypothesis, b: &Hypothesis| {
        let (pa, pb) = (
            a.camera_pose_in_map(&Se2::identity()),
            b.camera_pose_in_map(&Se2::identity()),
        );
        a.mirrored == b.mirrored
            && pa.rotation.angle_to(&pb.rotation).to_degrees() <= SAME_MOUNT.0
            && (pa.translation.vector - pb.translation.vector).norm() <= SAME_MOUNT.1
    };
    let mut out = BTreeMap::new();
    let mut group: Vec<u64> = Vec::new();
    for (k, &(e, h)) in held.iter().enumerate() {
        group.push(e);
        let ends = held.get(k + 1).is_none_or(|(_, next)| !same(h, next));
        if ends {
            for g in group.drain(..) {
                out.insert(g, h.clone());
            }
        }
    }
    out
}

/// The hypothesis keyframe `r` is rendered with (see the module doc): its
/// epoch's mount when that holds there (usable, or pending and confirmed
/// later), else the next mount, else the run's final alignment.
fn alignment_for<'a>(
    r: &KeyframeRecord,
    epochs: &'a BTreeMap<u64, Hypothesis>,
    last: Option<&'a Hypothesis>,
) -> Option<&'a Hypothesis> {
    let from = match r.aligned {
        Aligned::Usable | Aligned::Pending => r.epoch,
        Aligned::Stale => r.epoch + 1,
    };
    epochs.range(from..).next().map(|(_, h)| h).or(last)
}

/// Runs the engine over `dataset` and writes the outputs under `out`.
pub fn run_dataset(dataset: &Path, out: &Path, opts: &RunOptions) -> Result<RunSummary> {
    let ds =
        Dataset::open(dataset).with_context(|| format!("opening dataset {}", dataset.display()))?;
    let mut params = opts.params.clone();
    params.odometry.keyframe_distance = 0.0;
    params.odometry.keyframe_angle = 0.0;
    params.segmentation_size = None; // rendered at the end with the final alignment
                                     // The same pipeline as the daemon's, every scan a keyframe.
    let mut pipeline = Pipeline::new(params.clone(), None, Selection::EveryScan);
    let (w, h) = (
        params.intrinsics.width as usize,
        params.intrinsics.height as usize,
    );

    let mut records: Vec<KeyframeRecord> = Vec::new();
    let mut history: Vec<HistoryEntry> = Vec::new();
    let mut skipped = Vec::new();
    // Each epoch's latest usable hypothesis (the most refined one).
    let mut epochs: Epochs = BTreeMap::new();
    let progress = outputs::Progress::new(opts.progress, ds.keyframes.len(), "keyframes");
    for files in &ds.keyframes {
        progress.inc();
        let kf = match load_keyframe(files) {
            Ok(kf) => kf,
            Err(e) => {
                tracing::warn!("skipping keyframe {}: {e}", files.index);
                skipped.push(format!("{}: {e}", files.index));
                continue;
            }
        };
        if kf.image.width() as usize != w || kf.image.height() as usize != h {
            // One bad image loses its keyframe, not the run.
            let e = format!(
                "{}: image is {}x{}, the camera intrinsics are for {w}x{h}",
                files.image.as_deref().unwrap_or(Path::new("?")).display(),
                kf.image.width(),
                kf.image.height()
            );
            tracing::warn!("skipping keyframe {}: {e}", files.index);
            skipped.push(format!("{}: {e}", files.index));
            continue;
        }
        let tracked = match pipeline.scans().track(&kf.returns, files.index) {
            Ok(Some(t)) => t,
            Ok(None) => continue, // not with `Selection::EveryScan`
            Err(e) => {
                tracing::warn!("skipping keyframe {}: {e}", files.index);
                skipped.push(format!("{}: {e}", files.index));
                continue;
            }
        };
        GrayView::new(kf.image.as_raw(), w, h, w)
            .map_err(|e| anyhow::anyhow!("keyframe {}: {e}", files.index))?;
        let frame = FrameRef {
            pixels: kf.image.as_raw(),
            width: w as u32,
            height: h as u32,
        };
        let report = pipeline
            .keyframes_mut()
            .process(&tracked, Some(frame), false, |_| {});
        let outk = report.pose;
        if let PoseSource::LidarOnly(why) = &outk.source {
            let e = match why {
                LidarOnlyReason::Engine(e) | LidarOnlyReason::UnusableFrame(e) => e.clone(),
                other => format!("{other:?}"),
            };
            tracing::warn!("keyframe {}: {e}", files.index);
            skipped.push(format!("{}: {e}", files.index));
            continue;
        }
        let id = outk.id;
        let st = &outk.status;
        let aligned = if st.usable {
            Aligned::Usable
        } else if epochs.contains_key(&st.epoch) {
            Aligned::Stale
        } else {
            Aligned::Pending
        };
        if st.usable {
            if let Some(b) = &st.best {
                let held = epochs.get(&st.epoch).map_or(0, |(_, n)| *n);
                epochs.insert(st.epoch, (b.clone(), held + 1));
            }
        }
        history.push(HistoryEntry {
            scan: files.index,
            keyframe: id,
            state: st.state,
            epoch: st.epoch,
            hypotheses: st.hypotheses,
            iterations: st.ransac_iterations,
            inlier_ratio: st.inlier_ratio,
            support: st.support,
            confidence: st.confidence,
            best: st
                .best
                .as_ref()
                .map(|b| (b.d, b.phi, [b.o.x, b.o.y], b.mirrored)),
            tracks: outk.tracks,
            verdict: st.best_pair,
        });
        let stem = files
            .image
            .as_ref()
            .and_then(|p| p.file_stem())
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| format!("{}", files.index));
        records.push(KeyframeRecord {
            scan: files.index,
            stem,
            // The fused pose when the camera is fused (the odometry's otherwise).
            map_pose: outk.map_pose,
            epoch: st.epoch,
            aligned,
            points: tracked.points.clone(),
        });
    }
    drop(progress);
    if records.is_empty() {
        bail!("no keyframe of {} could be used", dataset.display());
    }

    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let engine = pipeline.keyframes();
    let best = engine.alignment().cloned();
    let last_epoch = engine.status().epoch;
    if let Some(b) = &best {
        // The last epoch's final hypothesis is the engine's: the most refined
        // (a single-epoch run is rendered with it throughout).
        let held = epochs.get(&last_epoch).map_or(0, |(_, n)| *n);
        epochs.insert(last_epoch, (b.clone(), held));
    }
    let mounts = mount_alignments(&epochs, best.as_ref().map(|_| last_epoch));
    let mirrored = best.as_ref().is_some_and(|b| b.mirrored);
    let plan = engine.engine().plan(mirrored);
    let poses: Vec<(u64, Se2)> = records
        .iter()
        .map(|r| (r.scan, unmirror_se2(&r.map_pose, mirrored)))
        .collect();
    outputs::write_floorplan(out, &plan)?;
    outputs::write_trajectory(out, &poses, &history)?;
    outputs::write_alignment(out, best.as_ref(), engine.status(), &history)?;
    outputs::write_floorplan_svg(out, &plan, &poses)?;
    if best.is_some() {
        if opts.segmentation || opts.overlays {
            let progress = outputs::Progress::new(opts.progress, records.len(), "pictures");
            for (i, r) in records.iter().enumerate() {
                progress.inc();
                let Some(b) = alignment_for(r, &mounts, best.as_ref()) else {
                    continue;
                };
                let t = b.camera_pose_in_map(&r.map_pose);
                let labels = engine.render_labels(&plan, &t, w as u32, h as u32);
                let Some(labels) = labels else { continue };
                if opts.segmentation {
                    outputs::write_labels(out, &r.stem, &labels, w as u32, h as u32)?;
                }
                if opts.overlays {
                    let files = ds.keyframes.iter().find(|f| f.index == r.scan);
                    if let Some(img) = files.and_then(|f| load_keyframe(f).ok()) {
                        outputs::write_overlay(
                            out,
                            &r.stem,
                            img.image.as_raw(),
                            &labels,
                            w as u32,
                            h as u32,
                        )?;
                        if !(i as u64).is_multiple_of(CALIBRATION_CHECK_EVERY) {
                            continue;
                        }
                        // The calibration check, with the same alignment.
                        let walls: Vec<_> = plan
                            .walls
                            .iter()
                            .map(|w| (w.segment.a, w.segment.b))
                            .collect();
                        let check = super::calibration_check::picture(
                            img.image.as_raw(),
                            w as u32,
                            h as u32,
                            &params.intrinsics,
                            &t,
                            &unmirror_se2(&r.map_pose, b.mirrored),
                            b.mirrored,
                            &r.points,
                            &walls,
                        );
                        let dir = out.join("calibration");
                        std::fs::create_dir_all(&dir)
                            .with_context(|| format!("creating {}", dir.display()))?;
                        let path = dir.join(format!("{}.png", r.stem));
                        check
                            .save(&path)
                            .with_context(|| format!("writing {}", path.display()))?;
                    }
                }
            }
        }
    } else {
        tracing::warn!("no alignment was found: no segmentation written");
    }
    Ok(RunSummary {
        keyframes: records.len(),
        skipped,
        out: out.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector2};

    fn hyp(d: f64) -> Hypothesis {
        Hypothesis {
            d,
            phi: 0.0,
            o: Vector2::zeros(),
            mirrored: false,
            r_g: Matrix3::identity(),
        }
    }

    /// The simulator's room as a dataset folder, run with overlays: every
    /// tenth keyframe's overlay has its calibration check beside it, at the
    /// image's size, with the points and the boundary drawn in colour on
    /// the gray image.
    #[test]
    fn a_dataset_run_writes_a_calibration_check_beside_each_overlay() {
        let dir = std::env::temp_dir().join(format!("layoutd-run-check-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut scenario = layoutd_sim::Scenario::builtin("room").expect("room");
        scenario.spec.trajectory.max_keyframes = Some(16);
        layoutd_sim::write_dataset(&scenario, &dir.join("data")).expect("dataset");
        let opts = RunOptions {
            params: crate::daemon::convert::engine_params(&layoutd_config::Config::default(), None),
            segmentation: false,
            overlays: true,
            progress: false,
        };
        let out = dir.join("out");
        run_dataset(&dir.join("data"), &out, &opts).expect("run");
        let overlays: Vec<String> = std::fs::read_dir(out.join("overlays"))
            .expect("overlays/")
            .map(|e| e.expect("entry").path())
            .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .collect();
        assert!(!overlays.is_empty(), "no overlay written");
        let checks: Vec<String> = std::fs::read_dir(out.join("calibration"))
            .expect("calibration/")
            .map(|e| e.expect("entry").path())
            .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .collect();
        // Keyframes 0 and 10 of the 16 (stems undist1, undist11).
        let mut sorted = checks.clone();
        sorted.sort();
        assert_eq!(sorted, ["undist1", "undist11"], "{overlays:?}");
        let (w, h) = (opts.params.intrinsics.width, opts.params.intrinsics.height);
        for stem in &checks {
            assert!(overlays.contains(stem), "{stem}: no overlay beside it");
            let path = out.join("calibration").join(format!("{stem}.png"));
            let img = image::open(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
                .to_rgb8();
            assert_eq!(img.dimensions(), (w, h), "{stem}");
            let coloured = img
                .pixels()
                .filter(|p| p.0[0] != p.0[1] || p.0[1] != p.0[2])
                .count();
            assert!(coloured > 100, "{stem}: only {coloured} coloured pixels");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn rec(epoch: u64, aligned: Aligned) -> KeyframeRecord {
        KeyframeRecord {
            scan: 0,
            stem: String::new(),
            map_pose: Se2::identity(),
            epoch,
            aligned,
            points: Vec::new(),
        }
    }

    /// A run that found epoch 1, lost it to a bump, searched through epoch
    /// 2 (never confirmed) and won epoch 3: each keyframe is rendered with
    /// the hypothesis the camera was at, never the stale one after the bump.
    #[test]
    fn keyframes_are_rendered_with_their_mounts_alignment() {
        let epochs: Epochs = [(1, (hyp(1.0), 10)), (3, (hyp(3.0), 10))].into();
        let last = hyp(3.0);
        let mounts = mount_alignments(&epochs, Some(3));
        let d = |r: KeyframeRecord| alignment_for(&r, &mounts, Some(&last)).map(|h| h.d);
        assert_eq!(d(rec(0, Aligned::Pending)), Some(1.0)); // searching at the start
        assert_eq!(d(rec(1, Aligned::Pending)), Some(1.0)); // selected, confirmed later
        assert_eq!(d(rec(1, Aligned::Usable)), Some(1.0));
        assert_eq!(d(rec(1, Aligned::Stale)), Some(3.0)); // after the bump
        assert_eq!(d(rec(2, Aligned::Pending)), Some(3.0)); // a candidate that never held
        assert_eq!(d(rec(3, Aligned::Usable)), Some(3.0));
        // A loss that never re-aligned falls back to the final alignment.
        assert_eq!(d(rec(3, Aligned::Stale)), Some(3.0));
        assert_eq!(
            alignment_for(&rec(0, Aligned::Pending), &BTreeMap::new(), None),
            None
        );
    }

    /// A support loss without a bump: the same mount found again (epoch 3,
    /// 1 cm off), with a wrong hypothesis that held for one keyframe in
    /// between (epoch 2). Everything is rendered with the mount's final
    /// hypothesis, and the short-lived one is never used.
    #[test]
    fn a_mount_found_again_is_one_mount() {
        let epochs: Epochs = [
            (1, (hyp(1.0), 20)),
            (2, (hyp(2.0), 1)),
            (3, (hyp(1.01), 15)),
        ]
        .into();
        let mounts = mount_alignments(&epochs, Some(3));
        assert!(!mounts.contains_key(&2));
        let last = hyp(1.01);
        for r in [
            rec(1, Aligned::Usable),
            rec(1, Aligned::Stale),
            rec(2, Aligned::Usable),
            rec(2, Aligned::Stale),
            rec(3, Aligned::Usable),
        ] {
            assert_eq!(
                alignment_for(&r, &mounts, Some(&last)).map(|h| h.d),
                Some(1.01)
            );
        }
    }
}
