//! Point-to-line ICP (docs/design.md §5.1; the paper tracks the LiDAR by ICP, its
//! reference [Rusinkiewicz & Levoy 2001]).
//!
//! [`align`] finds the rigid motion `T` that maps the `source` cloud onto the
//! `target` cloud: `x_target = T x_source`. With `source` the scan of keyframe
//! `i` and `target` the scan of keyframe `j`, `T` is exactly the LiDAR motion
//! `(R^l, t^l)` of docs/design.md §4.5 (`x_j = R^l x_i + t^l`), i.e.
//! `pose_j^-1 * pose_i` for map poses (see [`crate::lidar::motion_between`]).
//! With `source` a scan and `target` a local map in map coordinates, `T` is
//! the scan's pose in the map.
//!
//! Each iteration pairs every transformed source point with its nearest target
//! point and minimises the distance to that point's local line, the line
//! fitted to its neighbourhood: `r = n . (R p + t - c)` with `n` the normal
//! and `c` the centroid of the neighbourhood, by one Gauss-Newton step. (The
//! line through the nearest point `q` itself would do on clean data, but
//! with a noisy target, a local map of several scans centimetres thick, the
//! nearest `q` lies on the source point's side of the band: the residuals
//! shrink, the steps with them, and the estimate stops short of a turn:
//! a turn bias, docs/results.md §4.1.) Robustness to clutter and
//! outliers comes from four layers: a correspondence gate shrinking
//! coarse-to-fine, rejection of targets that are not on a line (normal
//! flatness), trimming of the worst residuals, and an M-estimator kernel
//! (Huber or Cauchy) in iteratively reweighted least squares.
//!
//! The information matrix is the weighted point-to-line Gauss-Newton Hessian
//! divided by the residual variance, in the parameters `(x, y, theta)` of
//! `T` perturbed additively (`T' = (x + dx, y + dy, theta + dtheta)`), i.e.
//! translations in the target frame. Consecutive returns are not independent,
//! so treat it as a relative weight when fusing (docs/design.md §8) rather than a
//! calibrated covariance. A translation direction the geometry does not fix
//! (a corridor's axis) is found by eigen-analysis of the translation block
//! after marginalising rotation (Schur complement); along it the solution
//! keeps the initial guess instead of drifting on noise.

use super::grid::PointGrid;
use super::normals::{estimate_cell_normals, estimate_normals, symmetric_eigen2};
use crate::geometry::Se2;
use nalgebra::{Matrix2, Matrix3, Point2, Vector2, Vector3};
use thiserror::Error;

/// M-estimator used to reweight residuals (IRLS).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustKernel {
    /// Plain least squares.
    Squared,
    /// Huber: quadratic within `delta` (m), linear beyond.
    Huber {
        /// Transition residual (m).
        delta: f64,
    },
    /// Cauchy (Lorentzian): weight `1 / (1 + (r / scale)^2)`; strongly
    /// discounts clutter.
    Cauchy {
        /// Scale residual (m).
        scale: f64,
    },
}

impl RobustKernel {
    /// IRLS weight of a residual.
    pub fn weight(&self, r: f64) -> f64 {
        match *self {
            RobustKernel::Squared => 1.0,
            RobustKernel::Huber { delta } => {
                let a = r.abs();
                if a <= delta {
                    1.0
                } else {
                    delta / a
                }
            }
            RobustKernel::Cauchy { scale } => {
                let u = r / scale;
                1.0 / (1.0 + u * u)
            }
        }
    }
}

/// Parameters of [`align`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcpParams {
    /// Iteration budget over all coarse-to-fine stages.
    pub max_iterations: usize,
    /// Iterations after which a coarse stage hands over to the next one.
    pub max_stage_iterations: usize,
    /// Coarse stages use every `coarse_stride`-th source point (the final
    /// stage uses all): a 1600-point scan does not need 1600 points to get
    /// into the basin.
    pub coarse_stride: usize,
    /// Correspondence gate of the first stage (m): bounds the initial error
    /// that can be recovered.
    pub max_correspondence_distance: f64,
    /// Correspondence gate of the final stage (m), reached by shrinking the
    /// gate by `gate_shrink` at each stage. Keep it at most `grid_cell` for
    /// the fast nearest-neighbour path.
    pub min_correspondence_distance: f64,
    /// Factor by which the gate shrinks from one stage to the next, in (0, 1).
    pub gate_shrink: f64,
    /// Residual weighting.
    pub kernel: RobustKernel,
    /// Fraction of correspondences kept (the smallest residuals), in (0, 1].
    pub trim_fraction: f64,
    /// Target normals per point from the neighbours within `normal_radius`
    /// (slower) instead of per grid cell from the 3 x 3 block of cells.
    pub per_point_normals: bool,
    /// Residuals against the target's fitted local line (through the
    /// neighbourhood's centroid) rather than through the nearest target
    /// point. With noisy targets the nearest point of a thick band of returns
    /// is biased towards the source point across the band, which shrinks the
    /// residuals and the Gauss-Newton steps: the estimate creeps and stops
    /// short of the optimum, towards the initial guess.
    pub line_residual: bool,
    /// Radius of the neighbourhood for per-point target normals (m).
    pub normal_radius: f64,
    /// Minimum neighbours (including the point) for a target normal.
    pub min_normal_neighbours: usize,
    /// Targets whose neighbourhood flatness (eigenvalue ratio) exceeds this
    /// are not on a line and are never matched.
    pub max_flatness: f64,
    /// Grid cell side of the target index (m).
    pub grid_cell: f64,
    /// Minimum source and target points.
    pub min_points: usize,
    /// Minimum correspondences in every iteration.
    pub min_correspondences: usize,
    /// Convergence: translation step (m) below which the final stage stops.
    pub translation_tolerance: f64,
    /// Convergence: rotation step (rad) below which the final stage stops.
    pub rotation_tolerance: f64,
    /// A coarse stage ends when its step is below this many times the
    /// tolerances.
    pub stage_tolerance_factor: f64,
    /// A translation direction is unconstrained when its information (after
    /// marginalising rotation) is below this fraction of the total weight,
    /// i.e. when the weighted mean squared normal component along it is below
    /// this (a room gives about 0.3-0.5; a corridor about 0).
    pub degeneracy_ratio: f64,
    /// Strength of the prior that keeps a degenerate direction at the initial
    /// guess, as a fraction of the total weight (see `degeneracy_ratio`).
    pub degeneracy_prior: f64,
    /// Residual standard deviation floor (m) used for the information matrix,
    /// so a perfect synthetic fit does not claim infinite information.
    pub sigma_floor: f64,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            max_iterations: 40,
            max_stage_iterations: 8,
            coarse_stride: 4,
            max_correspondence_distance: 0.5,
            min_correspondence_distance: 0.1,
            gate_shrink: 0.4,
            kernel: RobustKernel::Cauchy { scale: 0.03 },
            trim_fraction: 0.95,
            per_point_normals: false,
            line_residual: true,
            normal_radius: 0.15,
            min_normal_neighbours: 4,
            max_flatness: 0.1,
            grid_cell: 0.1,
            min_points: 20,
            min_correspondences: 15,
            translation_tolerance: 1e-4,
            rotation_tolerance: 1e-4,
            stage_tolerance_factor: 10.0,
            degeneracy_ratio: 0.02,
            degeneracy_prior: 1e-3,
            sigma_floor: 0.002,
        }
    }
}

/// Why an alignment failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IcpError {
    /// The source cloud is too small to constrain a motion.
    #[error("too few source points: {found} (need {required})")]
    TooFewSourcePoints {
        /// Points given.
        found: usize,
        /// Points required.
        required: usize,
    },
    /// The target cloud is too small (or has too few points on lines).
    #[error("too few target points on lines: {found} (need {required})")]
    TooFewTargetPoints {
        /// Usable points.
        found: usize,
        /// Points required.
        required: usize,
    },
    /// Too few source points found a target within the gate.
    #[error("too few correspondences at iteration {iteration}: {found} (need {required}); initial guess too far off?")]
    TooFewCorrespondences {
        /// Correspondences found.
        found: usize,
        /// Correspondences required.
        required: usize,
        /// 1-based iteration.
        iteration: usize,
    },
    /// The Gauss-Newton system was singular (e.g. all targets on one point).
    #[error("singular normal equations at iteration {iteration}")]
    Singular {
        /// 1-based iteration.
        iteration: usize,
    },
    /// The iteration budget ran out before the step became small; the last
    /// estimate is attached for callers that want it anyway.
    #[error("no convergence after {} iterations (rmse {:.4} m)", .result.iterations, .result.rmse)]
    NotConverged {
        /// The last estimate.
        result: Box<IcpResult>,
    },
}

/// A converged alignment.
#[derive(Debug, Clone, PartialEq)]
pub struct IcpResult {
    /// `T` with `x_target = T x_source`; for source = keyframe `i` and target
    /// = keyframe `j` this is `(R^l, t^l)`.
    pub motion: Se2,
    /// 3x3 information of `(x, y, theta)` of `motion` (additive perturbation,
    /// translation in the target frame): Hessian / residual variance.
    pub information: Matrix3<f64>,
    /// Unit translation direction (target frame) the scene does not
    /// constrain, if any; along it `motion` keeps the initial guess.
    pub degenerate: Option<Vector2<f64>>,
    /// Information of the least constrained translation direction over the
    /// total weight (see [`weakest_translation`]); `degenerate` is set when it
    /// is below [`IcpParams::degeneracy_ratio`].
    pub constraint: f64,
    /// Root mean square point-to-line residual of the kept correspondences (m).
    pub rmse: f64,
    /// Robust residual standard deviation used for `information` (m).
    pub sigma: f64,
    /// Correspondences kept in the final iteration.
    pub inliers: usize,
    /// `inliers` over the number of source points.
    pub inlier_fraction: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// A target cloud prepared for repeated alignment: spatial index and normals.
/// Build it once per keyframe (or local map) and align many sources to it.
#[derive(Debug, Clone)]
pub struct IcpTarget {
    grid: PointGrid,
    /// Unit normal per grid point; zero for points not on a line.
    normals: Vec<Vector2<f64>>,
    /// Per grid point `k`, the offset `o_k` of its local line
    /// `normal_k . x = o_k`: the residual of a source point `x` paired with
    /// `k` is `normal_k . x - o_k`.
    offsets: Vec<f64>,
    usable: usize,
}

impl IcpTarget {
    /// Indexes `points` and estimates their normals.
    pub fn new(points: &[Point2<f64>], params: &IcpParams) -> Result<Self, IcpError> {
        let grid = PointGrid::new(points, params.grid_cell);
        let lines = if params.per_point_normals {
            estimate_normals(&grid, params.normal_radius, params.min_normal_neighbours)
        } else {
            estimate_cell_normals(&grid, params.min_normal_neighbours)
        };
        let pts = grid.points();
        let (normals, offsets): (Vec<Vector2<f64>>, Vec<f64>) = lines
            .iter()
            .zip(pts)
            .map(|(l, q)| match l {
                Some(l) if l.flatness <= params.max_flatness => {
                    let through = if params.line_residual { l.centroid } else { *q };
                    (l.normal, l.normal.dot(&through.coords))
                }
                _ => (Vector2::zeros(), 0.0),
            })
            .unzip();
        let usable = normals.iter().filter(|n| n.x != 0.0 || n.y != 0.0).count();
        if usable < params.min_points {
            return Err(IcpError::TooFewTargetPoints {
                found: usable,
                required: params.min_points,
            });
        }
        Ok(Self {
            grid,
            normals,
            offsets,
            usable,
        })
    }

    /// Target points (grid order).
    pub fn points(&self) -> &[Point2<f64>] {
        self.grid.points()
    }

    /// Unit normals in the order of [`IcpTarget::points`] (zero where the
    /// point is not on a line).
    pub fn normals(&self) -> &[Vector2<f64>] {
        &self.normals
    }

    /// Number of points that lie on a line (usable as targets).
    pub fn usable_points(&self) -> usize {
        self.usable
    }

    /// The spatial index.
    pub fn grid(&self) -> &PointGrid {
        &self.grid
    }
}

#[derive(Clone, Copy)]
struct Corr {
    r: f64,
    j: [f64; 3],
    src: u32,
    tgt: u32,
}

/// Aligns `source` onto `target` starting from `initial` (e.g. a motion
/// prior): returns `T` with `x_target = T x_source`. Builds the target index;
/// use [`align_to`] to reuse one.
pub fn align(
    source: &[Point2<f64>],
    target: &[Point2<f64>],
    initial: &Se2,
    params: &IcpParams,
) -> Result<IcpResult, IcpError> {
    if source.len() < params.min_points {
        return Err(IcpError::TooFewSourcePoints {
            found: source.len(),
            required: params.min_points,
        });
    }
    let t = IcpTarget::new(target, params)?;
    align_to(source, &t, initial, params)
}

/// The unconstrained translation direction of a point-to-line Hessian, if any
/// (see [`IcpParams::degeneracy_ratio`]): eigen-analysis of the translation
/// block with rotation marginalised out.
pub fn degenerate_direction(h: &Matrix3<f64>, weight_sum: f64, ratio: f64) -> Option<Vector2<f64>> {
    let (constraint, dir) = weakest_translation(h, weight_sum);
    (constraint < ratio).then_some(dir)
}

/// The least constrained translation direction of a point-to-line Hessian and
/// its information relative to the total weight (rotation marginalised out):
/// about 0.3-0.5 in a room, about 0 along a corridor.
pub fn weakest_translation(h: &Matrix3<f64>, weight_sum: f64) -> (f64, Vector2<f64>) {
    let htt = Matrix2::new(h[(0, 0)], h[(0, 1)], h[(1, 0)], h[(1, 1)]);
    let htq = Vector2::new(h[(0, 2)], h[(1, 2)]);
    let hqq = h[(2, 2)];
    let s = if hqq > 1e-12 * weight_sum.max(1e-12) {
        htt - htq * htq.transpose() / hqq
    } else {
        htt
    };
    let (l0, _, v0) = symmetric_eigen2(s[(0, 0)], 0.5 * (s[(0, 1)] + s[(1, 0)]), s[(1, 1)]);
    (l0.max(0.0) / weight_sum.max(1e-300), v0)
}

/// Aligns `source` onto a prepared `target` starting from `initial`.
pub fn align_to(
    source: &[Point2<f64>],
    target: &IcpTarget,
    initial: &Se2,
    params: &IcpParams,
) -> Result<IcpResult, IcpError> {
    if source.len() < params.min_points {
        return Err(IcpError::TooFewSourcePoints {
            found: source.len(),
            required: params.min_points,
        });
    }
    let min_corr = params.min_correspondences.max(3);
    let final_gate = params.min_correspondence_distance;
    let mut gate = params.max_correspondence_distance.max(final_gate);
    let mut pose = *initial;
    let mut corrs: Vec<Corr> = Vec::with_capacity(source.len());
    // Correspondences in use: `corrs[..kept]` (the trimmed ones follow).
    let mut kept = 0;
    // Whether `corrs` is a full-resolution association with the final gate.
    let mut associated_full = false;
    let mut iteration = 0;
    // Iterations spent in the final stage; past `FREEZE_AFTER` the pairs are
    // frozen so that nearest-neighbour switching (a target point flipping
    // between two neighbours) cannot keep the estimate oscillating: with
    // fixed pairs the point-to-line problem converges.
    const FREEZE_AFTER: usize = 4;
    let mut final_iterations = 0;
    let mut stage_iterations = 0;
    let coarse_stride = params
        .coarse_stride
        .clamp(1, (source.len() / (4 * min_corr).max(1)).max(1));
    loop {
        if iteration >= params.max_iterations {
            return match evaluate(
                source, target, &pose, final_gate, params, iteration, &mut corrs,
            ) {
                Some(result) => Err(IcpError::NotConverged {
                    result: Box::new(result),
                }),
                None => Err(IcpError::TooFewCorrespondences {
                    found: corrs.len(),
                    required: min_corr,
                    iteration,
                }),
            };
        }
        iteration += 1;
        let final_stage = gate <= final_gate * (1.0 + 1e-9);
        if final_stage {
            final_iterations += 1;
        }
        stage_iterations += 1;
        if final_stage && final_iterations > FREEZE_AFTER {
            relinearise(source, target, &pose, &mut corrs[..kept]);
        } else {
            // Coarse stages only need the gist of the scan: a strided subset.
            let stride = if final_stage { 1 } else { coarse_stride };
            associate(source, target, &pose, gate, stride, &mut corrs);
            if corrs.len() < min_corr {
                return Err(IcpError::TooFewCorrespondences {
                    found: corrs.len(),
                    required: min_corr,
                    iteration,
                });
            }
            kept = trim(&mut corrs, params.trim_fraction, min_corr);
            associated_full = final_stage;
        }
        let sys = accumulate(&corrs[..kept], &params.kernel);
        let prior =
            degenerate_direction(&sys.h, sys.weight_sum, params.degeneracy_ratio).map(|d| {
                let offset = d.x * (pose.x - initial.x) + d.y * (pose.y - initial.y);
                (d, params.degeneracy_prior * sys.weight_sum, offset)
            });
        let step = solve(&sys.h, &sys.g, prior).ok_or(IcpError::Singular { iteration })?;
        pose = Se2::new(pose.x + step.x, pose.y + step.y, pose.theta + step.z);
        let dt = (step.x * step.x + step.y * step.y).sqrt();
        let dr = step.z.abs();
        let factor = if final_stage {
            1.0
        } else {
            params.stage_tolerance_factor
        };
        if dt < params.translation_tolerance * factor && dr < params.rotation_tolerance * factor {
            if final_stage {
                // The pairs of the last association (all of them, trimmed or
                // not) at the converged pose, which moved by less than the
                // tolerances since: re-pairing would cost a nearest-neighbour
                // search per point for the same pairs.
                let result = if associated_full {
                    relinearise(source, target, &pose, &mut corrs);
                    statistics(source, &pose, params, iteration, &mut corrs)
                } else {
                    evaluate(
                        source, target, &pose, final_gate, params, iteration, &mut corrs,
                    )
                };
                return result.ok_or(IcpError::TooFewCorrespondences {
                    found: corrs.len(),
                    required: min_corr,
                    iteration,
                });
            }
            gate = (gate * params.gate_shrink).max(final_gate);
            stage_iterations = 0;
        } else if !final_stage && stage_iterations >= params.max_stage_iterations {
            // Sliding along a weakly constrained direction converges slowly;
            // the finer stages finish the job.
            gate = (gate * params.gate_shrink).max(final_gate);
            stage_iterations = 0;
        }
    }
}

/// Pairs every transformed source point with its nearest target on a line
/// within `gate`.
fn associate(
    source: &[Point2<f64>],
    target: &IcpTarget,
    pose: &Se2,
    gate: f64,
    stride: usize,
    corrs: &mut Vec<Corr>,
) {
    let (s, c) = pose.theta.sin_cos();
    corrs.clear();
    for (i, p) in source.iter().enumerate().step_by(stride) {
        let rp = Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y);
        let q = Point2::new(rp.x + pose.x, rp.y + pose.y);
        if let Some((k, _)) = target.grid.nearest(q, gate) {
            let n = target.normals[k];
            if n.x == 0.0 && n.y == 0.0 {
                continue;
            }
            corrs.push(Corr {
                r: n.dot(&q.coords) - target.offsets[k],
                j: [n.x, n.y, n.y * rp.x - n.x * rp.y],
                src: i as u32,
                tgt: k as u32,
            });
        }
    }
}

/// Recomputes residuals and Jacobians of fixed pairs at `pose`.
fn relinearise(source: &[Point2<f64>], target: &IcpTarget, pose: &Se2, corrs: &mut [Corr]) {
    let (s, c) = pose.theta.sin_cos();
    for corr in corrs.iter_mut() {
        let p = source[corr.src as usize];
        let k = corr.tgt as usize;
        let n = target.normals[k];
        let rp = Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y);
        let q = Point2::new(rp.x + pose.x, rp.y + pose.y);
        corr.r = n.dot(&q.coords) - target.offsets[k];
        corr.j = [n.x, n.y, n.y * rp.x - n.x * rp.y];
    }
}

struct System {
    h: Matrix3<f64>,
    g: Vector3<f64>,
    weight_sum: f64,
    weighted_sq: f64,
}

fn accumulate(corrs: &[Corr], kernel: &RobustKernel) -> System {
    // Symmetric 3x3: accumulate the 6 distinct entries in scalars.
    let (mut h00, mut h01, mut h02, mut h11, mut h12, mut h22) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut g0, mut g1, mut g2) = (0.0, 0.0, 0.0);
    let mut ws = 0.0;
    let mut wr2 = 0.0;
    for c in corrs {
        let w = kernel.weight(c.r);
        let [a, b, d] = c.j;
        h00 += w * a * a;
        h01 += w * a * b;
        h02 += w * a * d;
        h11 += w * b * b;
        h12 += w * b * d;
        h22 += w * d * d;
        let wr = w * c.r;
        g0 += wr * a;
        g1 += wr * b;
        g2 += wr * d;
        ws += w;
        wr2 += wr * c.r;
    }
    System {
        h: Matrix3::new(h00, h01, h02, h01, h11, h12, h02, h12, h22),
        g: Vector3::new(g0, g1, g2),
        weight_sum: ws,
        weighted_sq: wr2,
    }
}

/// Moves the `fraction` of correspondences with the smallest |residual| to
/// the front and returns their number (the others stay behind them).
fn trim(corrs: &mut [Corr], fraction: f64, min_keep: usize) -> usize {
    if fraction >= 1.0 || corrs.len() <= min_keep {
        return corrs.len();
    }
    let keep = ((corrs.len() as f64 * fraction).ceil() as usize).clamp(min_keep, corrs.len());
    if keep < corrs.len() {
        corrs.select_nth_unstable_by(keep, |a, b| a.r.abs().total_cmp(&b.r.abs()));
    }
    keep
}

/// Gauss-Newton step `-H^-1 g`. Along a degenerate translation direction `d`
/// a weak prior ties the estimate to the initial guess (information `mu` on
/// `d . (t - t0)`, with `offset = d . (t - t0)` now): with no information at
/// all the guess is kept, while weak but real structure (a door frame in a
/// corridor) still moves the estimate.
fn solve(
    h: &Matrix3<f64>,
    g: &Vector3<f64>,
    degenerate: Option<(Vector2<f64>, f64, f64)>,
) -> Option<Vector3<f64>> {
    let (mut h, mut g) = (*h, *g);
    if let Some((d, mu, offset)) = degenerate {
        let d3 = Vector3::new(d.x, d.y, 0.0);
        h += d3 * d3.transpose() * mu;
        g += d3 * (mu * offset);
    }
    h.cholesky().map(|ch| -ch.solve(&g))
}

/// Final statistics at `pose` with the final gate.
fn evaluate(
    source: &[Point2<f64>],
    target: &IcpTarget,
    pose: &Se2,
    gate: f64,
    params: &IcpParams,
    iterations: usize,
    corrs: &mut Vec<Corr>,
) -> Option<IcpResult> {
    associate(source, target, pose, gate, 1, corrs);
    statistics(source, pose, params, iterations, corrs)
}

/// Trims `corrs` and computes the result's statistics from them.
fn statistics(
    source: &[Point2<f64>],
    pose: &Se2,
    params: &IcpParams,
    iterations: usize,
    corrs: &mut [Corr],
) -> Option<IcpResult> {
    let min_corr = params.min_correspondences.max(3);
    if corrs.len() < min_corr {
        return None;
    }
    let kept = trim(corrs, params.trim_fraction, min_corr);
    let corrs = &corrs[..kept];
    let sys = accumulate(corrs, &params.kernel);
    let n = corrs.len() as f64;
    let rmse = (corrs.iter().map(|c| c.r * c.r).sum::<f64>() / n).sqrt();
    let dof = (n - 3.0).max(1.0);
    let sigma2 = (sys.weighted_sq / sys.weight_sum.max(1e-12) * n / dof)
        .max(params.sigma_floor * params.sigma_floor);
    let (constraint, weakest) = weakest_translation(&sys.h, sys.weight_sum);
    let degenerate = (constraint < params.degeneracy_ratio).then_some(weakest);
    Some(IcpResult {
        constraint,
        motion: *pose,
        information: sys.h / sigma2,
        degenerate,
        rmse,
        sigma: sigma2.sqrt(),
        inliers: corrs.len(),
        inlier_fraction: corrs.len() as f64 / source.len() as f64,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the walls of an axis-aligned w x h box centred at the origin.
    fn box_points(w: f64, h: f64, step: f64) -> Vec<Point2<f64>> {
        let mut v = Vec::new();
        let nx = (w / step) as usize;
        let ny = (h / step) as usize;
        for i in 0..=nx {
            let x = -w / 2.0 + i as f64 * step;
            v.push(Point2::new(x, -h / 2.0));
            v.push(Point2::new(x, h / 2.0));
        }
        for i in 1..ny {
            let y = -h / 2.0 + i as f64 * step;
            v.push(Point2::new(-w / 2.0, y));
            v.push(Point2::new(w / 2.0, y));
        }
        v
    }

    #[test]
    fn recovers_a_known_motion() {
        let target = box_points(6.0, 4.0, 0.02);
        let truth = Se2::new(0.12, -0.07, 0.05);
        let source: Vec<Point2<f64>> = target.iter().map(|p| truth.inverse().apply(*p)).collect();
        let r =
            align(&source, &target, &Se2::identity(), &IcpParams::default()).expect("converges");
        assert!((r.motion.x - truth.x).abs() < 1e-4, "{:?}", r.motion);
        assert!((r.motion.y - truth.y).abs() < 1e-4, "{:?}", r.motion);
        assert!(
            (r.motion.theta - truth.theta).abs() < 1e-5,
            "{:?}",
            r.motion
        );
        assert!(r.degenerate.is_none());
        assert!(r.information.symmetric_eigenvalues().min() > 0.0);
    }

    /// A scan of the walls of an axis-aligned `w` x `h` box centred at the
    /// origin from `pose`: `n` rays, Gaussian range noise of
    /// `3 mm + 0.4 %` of the range (the simulator's RPLIDAR A3), in the
    /// sensor frame.
    fn noisy_box_scan(
        pose: &Se2,
        w: f64,
        h: f64,
        n: usize,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Vec<Point2<f64>> {
        use rand::Rng;
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let (s, c) = (pose.theta + a).sin_cos();
                // Distance to the box boundary along (c, s) from inside.
                let tx = if c > 0.0 {
                    (w / 2.0 - pose.x) / c
                } else {
                    (-w / 2.0 - pose.x) / c
                };
                let ty = if s > 0.0 {
                    (h / 2.0 - pose.y) / s
                } else {
                    (-h / 2.0 - pose.y) / s
                };
                let r = tx.min(ty);
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
                let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                let r = r + (0.003 + 0.004 * r) * g;
                Point2::new(r * a.cos(), r * a.sin())
            })
            .collect()
    }

    /// The turn bias (docs/design.md §5.1): against a local map of several noisy scans (a
    /// band of returns centimetres thick), residuals through the nearest map
    /// point shrank the steps and ICP stopped short of the turn.
    /// Residuals to the fitted local lines recover it.
    #[test]
    fn recovers_a_turn_against_a_noisy_local_map() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (w, h) = (7.0, 4.5);
        // The local map: four scans 10 cm apart at their true poses.
        let map: Vec<Point2<f64>> = (0..4)
            .flat_map(|k| {
                let pose = Se2::new(-0.4 + 0.1 * k as f64, 0.2, 0.03 * k as f64);
                noisy_box_scan(&pose, w, h, 1600, &mut rng)
                    .into_iter()
                    .map(move |p| pose.apply(p))
            })
            .collect();
        let last = Se2::new(-0.1, 0.2, 0.09);
        let truth = Se2::new(0.05, 0.28, 0.09 + 0.15);
        let scan = noisy_box_scan(&truth, w, h, 1600, &mut rng);
        let r = align(&scan, &map, &last, &IcpParams::default()).expect("converges");
        println!(
            "{:?} err {:.4} %",
            r.motion,
            100.0 * (r.motion.theta - 0.24) / 0.15
        );
        let turn = truth.theta - last.theta;
        let err = r.motion.theta - truth.theta;
        let dt = ((r.motion.x - truth.x).powi(2) + (r.motion.y - truth.y).powi(2)).sqrt();
        assert!(
            err.abs() < 0.003 * turn,
            "rotation error {:.4} % of the turn",
            100.0 * err / turn
        );
        assert!(dt < 0.002, "translation error {dt} m");
    }

    #[test]
    fn corridor_is_degenerate_along_its_axis() {
        let target: Vec<Point2<f64>> = (0..1000)
            .flat_map(|i| {
                let x = -10.0 + i as f64 * 0.02;
                [Point2::new(x, -1.0), Point2::new(x, 1.2)]
            })
            .collect();
        let initial = Se2::new(0.3, 0.05, 0.0);
        let r = align(&target, &target, &initial, &IcpParams::default()).expect("converges");
        let d = r.degenerate.expect("flagged");
        assert!(d.x.abs() > 0.99, "{d}");
        // Along the axis the initial guess is kept; across it is corrected.
        assert!((r.motion.x - 0.3).abs() < 1e-9 && r.motion.y.abs() < 1e-4);
    }

    #[test]
    fn errors_are_typed() {
        let few = vec![Point2::new(1.0, 0.0); 5];
        let many = box_points(6.0, 4.0, 0.05);
        let p = IcpParams::default();
        assert!(matches!(
            align(&few, &many, &Se2::identity(), &p),
            Err(IcpError::TooFewSourcePoints { .. })
        ));
        assert!(matches!(
            align(&many, &few, &Se2::identity(), &p),
            Err(IcpError::TooFewTargetPoints { .. })
        ));
        let far = Se2::new(20.0, 0.0, 0.0);
        assert!(matches!(
            align(&many, &many, &far, &p),
            Err(IcpError::TooFewCorrespondences { .. })
        ));
        let tight = IcpParams {
            max_iterations: 1,
            ..p
        };
        assert!(matches!(
            align(&many, &many, &Se2::new(0.1, 0.0, 0.02), &tight),
            Err(IcpError::NotConverged { .. })
        ));
    }

    #[test]
    fn kernels_downweight_large_residuals() {
        let c = RobustKernel::Cauchy { scale: 0.1 };
        assert!((c.weight(0.0) - 1.0).abs() < 1e-12 && (c.weight(0.1) - 0.5).abs() < 1e-12);
        let h = RobustKernel::Huber { delta: 0.1 };
        assert!((h.weight(0.05) - 1.0).abs() < 1e-12 && (h.weight(0.4) - 0.25).abs() < 1e-12);
        assert_eq!(RobustKernel::Squared.weight(9.0), 1.0);
    }
}
