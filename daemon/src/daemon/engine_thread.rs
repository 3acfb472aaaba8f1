//! The engine thread: the IPC adapter and the persistence around the
//! pipeline's keyframe stage ([`KeyframeStage::process`], which owns the
//! engine, the frame size, the restored prior and the epochs). It publishes
//! the pose, layout, alignment status (and labels when enabled) from the
//! same thread (iceoryx2 ports are not `Send`), answers control requests
//! between keyframes, reports stale sensors, and persists the state at each
//! alignment change and on shutdown.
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
use layoutd_config::YieldingConfig;
use layoutd_fusion::align::AlignmentState as EngineAlignState;
use layoutd_fusion::engine::FloorPlan;
use layoutd_fusion::pipeline::{
    AfterPose, FrameRef, KeyframeReport, KeyframeStage, PipelineEvent, PoseReport, PoseSource,
};
use layoutd_fusion::planar::LoopOutcome;
use layoutd_ipc::transport::{
    AlignmentPublisher, ControlServer, Ipc, IpcError, IpcOptions, IpcService, LabelsPublisher,
    LayoutPublisher, MapServer, PosePublisher,
};
use layoutd_ipc::{
    monotonic_now_ns, AlignedPose, AlignmentState, AlignmentStatus, ControlCommand, ControlRequest,
    ControlResponse, CONTROL_FAILED, CONTROL_OK, CONTROL_UNKNOWN_COMMAND, STALE_CAMERA,
    STALE_LIDAR,
};

use super::convert::{
    engine_params, fill_layout, labels_header, pose_message, state_code, status_message, MapFrame,
    StatusExtras,
};
use super::frame_pool::FramePool;
use super::ingest::Candidate;
use super::lockstep::LockstepAcks;
use super::map::{export, localise_message, transform_plan, ExportFormat, MapEvent, MapKeeper};
use super::saver::Saver;
use super::shared::Shared;
use super::{DaemonError, NotReady};
use crate::state::{DaemonState, SaveError};
use layoutd_fusion::geometry::Se2;
use layoutd_ipc::{MapCommand, MapExportFormat, MapRequest, MapResponse};

/// Keyframes between saves of a growing map.
const MAP_SAVE_EVERY: u64 = 100;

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
    /// The pipeline's keyframe stage (from the restored state when there was one).
    pub pipeline: KeyframeStage,
    /// The restored map (state file version 3), to relocalise in.
    pub map: Option<layoutd_fusion::map::SavedMap>,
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

impl Outputs {
    /// The node and the publishers, and the control server.
    fn open(
        root: &str,
        iceoryx2_config: Option<&std::path::Path>,
        lockstep: bool,
    ) -> Result<(Self, ControlServer<IpcService>), IpcError> {
        let ipc = Ipc::open_with(
            root,
            &IpcOptions::new("layoutd").iceoryx2_config(iceoryx2_config),
        )?;
        let pose = ipc.pose_publisher()?;
        let layout = ipc.layout_publisher()?;
        let alignment = ipc.alignment_publisher()?;
        let control = ipc.control_server()?;
        Ok((
            Outputs {
                ipc,
                pose,
                layout,
                alignment,
                labels: None,
                acks: LockstepAcks::new(lockstep),
            },
            control,
        ))
    }
}

/// Whether what follows a keyframe's pose gives way (`[daemon.yielding]`,
/// docs/design.md §2.3): the floor plan and the labels are skipped when the
/// next keyframe is already waiting (`waiting` candidates queued) or the
/// pose came later than the budget after the scan arrived. A lockstep
/// replay (`lockstep`) never yields: it waits for each keyframe, and its
/// outputs must be those of the offline runner.
pub fn after_pose(
    y: &YieldingConfig,
    lockstep: bool,
    waiting: usize,
    since_scan: Duration,
) -> AfterPose {
    let backlog = y.on_backlog && waiting > 0;
    let late = y.pose_budget().is_some_and(|b| since_scan > b);
    if !lockstep && (backlog || late) {
        AfterPose::MapOnly
    } else {
        AfterPose::Layout
    }
}

struct EngineLoop {
    config: Config,
    shared: Arc<Shared>,
    state_path: PathBuf,
    pipeline: KeyframeStage,
    last_stamp_ns: u64,
    stale_bits: u32,
    /// The frame poses and layouts are published in.
    frame: MapFrame,
    /// The restored map, the relocalisation in it and the map to save.
    map: MapKeeper,
    /// The last floor plan (session world frame) and whether it was
    /// un-mirrored: what the session's own map saves.
    last_plan: Option<(FloorPlan, bool)>,
    /// Writes the state file off the pose path.
    saver: Saver,
    /// Keyframes whose floor plan gave way to the pose path.
    layouts_skipped: u64,
    /// ... and whose labels did.
    labels_skipped: u64,
}

/// Runs the engine thread until a stop is requested (or ingest is gone);
/// saves the state before returning. `ready` gets `Ok` once every service
/// is offered.
pub fn run(setup: EngineSetup, ready: Sender<Result<(), NotReady>>) -> Result<(), DaemonError> {
    // The pose path: this thread's priority first (the front end's helper
    // thread inherits it).
    super::sched::pose_thread("engine", setup.config.daemon.scheduling.pose_priority);
    let opened = Outputs::open(
        &setup.root,
        setup.iceoryx2_config.as_deref(),
        setup.config.replay.lockstep,
    );
    let (mut out, control) = match opened {
        Ok(o) => o,
        Err(e) => {
            let e = Arc::new(e);
            let _ = ready.send(Err(NotReady::Ipc(e.clone())));
            return Err(DaemonError::Ipc(e));
        }
    };
    let map = MapKeeper::new(setup.map);
    let mut lp = EngineLoop {
        config: setup.config,
        shared: setup.shared,
        saver: Saver::spawn(setup.state_path.clone()),
        state_path: setup.state_path,
        pipeline: setup.pipeline,
        last_stamp_ns: 0,
        stale_bits: 0,
        frame: map.frame(),
        map,
        last_plan: None,
        layouts_skipped: 0,
        labels_skipped: 0,
    };
    match lp.map.restored_id() {
        Some(id) => tracing::info!(
            map_id = format_args!("{:016x}", lp.frame.map_id),
            restored = format_args!("{id:016x}"),
            "poses are in a new session frame until relocalised in the restored map"
        ),
        None => tracing::info!(
            map_id = format_args!("{:016x}", lp.frame.map_id),
            "poses are in a new session frame (no saved map)"
        ),
    }
    let map_server = match out.ipc.map_server() {
        Ok(s) => s,
        Err(e) => {
            let e = Arc::new(e);
            let _ = ready.send(Err(NotReady::Ipc(e.clone())));
            return Err(DaemonError::Ipc(e));
        }
    };
    // A late subscriber gets the current status at once (history 1).
    lp.publish_status(&out);
    let _ = ready.send(Ok(()));

    let result = lp.run_loop(
        &mut out,
        &control,
        &map_server,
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
        map_server: &MapServer<IpcService>,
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
                    let tuning = engine_params(&c, self.pipeline.frame_size()).align;
                    tracing::info!(
                        ransac_iterations = tuning.ransac_iterations,
                        max_hypotheses = tuning.max_hypotheses,
                        min_pair_rotation = tuning.min_pair_rotation,
                        "alignment tuning reloaded"
                    );
                    self.pipeline.set_align_tuning(tuning);
                }
                self.config = c;
            }
            control.serve_pending(|req| self.handle_control(req, out))?;
            map_server.serve_pending(|req| self.handle_map(req, out))?;
            self.check_stale(out);
            match candidates.recv_timeout(TICK) {
                Ok(c) => {
                    let sequence = c.sequence;
                    self.keyframe(&c, out, candidates);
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

    // The rest of StatusExtras, whatever it grows, at its defaults.
    #[allow(clippy::needless_update)]
    fn extras(&self) -> StatusExtras {
        StatusExtras {
            keyframe_id: self.pipeline.next_keyframe_id().saturating_sub(1),
            stamp_ns: self.last_stamp_ns,
            epoch_offset: self.pipeline.epoch_offset(),
            dropped_keyframes: self.shared.dropped_keyframes.load(Ordering::Relaxed),
            stale_sensors: self.stale_bits,
            frame: Some(self.frame),
            layouts_skipped: self.layouts_skipped,
            labels_skipped: self.labels_skipped,
            ..Default::default()
        }
    }

    fn status(&self) -> AlignmentStatus {
        let mut s = status_message(self.pipeline.status(), &self.extras());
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
                    self.pipeline.next_keyframe_id(),
                    s.live_hypotheses,
                    s.dropped_keyframes
                );
                ControlResponse::new(id, CONTROL_OK, s, &msg)
            }
            Some(ControlCommand::Realign) => {
                tracing::info!("re-alignment requested over the control service");
                self.pipeline.force_realign();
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
                Err(e) => ControlResponse::new(
                    id,
                    CONTROL_FAILED,
                    self.status(),
                    &format!("cannot save the state: {e}"),
                ),
            },
            None => ControlResponse::new(
                id,
                CONTROL_UNKNOWN_COMMAND,
                self.status(),
                &format!("unknown command code {}", req.command),
            ),
        }
    }

    /// Answers a map service request (`layoutctl map`, `localize`).
    fn handle_map(&mut self, req: &MapRequest, out: &Outputs) -> MapResponse {
        let id = req.request_id;
        let (result, message) = match MapCommand::from_code(req.command) {
            Some(MapCommand::Info) => (CONTROL_OK, self.map.info(self.persisted_map().as_ref())),
            Some(MapCommand::Save) => match self.save("map save request") {
                Ok(()) => (
                    CONTROL_OK,
                    format!("state and map saved to {}", self.state_path.display()),
                ),
                Err(e) => (CONTROL_FAILED, format!("cannot save the state: {e}")),
            },
            Some(MapCommand::Export) => self.export(req),
            Some(MapCommand::Clear) => {
                let was = self.map.restored_id();
                self.map.clear();
                self.frame = self.map.frame();
                self.publish_status(out);
                tracing::info!("map cleared over the map service");
                let msg = match was {
                    Some(m) => format!(
                        "forgot map {m:016x}: this session's map ({:016x}) is the map from now on",
                        self.frame.map_id
                    ),
                    None => format!(
                        "no restored map; this session's map ({:016x}) is the map",
                        self.frame.map_id
                    ),
                };
                (CONTROL_OK, msg)
            }
            Some(MapCommand::Localize) => {
                let [x, y, theta] = req.pose;
                if ![x, y, theta].iter().all(|v| v.is_finite()) {
                    (
                        CONTROL_FAILED,
                        format!("pose ({x}, {y}, {theta}): not finite numbers"),
                    )
                } else {
                    let mirrored = self.pipeline.alignment().is_some_and(|h| h.mirrored);
                    match self.map.localise_at(Se2::new(x, y, theta), mirrored) {
                        Ok(()) => {
                            self.frame = self.map.frame();
                            self.publish_status(out);
                            (
                                CONTROL_OK,
                                format!(
                                    "localising near ({x:.3}, {y:.3}, {theta:.3}) at the next keyframe"
                                ),
                            )
                        }
                        Err(e) => (CONTROL_FAILED, e.to_string()),
                    }
                }
            }
            None => (
                CONTROL_UNKNOWN_COMMAND,
                format!("unknown map command code {}", req.command),
            ),
        };
        let mut r = MapResponse::new(id, result, &message);
        r.map_id = self.frame.map_id;
        r.localization = self.frame.localization as u32;
        if let Some(m) = self.persisted_map() {
            r.saved_map_id = m.map_id;
            r.map_keyframes = m.keyframes.len() as u64;
            r.map_walls = m.walls.len() as u32;
        }
        r
    }

    fn export(&self, req: &MapRequest) -> (u32, String) {
        let Some(path) = req.path() else {
            return (CONTROL_FAILED, "the output directory is not UTF-8".into());
        };
        let dir = std::path::Path::new(path);
        if !dir.is_absolute() {
            return (
                CONTROL_FAILED,
                format!("output directory {path:?}: must be absolute (the daemon writes it)"),
            );
        }
        let format = match MapExportFormat::from_code(req.format) {
            Some(MapExportFormat::Nav2) => ExportFormat::Nav2,
            Some(MapExportFormat::Floorplan) => ExportFormat::Floorplan,
            Some(MapExportFormat::Svg) => ExportFormat::Svg,
            None => {
                return (
                    CONTROL_FAILED,
                    format!("unknown export format code {}", req.format),
                )
            }
        };
        let Some(m) = self.persisted_map() else {
            return (
                CONTROL_FAILED,
                "no map yet: nothing mapped in this session and none restored".into(),
            );
        };
        match export(&m, format, dir) {
            Ok(files) => {
                let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
                tracing::info!(files = %names.join(", "), "map exported");
                (CONTROL_OK, format!("wrote {}", names.join(", ")))
            }
            Err(e) => (CONTROL_FAILED, e.to_string()),
        }
    }

    /// The map to save now (see [`MapKeeper::persisted`]).
    fn persisted_map(&self) -> Option<layoutd_fusion::map::SavedMap> {
        let engine = self.pipeline.engine();
        let walls = engine.wall_map();
        let mirrored = self.pipeline.alignment().map(|h| h.mirrored);
        // After a loop closure the keyframes are where the pose graph put
        // them, not where they were published (docs/design.md §8.4).
        let graph = engine.loops().graph();
        let corrected = (!graph.loops().is_empty()).then(|| graph.poses());
        self.map
            .persisted(walls, self.last_plan.as_ref(), mirrored, corrected)
    }

    fn snapshot(&self) -> DaemonState {
        DaemonState {
            engine: self.pipeline.persisted_state(),
            map: self.persisted_map(),
        }
    }

    /// Saves now and waits (a request, the shutdown).
    fn save(&self, why: &str) -> Result<(), SaveError> {
        self.saver.save_now(self.snapshot(), why)
    }

    /// Saves on the saver thread (the pose path only takes the snapshot).
    fn save_later(&self, why: &str) {
        self.saver.save_later(self.snapshot(), why);
    }

    /// One keyframe: down into the pipeline once (the pose comes back
    /// first, published at once; then the layout and labels, unless they
    /// give way: [`after_pose`] with the candidates queued behind this one
    /// once its pose is out), then the rest published, and the state saved
    /// when the alignment changed.
    fn keyframe(&mut self, c: &Candidate, out: &mut Outputs, queue: &Receiver<Candidate>) {
        self.last_stamp_ns = c.keyframe.stamp_ns;
        let frame = c.frame.as_ref().map(|f| FrameRef {
            pixels: &f.pixels,
            width: f.width,
            height: f.height,
        });
        let labels = self.config.daemon.publish.segmentation;
        let t0 = std::time::Instant::now();
        let mut pose_ms = 0.0;
        let stale_lidar = self.stale_bits & STALE_LIDAR != 0;
        let mirrored = self.pipeline.alignment().is_some_and(|h| h.mirrored);
        let yielding = self.config.daemon.yielding;
        let lockstep = out.acks.enabled();
        let mut waiting = 0;
        let map = &mut self.map;
        let points = &c.keyframe.points;
        let report = self.pipeline.process_then(&c.keyframe, frame, labels, |p| {
            // Whether the map still explains this keyframe decides the frame
            // its pose is published in (docs/design.md §10.4).
            map.check(p.map_pose, points);
            let map_frame = map.frame();
            pose_ms = t0.elapsed().as_secs_f64() * 1e3;
            log_events(&p.events);
            let mut m = pose_message_of(p, stale_lidar, map_frame);
            // Localised: poses move from the session's frame into the map's.
            if let Some(t) = map.world_transform(mirrored) {
                localise_message(&mut m, &t);
            }
            if let Err(e) = out.pose.publish(&m) {
                tracing::warn!("cannot publish the pose: {e}");
            }
            waiting = queue.len();
            after_pose(&yielding, lockstep, waiting, c.received.elapsed())
        });
        let p = &report.pose;
        if let LoopOutcome::Closed {
            anchor,
            moved,
            rebuild,
            ..
        } = self.pipeline.engine().loop_outcome()
        {
            // Most closures move the trajectory by millimetres; one that
            // moves the map is worth the log.
            if *rebuild {
                tracing::info!(
                    keyframe = p.id,
                    anchor,
                    moved_m = moved.0,
                    moved_deg = moved.1.to_degrees(),
                    "loop closed: the map is rebuilt from the corrected trajectory"
                );
            } else {
                tracing::debug!(keyframe = p.id, anchor, moved_m = moved.0, "loop closed");
            }
        }
        // After the pose: relocalise (tens of ms, only when not behind).
        let may_attempt = lockstep || queue.is_empty();
        let was = self.frame;
        let was_frame = was;
        if let Some(e) = self
            .map
            .observe(p.map_pose, &c.keyframe.points, may_attempt)
        {
            log_map_event(&e, p.id);
        }
        self.frame = self.map.frame();
        if self.frame != was {
            tracing::info!(
                keyframe = p.id,
                map_id = format_args!("{:016x}", self.frame.map_id),
                localization = ?self.frame.localization,
                "the published frame changed"
            );
        }
        if report.layout_skipped {
            self.layouts_skipped += 1;
            self.labels_skipped += u64::from(report.labels_skipped);
            tracing::debug!(
                keyframe = p.id,
                waiting,
                pose_ms,
                layouts_skipped = self.layouts_skipped,
                "engine behind: layout and labels skipped (the map is updated)"
            );
            self.publish_status(out);
            if p.alignment_changed {
                self.save_later("alignment changed");
            }
            return;
        }
        let Some(plan) = &report.plan else {
            // LiDAR-only: no map update, the status only.
            self.publish_status(out);
            return;
        };
        let total_ms = t0.elapsed().as_secs_f64() * 1e3;
        tracing::debug!(
            keyframe = p.id,
            ingest_ms = (c.queued - c.received).as_secs_f64() * 1e3,
            queued_ms = t0.saturating_duration_since(c.queued).as_secs_f64() * 1e3,
            tracks = p.tracks,
            state = ?p.status.state,
            hypotheses = p.status.hypotheses,
            walls = plan.walls.len(),
            pose_ms,
            vision_ms = p.timings.vision_s * 1e3,
            localisation_ms = p.timings.localisation_s * 1e3,
            alignment_ms = p.timings.alignment_s * 1e3,
            total_ms,
            "keyframe"
        );
        let processed = self.pipeline.processed();
        if processed.is_multiple_of(100) {
            tracing::info!(
                keyframes = processed,
                state = ?p.status.state,
                epoch = p.epoch,
                walls = plan.walls.len(),
                dropped = self.shared.dropped_keyframes.load(Ordering::Relaxed),
                unpaired = self.shared.unpaired_keyframes.load(Ordering::Relaxed),
                "progress"
            );
        }
        self.publish_layout(&report, plan, out);
        if p.alignment_changed {
            // After the layout: the state holds the map too.
            self.save_later("alignment changed");
        } else if processed.is_multiple_of(MAP_SAVE_EVERY) || self.frame != was_frame {
            // The map grows: saved every so often, and when the frame changed.
            self.save_later("map");
        }
    }

    /// Publishes what follows the pose: the layout, the status and the labels.
    fn publish_layout(&mut self, r: &KeyframeReport, plan: &FloorPlan, out: &mut Outputs) {
        let (id, stamp, epoch) = (r.pose.id, r.pose.stamp_ns, r.pose.epoch);
        let plan_mirrored =
            self.pipeline.status().usable && self.pipeline.alignment().is_some_and(|h| h.mirrored);
        self.last_plan = Some((plan.clone(), plan_mirrored));
        let moved = self
            .map
            .world_transform(plan_mirrored)
            .map(|t| transform_plan(plan, &t));
        let plan = moved.as_ref().unwrap_or(plan);
        match out.layout.loan_default() {
            Ok(mut sample) => {
                if fill_layout(sample.payload_mut(), plan, id, stamp, epoch, self.frame) {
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
        if let Some(l) = &r.labels {
            publish_labels(out, id, stamp, epoch, l.width, l.height, &l.data);
        }
    }
}

/// The pose message of a keyframe's report. The camera pose is in it only
/// while the alignment is usable (the pipeline leaves it out otherwise); a
/// LiDAR-only pose carries the published state, `Lost` while the LiDAR is
/// stale.
fn pose_message_of(p: &PoseReport, stale_lidar: bool, frame: MapFrame) -> AlignedPose {
    let state = match p.source {
        PoseSource::Fused => state_code(p.status.state),
        PoseSource::LidarOnly(_) if stale_lidar => AlignmentState::Lost,
        PoseSource::LidarOnly(_) => state_code(p.status.state),
    };
    pose_message(
        p.id,
        p.stamp_ns,
        p.epoch,
        state,
        frame,
        &p.lidar_pose,
        &p.lidar_covariance,
        p.camera_pose.as_ref(),
    )
}

/// Logs what the map keeper did at a keyframe.
fn log_map_event(e: &MapEvent, keyframe: u64) {
    match e {
        MapEvent::Localized {
            pose,
            score,
            from_guess,
        } => tracing::info!(
            keyframe,
            x = pose.x,
            y = pose.y,
            theta = pose.theta,
            score,
            from_guess,
            "relocalised in the restored map"
        ),
        MapEvent::Ambiguous {
            best,
            second,
            scores,
        } => tracing::info!(
            keyframe,
            best = ?best,
            second = ?second,
            scores = ?scores,
            "relocalisation ambiguous: two distinct poses explain the scans; not taken"
        ),
        MapEvent::NotFound { score } => tracing::debug!(
            keyframe,
            score,
            "relocalisation: nothing in the map explains the scans yet"
        ),
        MapEvent::Moved { pose } => tracing::warn!(
            keyframe,
            pose = ?pose,
            "the map places the robot elsewhere (carried?): the frame moved"
        ),
    }
}

/// Logs what the pipeline reports happened at a keyframe.
fn log_events(events: &[PipelineEvent]) {
    for e in events {
        match e {
            PipelineEvent::StateChanged { state, keyframe } => match state {
                EngineAlignState::Realigning => tracing::warn!(
                    keyframe,
                    "the best alignment lost its support (a bump?): realigning, poses from the LiDAR alone"
                ),
                EngineAlignState::Lost => {
                    tracing::warn!("no alignment explains the data: lost")
                }
                other => tracing::info!(state = ?other, "alignment state"),
            },
            PipelineEvent::RestoredConfirmed { epoch, keyframe } => tracing::info!(
                epoch,
                keyframe,
                "restored alignment confirmed by new keyframes"
            ),
            PipelineEvent::RestoredSelected { epoch } => tracing::info!(
                epoch,
                "restored alignment selected; waiting for new keyframes to confirm it"
            ),
            PipelineEvent::NewAlignment { epoch, hypothesis: h } => tracing::info!(
                epoch,
                d = h.d,
                phi = h.phi,
                o_x = h.o.x,
                o_y = h.o.y,
                mirrored = h.mirrored,
                "new alignment"
            ),
            PipelineEvent::FrameSizeChanged { width, height } => tracing::warn!(
                width,
                height,
                "the frame size changed mid-run: keyframe without image"
            ),
            PipelineEvent::UnusableFrame { keyframe, message } => {
                tracing::warn!("keyframe {keyframe}: unusable frame: {message}")
            }
            PipelineEvent::EngineError {
                errors,
                keyframe,
                message,
            } => tracing::warn!(errors, "keyframe {keyframe} not processed: {message}"),
        }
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

pub use layoutd_ipc::codes::state_name;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::ingest::OwnedFrame;
    use layoutd_dataset::parse_scan;
    use layoutd_fusion::pipeline::{Keyframe, Pipeline, Selection};
    use layoutd_sim::{Scenario, Simulator};
    use std::sync::atomic::AtomicBool;
    use std::time::Instant;

    #[test]
    fn after_pose_yields_only_when_behind() {
        let y = YieldingConfig::default();
        let quick = Duration::from_millis(1);
        assert_eq!(after_pose(&y, false, 0, quick), AfterPose::Layout);
        assert_eq!(after_pose(&y, false, 1, quick), AfterPose::MapOnly);
        // A lockstep replay waits for each keyframe: never behind.
        assert_eq!(after_pose(&y, true, 3, quick), AfterPose::Layout);
        let off = YieldingConfig {
            on_backlog: false,
            ..y
        };
        assert_eq!(after_pose(&off, false, 3, quick), AfterPose::Layout);
        let budget = YieldingConfig {
            on_backlog: false,
            pose_budget_s: 0.05,
        };
        let slow = Duration::from_millis(60);
        assert_eq!(after_pose(&budget, false, 0, quick), AfterPose::Layout);
        assert_eq!(after_pose(&budget, false, 0, slow), AfterPose::MapOnly);
    }

    /// The simulator's room as the ingest thread hands it over: keyframe
    /// scans tracked by the pipeline's scan stage, each with its frame.
    fn candidates(n: usize) -> (layoutd_fusion::engine::EngineParams, Vec<Candidate>) {
        let mut scenario = Scenario::builtin("room").expect("room");
        scenario.spec.trajectory.max_keyframes = Some(n);
        let sim = Simulator::new(scenario).expect("sim");
        let mut params = layoutd_fusion::engine::EngineParams::new(sim.intrinsics());
        params.segmentation_size = None;
        let mut scans = Pipeline::new(params.clone(), None, Selection::EveryScan)
            .split()
            .0;
        let out = sim
            .keyframes()
            .iter()
            .enumerate()
            .map(|(i, kf)| {
                let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
                let returns = parse_scan("room", &text).expect("scan");
                let keyframe: Keyframe = scans
                    .track(&returns, kf.frame_ns)
                    .expect("registers")
                    .expect("every scan a keyframe");
                let f = sim.frame_at(kf.frame_ns);
                Candidate {
                    sequence: i as u64,
                    keyframe,
                    frame: Some(OwnedFrame {
                        stamp_ns: kf.frame_ns,
                        width: f.width,
                        height: f.height,
                        pixels: f.pixels,
                    }),
                    received: Instant::now(),
                    queued: Instant::now(),
                }
            })
            .collect();
        (params, out)
    }

    /// Drives the engine loop's keyframe step with a queued backlog, as the
    /// engine thread takes candidates: while others wait behind a keyframe
    /// its layout gives way (counted in the published status), once the
    /// queue is empty it does not, and one at a time it never does. The
    /// map is the same as without any skip.
    #[test]
    fn layouts_give_way_to_a_backlog_and_only_then() {
        const N: usize = 6;
        let (params, cands) = candidates(N);
        let root = format!("layoutd-unit/yield-{}", std::process::id());
        let mut config = Config::default();
        config.daemon.publish.segmentation = true;
        let (mut out, _control) = Outputs::open(&root, None, false).expect("outputs");
        let ipc = Ipc::open_with(&root, &IpcOptions::new("test-yield")).expect("ipc");
        let layouts = ipc.layout_subscriber().expect("layout sub");
        let status = ipc.alignment_subscriber().expect("status sub");
        let dir = std::env::temp_dir().join(format!("layoutd-unit-yield-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let mut lp = EngineLoop {
            config,
            shared: Arc::new(Shared::new(Arc::new(AtomicBool::new(false)))),
            state_path: dir.join("state.json"),
            saver: Saver::spawn(dir.join("state.json")),
            pipeline: KeyframeStage::new(params.clone(), None),
            last_stamp_ns: 0,
            stale_bits: 0,
            frame: MapFrame::new_session(),
            map: MapKeeper::new(None),
            last_plan: None,
            layouts_skipped: 0,
            labels_skipped: 0,
        };
        let received = |layouts: &layoutd_ipc::transport::LayoutSubscriber<IpcService>| {
            let mut ids = Vec::new();
            while let Some(s) = layouts.receive().expect("receive") {
                ids.push(s.payload().keyframe_id);
            }
            ids
        };
        let (tx, rx) = crossbeam_channel::bounded(N);
        // The first four queued at once: three have a keyframe behind them.
        for c in cands.iter().take(4) {
            tx.send(c.clone()).expect("queue");
        }
        let mut published = Vec::new();
        while let Ok(c) = rx.try_recv() {
            lp.keyframe(&c, &mut out, &rx);
            published.extend(received(&layouts));
        }
        assert_eq!(lp.layouts_skipped, 3);
        assert_eq!(published, vec![3], "only the keyframe with none behind it");
        // One at a time: never behind, never skipped.
        for c in cands.iter().skip(4) {
            tx.send(c.clone()).expect("queue");
            let c = rx.try_recv().expect("queued");
            lp.keyframe(&c, &mut out, &rx);
            published.extend(received(&layouts));
        }
        assert_eq!(lp.layouts_skipped, 3);
        assert_eq!(published, vec![3, 4, 5]);
        let mut last = None;
        while let Some(s) = status.receive().expect("status") {
            last = Some(*s.payload());
        }
        let last = last.expect("a status per keyframe");
        assert_eq!(last.layouts_skipped, 3);
        assert_eq!(last.labels_skipped, lp.labels_skipped);

        // The map does not depend on the skips.
        let mut plain = KeyframeStage::new(params, None);
        for c in &cands {
            let f = c.frame.as_ref().map(|f| FrameRef {
                pixels: &f.pixels,
                width: f.width,
                height: f.height,
            });
            plain.process(&c.keyframe, f, false, |_| {});
        }
        assert_eq!(
            plain.persisted_state().walls,
            lp.pipeline.persisted_state().walls
        );
        assert_eq!(
            plain.persisted_state().alignment,
            lp.pipeline.persisted_state().alignment
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
