//! The running bridge: a Zenoh session, one ROS 2 publisher (a Zenoh
//! publisher and its `MP` liveliness token) per allowed topic, the node's
//! `NN` token, and one thread per layoutd service it reads.
//!
//! Why it never slows layoutd: it is one more iceoryx2 subscriber, and
//! iceoryx2 publishers never block on subscribers (a slow one loses its
//! oldest samples; the bridge counts them from the sequence numbers). On the
//! Zenoh side every put uses `CongestionControl::Drop`: a slow or cut link
//! drops samples instead of blocking a thread, and a put while no subscriber
//! matches is counted (`unmatched`). Zenoh re-establishes the configured
//! links by itself, so delivery resumes when a link returns, without a
//! restart.
//!
//! The daemon's control service is offered as ROS 2 services of the node
//! (`~/status`, `~/realign`, [`crate::service`]), answered by a thread of
//! their own so a slow daemon answer never holds a publisher.

use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use layoutd_config::{BridgeConfig, IpcConfig, ScanFormat, ZenohMode};
use layoutd_ipc::transport::{Ipc, IpcError, IpcOptions, SignalHandlingMode, WaitOutcome};
use layoutd_ipc::ControlCommand;
use zenoh::qos::CongestionControl;
use zenoh::Wait;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig};

use crate::convert::{self, BridgeCounts, Clock};
use crate::idl;
use crate::keys::{self, NodeInfo, Qos};
use crate::msgs::{self, RosMessage};
use crate::rate::RateLimiter;
use crate::service::{ControlLoop, Pending, ServiceInfo};

/// Errors starting the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The Zenoh configuration was refused.
    #[error("Zenoh configuration {key}: {message}")]
    ZenohConfig {
        /// The Zenoh config key.
        key: &'static str,
        /// Zenoh's words.
        message: String,
    },
    /// The Zenoh session did not open (an endpoint that cannot be listened on...).
    #[error("cannot open the Zenoh session: {0}")]
    Open(String),
    /// A publisher or token could not be declared.
    #[error("cannot declare {what} {key}: {message}")]
    Declare {
        /// "publisher" or "liveliness token".
        what: &'static str,
        /// Its key expression.
        key: String,
        /// Zenoh's words.
        message: String,
    },
    /// A ROS name from the config that is not one.
    #[error(transparent)]
    Name(#[from] keys::NameError),
    /// A message type without a definition (a build defect).
    #[error(transparent)]
    Idl(#[from] idl::IdlError),
    /// A reader thread could not be started.
    #[error("cannot start the {0} thread: {1}")]
    Thread(&'static str, std::io::Error),
}

/// Counters shared by the threads.
#[derive(Debug, Default)]
pub struct Counters {
    /// layoutd messages lost before the bridge read them (sequence gaps).
    pub lost: AtomicU64,
    /// Puts while no subscriber matched.
    pub unmatched: AtomicU64,
    /// Messages left out by the rate limits.
    pub rate_limited: AtomicU64,
    /// Messages put.
    pub published: AtomicU64,
    /// Messages that could not be converted or encoded (logged).
    pub failed: AtomicU64,
    /// layoutd messages read.
    pub received: AtomicU64,
    /// Service requests answered.
    pub requests: AtomicU64,
    /// Service requests refused (no rmw_zenoh attachment, not the request type).
    pub refused: AtomicU64,
}

impl Counters {
    /// A snapshot.
    pub fn snapshot(&self) -> BridgeCounts {
        BridgeCounts {
            lost: self.lost.load(Ordering::Relaxed),
            unmatched: self.unmatched.load(Ordering::Relaxed),
            rate_limited: self.rate_limited.load(Ordering::Relaxed),
            published: self.published.load(Ordering::Relaxed),
        }
    }
}

enum ZPublisher {
    Plain(zenoh::pubsub::Publisher<'static>),
    Cached(AdvancedPublisher<'static>),
}

/// One ROS 2 publisher.
pub struct Output {
    /// Relative topic name (`scan`).
    pub name: &'static str,
    /// Fully qualified topic (`/robot1/scan`).
    pub topic: String,
    /// Its key expression.
    pub key: String,
    /// Its `MP` liveliness token's key.
    pub token_key: String,
    publisher: ZPublisher,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; 16],
    sequence: AtomicI64,
    limiter: Mutex<RateLimiter>,
    counters: Arc<Counters>,
}

impl Output {
    /// Whether the rate limit lets a message out now (counted when not).
    fn admit(&self) -> bool {
        let ok = self
            .limiter
            .lock()
            .map(|mut l| l.admit(Instant::now()))
            .unwrap_or(true);
        if !ok {
            self.counters.rate_limited.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }

    /// Encodes and puts `msg` (stamped `stamp` in the attachment).
    fn put<M: RosMessage>(&self, msg: &M, stamp: &msgs::Time) {
        let bytes = match msgs::encode(msg) {
            Ok(b) => b,
            Err(e) => {
                self.counters.failed.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("{}: {e}", self.topic);
                return;
            }
        };
        let seq = self.sequence.fetch_add(1, Ordering::Relaxed) + 1;
        let unix_ns = i64::try_from(stamp.unix_ns()).unwrap_or(i64::MAX);
        let attachment = keys::attachment(seq, unix_ns, &self.gid).to_vec();
        let (matched, result) = match &self.publisher {
            ZPublisher::Plain(p) => (
                p.matching_status()
                    .wait()
                    .map(|m| m.matching())
                    .unwrap_or(true),
                p.put(bytes).attachment(attachment).wait(),
            ),
            ZPublisher::Cached(p) => (
                p.matching_status()
                    .wait()
                    .map(|m| m.matching())
                    .unwrap_or(true),
                p.put(bytes).attachment(attachment).wait(),
            ),
        };
        match result {
            Ok(()) => {
                self.counters.published.fetch_add(1, Ordering::Relaxed);
                if !matched {
                    self.counters.unmatched.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e) => {
                self.counters.failed.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("{}: put failed: {e}", self.topic);
            }
        }
    }

    /// Rate-limits, then puts.
    fn publish<M: RosMessage>(&self, msg: &M, stamp: &msgs::Time) {
        if self.admit() {
            self.put(msg, stamp);
        }
    }
}

/// The Zenoh configuration of `[bridge]`.
pub fn zenoh_config(cfg: &BridgeConfig) -> Result<zenoh::Config, BridgeError> {
    let mut z = zenoh::Config::default();
    let mut set = |key: &'static str, value: String| {
        z.insert_json5(key, &value)
            .map_err(|e| BridgeError::ZenohConfig {
                key,
                message: e.to_string(),
            })
    };
    let mode = match cfg.mode {
        ZenohMode::Peer => "\"peer\"",
        ZenohMode::Client => "\"client\"",
        ZenohMode::Router => "\"router\"",
    };
    set("mode", mode.into())?;
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    set("connect/endpoints", list(&cfg.connect))?;
    set("listen/endpoints", list(&cfg.listen))?;
    set(
        "scouting/multicast/enabled",
        cfg.multicast_scouting.to_string(),
    )?;
    // Keep trying the configured endpoints, at start and after a link drops,
    // at most every 2 s: a robot comes back into Wi-Fi range by itself.
    set("connect/timeout_ms", "-1".into())?;
    set("connect/exit_on_failure", "false".into())?;
    set(
        "connect/retry",
        "{ period_init_ms: 250, period_max_ms: 2000, period_increase_factor: 2 }".into(),
    )?;
    // The advanced publishers of TRANSIENT_LOCAL topics order their cache by
    // timestamp (rmw_zenoh's session config enables timestamping as well).
    set("timestamping/enabled", "true".into())?;
    Ok(z)
}

/// Service requests that may wait for the control thread.
const SERVICE_QUEUE: usize = 16;

/// What a running bridge shares with its threads.
struct Shared {
    cfg: BridgeConfig,
    ipc: IpcConfig,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    /// The daemon's last `mono_to_unix_ns`; `i64::MIN` until one arrived.
    offset_ns: AtomicI64,
    outputs: Vec<Output>,
    services: Vec<ServiceInfo>,
    /// The queryables' requests, taken by the control thread.
    pending: Mutex<Option<Receiver<Pending>>>,
}

impl Shared {
    fn output(&self, name: &str) -> Option<&Output> {
        self.outputs.iter().find(|o| o.name == name)
    }

    fn clock(&self) -> Clock {
        let v = self.offset_ns.load(Ordering::Relaxed);
        Clock {
            daemon_offset_ns: (v != i64::MIN).then_some(v),
        }
    }

    fn set_offset(&self, offset: i64) {
        self.offset_ns.store(offset, Ordering::Relaxed);
    }
}

/// A running bridge.
pub struct Bridge {
    session: zenoh::Session,
    shared: Arc<Shared>,
    _node_token: zenoh::liveliness::LivelinessToken,
    node_token_key: String,
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _service_tokens: Vec<zenoh::liveliness::LivelinessToken>,
    threads: Vec<(&'static str, JoinHandle<Result<(), IpcError>>)>,
}

/// Topic name, ROS type, QoS of each output.
fn outputs_of(cfg: &BridgeConfig) -> Vec<(&'static str, &'static str, &'static str, Qos)> {
    let t = &cfg.topics;
    let scan_type = match cfg.scan_format {
        ScanFormat::LaserScan => msgs::LaserScan::TYPE_NAME,
        ScanFormat::PointCloud2 => msgs::PointCloud2::TYPE_NAME,
    };
    let all = [
        ("scan", "scan", scan_type, Qos::DEFAULT, t.scan.enabled),
        (
            "odom",
            "odom",
            msgs::Odometry::TYPE_NAME,
            Qos::DEFAULT,
            t.odom.enabled,
        ),
        (
            "pose",
            "pose",
            msgs::PoseWithCovarianceStamped::TYPE_NAME,
            Qos::DEFAULT,
            t.pose.enabled,
        ),
        (
            "tf",
            "tf",
            msgs::TFMessage::TYPE_NAME,
            Qos {
                depth: 100,
                ..Qos::DEFAULT
            },
            t.tf.enabled,
        ),
        (
            "tf_static",
            "tf_static",
            msgs::TFMessage::TYPE_NAME,
            Qos::STATIC,
            t.tf_static.enabled,
        ),
        (
            "map",
            "map",
            msgs::OccupancyGrid::TYPE_NAME,
            Qos::STATIC,
            t.map.enabled,
        ),
        (
            "walls",
            "walls",
            msgs::MarkerArray::TYPE_NAME,
            Qos::DEFAULT,
            t.walls.enabled,
        ),
        (
            "diagnostics",
            "diagnostics",
            msgs::DiagnosticArray::TYPE_NAME,
            Qos::DEFAULT,
            t.diagnostics.enabled,
        ),
        (
            "image",
            "image/compressed",
            msgs::CompressedImage::TYPE_NAME,
            Qos::DEFAULT,
            t.image.enabled,
        ),
    ];
    all.into_iter()
        .filter(|o| o.4)
        .map(|(n, topic, ty, q, _)| (n, topic, ty, q))
        .collect()
}

fn rate_of(cfg: &BridgeConfig, name: &str) -> f64 {
    cfg.topics
        .all()
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| t.max_rate_hz)
        .unwrap_or(0.0)
}

impl Bridge {
    /// Opens the Zenoh session, declares the node and its publishers and
    /// starts reading layoutd's services under `ipc.root`.
    pub fn start(
        cfg: &BridgeConfig,
        ipc: &IpcConfig,
        stop: Arc<AtomicBool>,
    ) -> Result<Bridge, BridgeError> {
        if !cfg.robot.is_empty() {
            keys::check_relative_name("namespace", &cfg.robot)?;
        }
        let session = zenoh::open(zenoh_config(cfg)?)
            .wait()
            .map_err(|e| BridgeError::Open(e.to_string()))?;
        let node = NodeInfo {
            domain_id: cfg.domain_id,
            session_id: session.zid().to_string(),
            node_id: 0,
            namespace: cfg.robot.clone(),
            name: cfg.node_name.clone(),
            enclave: String::new(),
        };
        let node_token_key = node.node_token();
        let node_token = declare_token(&session, &node_token_key)?;
        let counters = Arc::new(Counters::default());
        let mut outputs = Vec::new();
        for (i, (name, rel, ty, qos)) in outputs_of(cfg).into_iter().enumerate() {
            let topic = keys::qualify(&cfg.robot, rel);
            let hash = idl::type_hash(ty)?;
            let dds = idl::dds_type_name(ty);
            let key = keys::topic_key(cfg.domain_id, &topic, &dds, &hash);
            let token_key = node.publisher_token(i as u32 + 1, &topic, &dds, &hash, &qos);
            let declare_err = |e: zenoh::Error| BridgeError::Declare {
                what: "publisher",
                key: key.clone(),
                message: e.to_string(),
            };
            let publisher = if qos.durability == keys::Durability::TransientLocal {
                // rmw_zenoh's TRANSIENT_LOCAL: an advanced publisher with a
                // cache of `depth` samples that late subscribers query.
                ZPublisher::Cached(
                    session
                        .declare_publisher(key.clone())
                        .congestion_control(CongestionControl::Drop)
                        .cache(CacheConfig::default().max_samples(qos.depth as usize))
                        .publisher_detection()
                        .wait()
                        .map_err(declare_err)?,
                )
            } else {
                ZPublisher::Plain(
                    session
                        .declare_publisher(key.clone())
                        .congestion_control(CongestionControl::Drop)
                        .wait()
                        .map_err(declare_err)?,
                )
            };
            let token = declare_token(&session, &token_key)?;
            tracing::info!("publishing {topic} ({ty}) on {key}");
            outputs.push(Output {
                name,
                topic,
                gid: keys::gid(&token_key),
                key,
                token_key,
                publisher,
                _token: token,
                sequence: AtomicI64::new(0),
                limiter: Mutex::new(RateLimiter::new(rate_of(cfg, name))),
                counters: counters.clone(),
            });
        }
        // The control services, entity ids after the publishers'.
        // Requests wait for the control thread in a bounded queue: a flood
        // of queries is refused with an error reply instead of growing it.
        let (tx, rx) = mpsc::sync_channel::<Pending>(SERVICE_QUEUE);
        let mut services = Vec::new();
        let mut queryables = Vec::new();
        let mut service_tokens = Vec::new();
        let wanted = [
            ("status", ControlCommand::Status, cfg.services.status),
            ("realign", ControlCommand::Realign, cfg.services.realign),
        ];
        let ty = msgs::TRIGGER_SERVICE;
        let (dds, hash) = (idl::dds_type_name(ty), idl::type_hash(ty)?);
        for (name, command, _) in wanted.into_iter().filter(|w| w.2) {
            let index = services.len();
            let fq_name = node.private_name(name);
            let key = keys::topic_key(cfg.domain_id, &fq_name, &dds, &hash);
            let entity_id = (outputs.len() + index) as u32 + 1;
            let token_key =
                node.service_token(entity_id, &fq_name, &dds, &hash, &keys::Qos::SERVICES);
            let tx = tx.clone();
            let refused = counters.clone();
            let busy_name = fq_name.clone();
            // rmw_zenoh declares its service queryables complete.
            let queryable = session
                .declare_queryable(key.clone())
                .complete(true)
                .callback(move |q| match tx.try_send((index, q)) {
                    Ok(()) => {}
                    Err(mpsc::TrySendError::Full((_, q))) => {
                        refused.refused.fetch_add(1, Ordering::Relaxed);
                        let why = format!(
                            "{busy_name}: {SERVICE_QUEUE} requests already wait for layoutd; try again"
                        );
                        let _ = q.reply_err(why).wait();
                    }
                    // The control thread is gone only at shutdown.
                    Err(mpsc::TrySendError::Disconnected(_)) => {}
                })
                .wait()
                .map_err(|e| BridgeError::Declare {
                    what: "queryable",
                    key: key.clone(),
                    message: e.to_string(),
                })?;
            service_tokens.push(declare_token(&session, &token_key)?);
            queryables.push(queryable);
            tracing::info!("serving {fq_name} ({ty}) on {key}");
            services.push(ServiceInfo {
                name,
                fq_name,
                key,
                token_key,
                command,
            });
        }
        let shared = Arc::new(Shared {
            cfg: cfg.clone(),
            ipc: ipc.clone(),
            counters,
            stop,
            offset_ns: AtomicI64::new(i64::MIN),
            outputs,
            services,
            pending: Mutex::new(Some(rx)),
        });
        let mut bridge = Bridge {
            session,
            shared,
            _node_token: node_token,
            node_token_key,
            _queryables: queryables,
            _service_tokens: service_tokens,
            threads: Vec::new(),
        };
        let want = |names: &[&str]| names.iter().any(|n| bridge.shared.output(n).is_some());
        let mut readers: Vec<(&'static str, Reader)> = Vec::new();
        if want(&["scan"]) {
            readers.push(("scan", read_scans));
        }
        if want(&["odom", "pose", "tf", "tf_static"]) {
            readers.push(("pose", read_poses));
        }
        if want(&["map", "walls"]) {
            readers.push(("layout", read_layouts));
        }
        // The status carries the clock offset: read it even when the
        // diagnostics topic is off.
        readers.push(("alignment", read_status));
        if want(&["image"]) {
            readers.push(("frame", read_frames));
        }
        if !bridge.shared.services.is_empty() {
            readers.push(("control", serve_control));
        }
        for (name, f) in readers {
            let shared = bridge.shared.clone();
            let handle = std::thread::Builder::new()
                .name(format!("bridge-{name}"))
                .spawn(move || f(&shared))
                .map_err(|e| BridgeError::Thread(name, e))?;
            bridge.threads.push((name, handle));
        }
        Ok(bridge)
    }

    /// The Zenoh session's id.
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// The node's liveliness token key.
    pub fn node_token(&self) -> &str {
        &self.node_token_key
    }

    /// The publishers.
    pub fn outputs(&self) -> &[Output] {
        &self.shared.outputs
    }

    /// The ROS 2 services.
    pub fn services(&self) -> &[ServiceInfo] {
        &self.shared.services
    }

    /// The counters.
    pub fn counters(&self) -> &Counters {
        &self.shared.counters
    }

    /// Whether a reader thread has ended (with its error, which is logged).
    pub fn failed_reader(&self) -> Option<&'static str> {
        self.threads
            .iter()
            .find(|(_, h)| h.is_finished())
            .map(|(n, _)| *n)
    }

    /// Stops the readers and closes the session (its tokens disappear, so
    /// ROS 2 graphs drop the node at once).
    pub fn shutdown(self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for (name, h) in self.threads {
            match h.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => tracing::error!("{name} reader: {e}"),
                Err(_) => tracing::error!("{name} reader panicked"),
            }
        }
        drop(self.shared);
        if let Err(e) = self.session.close().wait() {
            tracing::warn!("closing the Zenoh session: {e}");
        }
    }
}

fn declare_token(
    session: &zenoh::Session,
    key: &str,
) -> Result<zenoh::liveliness::LivelinessToken, BridgeError> {
    session
        .liveliness()
        .declare_token(key.to_string())
        .wait()
        .map_err(|e| BridgeError::Declare {
            what: "liveliness token",
            key: key.to_string(),
            message: e.to_string(),
        })
}

/// A reader thread's body.
type Reader = fn(&Shared) -> Result<(), IpcError>;

/// How long a reader waits before looking at the stop flag again.
const WAIT_SLICE: Duration = Duration::from_millis(100);

fn open_ipc(shared: &Shared, name: &str) -> Result<Ipc, IpcError> {
    let options = IpcOptions::new(&format!("layoutd-bridge-{name}"))
        .iceoryx2_config(shared.ipc.iceoryx2_config.as_deref())
        .signal_handling(SignalHandlingMode::Disabled);
    Ipc::open_with(&shared.ipc.root, &options)
}

/// Counts a gap in a sequence that should rise by one.
fn count_gap(shared: &Shared, last: &mut Option<u64>, now: u64) {
    if let Some(prev) = *last {
        if now > prev + 1 {
            shared
                .counters
                .lost
                .fetch_add(now - prev - 1, Ordering::Relaxed);
        }
    }
    *last = Some(now);
}

macro_rules! reader_loop {
    ($shared:expr, $sub:expr, |$s:ident| $body:block) => {{
        let sub = $sub;
        while !$shared.stop.load(Ordering::Relaxed) {
            while let Some($s) = sub.receive()? {
                $shared.counters.received.fetch_add(1, Ordering::Relaxed);
                $body
            }
            match sub.wait(WAIT_SLICE)? {
                WaitOutcome::Ready | WaitOutcome::TimedOut => {}
                WaitOutcome::Interrupted | WaitOutcome::TerminationRequested => {}
            }
        }
        Ok(())
    }};
}

fn read_scans(shared: &Shared) -> Result<(), IpcError> {
    let ipc = open_ipc(shared, "scan")?;
    let Some(out) = shared.output("scan") else {
        return Ok(());
    };
    let cfg = &shared.cfg;
    let mut last = None;
    reader_loop!(shared, ipc.scan_subscriber()?, |s| {
        let h = *s.user_header();
        count_gap(shared, &mut last, h.sequence);
        if !out.admit() {
            continue;
        }
        let clock = shared.clock();
        match cfg.scan_format {
            ScanFormat::LaserScan => {
                let m = convert::laser_scan(
                    &h,
                    s.payload(),
                    &clock,
                    &cfg.frames.laser,
                    cfg.range_min_m as f32,
                    cfg.range_max_m as f32,
                );
                out.put(&m, &m.header.stamp);
            }
            ScanFormat::PointCloud2 => {
                let m = convert::point_cloud(&h, s.payload(), &clock, &cfg.frames.laser);
                out.put(&m, &m.header.stamp);
            }
        }
    })
}

fn read_poses(shared: &Shared) -> Result<(), IpcError> {
    let ipc = open_ipc(shared, "pose")?;
    let f = &shared.cfg.frames;
    let mut last = None;
    let mut static_epoch: Option<(u64, u64)> = None;
    reader_loop!(shared, ipc.pose_subscriber()?, |s| {
        let p = *s.payload();
        shared.set_offset(p.mono_to_unix_ns);
        count_gap(shared, &mut last, p.keyframe_id);
        if let Some(o) = shared.output("odom") {
            let m = convert::odometry(&p, &f.map, &f.laser);
            o.publish(&m, &m.header.stamp);
        }
        if let Some(o) = shared.output("pose") {
            let m = convert::pose_stamped(&p, &f.map);
            o.publish(&m, &m.header.stamp);
        }
        if let Some(o) = shared.output("tf") {
            let m = convert::tf_map_laser(&p, &f.map, &f.laser);
            o.publish(&m, &m.transforms[0].header.stamp);
        }
        if let Some(o) = shared.output("tf_static") {
            // Once per alignment epoch (and map), while the camera pose is valid.
            if static_epoch != Some((p.epoch, p.map_id)) {
                if let Some(m) = convert::tf_laser_camera(&p, &f.laser, &f.camera) {
                    static_epoch = Some((p.epoch, p.map_id));
                    o.publish(&m, &m.transforms[0].header.stamp);
                }
            }
        }
    })
}

fn read_layouts(shared: &Shared) -> Result<(), IpcError> {
    let ipc = open_ipc(shared, "layout")?;
    let cfg = &shared.cfg;
    reader_loop!(shared, ipc.layout_subscriber()?, |s| {
        let l = s.payload();
        let offset = shared.clock().offset_ns();
        if let Some(o) = shared.output("map") {
            if o.admit() {
                let m = convert::occupancy_grid(l, offset, &cfg.frames.map, cfg.map_resolution_m);
                o.put(&m, &m.header.stamp);
            }
        }
        if let Some(o) = shared.output("walls") {
            if o.admit() {
                let m = convert::wall_markers(l, offset, &cfg.frames.map);
                let stamp = convert::ros_time(l.stamp_ns, offset);
                o.put(&m, &stamp);
            }
        }
    })
}

fn read_status(shared: &Shared) -> Result<(), IpcError> {
    let ipc = open_ipc(shared, "alignment")?;
    reader_loop!(shared, ipc.alignment_subscriber()?, |s| {
        let st = *s.payload();
        shared.set_offset(st.mono_to_unix_ns);
        if let Some(o) = shared.output("diagnostics") {
            let m = convert::diagnostics(&st, &shared.counters.snapshot(), &shared.cfg.robot);
            o.publish(&m, &m.header.stamp);
        }
    })
}

fn read_frames(shared: &Shared) -> Result<(), IpcError> {
    let ipc = open_ipc(shared, "frame")?;
    let Some(out) = shared.output("image") else {
        return Ok(());
    };
    let cfg = &shared.cfg;
    reader_loop!(shared, ipc.frame_subscriber()?, |s| {
        if !out.admit() {
            continue;
        }
        let h = *s.user_header();
        let len = (h.payload_len as usize).min(s.payload().len());
        match convert::compressed_image(
            &h,
            &s.payload()[..len],
            &shared.clock(),
            &cfg.frames.camera,
            cfg.image_scale,
            cfg.jpeg_quality.min(100) as u8,
        ) {
            Ok(m) => out.put(&m, &m.header.stamp),
            Err(e) => {
                shared.counters.failed.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("{e}");
            }
        }
    })
}

/// The control thread: answers the services' requests with the daemon's
/// control service, one at a time.
fn serve_control(shared: &Shared) -> Result<(), IpcError> {
    let Some(rx) = shared.pending.lock().ok().and_then(|mut p| p.take()) else {
        return Ok(());
    };
    let ipc = open_ipc(shared, "control")?;
    let client = ipc.control_client()?;
    let serve = ControlLoop {
        services: &shared.services,
        timeout: Duration::from_secs_f64(shared.cfg.services.timeout_s.clamp(0.01, 60.0)),
        answered: &shared.counters.requests,
        refused: &shared.counters.refused,
    };
    serve.run(&rx, &shared.stop, WAIT_SLICE, |command, timeout| {
        client.request(command, timeout)
    });
    Ok(())
}
