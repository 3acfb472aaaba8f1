//! Writing a simulation in the paper dataset's layout.
//!
//! ```text
//! OUT/images/undistN.png|jpg   8-bit gray camera images (N = 1, 2, ...)
//! OUT/lidar/N.txt              one revolution per keyframe (see Scan::to_dataset_text)
//! OUT/pose.txt                 x_cm y_cm theta_rad per keyframe, true, relative to keyframe 1
//! OUT/floorPlan.txt            true walls, cm, map frame (x_st y_st x_ed y_ed)
//! OUT/segmentGT/gtN.png        labels of every image at full size (0 floor, wall ids, 255)
//! OUT/truth.json               see crate::truth
//! OUT/scenario.toml            the scenario that made it
//! ```

use crate::scenario::{ImageFormat, Scenario};
use crate::simulator::{SimError, Simulator};
use crate::truth::{
    CameraTruth, EpochTruth, FurnitureTruth, GlassTruth, KeyframeTruth, LidarTruth, Truth,
    WallTruth, CONVENTIONS,
};
use layoutd_dataset::{
    format_pose_line, format_wall_line, write_gray_image, ImageEncoding, PlanarPose, Wall,
    WriteError,
};
use layoutd_fusion::geometry::Se2;
use nalgebra::Point2;
use std::path::{Path, PathBuf};

/// What a dataset write produced.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Output folder.
    pub out_dir: PathBuf,
    /// Keyframes written.
    pub keyframes: usize,
    /// Mount epochs (1 + bumps).
    pub epochs: usize,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |source| SimError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_text(path: &Path, text: &str) -> Result<(), SimError> {
    std::fs::write(path, text).map_err(io_err(path))
}

fn write_gray(
    path: &Path,
    w: u32,
    h: u32,
    data: &[u8],
    format: ImageFormat,
    quality: u8,
) -> Result<(), SimError> {
    let encoding = match format {
        ImageFormat::Png => ImageEncoding::Png,
        ImageFormat::Jpg => ImageEncoding::Jpeg { quality },
    };
    write_gray_image(path, w, h, data, encoding).map_err(|e| match e {
        WriteError::Io { path, source } => SimError::Io { path, source },
        WriteError::Encode { path, source } => SimError::Image { path, source },
    })
}

fn xy(p: Point2<f64>) -> [f64; 2] {
    [p.x, p.y]
}

/// Simulates `scenario` and writes it to `out_dir` (created if missing;
/// existing files of the same names are replaced). This is what
/// `layoutctl sim --scenario NAME|FILE --out DIR` runs.
pub fn write_dataset(scenario: &Scenario, out_dir: &Path) -> Result<DatasetSummary, SimError> {
    let sim = Simulator::new(scenario.clone())?;
    write_simulation(&sim, out_dir)
}

/// Writes an already built simulation.
pub fn write_simulation(sim: &Simulator, out_dir: &Path) -> Result<DatasetSummary, SimError> {
    let spec = &sim.scenario().spec;
    for sub in ["images", "lidar", "segmentGT"] {
        let p = out_dir.join(sub);
        std::fs::create_dir_all(&p).map_err(io_err(&p))?;
    }
    let map_from_world = sim.world_from_map().inverse();
    let to_map = |p: Point2<f64>| xy(map_from_world.apply(p));
    let mirrored = spec.lidar.mirrored;
    let (fmt, ext) = match spec.camera.image_format {
        ImageFormat::Png => (ImageFormat::Png, "png"),
        ImageFormat::Jpg => (ImageFormat::Jpg, "jpg"),
    };
    let intr = sim.intrinsics();
    let mut pose_txt = String::from(
        "#LiDAR location in cm, true (layoutd-sim), relative to keyframe 1\n# x y rad\n",
    );
    let mut keyframes = Vec::new();
    for kf in sim.keyframes() {
        let n = kf.number;
        let scan = sim.scan_at(kf.scan_start_ns);
        let scan_rel = format!("lidar/{n}.txt");
        write_text(&out_dir.join(&scan_rel), &scan.to_dataset_text())?;
        let frame = sim.frame_at(kf.frame_ns);
        let image_rel = format!("images/undist{n}.{ext}");
        write_gray(
            &out_dir.join(&image_rel),
            frame.width,
            frame.height,
            &frame.pixels,
            fmt,
            spec.camera.jpeg_quality,
        )?;
        let labels = sim.labels_at(kf.frame_ns);
        let labels_rel = format!("segmentGT/gt{n}.png");
        write_gray(
            &out_dir.join(&labels_rel),
            labels.width,
            labels.height,
            &labels.data,
            ImageFormat::Png,
            100,
        )?;
        let pose_map = map_from_world.compose(&kf.pose);
        let pose_file = if mirrored {
            Se2::new(pose_map.x, -pose_map.y, -pose_map.theta)
        } else {
            pose_map
        };
        pose_txt.push_str(&format_pose_line(&PlanarPose {
            x: pose_file.x,
            y: pose_file.y,
            theta: pose_file.theta,
        }));
        let ext_t = sim.extrinsic_at(kf.frame_ns);
        keyframes.push(KeyframeTruth {
            number: n,
            image: image_rel,
            scan: scan_rel,
            labels: labels_rel,
            arrive_ns: kf.arrive_ns,
            depart_ns: kf.depart_ns,
            scan_start_ns: scan.start_ns,
            scan_end_ns: scan.end_ns,
            sample_period_ns: 1e9 / spec.lidar.rate_hz / spec.lidar.samples_per_rev as f64,
            frame_ns: kf.frame_ns,
            exposure_gain: sim.exposure_at(kf.frame_ns),
            pose_world: kf.pose,
            pose_map,
            pose_file,
            epoch: ext_t.epoch,
            extrinsic: (&ext_t).into(),
        });
    }
    write_text(&out_dir.join("pose.txt"), &pose_txt)?;

    let world = sim.world();
    let mut plan = String::from(
        "# line segments [x_st,y_st,x_ed,y_ed] for floor plan in cm\n# layoutd-sim: map frame (physical LiDAR frame at keyframe 1); line k is truth.json walls[k]\n",
    );
    let walls: Vec<WallTruth> = world
        .walls
        .iter()
        .map(|w| WallTruth {
            id: w.id,
            a: to_map(w.seg.a),
            b: to_map(w.seg.b),
        })
        .collect();
    for w in &walls {
        plan.push_str(&format_wall_line(&Wall {
            a: Point2::new(w.a[0], w.a[1]),
            b: Point2::new(w.b[0], w.b[1]),
        }));
    }
    write_text(&out_dir.join("floorPlan.txt"), &plan)?;

    let epochs: Vec<EpochTruth> = sim
        .mount_epochs()
        .iter()
        .map(|(from_ns, mount)| EpochTruth {
            from_ns: *from_ns,
            mount: *mount,
            extrinsic: (&sim.extrinsic_at(*from_ns)).into(),
        })
        .collect();
    let dev = if mirrored {
        [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    } else {
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    };
    let truth = Truth {
        format: "layoutd-sim-truth",
        version: 1,
        scenario: spec.name.clone(),
        seed: spec.seed,
        conventions: CONVENTIONS.to_vec(),
        world_from_map: sim.world_from_map(),
        lidar: LidarTruth {
            height_m: spec.lidar.height_m,
            mirrored,
            samples_per_rev: spec.lidar.samples_per_rev,
            rate_hz: spec.lidar.rate_hz,
            sample_period_ns: 1e9 / spec.lidar.rate_hz / spec.lidar.samples_per_rev as f64,
            max_range_m: spec.lidar.max_range_m,
            device_from_lidar: dev,
        },
        camera: CameraTruth {
            intrinsics: intr,
            image_format: ext.to_string(),
            labels_size: [intr.width, intr.height],
        },
        walls,
        corners: world.corners.iter().map(|&c| to_map(c)).collect(),
        region: world.region.iter().map(|&c| to_map(c)).collect(),
        furniture: world
            .furniture
            .iter()
            .map(|f| FurnitureTruth {
                corners: f.corners.iter().map(|&c| to_map(c)).collect(),
                height_m: f.height,
            })
            .collect(),
        glass: world
            .glass
            .iter()
            .map(|g| GlassTruth {
                a: to_map(g.seg.a),
                b: to_map(g.seg.b),
                reflect_prob: g.reflect_prob,
            })
            .collect(),
        epochs: epochs.clone(),
        keyframes,
    };
    let json = serde_json::to_string_pretty(&truth)?;
    write_text(&out_dir.join("truth.json"), &json)?;
    write_text(&out_dir.join("scenario.toml"), &sim.scenario().source_text)?;
    Ok(DatasetSummary {
        out_dir: out_dir.to_path_buf(),
        keyframes: sim.keyframes().len(),
        epochs: epochs.len(),
    })
}
