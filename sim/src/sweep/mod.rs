//! The alignment sweep (docs/design.md §9.4): the whole offline engine on
//! random worlds and mounts nobody tuned on, scored against the simulator's
//! truth, summarised in one table.
//!
//! [`run`] draws `n` worlds from a seed ([`generate`]), runs each through the
//! engine as `layoutctl run` would ([`run::run_engine`]), scores every
//! keyframe with the definitions ([`score`]) and returns a
//! [`SweepReport`] whose [`SweepReport::table`] is the one table. With an
//! output folder it also writes, per draw, `draw-NNNN.toml` (the scenario:
//! replay it with `layoutctl sim --scenario FILE`) and
//! `draw-NNNN.keyframes.jsonl` (every keyframe's state and errors), one line
//! per draw in `draws.jsonl`, and `summary.json` and `table.txt` at the end.
//!
//! `make sweep` (N, SEED, OUT) runs it through `examples/sweep.rs`.

pub mod generate;
pub mod run;
pub mod score;

pub use generate::{draw, draw_seed, Draw, DrawFacts, GenerateError, GenerateOptions, Rejected};
pub use run::{run_draw, run_engine, DrawResult};
pub use score::{DrawScore, KeyframeScore};

use crate::simulator::Simulator;
use layoutd_fusion::align::AlignmentStatus;
use serde::Serialize;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// Reads the 3-sigma bounds (rotation deg, position m, height m) an
/// [`AlignmentStatus`] reports, for statuses that report them.
pub type UncertaintyFn = fn(&AlignmentStatus) -> Option<[f64; 3]>;

/// How to run a sweep.
#[derive(Debug, Clone, Default)]
pub struct SweepOptions {
    /// Image size, keyframe count, anti-aliasing of the draws.
    pub generate: GenerateOptions,
    /// Where to write the per-draw files (none: nothing is written).
    pub out: Option<PathBuf>,
    /// One line per finished draw on stderr.
    pub progress: bool,
    /// How to read the status' reported uncertainty; `None`: its
    /// `sigma3` ([`run::reported_sigma3`]).
    pub uncertainty: Option<UncertaintyFn>,
}

/// Why a sweep stopped.
#[derive(Debug, Error)]
pub enum SweepError {
    /// A draw could not be generated.
    #[error("draw {index}: {source}")]
    Generate {
        /// Index of the draw.
        index: usize,
        /// Why.
        source: GenerateError,
    },
    /// The simulator rejected a draw.
    #[error("draw {index} (seed {seed}): {source}")]
    Sim {
        /// Index of the draw.
        index: usize,
        /// Its seed.
        seed: u64,
        /// Why.
        source: crate::simulator::SimError,
    },
    /// An output file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// The figures over all draws (what [`SweepReport::table`] prints).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSummary {
    /// Draws run.
    pub draws: usize,
    /// Of them with textured walls.
    pub textured: usize,
    /// Of them with plain painted walls.
    pub plain: usize,
    /// Textured draws aligned within tolerance within 10 keyframes of the
    /// first turn.
    pub textured_aligned_10: usize,
    /// Plain draws aligned within tolerance within 20 keyframes of it.
    pub plain_aligned_20: usize,
    /// Plain draws aligned within tolerance within 10 keyframes of it.
    pub plain_aligned_10: usize,
    /// Draws never aligned within tolerance before their first knock.
    pub never_aligned: usize,
    /// Keyframes from the first turn to the alignment: median, p90 (nearest
    /// rank) over the draws that aligned.
    pub keyframes_to_align: Option<(usize, usize)>,
    /// Knocks in all draws.
    pub knocks: usize,
    /// Knocks re-aligned within 10 keyframes of the first turn after them.
    pub realigned_10: usize,
    /// Knocks never re-aligned within tolerance.
    pub never_realigned: usize,
    /// Median keyframes to re-align over the knocks re-aligned.
    pub keyframes_to_realign_median: Option<usize>,
    /// False-valid keyframes in all draws.
    pub false_valid: usize,
    /// Draws with at least one.
    pub draws_with_false_valid: usize,
    /// Draws whose usable keyframes all had the right handedness.
    pub handedness_right: usize,
    /// Draws with a usable keyframe of the wrong handedness.
    pub handedness_wrong: usize,
    /// Draws never usable (handedness undecided).
    pub handedness_undecided: usize,
    /// Usable keyframes with a reported 3 sigma, and those whose true error
    /// was inside it.
    pub sigma: (usize, usize),
    /// Keyframes run in all draws.
    pub keyframes: usize,
    /// Wall time of the whole sweep, seconds.
    pub seconds: f64,
}

/// A sweep's results.
#[derive(Debug, Clone)]
pub struct SweepReport {
    /// The sweep's seed.
    pub seed: u64,
    /// Every draw, in order.
    pub draws: Vec<DrawResult>,
    /// The figures over all of them.
    pub summary: SweepSummary,
}

/// Runs `n` draws of the sweep seeded `seed` (see the module doc).
pub fn run(n: usize, seed: u64, opts: &SweepOptions) -> Result<SweepReport, SweepError> {
    run_indices(0..n, seed, opts)
}

/// Runs draw `index` of the sweep seeded `seed` alone (to look at one
/// draw of a sweep again).
pub fn run_one(index: usize, seed: u64, opts: &SweepOptions) -> Result<SweepReport, SweepError> {
    run_indices(index..index + 1, seed, opts)
}

fn run_indices(
    indices: std::ops::Range<usize>,
    seed: u64,
    opts: &SweepOptions,
) -> Result<SweepReport, SweepError> {
    let start = Instant::now();
    if let Some(out) = &opts.out {
        std::fs::create_dir_all(out).map_err(|source| SweepError::Io {
            path: out.clone(),
            source,
        })?;
        // A fresh draws.jsonl: the sweep appends a line per draw.
        write(&out.join("draws.jsonl"), b"")?;
    }
    let mut draws = Vec::with_capacity(indices.len());
    for index in indices {
        let s = draw_seed(seed, index);
        let d = draw(s, index, &opts.generate)
            .map_err(|source| SweepError::Generate { index, source })?;
        if let Some(out) = &opts.out {
            write(
                &out.join(format!("draw-{index:04}.toml")),
                d.scenario.source_text.as_bytes(),
            )?;
        }
        let r = run_draw(&d, opts).map_err(|source| SweepError::Sim {
            index,
            seed: s,
            source,
        })?;
        if let Some(out) = &opts.out {
            write_draw(out, &r)?;
        }
        if opts.progress {
            eprintln!("{}", progress_line(&r));
        }
        draws.push(r);
        if let Some(out) = &opts.out {
            // The table so far: a sweep stopped early still has one.
            let summary = summarise(&draws, start.elapsed().as_secs_f64());
            write_table(out, seed, &draws, &summary)?;
        }
    }
    let summary = summarise(&draws, start.elapsed().as_secs_f64());
    let report = SweepReport {
        seed,
        draws,
        summary,
    };
    if let Some(out) = &opts.out {
        write_table(out, seed, &report.draws, &report.summary)?;
    }
    Ok(report)
}

fn write_table(
    out: &Path,
    seed: u64,
    draws: &[DrawResult],
    summary: &SweepSummary,
) -> Result<(), SweepError> {
    let json = serde_json::to_vec_pretty(summary).unwrap_or_default();
    write(&out.join("summary.json"), &json)?;
    write(
        &out.join("table.txt"),
        table(seed, draws, summary).as_bytes(),
    )
}

/// Runs any scenario (a replayed draw file, a built-in) through the same
/// engine loop and scoring as a draw. Its facts come from the scenario: the
/// knocks are its bumps given `at_keyframe`, the walls count as plain when
/// the default wall material is paint; the room count is unknown (0).
pub fn run_scenario(
    scenario: crate::Scenario,
    opts: &SweepOptions,
) -> Result<DrawResult, crate::simulator::SimError> {
    let spec = &scenario.spec;
    let sim = Simulator::new(scenario.clone())?;
    let c = &spec.camera;
    let knocks = spec
        .bumps
        .iter()
        .filter_map(|b| {
            Some(generate::KnockFacts {
                at_keyframe: b.at_keyframe?,
                tilt_deg: b.tilt_deg,
                yaw_deg: b.yaw_deg,
                roll_deg: b.roll_deg,
                offset_m: b.offset_m,
                height_m: b.height_m,
            })
        })
        .collect();
    let plain = spec.world.wall_material.kind == crate::scenario::MaterialKind::Paint;
    let facts = DrawFacts {
        rooms: 0,
        corridor: false,
        plain_walls: plain,
        wall_kind: if plain { "paint" } else { "textured" },
        floor_kind: "?",
        clutter: spec.world.clutter.len(),
        mirrored: spec.lidar.mirrored,
        tilt_deg: c.tilt_deg,
        yaw_deg: c.yaw_deg,
        roll_deg: c.roll_deg,
        height_m: c.height_m,
        offset_m: c.offset_m,
        lidar_height_m: spec.lidar.height_m,
        keyframes: sim.keyframes().len(),
        first_turn: score::first_turn(&generate::headings(&sim), 0).unwrap_or(0),
        knocks,
    };
    let d = Draw {
        index: 0,
        seed: spec.seed,
        scenario,
        facts,
    };
    run_draw(&d, opts)
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), SweepError> {
    std::fs::write(path, bytes).map_err(|source| SweepError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn write_draw(out: &Path, r: &DrawResult) -> Result<(), SweepError> {
    let mut rows = String::new();
    for k in &r.rows {
        rows.push_str(&serde_json::to_string(k).unwrap_or_default());
        rows.push('\n');
    }
    write(
        &out.join(format!("draw-{:04}.keyframes.jsonl", r.index)),
        rows.as_bytes(),
    )?;
    let path = out.join("draws.jsonl");
    let line = serde_json::to_string(r).unwrap_or_default();
    std::fs::OpenOptions::new()
        .append(true)
        .open(&path)
        .and_then(|mut f| writeln!(f, "{line}"))
        .map_err(|source| SweepError::Io { path, source })
}

fn progress_line(r: &DrawResult) -> String {
    let s = &r.score;
    format!(
        "draw {:4} seed {:20} {} {:8} kf {:3} turn {:3} align {:>4} knocks {:?} false-valid {} hand {:?} {:.1} s",
        r.index,
        r.seed,
        if r.facts.plain_walls { "plain   " } else { "textured" },
        if r.facts.mirrored { "mirrored" } else { "normal" },
        s.keyframes,
        s.first_turn,
        s.keyframes_to_align.map_or("-".into(), |n| n.to_string()),
        s.knocks.iter().map(|k| k.keyframes_to_realign).collect::<Vec<_>>(),
        s.false_valid,
        s.handedness_right,
        r.seconds
    )
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[usize], p: f64) -> Option<usize> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

fn summarise(draws: &[DrawResult], seconds: f64) -> SweepSummary {
    let plain = draws.iter().filter(|d| d.facts.plain_walls).count();
    let mut to_align: Vec<usize> = draws
        .iter()
        .filter_map(|d| d.score.keyframes_to_align)
        .collect();
    to_align.sort_unstable();
    let knocks: Vec<&score::KnockScore> = draws.iter().flat_map(|d| &d.score.knocks).collect();
    let mut to_realign: Vec<usize> = knocks
        .iter()
        .filter_map(|k| k.keyframes_to_realign)
        .collect();
    to_realign.sort_unstable();
    let count = |f: &dyn Fn(&DrawResult) -> bool| draws.iter().filter(|d| f(d)).count();
    SweepSummary {
        draws: draws.len(),
        textured: draws.len() - plain,
        plain,
        textured_aligned_10: count(&|d| !d.facts.plain_walls && d.score.aligned_within_10),
        plain_aligned_20: count(&|d| d.facts.plain_walls && d.score.aligned_in_time),
        plain_aligned_10: count(&|d| d.facts.plain_walls && d.score.aligned_within_10),
        never_aligned: count(&|d| d.score.aligned_at.is_none()),
        keyframes_to_align: percentile(&to_align, 0.5).zip(percentile(&to_align, 0.9)),
        knocks: knocks.len(),
        realigned_10: knocks.iter().filter(|k| k.in_time).count(),
        never_realigned: knocks.iter().filter(|k| k.realigned_at.is_none()).count(),
        keyframes_to_realign_median: percentile(&to_realign, 0.5),
        false_valid: draws.iter().map(|d| d.score.false_valid).sum(),
        draws_with_false_valid: count(&|d| d.score.false_valid > 0),
        handedness_right: count(&|d| d.score.handedness_right == Some(true)),
        handedness_wrong: count(&|d| d.score.handedness_right == Some(false)),
        handedness_undecided: count(&|d| d.score.handedness_right.is_none()),
        sigma: (
            draws.iter().map(|d| d.score.sigma_reported).sum(),
            draws.iter().map(|d| d.score.sigma_inside).sum(),
        ),
        keyframes: draws.iter().map(|d| d.score.keyframes).sum(),
        seconds,
    }
}

fn share(k: usize, n: usize) -> String {
    if n == 0 {
        "n/a (none)".into()
    } else {
        format!("{:5.1} % ({k}/{n})", 100.0 * k as f64 / n as f64)
    }
}

impl SweepReport {
    /// The one table over all draws, then one line per draw that had
    /// false-valid keyframes, the wrong handedness, or never (re-)aligned.
    pub fn table(&self) -> String {
        table(self.seed, &self.draws, &self.summary)
    }
}

/// The table of [`SweepReport::table`] over `draws`.
fn table(seed: u64, draws: &[DrawResult], s: &SweepSummary) -> String {
    {
        let mut t = String::new();
        let _ = writeln!(
            t,
            "alignment sweep: {} draws, seed {}, {} keyframes",
            s.draws, seed, s.keyframes
        );
        let row = |t: &mut String, k: &str, v: String| {
            let _ = writeln!(t, "  {k:<58} {v}");
        };
        row(
            &mut t,
            "aligned within tolerance <= 10 kf after 1st turn, textured",
            share(s.textured_aligned_10, s.textured),
        );
        row(
            &mut t,
            "aligned within tolerance <= 20 kf after 1st turn, plain",
            share(s.plain_aligned_20, s.plain),
        );
        row(
            &mut t,
            "aligned within tolerance <= 10 kf after 1st turn, plain",
            share(s.plain_aligned_10, s.plain),
        );
        row(
            &mut t,
            "never aligned within tolerance (before any knock)",
            format!("{}", s.never_aligned),
        );
        row(
            &mut t,
            "keyframes to align after the 1st turn (median, p90)",
            s.keyframes_to_align
                .map_or("n/a".into(), |(m, p)| format!("{m}, {p}")),
        );
        row(
            &mut t,
            "knocks re-aligned <= 10 kf after the next turn",
            share(s.realigned_10, s.knocks),
        );
        row(
            &mut t,
            "keyframes to re-align after a knock (median)",
            s.keyframes_to_realign_median
                .map_or("n/a".into(), |m| m.to_string()),
        );
        row(
            &mut t,
            "knocks never re-aligned",
            format!("{}", s.never_realigned),
        );
        row(
            &mut t,
            "false-valid keyframes (total; draws with any)",
            format!("{}; {}", s.false_valid, s.draws_with_false_valid),
        );
        row(
            &mut t,
            "handedness right (wrong, never usable)",
            format!(
                "{} ({}, {})",
                share(s.handedness_right, s.draws),
                s.handedness_wrong,
                s.handedness_undecided
            ),
        );
        row(
            &mut t,
            "usable keyframes with true error inside reported 3 sigma",
            if s.sigma.0 == 0 {
                "n/a (no uncertainty reported)".into()
            } else {
                share(s.sigma.1, s.sigma.0)
            },
        );
        row(
            &mut t,
            "wall time (total; per draw)",
            format!(
                "{:.0} s; {:.1} s",
                s.seconds,
                s.seconds / s.draws.max(1) as f64
            ),
        );
        let bad: Vec<&DrawResult> = draws
            .iter()
            .filter(|d| {
                d.score.false_valid > 0
                    || d.score.handedness_right != Some(true)
                    || d.score.aligned_at.is_none()
                    || d.score.knocks.iter().any(|k| k.realigned_at.is_none())
            })
            .collect();
        if !bad.is_empty() {
            let _ = writeln!(
                t,
                "draws with false-valid keyframes, wrong/undecided handedness, or never (re-)aligned:"
            );
            for d in bad {
                let _ = writeln!(t, "  {}", describe(d));
            }
        }
        t
    }
}

/// One line saying what a draw was and how it went.
pub fn describe(d: &DrawResult) -> String {
    let f = &d.facts;
    let s = &d.score;
    let knocks: Vec<String> = f
        .knocks
        .iter()
        .zip(&s.knocks)
        .map(|(k, r)| {
            format!(
                "kf {} ({:+.1}/{:+.1}/{:+.1} deg, {:.1} cm) realign {}",
                k.at_keyframe,
                k.tilt_deg,
                k.yaw_deg,
                k.roll_deg,
                100.0 * (k.offset_m[0].hypot(k.offset_m[1])).hypot(k.height_m),
                r.keyframes_to_realign
                    .map_or("never".into(), |n| n.to_string())
            )
        })
        .collect();
    format!(
        "draw {} seed {}: {} room(s){} {} walls {} floor, {} box(es), {} LiDAR; tilt {:.1} yaw {:+.1} roll {:+.1} deg, h {:.2} m, offset ({:+.2}, {:+.2}) m; \
         {} kf, turn at {}, aligned {}; knocks [{}]; false-valid {}{}; handedness {}; final {} {}",
        d.index,
        d.seed,
        f.rooms,
        if f.corridor { " +corridor" } else { "" },
        f.wall_kind,
        f.floor_kind,
        f.clutter,
        if f.mirrored { "mirrored" } else { "normal" },
        f.tilt_deg,
        f.yaw_deg,
        f.roll_deg,
        f.height_m,
        f.offset_m[0],
        f.offset_m[1],
        s.keyframes,
        s.first_turn,
        s.keyframes_to_align
            .map_or("never".into(), |n| format!("+{n}")),
        knocks.join("; "),
        s.false_valid,
        s.false_valid_worst.map_or(String::new(), |e| format!(
            " (first at kf index {}, worst {:.2} deg / {:.1} cm / {:.1} cm)",
            s.false_valid_at.first().copied().unwrap_or(0),
            e[0],
            100.0 * e[1],
            100.0 * e[2]
        )),
        match s.handedness_right {
            Some(true) => "right",
            Some(false) => "WRONG",
            None => "never usable",
        },
        s.final_state,
        s.final_error.map_or("-".into(), |e| format!(
            "{:.2} deg / {:.1} cm / {:.1} cm",
            e[0],
            100.0 * e[1],
            100.0 * e[2]
        )),
    )
}
