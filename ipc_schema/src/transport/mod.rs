//! The transport: the one place that knows how layoutd's iceoryx2 services
//! are set up. Every driver, the daemon and `layoutctl` open their ports here,
//! so the settings (slice sizes, buffers, history, overflow, attributes, event
//! ids) are written once and always agree.
//!
//! ```no_run
//! use layoutd_ipc::transport::{Ipc, IpcOptions};
//! use layoutd_ipc::ScanHeader;
//! # fn main() -> Result<(), layoutd_ipc::transport::IpcError> {
//! let ipc = Ipc::open_with("layoutd", &IpcOptions::new("rplidar-driver"))?;
//! let scans = ipc.scan_publisher()?;
//! let mut loan = scans.loan(1600)?;
//! *loan.header_mut() = ScanHeader { sample_count: 1600, ..Default::default() };
//! let sample = loan.write_from_fn(|_| Default::default());
//! sample.send()?;
//! # Ok(()) }
//! ```
//!
//! What is fixed here (see [`settings`] for the numbers and their memory):
//! - every publish-subscribe service is paired with an event service of the
//!   same name; publishers announce each sample ([`EVENT_SAMPLE`]) and
//!   iceoryx2 announces publishers appearing, leaving and found dead;
//! - safe overflow everywhere: publishing never blocks on a slow subscriber,
//!   the subscriber loses its oldest sample instead;
//! - slices use a static allocation strategy with a maximum fixed when the
//!   publisher is created (frames: `width x height x bytes_per_pixel`);
//! - every service carries the attribute `layoutd.schema = SCHEMA_VERSION`
//!   and is opened with a verifier requiring it; a mismatch becomes
//!   [`IpcError::SchemaMismatch`] naming both versions and the service;
//! - stale resources of dead nodes (a SIGKILLed driver) are removed when a
//!   process opens its [`Ipc`], so a restarted process can take its services
//!   over;
//! - iceoryx2's own SIGINT/SIGTERM handling is off by default
//!   ([`IpcOptions::signal_handling`]) because layoutd's processes handle
//!   signals themselves.
//!
//! Ports of `ipc::Service` are not `Send` (iceoryx2's single-threaded policy):
//! create them on the thread that uses them, or use
//! [`IpcThreadsafe`] (`ipc_threadsafe::Service`) when one must cross threads.

mod control;
pub mod diagnose;
mod error;
mod inspect;
mod map;
mod pubsub;
pub mod settings;

use core::fmt::Debug;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeCreationFailure, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
use iceoryx2::service::static_config::StaticConfig;

pub use control::{ControlClient, ControlServer};
pub use error::{IpcError, SchemaMismatch};
pub use inspect::{NodeInfo, NodeLiveness, ServiceInfo};
pub use map::{MapClient, MapServer};
pub use pubsub::{
    Announcements, SliceLoan, SlicePublisher, SliceSample, SliceSubscriber, StructPublisher,
    StructSubscriber, WaitOutcome,
};
pub use settings::{
    settings, ControlSettings, FrameGeometry, ServiceSettings, CONTROL_SETTINGS, CONTROL_TIMEOUT,
    EVENT_CONTROL_REQUEST, EVENT_CONTROL_RESPONSE, EVENT_PUBLISHER_CONNECTED, EVENT_PUBLISHER_DEAD,
    EVENT_PUBLISHER_DISCONNECTED, EVENT_SAMPLE, SCAN_MAX_SAMPLES, SCHEMA_ATTRIBUTE_KEY,
};

pub use iceoryx2::prelude::SignalHandlingMode;
pub use iceoryx2::sample::Sample;
pub use iceoryx2::sample_mut::SampleMut;
pub use iceoryx2::service::ipc::Service as IpcService;
pub use iceoryx2::service::ipc_threadsafe::Service as IpcThreadsafeService;

use crate::names::{service_name, Topic};
use crate::{
    AlignedPose, AlignmentStatus, FrameHeader, LabelsHeader, Layout, LidarSample, ScanHeader,
    SCHEMA_VERSION,
};

/// Scan publisher: [`ScanHeader`] + `[LidarSample]`.
pub type ScanPublisher<S = IpcService> = SlicePublisher<S, ScanHeader, LidarSample>;
/// Scan subscriber.
pub type ScanSubscriber<S = IpcService> = SliceSubscriber<S, ScanHeader, LidarSample>;
/// Frame publisher: [`FrameHeader`] + `[u8]`.
pub type FramePublisher<S = IpcService> = SlicePublisher<S, FrameHeader, u8>;
/// Frame subscriber.
pub type FrameSubscriber<S = IpcService> = SliceSubscriber<S, FrameHeader, u8>;
/// Labels publisher: [`LabelsHeader`] + `[u8]`.
pub type LabelsPublisher<S = IpcService> = SlicePublisher<S, LabelsHeader, u8>;
/// Labels subscriber.
pub type LabelsSubscriber<S = IpcService> = SliceSubscriber<S, LabelsHeader, u8>;
/// Pose publisher.
pub type PosePublisher<S = IpcService> = StructPublisher<S, AlignedPose>;
/// Pose subscriber.
pub type PoseSubscriber<S = IpcService> = StructSubscriber<S, AlignedPose>;
/// Layout publisher.
pub type LayoutPublisher<S = IpcService> = StructPublisher<S, Layout>;
/// Layout subscriber.
pub type LayoutSubscriber<S = IpcService> = StructSubscriber<S, Layout>;
/// Alignment status publisher.
pub type AlignmentPublisher<S = IpcService> = StructPublisher<S, AlignmentStatus>;
/// Alignment status subscriber.
pub type AlignmentSubscriber<S = IpcService> = StructSubscriber<S, AlignmentStatus>;

/// A publish-subscribe service and its paired event service.
type PairedServices<S, P, H> = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, P, H>,
    EventFactory<S>,
);

/// How to open an [`Ipc`].
#[derive(Debug, Clone)]
pub struct IpcOptions {
    /// iceoryx2 node name, shown by `layoutctl services` (e.g. "rplidar-driver").
    pub node_name: String,
    /// iceoryx2 config file (e.g. `/etc/layoutd/iceoryx2.toml` moving the root
    /// path under /run); `None`: iceoryx2's built-in defaults. Never searched
    /// relative to the working directory.
    pub iceoryx2_config: Option<PathBuf>,
    /// iceoryx2's SIGINT/SIGTERM handling in waits. Default
    /// [`SignalHandlingMode::Disabled`]: the process installs its own
    /// handlers (signal-hook, sd-notify) and iceoryx2 must not.
    pub signal_handling: SignalHandlingMode,
}

impl IpcOptions {
    /// Options with a node name, default config, iceoryx2 signal handling off.
    pub fn new(node_name: &str) -> Self {
        Self {
            node_name: node_name.to_string(),
            iceoryx2_config: None,
            signal_handling: SignalHandlingMode::Disabled,
        }
    }

    /// Options named after the running executable.
    pub fn from_executable() -> Self {
        let name = std::env::current_exe()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "layoutd-process".to_string());
        Self::new(&name)
    }

    /// Sets the iceoryx2 config file.
    pub fn iceoryx2_config(mut self, path: Option<&Path>) -> Self {
        self.iceoryx2_config = path.map(Path::to_path_buf);
        self
    }

    /// Sets iceoryx2's signal handling (enable it only in processes that
    /// install no handlers of their own, e.g. `layoutctl echo`).
    pub fn signal_handling(mut self, mode: SignalHandlingMode) -> Self {
        self.signal_handling = mode;
        self
    }
}

/// What was cleaned when the [`Ipc`] was opened.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed: (name, pid).
    pub cleaned: Vec<(String, i32)>,
    /// Dead nodes that could not be cleaned (permissions, another cleaner).
    pub failed: Vec<(String, i32)>,
}

/// An iceoryx2 node under a layoutd service root, with the typed ports of
/// every topic.
#[derive(Debug)]
pub struct Ipc<S: Service = IpcService> {
    node: Node<S>,
    root: String,
    signal_handling: SignalHandlingMode,
    cleanup: CleanupReport,
}

/// An [`Ipc`] whose ports are `Send` (`ipc_threadsafe::Service`, a mutex per port).
pub type IpcThreadsafe = Ipc<IpcThreadsafeService>;

impl Ipc<IpcService> {
    /// Opens a node named after the executable under `root`, with an
    /// optional iceoryx2 config file. Cleans stale nodes of dead processes
    /// first.
    pub fn open(root: &str, iceoryx2_config: Option<&Path>) -> Result<Self, IpcError> {
        Self::open_service(
            root,
            &IpcOptions::from_executable().iceoryx2_config(iceoryx2_config),
        )
    }

    /// Opens a node with explicit options.
    pub fn open_with(root: &str, options: &IpcOptions) -> Result<Self, IpcError> {
        Self::open_service(root, options)
    }
}

/// Loads an iceoryx2 config file (or the built-in defaults).
pub fn load_iceoryx2_config(path: Option<&Path>) -> Result<Config, IpcError> {
    let Some(path) = path else {
        return Ok(Config::default());
    };
    let fp = FilePath::new(path.as_os_str().as_bytes()).map_err(|e| IpcError::Config {
        path: path.to_path_buf(),
        reason: format!("not a valid iceoryx2 file path ({e:?})"),
    })?;
    Config::from_file(&fp).map_err(|e| IpcError::Config {
        path: path.to_path_buf(),
        reason: format!("{e:?}"),
    })
}

impl<S: Service> Ipc<S> {
    /// Opens a node for any iceoryx2 service variant (e.g. [`IpcThreadsafe`]).
    pub fn open_service(root: &str, options: &IpcOptions) -> Result<Self, IpcError> {
        let config = load_iceoryx2_config(options.iceoryx2_config.as_deref())?;
        // Validate the root as a service name early.
        to_service_name(&service_name(root, Topic::Scan))?;
        // iceoryx2 falls back to its global config in a few places (cleaning a
        // dead node whose details are unreadable); make that ours too.
        let explicit = match options.iceoryx2_config.as_deref() {
            Some(path) => FilePath::new(path.as_os_str().as_bytes())
                .ok()
                .and_then(|fp| Config::setup_global_config_from_file(&fp).ok())
                .is_some_and(|global| *global == config),
            None => false,
        };
        let cleanup = clean_dead_nodes::<S>(&config, explicit);
        let mut config = config;
        if !explicit {
            // iceoryx2's own full scans at node creation/destruction would
            // reach for the working directory's config for detail-less dead
            // nodes; the scan above replaces them.
            config.global.node.cleanup_dead_nodes_on_creation = false;
            config.global.node.cleanup_dead_nodes_on_destruction = false;
        }
        let name = NodeName::new(&options.node_name).map_err(|e| IpcError::Name {
            what: "node",
            name: options.node_name.clone(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(options.signal_handling)
            .create::<S>()
            .map_err(|e| IpcError::Node {
                name: options.node_name.clone(),
                reason: match e {
                    NodeCreationFailure::InsufficientPermissions => format!(
                        "insufficient permissions under {} (iceoryx2 grants access to the owner only: run every layoutd process as the same user)",
                        config.global.root_path()
                    ),
                    other => format!("{other:?}"),
                },
            })?;
        tracing::debug!(node = %options.node_name, root, "iceoryx2 node created");
        Ok(Self {
            node,
            root: root.to_string(),
            signal_handling: options.signal_handling,
            cleanup,
        })
    }

    /// The service root.
    pub fn root(&self) -> &str {
        &self.root
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<S> {
        &self.node
    }

    /// The iceoryx2 config in use.
    pub fn config(&self) -> &Config {
        self.node.config()
    }

    /// Stale nodes cleaned at open.
    pub fn cleanup_report(&self) -> &CleanupReport {
        &self.cleanup
    }

    /// Removes resources of nodes that died since open (e.g. before taking a
    /// service over again). Returns how many were cleaned.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// A WaitSet with this Ipc's signal handling, to attach several
    /// subscribers' listeners (and deadlines) to.
    pub fn waitset(&self) -> Result<WaitSet<S>, IpcError> {
        WaitSetBuilder::new()
            .signal_handling_mode(self.signal_handling)
            .create::<S>()
            .map_err(|e| IpcError::Wait {
                reason: format!("cannot create a WaitSet ({e:?})"),
            })
    }

    // ----------------------------------------------------------- publishers

    /// Publisher of LiDAR revolutions, up to [`SCAN_MAX_SAMPLES`] samples each.
    pub fn scan_publisher(&self) -> Result<ScanPublisher<S>, IpcError> {
        self.slice_publisher(Topic::Scan, SCAN_MAX_SAMPLES)
    }

    /// Publisher of camera frames of at most `geometry.frame_bytes()` bytes.
    pub fn frame_publisher(&self, geometry: FrameGeometry) -> Result<FramePublisher<S>, IpcError> {
        tracing::info!(
            width = geometry.width,
            height = geometry.height,
            bytes_per_pixel = geometry.bytes_per_pixel,
            preallocated_mb = geometry.data_segment_bytes() as f64 / 1e6,
            "frame publisher"
        );
        self.slice_publisher(Topic::Frame, geometry.frame_bytes())
    }

    /// Publisher of segmentation labels of at most `width x height` pixels.
    pub fn labels_publisher(
        &self,
        width: u32,
        height: u32,
    ) -> Result<LabelsPublisher<S>, IpcError> {
        self.slice_publisher(Topic::Labels, width as usize * height as usize)
    }

    /// Publisher of aligned poses.
    pub fn pose_publisher(&self) -> Result<PosePublisher<S>, IpcError> {
        self.struct_publisher(Topic::Pose)
    }

    /// Publisher of layouts.
    pub fn layout_publisher(&self) -> Result<LayoutPublisher<S>, IpcError> {
        self.struct_publisher(Topic::Layout)
    }

    /// Publisher of alignment status.
    pub fn alignment_publisher(&self) -> Result<AlignmentPublisher<S>, IpcError> {
        self.struct_publisher(Topic::Alignment)
    }

    // ---------------------------------------------------------- subscribers

    /// Subscriber of LiDAR revolutions.
    pub fn scan_subscriber(&self) -> Result<ScanSubscriber<S>, IpcError> {
        self.slice_subscriber(Topic::Scan)
    }

    /// Subscriber of camera frames.
    pub fn frame_subscriber(&self) -> Result<FrameSubscriber<S>, IpcError> {
        self.slice_subscriber(Topic::Frame)
    }

    /// Subscriber of segmentation labels.
    pub fn labels_subscriber(&self) -> Result<LabelsSubscriber<S>, IpcError> {
        self.slice_subscriber(Topic::Labels)
    }

    /// Subscriber of aligned poses.
    pub fn pose_subscriber(&self) -> Result<PoseSubscriber<S>, IpcError> {
        self.struct_subscriber(Topic::Pose)
    }

    /// Subscriber of layouts.
    pub fn layout_subscriber(&self) -> Result<LayoutSubscriber<S>, IpcError> {
        self.struct_subscriber(Topic::Layout)
    }

    /// Subscriber of alignment status.
    pub fn alignment_subscriber(&self) -> Result<AlignmentSubscriber<S>, IpcError> {
        self.struct_subscriber(Topic::Alignment)
    }

    // -------------------------------------------------------------- control

    /// The daemon's end of the control service.
    pub fn control_server(&self) -> Result<ControlServer<S>, IpcError> {
        control::server(self)
    }

    /// A client of the control service.
    pub fn control_client(&self) -> Result<ControlClient<S>, IpcError> {
        control::client(self)
    }

    // ------------------------------------------------------------------ map

    /// The daemon's end of the map service.
    pub fn map_server(&self) -> Result<MapServer<S>, IpcError> {
        map::server(self)
    }

    /// A client of the map service.
    pub fn map_client(&self) -> Result<MapClient<S>, IpcError> {
        map::client(self)
    }

    // ---------------------------------------------------------------- inspect

    /// Live services under this root.
    pub fn services(&self) -> Result<Vec<ServiceInfo>, IpcError> {
        inspect::services::<S>(self.config(), &self.root)
    }

    /// All iceoryx2 nodes of this config (alive and dead).
    pub fn nodes(&self) -> Result<Vec<NodeInfo>, IpcError> {
        inspect::nodes::<S>(self.config())
    }

    // ------------------------------------------------------------ internals

    fn slice_publisher<H, E>(
        &self,
        topic: Topic,
        max_len: usize,
    ) -> Result<SlicePublisher<S, H, E>, IpcError>
    where
        H: Debug + ZeroCopySend + Default + 'static,
        E: Debug + ZeroCopySend + 'static,
    {
        let name = service_name(&self.root, topic);
        let (factory, events) = self.open_slice_service::<H, E>(topic, &name)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(settings(topic).publisher_loans)
            .create()
            .map_err(|e| port_error(&name, "publisher", format!("{e:?}")))?;
        let notifier = events
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_SAMPLE))
            .create()
            .map_err(|e| port_error(&name, "notifier", format!("{e:?}")))?;
        Ok(SlicePublisher {
            service: name,
            publisher,
            announcer: pubsub::Announcer { notifier },
            max_len: max_len.max(1),
        })
    }

    fn struct_publisher<P>(&self, topic: Topic) -> Result<StructPublisher<S, P>, IpcError>
    where
        P: Debug + ZeroCopySend + 'static,
    {
        let name = service_name(&self.root, topic);
        let (factory, events) = self.open_struct_service::<P>(topic, &name)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(settings(topic).publisher_loans)
            .create()
            .map_err(|e| port_error(&name, "publisher", format!("{e:?}")))?;
        let notifier = events
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_SAMPLE))
            .create()
            .map_err(|e| port_error(&name, "notifier", format!("{e:?}")))?;
        Ok(StructPublisher {
            service: name,
            publisher,
            announcer: pubsub::Announcer { notifier },
        })
    }

    fn slice_subscriber<H, E>(&self, topic: Topic) -> Result<SliceSubscriber<S, H, E>, IpcError>
    where
        H: Debug + ZeroCopySend + 'static,
        E: Debug + ZeroCopySend + 'static,
    {
        let name = service_name(&self.root, topic);
        let (factory, events) = self.open_slice_service::<H, E>(topic, &name)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(settings(topic).subscriber_buffer)
            .create()
            .map_err(|e| port_error(&name, "subscriber", format!("{e:?}")))?;
        let wakeup = self.wakeup(&name, &events)?;
        Ok(SliceSubscriber {
            service: name,
            subscriber,
            wakeup,
        })
    }

    fn struct_subscriber<P>(&self, topic: Topic) -> Result<StructSubscriber<S, P>, IpcError>
    where
        P: Debug + ZeroCopySend + 'static,
    {
        let name = service_name(&self.root, topic);
        let (factory, events) = self.open_struct_service::<P>(topic, &name)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(settings(topic).subscriber_buffer)
            .create()
            .map_err(|e| port_error(&name, "subscriber", format!("{e:?}")))?;
        let wakeup = self.wakeup(&name, &events)?;
        Ok(StructSubscriber {
            service: name,
            subscriber,
            wakeup,
        })
    }

    fn wakeup(&self, name: &str, events: &EventFactory<S>) -> Result<pubsub::Wakeup<S>, IpcError> {
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| port_error(name, "listener", format!("{e:?}")))?;
        Ok(pubsub::Wakeup {
            listener,
            waitset: self.waitset()?,
        })
    }

    fn open_slice_service<H, E>(
        &self,
        topic: Topic,
        name: &str,
    ) -> Result<PairedServices<S, [E], H>, IpcError>
    where
        H: Debug + ZeroCopySend + 'static,
        E: Debug + ZeroCopySend + 'static,
    {
        let s = settings(topic);
        let sname = to_service_name(name)?;
        let factory = configure(
            self.node
                .service_builder(&sname)
                .publish_subscribe::<[E]>()
                .user_header::<H>(),
            &s,
        )
        .open_or_create_with_attributes(&schema_verifier()?)
        .map_err(|e| {
            self.pubsub_error(
                name,
                &s,
                e,
                &type_detail::<H>(TypeVariant::FixedSize),
                &type_detail::<E>(TypeVariant::Dynamic),
            )
        })?;
        let events = self.open_event_service(
            &sname,
            name,
            s.max_publishers,
            s.max_subscribers,
            s.max_nodes,
            true,
        )?;
        Ok((factory, events))
    }

    fn open_struct_service<P>(
        &self,
        topic: Topic,
        name: &str,
    ) -> Result<PairedServices<S, P, ()>, IpcError>
    where
        P: Debug + ZeroCopySend + 'static,
    {
        let s = settings(topic);
        let sname = to_service_name(name)?;
        let factory = configure(
            self.node.service_builder(&sname).publish_subscribe::<P>(),
            &s,
        )
        .open_or_create_with_attributes(&schema_verifier()?)
        .map_err(|e| {
            self.pubsub_error(
                name,
                &s,
                e,
                &type_detail::<()>(TypeVariant::FixedSize),
                &type_detail::<P>(TypeVariant::FixedSize),
            )
        })?;
        let events = self.open_event_service(
            &sname,
            name,
            s.max_publishers,
            s.max_subscribers,
            s.max_nodes,
            true,
        )?;
        Ok((factory, events))
    }

    /// The event service paired with a data service. `publisher_events`:
    /// iceoryx2 announces notifiers created/dropped/dead.
    pub(crate) fn open_event_service(
        &self,
        sname: &ServiceName,
        name: &str,
        notifiers: usize,
        listeners: usize,
        nodes: usize,
        publisher_events: bool,
    ) -> Result<EventFactory<S>, IpcError> {
        let mut b = self
            .node
            .service_builder(sname)
            .event()
            .max_notifiers(notifiers)
            .max_listeners(listeners)
            .max_nodes(nodes)
            .event_id_max_value(settings::EVENT_ID_MAX);
        if publisher_events {
            b = b
                .notifier_created_event(EventId::new(EVENT_PUBLISHER_CONNECTED))
                .notifier_dropped_event(EventId::new(EVENT_PUBLISHER_DISCONNECTED))
                .notifier_dead_event(EventId::new(EVENT_PUBLISHER_DEAD));
        } else {
            b = b
                .disable_notifier_created_event()
                .disable_notifier_dropped_event()
                .disable_notifier_dead_event();
        }
        b.open_or_create_with_attributes(&schema_verifier()?).map_err(|e| {
            use iceoryx2::service::builder::event::EventOpenError as O;
            match e {
                EventOpenOrCreateError::EventOpenError(O::IncompatibleAttributes) => {
                    IpcError::SchemaMismatch(Box::new(self.schema_mismatch(
                        name,
                        MessagingPattern::Event,
                        "event".to_string(),
                    )))
                }
                EventOpenOrCreateError::EventOpenError(o) => IpcError::IncompatibleService {
                    service: name.to_string(),
                    pattern: "event",
                    reason: format!(
                        "{o:?}: the existing event service was created with other settings (a peer from another build?); required: {notifiers} notifiers, {listeners} listeners, {nodes} nodes, max event id {}, publisher events {}",
                        settings::EVENT_ID_MAX,
                        publisher_events
                    ),
                },
                other => IpcError::Service {
                    service: name.to_string(),
                    pattern: "event",
                    reason: format!("{other:?}"),
                },
            }
        })
    }

    /// Maps a publish-subscribe open/create failure to a readable error,
    /// reading the existing service's settings and attributes.
    fn pubsub_error(
        &self,
        name: &str,
        required: &ServiceSettings,
        e: PublishSubscribeOpenOrCreateError,
        user_header: &TypeDetail,
        payload: &TypeDetail,
    ) -> IpcError {
        use PublishSubscribeOpenError as O;
        let ours = describe_types(user_header, payload);
        match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                O::IncompatibleAttributes | O::IncompatibleTypes,
            ) => IpcError::SchemaMismatch(Box::new(self.schema_mismatch(
                name,
                MessagingPattern::PublishSubscribe,
                ours,
            ))),
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                o @ (O::DoesNotSupportRequestedMinBufferSize
                | O::DoesNotSupportRequestedMinHistorySize
                | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | O::DoesNotSupportRequestedAmountOfPublishers
                | O::DoesNotSupportRequestedAmountOfSubscribers
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::IncompatibleOverflowBehavior),
            ) => {
                let existing = self
                    .details(name, MessagingPattern::PublishSubscribe)
                    .map(|c| {
                        let p = c.publish_subscribe();
                        format!(
                            "publishers {}, subscribers {}, buffer {}, borrowed {}, history {}, nodes {}, safe overflow {}",
                            p.max_publishers(),
                            p.max_subscribers(),
                            p.subscriber_max_buffer_size(),
                            p.subscriber_max_borrowed_samples(),
                            p.history_size(),
                            p.max_nodes(),
                            p.has_safe_overflow()
                        )
                    })
                    .unwrap_or_else(|| "unreadable".to_string());
                IpcError::IncompatibleService {
                    service: name.to_string(),
                    pattern: "publish-subscribe",
                    reason: format!(
                        "{o:?}: the existing service has {existing}; this process requires publishers {}, subscribers {}, buffer {}, borrowed {}, history {}, nodes {}, safe overflow true",
                        required.max_publishers,
                        required.max_subscribers,
                        required.subscriber_buffer,
                        required.subscriber_borrowed,
                        required.history,
                        required.max_nodes
                    ),
                }
            }
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => IpcError::Service {
                service: name.to_string(),
                pattern: "publish-subscribe",
                reason: explain_common(&format!("{o:?}")),
            },
            PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(c) => {
                IpcError::Service {
                    service: name.to_string(),
                    pattern: "publish-subscribe",
                    reason: explain_common(&format!("{c:?}")),
                }
            }
            PublishSubscribeOpenOrCreateError::SystemInFlux => IpcError::Service {
                service: name.to_string(),
                pattern: "publish-subscribe",
                reason: "another process keeps creating and removing the service".to_string(),
            },
        }
    }

    pub(crate) fn details(&self, name: &str, pattern: MessagingPattern) -> Option<StaticConfig> {
        let sname = ServiceName::new(name).ok()?;
        S::details(&sname, self.config(), pattern)
            .ok()
            .flatten()
            .map(|d| d.static_details)
    }

    /// Reads the existing service's schema attribute and types.
    pub(crate) fn schema_mismatch(
        &self,
        name: &str,
        pattern: MessagingPattern,
        our_types: String,
    ) -> SchemaMismatch {
        let details = self.details(name, pattern);
        let theirs = details.as_ref().and_then(schema_attribute);
        let their_types = details.as_ref().and_then(|c| match c.messaging_pattern() {
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(p) => {
                let t = p.message_type_details();
                Some(describe_types(&t.user_header, &t.payload))
            }
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::RequestResponse(r) => {
                let q = r.request_message_type_details();
                let a = r.response_message_type_details();
                Some(format!("request {}, response {}", q.payload.type_name(), a.payload.type_name()))
            }
            _ => None,
        });
        SchemaMismatch {
            service: name.to_string(),
            ours: SCHEMA_VERSION,
            theirs,
            our_types,
            their_types,
        }
    }
}

/// Live services under `root` for an iceoryx2 config, without creating a
/// node (`layoutctl services`).
pub fn list_services(config: &Config, root: &str) -> Result<Vec<ServiceInfo>, IpcError> {
    inspect::services::<IpcService>(config, root)
}

/// The names of every service of an iceoryx2 config, under any root (to
/// say what is there when the expected root is empty).
pub fn list_service_names(config: &Config) -> Result<Vec<String>, IpcError> {
    inspect::service_names::<IpcService>(config)
}

/// Every iceoryx2 node (alive and dead) of an iceoryx2 config.
pub fn list_nodes(config: &Config) -> Result<Vec<NodeInfo>, IpcError> {
    inspect::nodes::<IpcService>(config)
}

/// The schema version attribute of a service, if any.
pub(crate) fn schema_attribute(c: &StaticConfig) -> Option<String> {
    let key = AttributeKey::try_from(SCHEMA_ATTRIBUTE_KEY).ok()?;
    c.attributes().key_value(&key, 0).map(|v| v.to_string())
}

use iceoryx2::service::attribute::AttributeKey;

fn configure<P, H, S>(
    b: iceoryx2::service::builder::publish_subscribe::Builder<P, H, S>,
    s: &ServiceSettings,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, H, S>
where
    P: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
    S: Service,
{
    b.max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .subscriber_max_buffer_size(s.subscriber_buffer)
        .subscriber_max_borrowed_samples(s.subscriber_borrowed)
        .history_size(s.history)
        .max_nodes(s.max_nodes)
        .enable_safe_overflow(true)
}

/// Services are created with `layoutd.schema = SCHEMA_VERSION` and opened
/// requiring it.
pub(crate) fn schema_verifier() -> Result<AttributeVerifier, IpcError> {
    let bad = |what: &str| IpcError::Service {
        service: String::new(),
        pattern: "attribute",
        reason: format!("cannot build the schema attribute ({what})"),
    };
    let key = AttributeKey::try_from(SCHEMA_ATTRIBUTE_KEY).map_err(|_| bad("key"))?;
    let value =
        iceoryx2::service::attribute::AttributeValue::try_from(SCHEMA_VERSION.to_string().as_str())
            .map_err(|_| bad("value"))?;
    AttributeVerifier::new()
        .require(&key, &value)
        .map_err(|_| bad("verifier"))
}

pub(crate) fn to_service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::Name {
        what: "service",
        name: name.to_string(),
        reason: format!("{e:?}"),
    })
}

pub(crate) fn port_error(service: &str, port: &'static str, reason: String) -> IpcError {
    IpcError::Port {
        service: service.to_string(),
        port,
        reason: explain_common(&reason),
    }
}

fn type_detail<T: ZeroCopySend>(variant: TypeVariant) -> TypeDetail {
    TypeDetail::new::<T>(variant)
}

fn describe_types(user_header: &TypeDetail, payload: &TypeDetail) -> String {
    let slice = if payload.variant() == TypeVariant::Dynamic {
        " slice"
    } else {
        ""
    };
    format!(
        "header {} ({} B), payload {} ({} B){slice}",
        user_header.type_name(),
        user_header.size(),
        payload.type_name(),
        payload.size()
    )
}

/// Adds the likely cause to iceoryx2's terse error codes.
fn explain_common(code: &str) -> String {
    let hint = if code.contains("InsufficientPermissions") {
        "; iceoryx2 grants access to the owner only: run every layoutd process as the same user"
    } else if code.contains("VersionMismatch") {
        "; the service was created by a process built with another iceoryx2 version"
    } else if code.contains("HangsInCreation") || code.contains("Corrupted") {
        "; leftovers of a crashed process: stop all layoutd processes and run `iox2 service cleanup` or remove the stale files"
    } else if code.contains("ExceedsMaxNumberOfNodes") || code.contains("ExceedsMax") {
        "; too many processes use the service (dead ones are cleaned at start)"
    } else if code.contains("OutOfMemory") || code.contains("ExceedsMaxLoans") {
        "; every preallocated chunk is in use: subscribers hold too many samples"
    } else {
        ""
    };
    format!("{code}{hint}")
}

/// Removes the stale resources of dead nodes (processes killed without
/// cleaning up: iceoryx2 issues #601, #1584). Without this a restarted
/// driver may find its service full of dead publishers or unusable.
///
/// A dead node without readable details is cleaned by iceoryx2 with its
/// *global* config, which it searches relative to the working directory; it
/// is skipped unless `explicit_config` made that global config ours.
fn clean_dead_nodes<S: Service>(config: &Config, explicit_config: bool) -> CleanupReport {
    use iceoryx2::node::NodeCleanupFailure;
    let mut report = CleanupReport::default();
    let mut dead = Vec::new();
    let listed = Node::<S>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!("cannot list iceoryx2 nodes to clean dead ones: {e:?}");
    }
    for view in dead {
        let (name, pid) = match view.details() {
            Some(d) => (d.name().to_string(), d.process_id().value()),
            None if !explicit_config => {
                tracing::debug!(id = %view.id(), "dead iceoryx2 node without details left alone");
                continue;
            }
            None => (String::from("?"), -1),
        };
        match view.try_remove_stale_resources() {
            Ok(()) => {
                tracing::info!(node = %name, pid, "removed stale iceoryx2 resources of a dead process");
                report.cleaned.push((name, pid));
            }
            Err(
                e @ (NodeCleanupFailure::ResourcesAlreadyCleanedUp
                | NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode),
            ) => {
                tracing::debug!(node = %name, pid, "dead node handled elsewhere: {e:?}");
            }
            Err(e) => {
                tracing::warn!(node = %name, pid, "cannot remove stale iceoryx2 resources: {e:?}");
                report.failed.push((name, pid));
            }
        }
    }
    report
}
