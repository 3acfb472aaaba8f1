//! The floor's motion in the top-down view as the KLT's prior before there
//! is an alignment (docs/design.md §5.2).
//!
//! Consecutive keyframes are 10-25 cm apart, so floor points near a low or
//! steeply tilted camera move by a hundred pixels or more and shear; from
//! zero motion the pyramid loses most of them, and without tracks no
//! hypothesis forms. The alignment's prediction needs an alignment. What is
//! known before one is the vertical (the top-down view of eq. 1) and the
//! LiDAR's motion, and in the top-down view the floor moves rigidly:
//! `q_j = R(s theta) q_i + t_g` for a LiDAR turn `theta`, with `s = +-1`
//! (`det M` of eq. 2: the LiDAR's handedness against the view's), and
//! `t_g = M^-1 (R_l o + t_l - o) / d`. Away from turns in place the lever arm
//! `R_l o - o` is small beside `t_l`, so `t_g ~ G t_l` with `G = M^-1 / d` a
//! fixed similarity (or a reflection-similarity where `s = -1`) of the mount.
//! Both `s` and `G` are read off the floor homographies of earlier pairs
//! ([`super::floor_normal::FloorPlane`]), so the prior follows the mount
//! without knowing it, and a knock is forgotten after one good pair.

use nalgebra::{Matrix2, Matrix3, Vector2};

use super::topdown::TopDown;
use crate::geometry::Se2;

/// A floor homography is taken as rigid in the top-down view when its
/// linear part's determinant is within this of 1 and its columns are this
/// close to orthogonal: a wrong vertical or a plane that is not the floor
/// fails it.
const RIGID_TOL: f64 = 0.05;
/// A turn of at least this (rad, about 2 deg) decides the handedness sign.
const MIN_TURN_RAD: f64 = 0.035;
/// Pairs the model is fitted to, newest first.
const WINDOW: usize = 6;
/// Each older pair weighs this much less than the next: after a knock the
/// new mount's pairs take over within a few keyframes.
const AGE_WEIGHT: f64 = 0.7;
/// Ridge on the lever arm `u`: without turns it is unobservable and stays
/// near zero instead of absorbing noise.
const LEVER_RIDGE: f64 = 1e-3;

/// One rigid pair: the LiDAR's motion and the floor's in the top-down view.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PairMotion {
    lidar: Se2,
    theta_g: f64,
    t_g: Vector2<f64>,
}

/// What the floor's earlier motion says about the next pair's.
///
/// With `R'` the view's turn `R(s theta)`, `t_g = G t_l + (R' - I) u`
/// (`u = G o`): linear in the four numbers of `G` (a similarity
/// `[[a, -b], [b, a]]`, or `[[a, b], [b, -a]]` where `s = -1`) and `u`, so a
/// weighted least-squares fit over the last pairs gives both.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FloorMotionPrior {
    /// `s`: +1 where the top-down view turns with the LiDAR, -1 against it.
    sign: Option<f64>,
    /// The last rigid pairs, newest first.
    pairs: std::collections::VecDeque<PairMotion>,
}

impl FloorMotionPrior {
    /// An empty prior (predicts nothing until a pair is observed).
    pub fn new() -> Self {
        Self::default()
    }

    /// Learns from one pair: `h_px` the floor homography fitted to its
    /// tracks (pixels of keyframe i to pixels of j), `td` the top-down view
    /// it was seen in, `lidar` the LiDAR's motion of the pair (coordinates
    /// of i into j, [`crate::lidar::motion_between`]). Returns whether the
    /// pair was rigid in the view and taken.
    pub fn observe(&mut self, h_px: &Matrix3<f64>, td: &TopDown, lidar: &Se2) -> bool {
        let Some((theta_g, t_g)) = rigid_part(h_px, td) else {
            return false;
        };
        let theta_l = lidar.theta;
        if theta_l.abs() >= MIN_TURN_RAD {
            let ratio = theta_g / theta_l;
            // The view turns by the LiDAR's angle, either way.
            if (ratio.abs() - 1.0).abs() < 0.3 {
                self.sign = Some(ratio.signum());
            }
        }
        self.pairs.push_front(PairMotion {
            lidar: *lidar,
            theta_g,
            t_g,
        });
        self.pairs.truncate(WINDOW);
        true
    }

    /// `G` (as its two numbers) and `u` fitted to the pairs, for sign `s`.
    fn fit(&self, s: f64) -> Option<(Vector2<f64>, Vector2<f64>)> {
        // Unknowns x = (a, b, u_x, u_y); each pair gives two rows.
        let mut ata = nalgebra::Matrix4::<f64>::zeros();
        let mut atb = nalgebra::Vector4::<f64>::zeros();
        let mut w = 1.0;
        for p in &self.pairs {
            let t = p.lidar.translation();
            let r = rot(s * p.lidar.theta) - Matrix2::identity();
            // G t for G = [[a, -s' b], [b, s' a]]-type: rows in (a, b).
            let (gx, gy) = if s > 0.0 {
                ([t.x, -t.y], [t.y, t.x])
            } else {
                ([t.x, t.y], [-t.y, t.x])
            };
            let rows = [
                [gx[0], gx[1], r[(0, 0)], r[(0, 1)]],
                [gy[0], gy[1], r[(1, 0)], r[(1, 1)]],
            ];
            for (row, b) in rows.iter().zip([p.t_g.x, p.t_g.y]) {
                let v = nalgebra::Vector4::from_row_slice(row);
                ata += v * v.transpose() * w;
                atb += v * b * w;
            }
            w *= AGE_WEIGHT;
        }
        ata[(2, 2)] += LEVER_RIDGE;
        ata[(3, 3)] += LEVER_RIDGE;
        let x = ata.cholesky()?.solve(&atb);
        let g = Vector2::new(x[0], x[1]);
        (g.norm() > 1e-6).then_some((g, Vector2::new(x[2], x[3])))
    }

    /// The floor homography predicted for a pair with LiDAR motion `lidar`
    /// in the view `td` (pixels of i to pixels of j), or `None` before a
    /// pair with translation has been observed. Before a turn has decided
    /// `s`, the fit and the prediction take `s = +1`; on straight driving
    /// the two agree.
    pub fn predict(&self, td: &TopDown, lidar: &Se2) -> Option<Matrix3<f64>> {
        let s = self.sign.unwrap_or(1.0);
        let (g, u) = self.fit(s)?;
        let t = lidar.translation();
        let gt = if s > 0.0 {
            Vector2::new(g.x * t.x - g.y * t.y, g.y * t.x + g.x * t.y)
        } else {
            Vector2::new(g.x * t.x + g.y * t.y, g.y * t.x - g.x * t.y)
        };
        let theta = self.sign.map_or(0.0, |s| s * lidar.theta);
        let r = rot(theta);
        let t_g = gt + (r - Matrix2::identity()) * u;
        let a = Matrix3::new(
            r[(0, 0)],
            r[(0, 1)],
            t_g.x,
            r[(1, 0)],
            r[(1, 1)],
            t_g.y,
            0.0,
            0.0,
            1.0,
        );
        Some(td.h_g.try_inverse()? * a * td.h_g)
    }
}

fn rot(a: f64) -> Matrix2<f64> {
    let (s, c) = a.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// The top-down view's rotation angle and translation of a floor
/// homography, if it is rigid there.
fn rigid_part(h_px: &Matrix3<f64>, td: &TopDown) -> Option<(f64, Vector2<f64>)> {
    let a = td.h_g * h_px * td.h_g.try_inverse()?;
    if a[(2, 2)].abs() < 1e-12 {
        return None;
    }
    let a = a / a[(2, 2)];
    // The floor's top-down motion has no projective part.
    if a[(2, 0)].hypot(a[(2, 1)]) > 0.02 {
        return None;
    }
    let lin = Matrix2::new(a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    let c0 = lin.column(0);
    let c1 = lin.column(1);
    if (lin.determinant() - 1.0).abs() > RIGID_TOL
        || c0.dot(&c1).abs() > RIGID_TOL
        || (c0.norm() - c1.norm()).abs() > RIGID_TOL
    {
        return None;
    }
    let theta = (lin[(1, 0)] - lin[(0, 1)]).atan2(lin[(0, 0)] + lin[(1, 1)]);
    Some((theta, Vector2::new(a[(0, 2)], a[(1, 2)])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::vision::topdown::floor_homography;
    use nalgebra::{Rotation3, Vector3};

    fn view(tilt_deg: f64) -> TopDown {
        let down = Rotation3::from_euler_angles(tilt_deg.to_radians(), 0.0, 0.02) * Vector3::y();
        TopDown::from_vertical(&Intrinsics::paper_dataset(), &down).expect("a view")
    }

    /// The mount's true floor homography for a LiDAR motion: eq. 2's
    /// similarity with heading `phi`, height `d`, offset `o`, mirrored or not.
    fn truth(td: &TopDown, lidar: &Se2, phi: f64, mirror: bool) -> Matrix3<f64> {
        let s = if mirror {
            Matrix2::new(1.0, 0.0, 0.0, -1.0)
        } else {
            Matrix2::identity()
        };
        let m = s * rot(phi) * Matrix2::new(1.0, 0.0, 0.0, -1.0);
        let o = Vector2::new(0.12, -0.05);
        floor_homography(td, &lidar.rotation(), &lidar.translation(), 0.8, &m, &o)
            .expect("a homography")
    }

    fn apply(h: &Matrix3<f64>, x: f64, y: f64) -> Vector2<f64> {
        let p = h * Vector3::new(x, y, 1.0);
        Vector2::new(p.x / p.z, p.y / p.z)
    }

    #[test]
    fn predicts_the_next_pair_of_either_handedness() {
        let td = view(25.0);
        for mirror in [false, true] {
            let mut prior = FloorMotionPrior::new();
            let straight = Se2::new(-0.15, 0.0, 0.0);
            assert!(prior.predict(&td, &straight).is_none());
            assert!(prior.observe(&truth(&td, &straight, 0.4, mirror), &td, &straight));
            let turn = Se2::new(-0.12, 0.01, 0.12);
            assert!(prior.observe(&truth(&td, &turn, 0.4, mirror), &td, &turn));
            // A longer step on a new heading, turning: predicted within a
            // few pixels of the truth over the floor's part of the image.
            let next = Se2::new(-0.2, 0.02, -0.1);
            let h = prior.predict(&td, &next).expect("a prediction");
            let t = truth(&td, &next, 0.4, mirror);
            for (x, y) in [(400.0, 900.0), (960.0, 1000.0), (1500.0, 800.0)] {
                let e = (apply(&h, x, y) - apply(&t, x, y)).norm();
                assert!(e < 6.0, "mirror {mirror}: ({x}, {y}) {e:.1} px off");
            }
        }
    }

    #[test]
    fn a_homography_that_is_not_rigid_in_the_view_is_not_taken() {
        let td = view(25.0);
        let lidar = Se2::new(-0.15, 0.0, 0.05);
        // The same motion seen through a view 20 deg off the true vertical
        // (a wall's motion taken for the floor's looks like this).
        let h = truth(&view(45.0), &lidar, 0.4, false);
        let mut prior = FloorMotionPrior::new();
        assert!(!prior.observe(&h, &td, &lidar));
        assert!(prior.predict(&td, &lidar).is_none());
    }
}
