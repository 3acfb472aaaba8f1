//! Random worlds and mounts for the sweep (docs/design.md §9.4).
//!
//! Each draw is a scenario file's text, parsed by [`Scenario::from_toml_str`]
//! like any file, so the exact world a draw ran on can be written out and
//! replayed with `layoutctl sim --scenario FILE`. A draw is a function of its
//! own seed alone ([`draw_seed`] derives it from the sweep's seed and the
//! draw's index): draw 37 of a sweep can be regenerated without the 36 before.
//!
//! The worlds: one to three rooms in a chain along x, each a rectangle of its
//! own size and vertical offset (a room 1.6-2.2 m wide is a corridor), joined
//! by partition walls with a doorway the path goes through; sometimes a
//! doorway in an outer wall; 0-3 boxes of furniture per room, placed off the
//! path; plain paint or textured walls; tiled, carpeted or concrete floors.
//! The path visits random points in each room (the fillets at its waypoints
//! are the turns); the simulator adds its own heading wiggle between stops,
//! the robot's rocking from side to side. The mounts span the practical range
//! of the issue: tilt 0-35 deg, yaw +-45 deg, roll +-5 deg, height
//! 0.3-1.5 m, offset up to 0.4 m, either LiDAR handedness; 0-2 knocks of up
//! to 15 deg tilt, 15 deg yaw and 5 cm, each placed so a turn follows it.

use super::score::first_turn;
use crate::scenario::{Scenario, ScenarioError};
use crate::simulator::{SimError, Simulator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use thiserror::Error;

/// Why a draw could not be made.
#[derive(Debug, Error)]
pub enum GenerateError {
    /// Every attempt gave a world the checks rejected (a generator bug).
    #[error("draw seed {seed}: no valid world in {attempts} attempts (last: {last})")]
    NoValidWorld {
        /// The draw's seed.
        seed: u64,
        /// Attempts made.
        attempts: usize,
        /// Why the last attempt was rejected.
        last: String,
    },
    /// The generated text did not parse or validate (a generator bug).
    #[error("draw seed {seed}: generated scenario is invalid: {source}")]
    Scenario {
        /// The draw's seed.
        seed: u64,
        /// The parse or validation error.
        source: ScenarioError,
    },
    /// The simulator rejected the generated world (a generator bug).
    #[error("draw seed {seed}: simulator rejected the generated world: {source}")]
    Sim {
        /// The draw's seed.
        seed: u64,
        /// The simulator's error.
        source: SimError,
    },
}

/// What the generator needs to know besides the seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerateOptions {
    /// Image width in pixels; the paper's 1920x1080 camera scaled to it
    /// (height and intrinsics follow, 16:9).
    pub image_width: u32,
    /// Anti-aliasing samples per pixel side at surface edges.
    pub supersample: u32,
    /// The path is cut after this many keyframes.
    pub max_keyframes: usize,
}

/// The full sweep's: the paper's full 1920x1080 camera (the engine's
/// default vision parameters are in pixels of it: at 960 px or less it finds
/// no KLT tracks at all), 100 keyframes.
impl Default for GenerateOptions {
    fn default() -> Self {
        Self {
            image_width: 1920,
            supersample: 1,
            max_keyframes: 100,
        }
    }
}

/// A knock as drawn (the change added to the mount).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct KnockFacts {
    /// It happens just before this keyframe (1-based).
    pub at_keyframe: usize,
    /// Change of tilt, degrees.
    pub tilt_deg: f64,
    /// Change of yaw, degrees.
    pub yaw_deg: f64,
    /// Change of roll, degrees.
    pub roll_deg: f64,
    /// Change of the horizontal offset, metres.
    pub offset_m: [f64; 2],
    /// Change of height, metres.
    pub height_m: f64,
}

/// What kind of world and mount a draw is, for the report's rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DrawFacts {
    /// Rooms in the chain.
    pub rooms: usize,
    /// Whether one of them is a corridor (1.6-2.2 m wide).
    pub corridor: bool,
    /// Plain painted walls (no texture for vertical segments).
    pub plain_walls: bool,
    /// Wall material kind of the textured walls (or `paint`).
    pub wall_kind: &'static str,
    /// Floor material kind.
    pub floor_kind: &'static str,
    /// Furniture boxes.
    pub clutter: usize,
    /// LiDAR mounted upside down (mirrored scans).
    pub mirrored: bool,
    /// Camera tilt, degrees.
    pub tilt_deg: f64,
    /// Camera yaw, degrees.
    pub yaw_deg: f64,
    /// Camera roll, degrees.
    pub roll_deg: f64,
    /// Camera height above the floor, metres.
    pub height_m: f64,
    /// Camera offset from the LiDAR, metres.
    pub offset_m: [f64; 2],
    /// LiDAR height above the floor, metres.
    pub lidar_height_m: f64,
    /// Keyframes of the path.
    pub keyframes: usize,
    /// 0-based index of the first turn (docs/design.md §9.4).
    pub first_turn: usize,
    /// The knocks.
    pub knocks: Vec<KnockFacts>,
}

/// One draw: a checked scenario and what it is.
#[derive(Debug, Clone)]
pub struct Draw {
    /// Index in the sweep.
    pub index: usize,
    /// The draw's own seed (regenerate it with [`draw`]).
    pub seed: u64,
    /// The scenario (its `source_text` is the TOML file to replay).
    pub scenario: Scenario,
    /// What kind of draw it is.
    pub facts: DrawFacts,
}

/// The seed of draw `index` of a sweep seeded `sweep_seed` (SplitMix64 of
/// both: neighbouring draws get unrelated streams).
pub fn draw_seed(sweep_seed: u64, index: usize) -> u64 {
    let mut z = sweep_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(
        (index as u64)
            .wrapping_add(1)
            .wrapping_mul(0xbf58_476d_1ce4_e5b9),
    );
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    // 63 bits: the seed goes into the scenario file, whose integers are i64.
    (z ^ (z >> 31)) >> 1
}

/// Clearance of every keyframe's LiDAR centre from walls and furniture, m.
const CLEARANCE_M: f64 = 0.4;
/// Distance of the path's waypoints from the walls of their room, m.
const MARGIN_M: f64 = 0.7;
/// Turn radius of the path's fillets, m.
const TURN_RADIUS_M: f64 = 0.45;
/// Attempts before giving up on a seed.
const ATTEMPTS: usize = 200;
/// Fewest keyframes of a draw: the first turn, alignment after it, knocks.
const MIN_KEYFRAMES: usize = 50;
/// A knock comes at least this many keyframes after the first turn or the
/// previous knock (the alignment before it can settle).
const KNOCK_GAP: usize = 20;
/// After the turn that follows a knock, at least this many keyframes remain
/// (the re-alignment's window: within 10 of that turn, docs/design.md §9.4).
const AFTER_TURN: usize = 12;

/// An axis-aligned room of the chain.
#[derive(Debug, Clone, Copy)]
struct Room {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    corridor: bool,
}

impl Room {
    /// A uniformly drawn point at least `m` from the room's walls.
    fn inner_point(&self, m: f64, rng: &mut ChaCha8Rng) -> [f64; 2] {
        [
            uniform(rng, self.x0 + m, self.x1 - m),
            uniform(rng, self.y0 + m, self.y1 - m),
        ]
    }
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        0.5 * (lo + hi)
    }
}

/// Generates draw `index` from its seed (see [`draw_seed`]).
pub fn draw(seed: u64, index: usize, opts: &GenerateOptions) -> Result<Draw, GenerateError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut last = String::new();
    for _ in 0..ATTEMPTS {
        match attempt(seed, &mut rng, opts)? {
            Ok((scenario, facts)) => {
                return Ok(Draw {
                    index,
                    seed,
                    scenario,
                    facts,
                })
            }
            Err(why) => last = why,
        }
    }
    Err(GenerateError::NoValidWorld {
        seed,
        attempts: ATTEMPTS,
        last,
    })
}

/// The world's parts as drawn, before knocks (which need the keyframes).
struct Sketch {
    text: String,
    facts: DrawFacts,
}

/// One attempt: `Ok(Err(why))` when the world is rejected (try again).
#[allow(clippy::type_complexity)]
fn attempt(
    seed: u64,
    rng: &mut ChaCha8Rng,
    opts: &GenerateOptions,
) -> Result<Result<(Scenario, DrawFacts), String>, GenerateError> {
    let sketch = match sketch(seed, rng, opts) {
        Ok(s) => s,
        Err(why) => return Ok(Err(why)),
    };
    let scenario = parse(seed, &sketch.text)?;
    let sim = Simulator::new(scenario).map_err(|source| GenerateError::Sim { seed, source })?;
    if let Err(why) = check_world(&sim) {
        return Ok(Err(why));
    }
    let headings = headings(&sim);
    let n = headings.len();
    if n < MIN_KEYFRAMES {
        return Ok(Err(format!("{n} keyframes, fewer than {MIN_KEYFRAMES}")));
    }
    let Some(turn) = first_turn(&headings, 0) else {
        return Ok(Err("no turn".into()));
    };
    if turn + AFTER_TURN >= n {
        return Ok(Err(format!("first turn at {turn} of {n} keyframes")));
    }
    let mut facts = sketch.facts;
    facts.keyframes = n;
    facts.first_turn = turn;
    let mut text = sketch.text;
    // Knocks: each at a random keyframe after the first turn (or the last
    // knock) such that a turn follows it with room to re-align.
    let wanted = rng.random_range(0..=2usize);
    let mut after = turn;
    for _ in 0..wanted {
        let lo = after + KNOCK_GAP;
        let candidates: Vec<usize> = (lo..n)
            .filter(|&b| first_turn(&headings, b).is_some_and(|t| t + AFTER_TURN < n))
            .collect();
        if candidates.is_empty() {
            break;
        }
        let b = candidates[rng.random_range(0..candidates.len())];
        let knock = draw_knock(rng, b + 1, facts.tilt_deg + sum_tilt(&facts.knocks));
        write_knock(&mut text, &knock);
        facts.knocks.push(knock);
        after = b;
    }
    let scenario = parse(seed, &text)?;
    Ok(Ok((scenario, facts)))
}

fn sum_tilt(k: &[KnockFacts]) -> f64 {
    k.iter().map(|k| k.tilt_deg).sum()
}

fn parse(seed: u64, text: &str) -> Result<Scenario, GenerateError> {
    Scenario::from_toml_str(&format!("sweep-draw-{seed}"), text)
        .map_err(|source| GenerateError::Scenario { seed, source })
}

/// The keyframes' LiDAR headings (world frame), unwrapped.
pub fn headings(sim: &Simulator) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(sim.keyframes().len());
    for k in sim.keyframes() {
        let t = k.pose.theta;
        let t = match out.last() {
            Some(&p) => p + layoutd_fusion::geometry::wrap_angle(t - p),
            None => t,
        };
        out.push(t);
    }
    out
}

/// Every keyframe's LiDAR centre inside the floor region and at least
/// [`CLEARANCE_M`] from every wall and piece of furniture.
fn check_world(sim: &Simulator) -> Result<(), String> {
    let w = sim.world();
    for k in sim.keyframes() {
        let p = nalgebra::Point2::new(k.pose.x, k.pose.y);
        if !inside(&w.region, &p) {
            return Err(format!("keyframe {} at {p} is outside the floor", k.number));
        }
        for (s, _) in &w.lidar_segments {
            let d = segment_distance(&p, &s.a, &s.b);
            if d < CLEARANCE_M {
                return Err(format!(
                    "keyframe {} at {p} is {d:.2} m from a wall or box",
                    k.number
                ));
            }
        }
    }
    Ok(())
}

fn inside(poly: &[nalgebra::Point2<f64>], p: &nalgebra::Point2<f64>) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            c = !c;
        }
    }
    c
}

fn segment_distance(
    p: &nalgebra::Point2<f64>,
    a: &nalgebra::Point2<f64>,
    b: &nalgebra::Point2<f64>,
) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// A knock just before keyframe `at` (1-based) of a camera tilted
/// `tilt_deg` now: up to 15 deg of tilt (its sign chosen so the camera stays
/// between level-ish and 45 deg down), 15 deg of yaw, 3 deg of roll and a
/// displacement of up to 5 cm in a random direction.
fn draw_knock(rng: &mut ChaCha8Rng, at: usize, tilt_deg: f64) -> KnockFacts {
    let mut tilt = uniform(rng, -15.0, 15.0);
    if !(-5.0..=45.0).contains(&(tilt_deg + tilt)) {
        tilt = -tilt;
    }
    let yaw = uniform(rng, -15.0, 15.0);
    let roll = uniform(rng, -3.0, 3.0);
    let r = 0.05 * rng.random::<f64>().cbrt();
    let (az, z) = (uniform(rng, 0.0, TAU), uniform(rng, -1.0, 1.0));
    let s = (1.0 - z * z).sqrt();
    KnockFacts {
        at_keyframe: at,
        tilt_deg: round4(tilt),
        yaw_deg: round4(yaw),
        roll_deg: round4(roll),
        offset_m: [round4(r * s * az.cos()), round4(r * s * az.sin())],
        height_m: round4(r * z),
    }
}

fn write_knock(text: &mut String, k: &KnockFacts) {
    let _ = write!(
        text,
        "\n[[bumps]]\nat_keyframe = {}\ntilt_deg = {}\nyaw_deg = {}\nroll_deg = {}\noffset_m = [{}, {}]\nheight_m = {}\n",
        k.at_keyframe,
        f(k.tilt_deg),
        f(k.yaw_deg),
        f(k.roll_deg),
        f(k.offset_m[0]),
        f(k.offset_m[1]),
        f(k.height_m)
    );
}

/// Rounded to 0.1 mm / 0.0001 deg: the file holds exactly what ran.
fn round4(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

/// A TOML float.
fn f(v: f64) -> String {
    format!("{:.4}", round4(v) + 0.0)
}

fn material(kind: &str, brightness: f64, contrast: f64, scale: f64, variation: f64) -> String {
    format!(
        "{{ kind = \"{kind}\", brightness = {}, contrast = {}, scale_m = {}, variation = {} }}",
        f(brightness),
        f(contrast),
        f(scale),
        f(variation)
    )
}

/// A textured wall material: (kind, TOML).
fn textured_wall(rng: &mut ChaCha8Rng) -> (&'static str, String) {
    if rng.random_bool(0.5) {
        let m = material(
            "bricks",
            uniform(rng, 0.5, 0.8),
            uniform(rng, 0.2, 0.4),
            uniform(rng, 0.2, 0.35),
            uniform(rng, 0.05, 0.15),
        );
        ("bricks", m)
    } else {
        let m = material(
            "concrete",
            uniform(rng, 0.5, 0.75),
            uniform(rng, 0.2, 0.4),
            uniform(rng, 0.2, 0.5),
            uniform(rng, 0.05, 0.2),
        );
        ("concrete", m)
    }
}

/// Plain paint: the low-texture case.
fn plain_wall(rng: &mut ChaCha8Rng) -> String {
    material(
        "paint",
        uniform(rng, 0.6, 0.9),
        uniform(rng, 0.0, 0.04),
        0.5,
        uniform(rng, 0.02, 0.08),
    )
}

/// Draws the rooms, the path, the furniture, the materials and the sensors.
fn sketch(seed: u64, rng: &mut ChaCha8Rng, opts: &GenerateOptions) -> Result<Sketch, String> {
    // Rooms in a chain along x; consecutive ones overlap in y by enough for
    // a doorway with the path's margin on both sides.
    let n_rooms = rng.random_range(1..=3usize);
    let mut rooms: Vec<Room> = Vec::with_capacity(n_rooms);
    let mut x = 0.0;
    let corridor_at = if n_rooms > 1 && rng.random_bool(0.5) {
        Some(rng.random_range(0..n_rooms))
    } else if n_rooms == 1 && rng.random_bool(0.15) {
        Some(0)
    } else {
        None
    };
    for i in 0..n_rooms {
        let corridor = corridor_at == Some(i);
        let (len, wid) = if corridor {
            (uniform(rng, 4.0, 8.0), uniform(rng, 1.6, 2.2))
        } else {
            (uniform(rng, 3.5, 7.0), uniform(rng, 3.0, 6.0))
        };
        let y0 = match rooms.last() {
            // Overlap of at least 1.6 m with the previous room.
            Some(p) => uniform(rng, p.y0 - wid + 1.6, (p.y1 - 1.6).max(p.y0 - wid + 1.6)),
            None => 0.0,
        };
        let y0 = (y0 * 100.0).round() / 100.0;
        let (len, wid) = ((len * 100.0).round() / 100.0, (wid * 100.0).round() / 100.0);
        rooms.push(Room {
            x0: x,
            x1: x + len,
            y0,
            y1: y0 + wid,
            corridor,
        });
        x += len;
    }

    // The outer wall, counter-clockwise: bottom edges left to right, top
    // edges right to left.
    let mut outer: Vec<[f64; 2]> = Vec::new();
    for r in &rooms {
        outer.push([r.x0, r.y0]);
        outer.push([r.x1, r.y0]);
    }
    for r in rooms.iter().rev() {
        outer.push([r.x1, r.y1]);
        outer.push([r.x0, r.y1]);
    }
    let outer = simplify(&outer);

    // Doorways between rooms: centre height y_d, width 1.0-1.3 m.
    let mut doors: Vec<(f64, f64)> = Vec::new(); // (y_d, width)
    let mut partitions = String::new();
    for w in rooms.windows(2) {
        let (lo, hi) = (w[0].y0.max(w[1].y0), w[0].y1.min(w[1].y1));
        let width = uniform(rng, 1.0, 1.3);
        let yd = uniform(
            rng,
            lo + MARGIN_M.max(0.2 + width / 2.0),
            hi - MARGIN_M.max(0.2 + width / 2.0),
        );
        let (width, yd) = (
            (width * 100.0).round() / 100.0,
            (yd * 100.0).round() / 100.0,
        );
        let xb = w[0].x1;
        let from = yd - width / 2.0 - lo;
        doors.push((yd, width));
        let _ = write!(
            partitions,
            "\n[[world.walls]]\npoints = [[{}, {}], [{}, {}]]\nopenings = [{{ segment = 0, from_m = {}, to_m = {} }}]\n",
            f(xb),
            f(lo),
            f(xb),
            f(hi),
            f(from),
            f(from + width)
        );
    }

    // The path: random points in each room, through the doorways.
    let mut wp: Vec<[f64; 2]> = Vec::new();
    for (i, r) in rooms.iter().enumerate() {
        let visits = if n_rooms == 1 {
            rng.random_range(4..=6usize)
        } else {
            rng.random_range(1..=3usize)
        };
        if i == 0 {
            // Start in the left part of the first room.
            let mid = 0.5 * (r.x0 + r.x1);
            wp.push([
                uniform(rng, r.x0 + MARGIN_M, mid.max(r.x0 + MARGIN_M)),
                uniform(rng, r.y0 + MARGIN_M, r.y1 - MARGIN_M),
            ]);
        } else {
            let (yd, _) = doors[i - 1];
            wp.push([r.x0 + MARGIN_M, yd]);
        }
        let exit = if i + 1 < n_rooms {
            Some([r.x1 - MARGIN_M, doors[i].0])
        } else {
            None
        };
        for v in 0..visits {
            // The first candidate that keeps the path's turns gentle (see
            // `check_path`), towards the room's exit for the last visit.
            let next = if v + 1 == visits { exit } else { None };
            let mut chosen = None;
            for _ in 0..60 {
                let c = r.inner_point(MARGIN_M, rng);
                let mut t = wp.clone();
                t.push(c);
                t.extend(next);
                if check_path(&t).is_ok() {
                    chosen = Some(c);
                    break;
                }
            }
            match chosen {
                Some(c) => wp.push(c),
                None => break,
            }
        }
        wp.extend(exit);
    }
    let wp: Vec<[f64; 2]> = wp
        .iter()
        .map(|p| {
            [
                (p[0] * 100.0).round() / 100.0,
                (p[1] * 100.0).round() / 100.0,
            ]
        })
        .collect();
    check_path(&wp)?;

    // Furniture off the path.
    let mut clutter = String::new();
    let mut n_clutter = 0;
    for r in &rooms {
        let k = if r.corridor {
            0
        } else {
            rng.random_range(0..=3usize)
        };
        for _ in 0..k {
            let size = [
                uniform(rng, 0.3, 1.2),
                uniform(rng, 0.3, 1.0),
                uniform(rng, 0.2, 1.2),
            ];
            let half = 0.5 * (size[0].hypot(size[1]));
            let c = r.inner_point(0.1 + half, rng);
            // Clear of the path's lines and (more) of its corners, whose
            // fillets cut inside.
            let clear_line = path_distance(&wp, c) > half + 0.6;
            let clear_corner = wp
                .iter()
                .all(|p| (p[0] - c[0]).hypot(p[1] - c[1]) > half + 1.2);
            if !(clear_line && clear_corner) {
                continue;
            }
            let mat = if rng.random_bool(0.5) {
                material("concrete", uniform(rng, 0.3, 0.6), 0.3, 0.3, 0.1)
            } else {
                material("bricks", uniform(rng, 0.3, 0.6), 0.3, 0.2, 0.1)
            };
            let _ = write!(
                clutter,
                "\n[[world.clutter]]\ncenter = [{}, {}]\nsize = [{}, {}, {}]\nyaw_deg = {}\nmaterial = {mat}\n",
                f(c[0]),
                f(c[1]),
                f(size[0]),
                f(size[1]),
                f(size[2]),
                f(uniform(rng, 0.0, 90.0))
            );
            n_clutter += 1;
        }
    }

    // Materials.
    let plain = rng.random_bool(0.35);
    let (wall_kind, wall) = if plain {
        ("paint", plain_wall(rng))
    } else {
        textured_wall(rng)
    };
    let (floor_kind, floor) = match rng.random_range(0..3) {
        0 => (
            "tiles",
            material(
                "tiles",
                uniform(rng, 0.4, 0.65),
                uniform(rng, 0.2, 0.4),
                uniform(rng, 0.3, 0.6),
                uniform(rng, 0.05, 0.2),
            ),
        ),
        1 => (
            "carpet",
            material(
                "carpet",
                uniform(rng, 0.3, 0.55),
                uniform(rng, 0.3, 0.5),
                uniform(rng, 0.015, 0.04),
                uniform(rng, 0.1, 0.2),
            ),
        ),
        _ => (
            "concrete",
            material(
                "concrete",
                uniform(rng, 0.45, 0.65),
                uniform(rng, 0.12, 0.3),
                uniform(rng, 0.2, 0.4),
                uniform(rng, 0.05, 0.15),
            ),
        ),
    };

    // Sensors and mount.
    let mirrored = rng.random_bool(0.5);
    let lidar_h = round2(uniform(rng, 0.2, 0.4));
    let tilt = round4(uniform(rng, 0.0, 35.0));
    let yaw = round4(uniform(rng, -45.0, 45.0));
    let roll = round4(uniform(rng, -5.0, 5.0));
    let cam_h = round4(uniform(rng, 0.3, 1.5));
    let r = 0.4 * rng.random::<f64>().sqrt();
    let az = uniform(rng, -PI, PI);
    let offset = [round4(r * az.cos()), round4(r * az.sin())];
    let wall_height = round2(uniform(rng, 2.4, 3.0));
    let s = opts.image_width as f64 / 1920.0;
    let k = layoutd_fusion::camera::Intrinsics::paper_dataset();
    let height = (1080.0 * s).round() as u32;
    let outer_opening = if rng.random_bool(0.4) {
        // A doorway in a long outer wall, leading nowhere the robot goes.
        let segs: Vec<usize> = (0..outer.len())
            .filter(|&j| {
                let (a, b) = (outer[j], outer[(j + 1) % outer.len()]);
                (b[0] - a[0]).hypot(b[1] - a[1]) >= 2.5
            })
            .collect();
        segs.get(rng.random_range(0..segs.len().max(1))).map(|&j| {
            let (a, b) = (outer[j], outer[(j + 1) % outer.len()]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let from = round2(uniform(rng, 0.5, len - 1.5));
            format!(
                "openings = [{{ segment = {j}, from_m = {}, to_m = {} }}]\n",
                f(from),
                f(from + 0.9)
            )
        })
    } else {
        None
    };

    let mut text = String::new();
    let _ = writeln!(
        text,
        "# Sweep draw (seed {seed}): {n_rooms} room(s){}, {} walls, {floor_kind} floor, {n_clutter} box(es).\n\
         # Replay: layoutctl sim --scenario THIS_FILE --out DIR, then layoutctl run on DIR.",
        if corridor_at.is_some() { " with a corridor" } else { "" },
        if plain { "plain painted" } else { wall_kind }
    );
    let _ = writeln!(text, "name = \"sweep-{seed}\"");
    let _ = writeln!(
        text,
        "description = \"random world and mount of the alignment sweep\""
    );
    let _ = writeln!(text, "seed = {}", seed & i64::MAX as u64);
    let _ = writeln!(text, "\n[world]\nwall_height_m = {}", f(wall_height));
    let _ = writeln!(text, "floor = {floor}\nwall_material = {wall}");
    let pts: Vec<String> = outer
        .iter()
        .map(|p| format!("[{}, {}]", f(p[0]), f(p[1])))
        .collect();
    let _ = write!(
        text,
        "\n[[world.walls]]\npoints = [{}]\nclosed = true\n{}",
        pts.join(", "),
        outer_opening.unwrap_or_default()
    );
    text.push_str(&partitions);
    text.push_str(&clutter);
    let wps: Vec<String> = wp
        .iter()
        .map(|p| format!("[{}, {}]", f(p[0]), f(p[1])))
        .collect();
    let _ = writeln!(
        text,
        "\n[trajectory]\nwaypoints = [{}]\nturn_radius_m = {}\nkeyframe_spacing_m = [0.10, 0.20]\nmax_keyframes = {}",
        wps.join(", "),
        f(TURN_RADIUS_M),
        opts.max_keyframes
    );
    let _ = writeln!(
        text,
        "\n[lidar]\nheight_m = {}\nmirrored = {mirrored}",
        f(lidar_h)
    );
    let _ = writeln!(
        text,
        "\n[camera]\nintrinsics = {{ fx = {}, fy = {}, cx = {}, cy = {}, skew = {}, width = {}, height = {height} }}\n\
         height_m = {}\noffset_m = [{}, {}]\ntilt_deg = {}\nyaw_deg = {}\nroll_deg = {}\nsupersample = {}",
        f(k.fx * s),
        f(k.fy * s),
        f((k.cx + 0.5) * s - 0.5),
        f((k.cy + 0.5) * s - 0.5),
        f(k.skew * s),
        opts.image_width,
        f(cam_h),
        f(offset[0]),
        f(offset[1]),
        f(tilt),
        f(yaw),
        f(roll),
        opts.supersample
    );
    Ok(Sketch {
        text,
        facts: DrawFacts {
            rooms: n_rooms,
            corridor: corridor_at.is_some(),
            plain_walls: plain,
            wall_kind,
            floor_kind,
            clutter: n_clutter,
            mirrored,
            tilt_deg: tilt,
            yaw_deg: yaw,
            roll_deg: roll,
            height_m: cam_h,
            offset_m: offset,
            lidar_height_m: lidar_h,
            keyframes: 0,
            first_turn: 0,
            knocks: Vec::new(),
        },
    })
}

fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

/// Drops repeated and collinear vertices of a closed polygon.
fn simplify(p: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut q: Vec<[f64; 2]> = Vec::new();
    for &v in p {
        if q.last()
            .is_none_or(|l| (l[0] - v[0]).abs() > 1e-6 || (l[1] - v[1]).abs() > 1e-6)
        {
            q.push(v);
        }
    }
    while q.len() > 1
        && (q[0][0] - q[q.len() - 1][0]).abs() < 1e-6
        && (q[0][1] - q[q.len() - 1][1]).abs() < 1e-6
    {
        q.pop();
    }
    let n = q.len();
    (0..n)
        .filter(|&i| {
            let (a, b, c) = (q[(i + n - 1) % n], q[i], q[(i + 1) % n]);
            let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
            cross.abs() > 1e-9
        })
        .map(|i| q[i])
        .collect()
}

/// The path's turns stay gentle enough for its fillets: at most 135 deg at
/// a waypoint, and the fillet's tangent length fits in half of each leg.
fn check_path(wp: &[[f64; 2]]) -> Result<(), String> {
    for w in wp.windows(2) {
        if (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) < 0.3 {
            return Err("path legs shorter than 0.3 m".into());
        }
    }
    for (i, w) in wp.windows(3).enumerate() {
        let d1 = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
        let d2 = [w[2][0] - w[1][0], w[2][1] - w[1][1]];
        let (l1, l2) = (d1[0].hypot(d1[1]), d2[0].hypot(d2[1]));
        let turn = (d1[0] * d2[1] - d1[1] * d2[0])
            .atan2(d1[0] * d2[0] + d1[1] * d2[1])
            .abs();
        if turn > 135f64.to_radians() {
            return Err(format!(
                "turn of {:.0} deg at waypoint {}",
                turn.to_degrees(),
                i + 1
            ));
        }
        let tangent = TURN_RADIUS_M * (turn / 2.0).tan();
        if tangent > 0.5 * l1.min(l2) {
            return Err(format!(
                "legs too short for the fillet at waypoint {}",
                i + 1
            ));
        }
    }
    Ok(())
}

/// Distance from `c` to the path's polyline.
fn path_distance(wp: &[[f64; 2]], c: [f64; 2]) -> f64 {
    let p = nalgebra::Point2::new(c[0], c[1]);
    wp.windows(2)
        .map(|w| {
            segment_distance(
                &p,
                &nalgebra::Point2::new(w[0][0], w[0][1]),
                &nalgebra::Point2::new(w[1][0], w[1][1]),
            )
        })
        .fold(f64::INFINITY, f64::min)
}
