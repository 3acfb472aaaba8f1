// The floor plan and the cameras the segmentation's tests
// (`fusion/src/engine/segmentation.rs`) and the render bench
// (`fusion/benches/render.rs`) both render: `include!`d into each, so the
// names come from the including scope (`FloorPlan`, `PlanWall`, `Segment2`
// and nalgebra's `Isometry3`, `Matrix3`, `Point2`, `Rotation3`,
// `Translation3`, `UnitQuaternion`, `Vector3`).

/// A camera 0.73 m up at (x, y), pitched down 25 degrees, looking along `yaw`.
#[allow(dead_code)]
pub fn camera(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    camera_rolled(x, y, yaw, 25f64.to_radians(), 0.0)
}

/// A camera 0.73 m up at (x, y) looking along `yaw`, pitched down by
/// `pitch` and rolled by `roll` about its optical axis.
#[allow(dead_code)]
pub fn camera_rolled(x: f64, y: f64, yaw: f64, pitch: f64, roll: f64) -> Isometry3<f64> {
    let z = Vector3::new(
        yaw.cos() * pitch.cos(),
        yaw.sin() * pitch.cos(),
        -pitch.sin(),
    );
    let xc = Vector3::new(yaw.sin(), -yaw.cos(), 0.0);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[xc, z.cross(&xc), z]))
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
    Isometry3::from_parts(
        Translation3::new(x, y, 0.73),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// An 8 x 5 m room with a door at x = 8, y in `door`, and the explored floor
/// a little inside it (a concave outline: an alcove); every wall has
/// `support` scans.
#[allow(dead_code)]
pub fn room_with_door(door: (f64, f64), support: u32) -> FloorPlan {
    let p = Point2::new;
    let outline = [
        p(0.0, 0.0),
        p(8.0, 0.0),
        p(8.0, door.0),
        p(8.0, door.1),
        p(8.0, 5.0),
        p(4.0, 5.0),
        p(4.0, 5.6),
        p(2.5, 5.6),
        p(2.5, 5.0),
        p(0.0, 5.0),
    ];
    let walls = (0..outline.len())
        .filter(|&i| i != 2) // the door
        .enumerate()
        .map(|(k, i)| PlanWall {
            id: k as u32 + 1,
            segment: Segment2::new(outline[i], outline[(i + 1) % outline.len()]),
            support,
        })
        .collect();
    let region = outline
        .iter()
        .map(|q| p(q.x.clamp(0.1, 7.9), q.y.clamp(0.1, 5.5)))
        .collect();
    FloorPlan {
        walls,
        corners: outline.to_vec(),
        region,
    }
}
