//! The engine thread: runs [`KeyframeEngine::process`] on each keyframe
//! candidate, publishes the pose, layout, alignment status (and labels when
//! enabled) from the same thread (iceoryx2 ports are not `Send`), answers
//! control requests between keyframes, reports stale sensors, and persists
//! the state at each alignment change and on shutdown.
//!
//! It waits on the candidate channel with a short timeout (25 ms) and serves
//! the control service after every wait, so a control request is answered
//! within about 25 ms while idle and right after the current keyframe while
//! busy.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};
use layoutd_config::Config;
use layoutd_fusion::align::extrinsic::unmirror_se2;
use layoutd_fusion::align::{AlignmentState as EngineAlignState, Hypothesis};
use layoutd_fusion::engine::{EngineState, KeyframeData, KeyframeEngine, LayoutOutput, PoseOutput};
use layoutd_fusion::vision::GrayView;
use layoutd_ipc::transport::{
    AlignmentPublisher, ControlServer, Ipc, IpcError, IpcOptions, IpcService, LabelsPublisher,
    LayoutPublisher, PosePublisher,
};
use layoutd_ipc::{
    monotonic_now_ns, AlignmentState, AlignmentStatus, ControlCommand, ControlRequest,
    ControlResponse, CONTROL_FAILED, CONTROL_OK, CONTROL_UNKNOWN_COMMAND, STALE_CAMERA,
    STALE_LIDAR,
};
use nalgebra::Matrix3;

use super::convert::{
    engine_params, fill_layout, labels_header, pose_from_output, pose_message, status_message,
    StatusExtras,
};
use super::frame_pool::FramePool;
use super::ingest::Candidate;
use super::lockstep::LockstepAcks;
use super::shared::Shared;
use super::DaemonError;
use crate::state::save_atomic;

/// The longest the thread sleeps before serving control and checking flags.
const TICK: Duration = Duration::from_millis(25);

/// What the engine thread needs.
pub struct EngineSetup {
    /// Service root.
    pub root: String,
    /// iceoryx2 config file.
    pub iceoryx2_config: Option<PathBuf>,
    /// The config at start.
    pub config: Config,
    /// `state_dir/state.json`.
    pub state_path: PathBuf,
    /// A restored state, used as the engine's prior.
    pub prior: Option<EngineState>,
    /// Shared counters and flags.
    pub shared: Arc<Shared>,
    /// Keyframe candidates from ingest.
    pub candidates: Receiver<Candidate>,
    /// Live config reloads.
    pub reloads: Receiver<Config>,
    /// Where a processed keyframe's frame buffer goes back to the ingest.
    pub frame_pool: FramePool,
}

struct Outputs {
    ipc: Ipc,
    pose: PosePublisher,
    layout: LayoutPublisher,
    alignment: AlignmentPublisher,
    labels: Option<(u32, u32, LabelsPublisher)>,
    /// Lockstep replay: acks of processed keyframes.
    acks: LockstepAcks,
}

struct EngineLoop {
    config: Config,
    shared: Arc<Shared>,
    state_path: PathBuf,
    engine: KeyframeEngine,
    /// Frame size the engine's intrinsics are scaled to.
    frame_size: Option<(u32, u32)>,
    /// Processed keyframes of this engine (its size can change only before the first).
    processed: u64,
    /// The restored state while it is still the best knowledge (not yet
    /// replaced by a new alignment, not dropped by a realign request).
    prior: Option<EngineState>,
    epoch_offset: u64,
    /// The restored alignment is the best again but not yet tracked.
    restored_pending: bool,
    next_keyframe_id: u64,
    last_stamp_ns: u64,
    last_state: EngineAlignState,
    last_epoch: u64,
    stale_bits: u32,
    engine_errors: u64,
}

/// Runs the engine thread until a stop is requested (or ingest is gone);
/// saves the state before returning. `ready` gets `Ok` once every service
/// is offered.
pub fn run(setup: EngineSetup, ready: Sender<Result<(), String>>) -> Result<(), DaemonError> {
    let opened = (|| {
        let ipc = Ipc::open_with(
            &setup.root,
            &IpcOptions::new("layoutd").iceoryx2_config(setup.iceoryx2_config.as_deref()),
        )?;
        let pose = ipc.pose_publisher()?;
        let layout = ipc.layout_publisher()?;
        let alignment = ipc.alignment_publisher()?;
        let control = ipc.control_server()?;
        Ok::<_, IpcError>((
            Outputs {
                ipc,
                pose,
                layout,
                alignment,
                labels: None,
                acks: LockstepAcks::new(setup.config.replay.lockstep),
            },
            control,
        ))
    })();
    let (mut out, control) = match opened {
        Ok(o) => o,
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return Err(e.into());
        }
    };
    let params = engine_params(&setup.config, None);
    let engine = match &setup.prior {
        Some(p) => KeyframeEngine::with_prior(params, p),
        None => KeyframeEngine::new(params),
    };
    let epoch_offset = setup.prior.as_ref().map_or(0, |p| p.epoch);
    let mut lp = EngineLoop {
        config: setup.config,
        shared: setup.shared,
        state_path: setup.state_path,
        engine,
        frame_size: None,
        processed: 0,
        prior: setup.prior,
        epoch_offset,
        restored_pending: false,
        next_keyframe_id: 0,
        last_stamp_ns: 0,
        last_state: EngineAlignState::Searching,
        last_epoch: 0,
        stale_bits: 0,
        engine_errors: 0,
    };
    // A late subscriber gets the current status at once (history 1).
    lp.publish_status(&out);
    let _ = ready.send(Ok(()));

    let result = lp.run_loop(
        &mut out,
        &control,
        &setup.candidates,
        &setup.reloads,
        &setup.frame_pool,
    );
    let _ = lp.save("shutdown");
    tracing::debug!("engine thread stopped");
    result
}

impl EngineLoop {
    fn run_loop(
        &mut self,
        out: &mut Outputs,
        control: &ControlServer<IpcService>,
        candidates: &Receiver<Candidate>,
        reloads: &Receiver<Config>,
        frame_pool: &FramePool,
    ) -> Result<(), DaemonError> {
        while !self.shared.stopping() {
            self.shared.engine_beat();
            while let Ok(c) = reloads.try_recv() {
                let (old, new) = (&self.config.daemon, &c.daemon);
                // daemon.keyframe applies live in the ingest thread's
                // odometry; the alignment's tuning applies here, except the
                // handedness, which needs a new search (a restart).
                if old.alignment != new.alignment {
                    if old.alignment.handedness != new.alignment.handedness {
                        tracing::warn!(
                            "daemon.alignment.handedness changes apply at the next restart"
                        );
                    }
                    let tuning = engine_params(&c, self.frame_size).align;
                    tracing::info!(
                        ransac_iterations = tuning.ransac_iterations,
                        max_hypotheses = tuning.max_hypotheses,
                        min_pair_rotation = tuning.min_pair_rotation,
                        "alignment tuning reloaded"
                    );
                    self.engine.set_align_tuning(tuning);
                }
                self.config = c;
            }
            control.serve_pending(|req| self.handle_control(req, out))?;
            self.check_stale(out);
            match candidates.recv_timeout(TICK) {
                Ok(c) => {
                    let sequence = c.sequence;
                    self.keyframe(&c, out);
                    if let Some(frame) = c.frame {
                        frame_pool.give(frame.pixels);
                    }
                    // Published: a lockstep replay may send the next scan.
                    out.acks.ack(&out.ipc, sequence);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        Ok(())
    }

    fn extras(&self) -> StatusExtras {
        StatusExtras {
            keyframe_id: self.next_keyframe_id.saturating_sub(1),
            stamp_ns: self.last_stamp_ns,
            epoch_offset: self.epoch_offset,
            dropped_keyframes: self.shared.dropped_keyframes.load(Ordering::Relaxed),
            stale_sensors: self.stale_bits,
        }
    }

    fn status(&self) -> AlignmentStatus {
        let mut s = status_message(self.engine.status(), &self.extras());
        if self.stale_bits & STALE_LIDAR != 0 {
            // No scans: no poses, whatever the alignment.
            s.state = AlignmentState::Lost as u32;
        }
        s
    }

    fn publish_status(&self, out: &Outputs) {
        if let Err(e) = out.alignment.publish(&self.status()) {
            tracing::warn!("cannot publish the alignment status: {e}");
        }
    }

    fn check_stale(&mut self, out: &Outputs) {
        let timeout = self.config.daemon.stale_sensor_timeout();
        let mut bits = 0;
        let scan_age = self.shared.scan_age();
        let frame_age = self.shared.frame_age();
        if scan_age >= timeout {
            bits |= STALE_LIDAR;
        }
        if frame_age >= timeout {
            bits |= STALE_CAMERA;
        }
        if bits == self.stale_bits {
            return;
        }
        let changed = bits ^ self.stale_bits;
        for (bit, name, age) in [
            (STALE_LIDAR, "LiDAR", scan_age),
            (STALE_CAMERA, "camera", frame_age),
        ] {
            if changed & bit == 0 {
                continue;
            }
            if bits & bit != 0 {
                tracing::warn!(
                    sensor = name,
                    silent_s = age.as_secs_f64(),
                    timeout_s = timeout.as_secs_f64(),
                    "{name} stale: nothing received for {:.2} s (driver stopped or died?)",
                    age.as_secs_f64()
                );
            } else {
                tracing::info!(sensor = name, "{name} data resumed");
            }
        }
        self.stale_bits = bits;
        self.last_stamp_ns = monotonic_now_ns();
        self.publish_status(out);
    }

    fn handle_control(&mut self, req: &ControlRequest, out: &Outputs) -> ControlResponse {
        let id = req.request_id;
        match ControlCommand::from_code(req.command) {
            Some(ControlCommand::Status) => {
                let s = self.status();
                let msg = format!(
                    "state {}, epoch {}, keyframes {}, hypotheses {}, dropped {}",
                    state_name(s.state),
                    s.epoch,
                    self.next_keyframe_id,
                    s.live_hypotheses,
                    s.dropped_keyframes
                );
                ControlResponse::new(id, CONTROL_OK, s, &msg)
            }
            Some(ControlCommand::Realign) => {
                tracing::info!("re-alignment requested over the control service");
                self.engine.force_realign();
                self.prior = None;
                self.publish_status(out);
                ControlResponse::new(id, CONTROL_OK, self.status(), "re-alignment started")
            }
            Some(ControlCommand::SaveState) => match self.save("request") {
                Ok(()) => ControlResponse::new(
                    id,
                    CONTROL_OK,
                    self.status(),
                    &format!("state saved to {}", self.state_path.display()),
                ),
                Err(e) => ControlResponse::new(id, CONTROL_FAILED, self.status(), &e),
            },
            None => ControlResponse::new(
                id,
                CONTROL_UNKNOWN_COMMAND,
                self.status(),
                &format!("unknown command code {}", req.command),
            ),
        }
    }

    /// The state to persist: the engine's, with the restored prior standing
    /// in for what the engine has not re-established yet.
    fn persisted_state(&self) -> EngineState {
        let mut s = self.engine.state();
        s.epoch += self.epoch_offset;
        if let Some(p) = &self.prior {
            if s.alignment.is_none() {
                s.alignment = p.alignment.clone();
                s.alignment_evidence = p.alignment_evidence.clone();
                s.epoch = s.epoch.max(p.epoch);
            }
            if s.walls.is_empty() {
                s.walls = p.walls.clone();
            }
            s.keyframes += p.keyframes;
        }
        s
    }

    fn save(&self, why: &str) -> Result<(), String> {
        let s = self.persisted_state();
        match save_atomic(&self.state_path, &s) {
            Ok(()) => {
                tracing::info!(
                    path = %self.state_path.display(),
                    epoch = s.epoch,
                    aligned = s.alignment.is_some(),
                    walls = s.walls.len(),
                    "state saved ({why})"
                );
                Ok(())
            }
            Err(e) => {
                tracing::error!(path = %self.state_path.display(), "cannot save the state ({why}): {e}");
                Err(format!("cannot save the state: {e}"))
            }
        }
    }

    fn keyframe(&mut self, c: &Candidate, out: &mut Outputs) {
        let id = self.next_keyframe_id;
        self.next_keyframe_id += 1;
        self.last_stamp_ns = c.stamp_ns;
        let Some(frame) = &c.frame else {
            self.lidar_only(id, c, out);
            return;
        };
        let size = (frame.width, frame.height);
        if self.frame_size != Some(size) {
            if self.processed > 0 {
                tracing::warn!(
                    width = size.0,
                    height = size.1,
                    "the frame size changed mid-run: keyframe without image"
                );
                self.lidar_only(id, c, out);
                return;
            }
            // Scale the intrinsics to the frames actually received.
            let params = engine_params(&self.config, Some(size));
            self.engine = match &self.prior {
                Some(p) => KeyframeEngine::with_prior(params, p),
                None => KeyframeEngine::new(params),
            };
            self.frame_size = Some(size);
        }
        let image = match GrayView::new(
            &frame.pixels,
            frame.width as usize,
            frame.height as usize,
            frame.width as usize,
        ) {
            Ok(v) => v,
            Err(e) => {
                tracing::warn!("keyframe {id}: unusable frame: {e}");
                self.lidar_only(id, c, out);
                return;
            }
        };
        let data = KeyframeData {
            id,
            stamp_ns: c.stamp_ns,
            pose: c.pose,
            pose_information: c.pose_information,
            points: &c.points,
            image,
        };
        let t0 = std::time::Instant::now();
        let result = self.engine.process_pose(&data);
        let pose_ms = t0.elapsed().as_secs_f64() * 1e3;
        let output = match result {
            Ok(o) => o,
            Err(e) => {
                self.engine_errors += 1;
                tracing::warn!(
                    errors = self.engine_errors,
                    "keyframe {id} not processed: {e}"
                );
                self.lidar_only(id, c, out);
                return;
            }
        };
        self.processed += 1;
        // The pose first: the map, the floor plan and the labels take longer
        // and nothing that follows the robot should wait for them.
        let changed = self.follow_alignment(&output);
        if let Err(e) = out
            .pose
            .publish(&pose_from_output(id, &output, self.epoch_offset))
        {
            tracing::warn!("cannot publish the pose: {e}");
        }
        let layout = self.engine.update_layout(&data);
        let total_ms = t0.elapsed().as_secs_f64() * 1e3;
        tracing::debug!(
            keyframe = id,
            tracks = output.tracks,
            state = ?output.status.state,
            hypotheses = output.status.hypotheses,
            walls = layout.plan.walls.len(),
            pose_ms,
            vision_ms = output.timings.vision_s * 1e3,
            localisation_ms = output.timings.localisation_s * 1e3,
            alignment_ms = output.timings.alignment_s * 1e3,
            total_ms,
            "keyframe"
        );
        if self.processed.is_multiple_of(100) {
            tracing::info!(
                keyframes = self.processed,
                state = ?output.status.state,
                epoch = output.status.epoch + self.epoch_offset,
                walls = layout.plan.walls.len(),
                dropped = self.shared.dropped_keyframes.load(Ordering::Relaxed),
                unpaired = self.shared.unpaired_keyframes.load(Ordering::Relaxed),
                "progress"
            );
        }
        self.publish_layout(id, &output, &layout, out);
        if changed {
            // After the layout: the state holds the map too.
            let _ = self.save("alignment changed");
        }
    }

    /// Logs state changes and recognises a confirmed prior; true when the
    /// alignment changed and must be persisted.
    fn follow_alignment(&mut self, o: &PoseOutput) -> bool {
        let s = &o.status;
        if s.state != self.last_state {
            match s.state {
                EngineAlignState::Realigning => tracing::warn!(
                    keyframe = s.keyframe,
                    "the best alignment lost its support (a bump?): realigning, poses from the LiDAR alone"
                ),
                EngineAlignState::Lost => {
                    tracing::warn!("no alignment explains the data: lost")
                }
                other => tracing::info!(state = ?other, "alignment state"),
            }
            self.last_state = s.state;
        }
        if self.restored_pending && s.state == EngineAlignState::Tracking && s.usable {
            self.restored_pending = false;
            tracing::info!(
                epoch = s.epoch + self.epoch_offset,
                keyframe = s.keyframe,
                "restored alignment confirmed by new keyframes"
            );
        }
        if s.epoch != self.last_epoch {
            self.last_epoch = s.epoch;
            if let (Some(p), Some(best)) = (&self.prior, &s.best) {
                if p.alignment
                    .as_ref()
                    .is_some_and(|a| same_alignment(a, best))
                {
                    // The restored alignment is the best again: keep its
                    // epoch; it is confirmed once new keyframes track it.
                    self.epoch_offset = p.epoch.saturating_sub(s.epoch);
                    self.restored_pending = true;
                    tracing::info!(
                        epoch = p.epoch,
                        "restored alignment selected; waiting for new keyframes to confirm it"
                    );
                }
            } else {
                self.restored_pending = false;
            }
            if let Some(h) = &s.best {
                tracing::info!(
                    epoch = s.epoch + self.epoch_offset,
                    d = h.d,
                    phi = h.phi,
                    o_x = h.o.x,
                    o_y = h.o.y,
                    mirrored = h.mirrored,
                    "new alignment"
                );
            }
            self.prior = None;
            return true;
        }
        false
    }

    /// Publishes what follows the pose: the layout, the status and the labels.
    fn publish_layout(
        &mut self,
        id: u64,
        o: &PoseOutput,
        layout: &LayoutOutput,
        out: &mut Outputs,
    ) {
        let epoch = o.status.epoch + self.epoch_offset;
        match out.layout.loan_default() {
            Ok(mut sample) => {
                if fill_layout(sample.payload_mut(), &layout.plan, id, o.stamp_ns, epoch) {
                    tracing::debug!(
                        keyframe = id,
                        "floor plan larger than a Layout message: cut"
                    );
                }
                if let Err(e) = out.layout.send(sample) {
                    tracing::warn!("cannot publish the layout: {e}");
                }
            }
            Err(e) => tracing::warn!("cannot publish the layout: {e}"),
        }
        self.publish_status(out);
        if self.config.daemon.publish.segmentation && o.status.usable {
            if let (Some(t), Some((w, h))) = (&o.camera_pose, self.frame_size) {
                if let Some(labels) = self.engine.render_labels(&layout.plan, t, w, h) {
                    publish_labels(out, id, o.stamp_ns, epoch, w, h, &labels);
                }
            }
        }
    }

    /// A keyframe without a usable image: the pose from the LiDAR alone.
    fn lidar_only(&mut self, id: u64, c: &Candidate, out: &Outputs) {
        let mirrored = self.engine.alignment().is_some_and(|h| h.mirrored);
        let pose = unmirror_se2(&c.pose, mirrored);
        let cov = covariance(&c.pose_information, mirrored);
        let s = self.status();
        let m = pose_message(
            id,
            c.stamp_ns,
            s.epoch,
            AlignmentState::from_code(s.state).unwrap_or(AlignmentState::Lost),
            &pose,
            &cov,
            None,
        );
        if let Err(e) = out.pose.publish(&m) {
            tracing::warn!("cannot publish the pose: {e}");
        }
        self.publish_status(out);
    }
}

fn publish_labels(
    out: &mut Outputs,
    id: u64,
    stamp: u64,
    epoch: u64,
    w: u32,
    h: u32,
    labels: &[u8],
) {
    if out
        .labels
        .as_ref()
        .is_none_or(|(lw, lh, _)| (*lw, *lh) != (w, h))
    {
        out.labels = None;
        match out.ipc.labels_publisher(w, h) {
            Ok(p) => out.labels = Some((w, h, p)),
            Err(e) => {
                tracing::warn!("cannot offer the labels service: {e}");
                return;
            }
        }
    }
    if let Some((_, _, p)) = &out.labels {
        if let Err(e) = p.publish_copy(&labels_header(id, stamp, epoch, w, h), labels) {
            tracing::warn!("cannot publish the labels: {e}");
        }
    }
}

/// Two hypotheses describe the same mounting (a restored prior re-won).
fn same_alignment(a: &Hypothesis, b: &Hypothesis) -> bool {
    a.mirrored == b.mirrored
        && (a.d - b.d).abs() <= 0.05 * a.d.abs().max(0.1)
        && layoutd_fusion::geometry::wrap_angle(a.phi - b.phi).abs() <= 2f64.to_radians()
        && (a.o - b.o).norm() <= 0.05
}

/// Covariance from the odometry's information, regularised (a degenerate
/// direction gets a large finite variance) and un-mirrored like the pose.
fn covariance(info: &Matrix3<f64>, mirrored: bool) -> Matrix3<f64> {
    let reg = info + Matrix3::identity() * 1e-6;
    let mut c = reg
        .try_inverse()
        .unwrap_or_else(|| Matrix3::identity() * 1e6);
    if mirrored {
        let s = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, -1.0));
        c = s * c * s;
    }
    c
}

/// A readable name of a state code.
pub fn state_name(code: u32) -> &'static str {
    match AlignmentState::from_code(code) {
        Some(AlignmentState::Searching) => "searching",
        Some(AlignmentState::Tracking) => "tracking",
        Some(AlignmentState::Realigning) => "realigning",
        Some(AlignmentState::Lost) => "lost",
        Some(AlignmentState::Confirming) => "confirming",
        None => "unknown",
    }
}
