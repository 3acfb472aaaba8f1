//! The streaming simulator: scan, frame, labels and truth at any time.

use crate::camera::{self, Exposure, Frame};
use crate::lidar::{self, Scan};
use crate::noise::mix_seed;
use crate::rig::{t_world_lidar, upside_down, Mount, PaperAlignment};
use crate::scenario::{Scenario, ScenarioError};
use crate::trajectory::{Keyframe, Trajectory};
use crate::world::World;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::render::{render_labels, RenderOptions, SceneError};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use thiserror::Error;

/// Why a simulation could not be built or written.
#[derive(Debug, Error)]
pub enum SimError {
    /// The scenario file is bad.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The world's surfaces are inconsistent.
    #[error("{source_name}: world: {source}")]
    Scene {
        /// Scenario source.
        source_name: String,
        /// The problem.
        source: SceneError,
    },
    /// A bump is scheduled after the last keyframe.
    #[error(
        "{source_name}: bumps[{index}]: at keyframe {at} but the path has only {count} keyframes"
    )]
    BumpAfterEnd {
        /// Scenario source.
        source_name: String,
        /// Bump index.
        index: usize,
        /// Requested keyframe.
        at: usize,
        /// Keyframes available.
        count: usize,
    },
    /// Writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Encoding an image failed.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The encoder error.
        source: image::ImageError,
    },
    /// Serialising the truth failed.
    #[error("truth.json: {0}")]
    Json(#[from] serde_json::Error),
}

/// The camera's extrinsic at some time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsic {
    /// Index of the mount epoch (0 before the first bump).
    pub epoch: usize,
    /// The mount.
    pub mount: Mount,
    /// Camera (OpenCV) to physical LiDAR frame.
    pub t_lidar_cam: Isometry3<f64>,
    /// Camera to the device frame the scans are reported in (equal to
    /// `t_lidar_cam` unless the LiDAR is mirrored).
    pub t_device_cam: Isometry3<f64>,
    /// Camera height above the floor (the paper's d), metres.
    pub camera_height: f64,
    /// The paper's parameters in the physical LiDAR frame.
    pub paper: PaperAlignment,
    /// The paper's parameters in the device frame (what an alignment on the
    /// written scans should find).
    pub paper_device: PaperAlignment,
}

/// A label image: 0 floor, wall id, 255 unknown (furniture, ceiling).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Labels {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major labels.
    pub data: Vec<u8>,
}

/// A running simulation of one scenario.
#[derive(Debug)]
pub struct Simulator {
    scenario: Scenario,
    world: World,
    traj: Trajectory,
    intr: Intrinsics,
    epochs: Vec<(u64, Mount)>,
    exposure_phase: [f64; 2],
}

impl Simulator {
    /// Builds the world (textures are baked here: ~0.1 s per material).
    pub fn new(scenario: Scenario) -> Result<Self, SimError> {
        let spec = &scenario.spec;
        let world = World::build(spec).map_err(|source| SimError::Scene {
            source_name: scenario.source_name.clone(),
            source,
        })?;
        let traj = Trajectory::build(&spec.trajectory, &spec.lidar, mix_seed(spec.seed, 0, 0x7a1));
        let kf = traj.keyframes();
        let mut epochs = vec![(0u64, Mount::from_spec(&spec.camera))];
        let mut times = Vec::new();
        for (index, b) in spec.bumps.iter().enumerate() {
            let t = match (b.at_keyframe, b.at_time_s) {
                (Some(n), _) => {
                    if n > kf.len() {
                        return Err(SimError::BumpAfterEnd {
                            source_name: scenario.source_name.clone(),
                            index,
                            at: n,
                            count: kf.len(),
                        });
                    }
                    (kf[n - 2].depart_ns + kf[n - 1].arrive_ns) / 2
                }
                (None, Some(s)) => (s * 1e9).round() as u64,
                (None, None) => continue,
            };
            times.push((t, index));
        }
        times.sort();
        for (t, index) in times {
            let prev = epochs[epochs.len() - 1].1;
            epochs.push((t, prev.bumped(&spec.bumps[index])));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(spec.seed, 0, 0xe4b));
        let exposure_phase = [
            rng.random_range(0.0..std::f64::consts::TAU),
            rng.random_range(0.0..std::f64::consts::TAU),
        ];
        let intr = spec.camera.intrinsics();
        Ok(Self {
            scenario,
            world,
            traj,
            intr,
            epochs,
            exposure_phase,
        })
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The built world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The motion.
    pub fn trajectory(&self) -> &Trajectory {
        &self.traj
    }

    /// The keyframes (where the dataset's scans and images are taken).
    pub fn keyframes(&self) -> &[Keyframe] {
        self.traj.keyframes()
    }

    /// The camera intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        self.intr
    }

    /// End of the motion, ns (time starts at 0 on arrival at keyframe 1).
    pub fn duration_ns(&self) -> u64 {
        self.traj.end_ns()
    }

    /// One LiDAR revolution, ns.
    pub fn revolution_ns(&self) -> u64 {
        (1e9 / self.scenario.spec.lidar.rate_hz).round() as u64
    }

    /// Mount epochs: (start time ns, mount), the first from 0.
    pub fn mount_epochs(&self) -> &[(u64, Mount)] {
        &self.epochs
    }

    /// The map frame in the world: the physical LiDAR pose at keyframe 1.
    pub fn world_from_map(&self) -> Se2 {
        self.keyframes()[0].pose
    }

    /// The LiDAR pose in the world at `t_ns`.
    pub fn lidar_pose_at(&self, t_ns: u64) -> Se2 {
        self.traj.pose_at(t_ns)
    }

    /// The LiDAR pose in the map frame at `t_ns`.
    pub fn map_pose_at(&self, t_ns: u64) -> Se2 {
        self.world_from_map()
            .inverse()
            .compose(&self.lidar_pose_at(t_ns))
    }

    /// The extrinsic in force at `t_ns`.
    pub fn extrinsic_at(&self, t_ns: u64) -> Extrinsic {
        let epoch = self
            .epochs
            .partition_point(|e| e.0 <= t_ns)
            .saturating_sub(1);
        let mount = self.epochs[epoch].1;
        let hl = self.scenario.spec.lidar.height_m;
        let t_lidar_cam = mount.t_lidar_cam(hl);
        let t_device_cam = if self.scenario.spec.lidar.mirrored {
            upside_down() * t_lidar_cam
        } else {
            t_lidar_cam
        };
        let down_device = if self.scenario.spec.lidar.mirrored {
            Vector3::z()
        } else {
            -Vector3::z()
        };
        Extrinsic {
            epoch,
            mount,
            t_lidar_cam,
            t_device_cam,
            camera_height: mount.height_m,
            paper: PaperAlignment::from_extrinsic(&t_lidar_cam, -Vector3::z(), mount.height_m),
            paper_device: PaperAlignment::from_extrinsic(
                &t_device_cam,
                down_device,
                mount.height_m,
            ),
        }
    }

    /// `T_world_cam` at `t_ns`.
    pub fn t_world_cam_at(&self, t_ns: u64) -> Isometry3<f64> {
        let hl = self.scenario.spec.lidar.height_m;
        t_world_lidar(&self.lidar_pose_at(t_ns), hl) * self.extrinsic_at(t_ns).t_lidar_cam
    }

    /// The revolution that starts at `t_ns` (samples cast at their own times).
    pub fn scan_at(&self, t_ns: u64) -> Scan {
        lidar::revolution(
            &self.world,
            &self.scenario.spec.lidar,
            &self.traj,
            t_ns,
            self.scenario.spec.seed,
        )
    }

    /// Exposure gain at `t_ns`: slow, smooth changes as auto-exposure makes.
    pub fn exposure_at(&self, t_ns: u64) -> f32 {
        let c = &self.scenario.spec.camera;
        let t = t_ns as f64 * 1e-9;
        let tau = std::f64::consts::TAU;
        let s = 0.6 * (tau * t / 7.3 + self.exposure_phase[0]).sin()
            + 0.4 * (tau * t / 2.3 + self.exposure_phase[1]).sin();
        (c.exposure * (1.0 + c.exposure_variation * s)) as f32
    }

    /// The camera frame exposed at `t_ns`.
    pub fn frame_at(&self, t_ns: u64) -> Frame {
        let exposure = Exposure {
            gain: self.exposure_at(t_ns),
            noise_seed: mix_seed(self.scenario.spec.seed, t_ns, 0xca3e),
        };
        camera::render(
            &self.world,
            &self.scenario.spec.camera,
            &self.intr,
            &self.t_world_cam_at(t_ns),
            exposure,
            t_ns,
        )
    }

    /// Ground-truth labels of the frame at `t_ns`, full image size.
    pub fn labels_at(&self, t_ns: u64) -> Labels {
        Labels {
            width: self.intr.width,
            height: self.intr.height,
            data: render_labels(
                &self.world.scene,
                &self.intr,
                &self.t_world_cam_at(t_ns),
                &RenderOptions::default(),
            ),
        }
    }
}
