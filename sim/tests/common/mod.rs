//! Shared scenario texts for the tests (small images, few keyframes).
#![allow(dead_code)]

pub mod engine_run;

/// A rectangular room `[0, 6] x [0, 4]`, plain high-contrast surfaces, a
/// level camera, small images; `extra` is appended (more keys or tables).
pub fn box_room(lidar: &str, camera: &str, trajectory: &str) -> String {
    format!(
        r#"
name = "box"
seed = 9

[world]
wall_height_m = 2.5
floor = {{ kind = "paint", brightness = 0.2, contrast = 0.0, variation = 0.0 }}
wall_material = {{ kind = "paint", brightness = 0.9, contrast = 0.0, variation = 0.0 }}
ceiling_brightness = 0.55

[[world.walls]]
points = [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]
closed = true

[trajectory]
{trajectory}

[lidar]
{lidar}

[camera]
intrinsics = {{ fx = 266.05, fy = 266.55, cx = 245.3, cy = 129.7, skew = 0.0, width = 480, height = 270 }}
{camera}
"#
    )
}

/// Noise-free LiDAR settings.
pub const CLEAN_LIDAR: &str = "height_m = 0.3\nrange_sigma_m = 0.0\nrange_sigma_rel = 0.0\ndropout_prob = 0.0\nmixed_pixel_prob = 0.0\nangle_sigma_deg = 0.0\nsamples_per_rev = 720";

/// Noise-free, level camera 1 m above the floor at the LiDAR's centre.
pub const CLEAN_CAMERA: &str = "height_m = 1.0\noffset_m = [0.0, 0.0]\ntilt_deg = 0.0\nnoise_sigma = 0.0\nshot_noise = 0.0\nexposure_variation = 0.0\nvignetting = 0.0";

/// Three keyframes at rest poses facing +x.
pub const POSES: &str = "poses = [[2.0, 2.0, 0.0], [2.2, 2.0, 10.0], [2.4, 2.1, 20.0]]";

/// A scratch folder for one test.
pub fn scratch(name: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("layoutd-sim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}
