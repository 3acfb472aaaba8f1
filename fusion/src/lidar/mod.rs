//! LiDAR front end (docs/design.md §5.1, §7.1; the paper's section II-B): scan filtering,
//! point-to-line ICP between keyframes and against a local map, wall line
//! extraction, a wall map merged across keyframes, corners where walls meet,
//! and an occupancy grid from which the explored floor region is traced.
//!
//! Motion convention (docs/design.md §4.5, the paper's eq. 3): the LiDAR motion
//! `(R^l, t^l)` from keyframe `i` to keyframe `j` maps a static point's
//! coordinates in keyframe `i` to keyframe `j`: `x_j = R^l x_i + t^l`. With
//! LiDAR poses in the map (`x_map = pose_i.apply(x_i)`), this is
//! `(R^l, t^l) = pose_j^-1 * pose_i` (see [`motion_between`]).
//!
//! All coordinates are metres in the LiDAR frame (x forward, y left) or in the
//! map frame (the LiDAR frame of the first keyframe).

pub mod corners;
pub mod filter;
pub mod grid;
pub mod icp;
pub mod lines;
pub mod normals;
pub mod occupancy;
pub mod odometry;
pub mod search;
pub mod wall_map;

use crate::geometry::Se2;

/// The LiDAR motion `(R^l, t^l)` from keyframe `i` to keyframe `j` given both
/// poses in the map: `pose_j^-1 * pose_i`, so that `x_j = R^l x_i + t^l` for a
/// static point (docs/design.md §4.5, eq. 3 of the paper).
pub fn motion_between(pose_i: &Se2, pose_j: &Se2) -> Se2 {
    pose_j.inverse().compose(pose_i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    #[test]
    fn motion_maps_coordinates_of_i_into_j() {
        let pose_i = Se2::new(1.0, 2.0, 0.3);
        let pose_j = Se2::new(1.4, 2.2, 0.5);
        let x_map = Point2::new(4.0, -1.0);
        let x_i = pose_i.inverse().apply(x_map);
        let x_j = pose_j.inverse().apply(x_map);
        let m = motion_between(&pose_i, &pose_j);
        let got = m.apply(x_i);
        assert!((got - x_j).norm() < 1e-12, "{got} vs {x_j}");
    }
}
