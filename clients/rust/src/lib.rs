//! layoutd-client: read layoutd's topics and ask it for its status from an
//! application, in Rust or, through the C ABI of [`ffi`]
//! (`clients/c/layoutd_client.h`, `liblayoutd_client.so`), in C and C++.
//!
//! [`Client::connect`] finds the layoutd config as layoutctl and the
//! daemon do (an explicit path, else `$LAYOUTD_CONFIG`, else
//! `/etc/layoutd/layoutd.toml` when it exists, else the defaults), takes
//! the service root and the iceoryx2 config from it, and checks that the
//! services under the root carry this build's schema version. Subscribers
//! then receive with a timeout, sleeping in an iceoryx2 WaitSet (no
//! polling); a timeout says why nothing came: no publisher under that root
//! at that iceoryx2 root path (with the services that are there), or a
//! publisher that sent nothing yet.
//!
//! ```no_run
//! use std::time::Duration;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let client = layoutd_client::Client::connect(None)?;
//! let poses = client.pose_subscriber()?;
//! poses.wait_for_publisher(Duration::from_secs(10))?;
//! let pose = poses.receive(Duration::from_secs(1))?;
//! println!("keyframe {} at {:?}", pose.keyframe_id, pose.lidar_pose);
//! let status = client.status(Duration::from_secs(2))?;
//! println!("alignment state {}", status.state);
//! # Ok(()) }
//! ```
//!
//! A client and its subscribers belong to the thread that made them
//! (iceoryx2's ports of the single-threaded service variant are not
//! `Send`). Every process sharing the services must run as the same user
//! (iceoryx2 grants access to the owner only) with the same iceoryx2 config.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

mod error;
pub mod ffi;

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use layoutd_ipc::transport::diagnose::{self, Finding};
use layoutd_ipc::transport::{
    list_services, load_iceoryx2_config, ControlClient, Ipc, IpcOptions, IpcService,
    SliceSubscriber as IpcSliceSubscriber, StructSubscriber as IpcStructSubscriber, WaitOutcome,
    SCHEMA_ATTRIBUTE_KEY,
};

pub use error::{
    ConnectError, ControlError, IpcError, NoMessages, NoService, PermissionDenied, ReceiveError,
    SchemaMismatch, SubscribeError,
};
pub use layoutd_ipc::{
    AlignedPose, AlignmentStatus, ControlCommand, ControlResponse, LabelsHeader, Layout,
    LidarSample, ScanHeader, Topic, CONTROL_OK, SCHEMA_VERSION,
};

/// Where the client connected: the service root and the iceoryx2 config,
/// and where they came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Target {
    /// The service root (`ipc.root`).
    pub root: String,
    /// The iceoryx2 config file (`ipc.iceoryx2_config`); `None`: iceoryx2's
    /// built-in defaults.
    pub iceoryx2_config: Option<PathBuf>,
    /// The iceoryx2 root path (where the services' files are).
    pub iceoryx2_root: String,
    /// Where the layoutd config came from (`FILE (given to connect)`,
    /// `$LAYOUTD_CONFIG=FILE`, the installed file, or the defaults).
    pub config_source: String,
}

/// What the client and its subscribers share (a subscriber may outlive the
/// client that opened it).
#[derive(Debug)]
struct Shared {
    target: Target,
    config: Config,
}

impl Shared {
    /// The permission problem behind an iceoryx2 error, if there is one.
    fn permission(&self, e: &IpcError) -> Option<PermissionDenied> {
        let text = e.to_string();
        let suspicious = matches!(e, IpcError::Node { .. })
            || text.contains("Permission")
            || text.contains("InternalError");
        if !suspicious {
            return None;
        }
        match diagnose::permission_problem(&self.config) {
            Some(Finding::Permission { file, owner, me }) => Some(PermissionDenied {
                file,
                owner,
                me,
                reason: Some(text),
            }),
            _ => None,
        }
    }

    /// What is there instead of a publisher on `service` (the services
    /// under the root and elsewhere), or the permission problem hiding it.
    fn no_service(&self, service: &str) -> Result<NoService, PermissionDenied> {
        match diagnose::find(Some(&self.config), &self.target.root, service) {
            Finding::Permission { file, owner, me } => Err(PermissionDenied {
                file,
                owner,
                me,
                reason: None,
            }),
            Finding::Missing {
                under_root,
                elsewhere,
            } => Ok(self.no_service_with(service, under_root, elsewhere)),
            // Other processes are attached but none publishes (other
            // subscribers): still no publisher.
            Finding::Silent { .. } => {
                let under_root = list_services(&self.config, &self.target.root)
                    .unwrap_or_default()
                    .into_iter()
                    .map(|s| s.name)
                    .filter(|n| n != service)
                    .collect::<std::collections::BTreeSet<_>>()
                    .into_iter()
                    .collect();
                Ok(self.no_service_with(service, under_root, Vec::new()))
            }
        }
    }

    fn no_service_with(
        &self,
        service: &str,
        under_root: Vec<String>,
        elsewhere: Vec<String>,
    ) -> NoService {
        NoService {
            service: service.to_string(),
            root: self.target.root.clone(),
            iceoryx2_root: self.target.iceoryx2_root.clone(),
            under_root,
            elsewhere,
            config_source: self.target.config_source.clone(),
        }
    }

    fn subscribe_error(&self, e: IpcError) -> SubscribeError {
        if let Some(p) = self.permission(&e) {
            return SubscribeError::PermissionDenied(p);
        }
        match e {
            IpcError::SchemaMismatch(m) => SubscribeError::SchemaMismatch(m),
            other => SubscribeError::Ipc(other),
        }
    }

    fn receive_error(&self, e: IpcError) -> ReceiveError {
        if let Some(p) = self.permission(&e) {
            return ReceiveError::PermissionDenied(p);
        }
        match e {
            IpcError::Interrupted => ReceiveError::Interrupted,
            other => ReceiveError::Ipc(other),
        }
    }
}

/// A connection to layoutd's services under one root.
#[derive(Debug)]
pub struct Client {
    ipc: Ipc,
    shared: Rc<Shared>,
    control: RefCell<Option<ControlClient<IpcService>>>,
}

impl Client {
    /// Connects with the layoutd config at `config` (`None`: found as the
    /// daemon finds its own, see the crate's documentation). Does not wait
    /// for layoutd: subscribers wait for their publisher.
    pub fn connect(config: Option<&Path>) -> Result<Client, ConnectError> {
        let mut located = layoutd_config::locate(config);
        if let Some(p) = config {
            located.source = format!("{} (given to connect)", p.display());
        }
        let (root, iceoryx2_config) = match &located.path {
            Some(path) => {
                let cfg = layoutd_config::load_file(path).map_err(|e| ConnectError::Config {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
                (cfg.ipc.root.clone(), cfg.ipc.iceoryx2_config.clone())
            }
            None => (layoutd_ipc::DEFAULT_ROOT.to_string(), None),
        };
        Self::connect_to(&root, iceoryx2_config.as_deref(), &located.source)
    }

    /// Connects to `root` with the iceoryx2 config file `iceoryx2_config`,
    /// without a layoutd config (`config_source` names where they came from
    /// in messages).
    pub fn connect_to(
        root: &str,
        iceoryx2_config: Option<&Path>,
        config_source: &str,
    ) -> Result<Client, ConnectError> {
        let ipc_error = |source| ConnectError::Ipc {
            source,
            config_source: config_source.to_string(),
        };
        let config = load_iceoryx2_config(iceoryx2_config).map_err(ipc_error)?;
        let shared = Rc::new(Shared {
            target: Target {
                root: root.to_string(),
                iceoryx2_config: iceoryx2_config.map(Path::to_path_buf),
                iceoryx2_root: config.global.root_path().to_string(),
                config_source: config_source.to_string(),
            },
            config,
        });
        let options = IpcOptions::from_executable().iceoryx2_config(iceoryx2_config);
        let ipc = Ipc::open_with(root, &options).map_err(|e| match shared.permission(&e) {
            Some(p) => ConnectError::PermissionDenied(p),
            None => ipc_error(e),
        })?;
        check_schema(&shared)?;
        Ok(Client {
            ipc,
            shared,
            control: RefCell::new(None),
        })
    }

    /// Where the client connected.
    pub fn target(&self) -> &Target {
        &self.shared.target
    }

    /// The service root.
    pub fn root(&self) -> &str {
        &self.shared.target.root
    }

    /// Subscriber of aligned poses (`ROOT/pose`).
    pub fn pose_subscriber(&self) -> Result<Subscriber<AlignedPose>, SubscribeError> {
        let inner = self
            .ipc
            .pose_subscriber()
            .map_err(|e| self.shared.subscribe_error(e))?;
        self.struct_subscriber(inner)
    }

    /// Subscriber of layouts (`ROOT/layout`).
    pub fn layout_subscriber(&self) -> Result<Subscriber<Layout>, SubscribeError> {
        let inner = self
            .ipc
            .layout_subscriber()
            .map_err(|e| self.shared.subscribe_error(e))?;
        self.struct_subscriber(inner)
    }

    /// Subscriber of alignment status (`ROOT/alignment`).
    pub fn alignment_subscriber(&self) -> Result<Subscriber<AlignmentStatus>, SubscribeError> {
        let inner = self
            .ipc
            .alignment_subscriber()
            .map_err(|e| self.shared.subscribe_error(e))?;
        self.struct_subscriber(inner)
    }

    /// Subscriber of LiDAR revolutions (`ROOT/scan`).
    pub fn scan_subscriber(&self) -> Result<ScanSubscriber, SubscribeError> {
        let inner = self
            .ipc
            .scan_subscriber()
            .map_err(|e| self.shared.subscribe_error(e))?;
        self.slice_subscriber(inner)
    }

    /// Subscriber of segmentation labels (`ROOT/labels`).
    pub fn labels_subscriber(&self) -> Result<LabelsSubscriber, SubscribeError> {
        let inner = self
            .ipc
            .labels_subscriber()
            .map_err(|e| self.shared.subscribe_error(e))?;
        self.slice_subscriber(inner)
    }

    /// The daemon's alignment status (control command "status").
    pub fn status(&self, timeout: Duration) -> Result<AlignmentStatus, ControlError> {
        self.control(ControlCommand::Status, timeout)
            .map(|r| r.status)
    }

    /// Asks the daemon to drop its alignment and search anew; returns its
    /// answer (message and status).
    pub fn realign(&self, timeout: Duration) -> Result<ControlResponse, ControlError> {
        self.control(ControlCommand::Realign, timeout)
    }

    /// Sends a control command and waits up to `timeout` for the answer.
    pub fn control(
        &self,
        command: ControlCommand,
        timeout: Duration,
    ) -> Result<ControlResponse, ControlError> {
        let shared = &self.shared;
        let control_error = |e: IpcError| {
            if let Some(p) = shared.permission(&e) {
                return ControlError::PermissionDenied(p);
            }
            match e {
                IpcError::SchemaMismatch(m) => ControlError::SchemaMismatch(m),
                IpcError::Interrupted => ControlError::Interrupted,
                IpcError::ControlTimeout { service, .. } => {
                    match diagnose::find(Some(&shared.config), &shared.target.root, &service) {
                        Finding::Silent { .. } => ControlError::NoAnswer { service, timeout },
                        _ => match shared.no_service(&service) {
                            Ok(n) => ControlError::NoService(Box::new(n)),
                            Err(p) => ControlError::PermissionDenied(p),
                        },
                    }
                }
                other => ControlError::Ipc(other),
            }
        };
        let mut slot = self.control.borrow_mut();
        let client = match slot.as_mut() {
            Some(c) => c,
            None => slot.insert(self.ipc.control_client().map_err(control_error)?),
        };
        let r = client
            .request(command, timeout.min(MAX_WAIT))
            .map_err(control_error)?;
        if r.result != CONTROL_OK {
            return Err(ControlError::Refused {
                command: match command {
                    ControlCommand::Status => "status",
                    ControlCommand::Realign => "realign",
                    ControlCommand::SaveState => "save state",
                },
                result: r.result,
                message: r.message(),
            });
        }
        Ok(r)
    }

    fn struct_subscriber<T>(
        &self,
        inner: IpcStructSubscriber<IpcService, T>,
    ) -> Result<Subscriber<T>, SubscribeError>
    where
        T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    {
        let name = ServiceName::new(inner.service_name())
            .map_err(|e| SubscribeError::Ipc(name_error(inner.service_name(), e)))?;
        // The subscriber created the service if it did not exist; this
        // second handle only counts its publishers.
        let factory = self
            .ipc
            .node()
            .service_builder(&name)
            .publish_subscribe::<T>()
            .open_with_attributes(&schema_verifier())
            .map_err(|e| SubscribeError::Ipc(open_error(inner.service_name(), e)))?;
        Ok(Subscriber {
            watch: Watch {
                shared: Rc::clone(&self.shared),
                publishers: Box::new(move || factory.dynamic_config().number_of_publishers()),
            },
            inner,
        })
    }

    fn slice_subscriber<H, E>(
        &self,
        inner: IpcSliceSubscriber<IpcService, H, E>,
    ) -> Result<SliceSubscriber<H, E>, SubscribeError>
    where
        H: core::fmt::Debug + ZeroCopySend + Copy + 'static,
        E: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    {
        let name = ServiceName::new(inner.service_name())
            .map_err(|e| SubscribeError::Ipc(name_error(inner.service_name(), e)))?;
        let factory = self
            .ipc
            .node()
            .service_builder(&name)
            .publish_subscribe::<[E]>()
            .user_header::<H>()
            .open_with_attributes(&schema_verifier())
            .map_err(|e| SubscribeError::Ipc(open_error(inner.service_name(), e)))?;
        Ok(SliceSubscriber {
            watch: Watch {
                shared: Rc::clone(&self.shared),
                publishers: Box::new(move || factory.dynamic_config().number_of_publishers()),
            },
            inner,
        })
    }
}

/// The longest single wait handed to iceoryx2; longer timeouts (up to
/// "forever", `Duration::MAX`) are waited in steps of it.
const MAX_WAIT: Duration = Duration::from_secs(3600);

fn name_error(name: &str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Name {
        what: "service",
        name: name.to_string(),
        reason: format!("{e:?}"),
    }
}

fn open_error(name: &str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Service {
        service: name.to_string(),
        pattern: "publish-subscribe",
        reason: format!("{e:?}"),
    }
}

/// Requires `layoutd.schema = SCHEMA_VERSION`, as the transport does.
fn schema_verifier() -> AttributeVerifier {
    let pair = AttributeKey::try_from(SCHEMA_ATTRIBUTE_KEY).ok().zip(
        iceoryx2::service::attribute::AttributeValue::try_from(SCHEMA_VERSION.to_string().as_str())
            .ok(),
    );
    match pair {
        Some((key, value)) => AttributeVerifier::new()
            .require(&key, &value)
            .unwrap_or_else(|_| AttributeVerifier::new()),
        // Both are short constants: building them cannot fail.
        None => AttributeVerifier::new(),
    }
}

use iceoryx2::service::attribute::{AttributeKey, AttributeVerifier};

/// Every layoutd service under the root must carry this build's schema version:
/// a daemon of another build is refused at connect, naming both versions.
fn check_schema(shared: &Shared) -> Result<(), ConnectError> {
    let services =
        list_services(&shared.config, &shared.target.root).map_err(|source| ConnectError::Ipc {
            source,
            config_source: shared.target.config_source.clone(),
        })?;
    let ours = SCHEMA_VERSION.to_string();
    let root = &shared.target.root;
    // The topics and the control service; other services under the root
    // (the replay's lockstep acknowledgements) carry no schema.
    let ours_by_name = |name: &str| {
        Topic::ALL
            .iter()
            .any(|&t| layoutd_ipc::service_name(root, t) == name)
            || layoutd_ipc::control_service_name(root) == name
    };
    for s in services.into_iter().filter(|s| ours_by_name(&s.name)) {
        if s.schema.as_deref() != Some(ours.as_str()) {
            return Err(ConnectError::SchemaMismatch(Box::new(SchemaMismatch {
                service: s.name,
                ours: SCHEMA_VERSION,
                theirs: s.schema,
                our_types: format!("layoutd.v{SCHEMA_VERSION}.*"),
                their_types: s.types,
            })));
        }
    }
    Ok(())
}

/// What a subscriber needs to say why nothing arrives.
struct Watch {
    shared: Rc<Shared>,
    publishers: Box<dyn Fn() -> usize>,
}

impl core::fmt::Debug for Watch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Watch")
            .field("target", &self.shared.target)
            .finish()
    }
}

impl Watch {
    /// The error for a receive that waited `waited` on `service` for nothing.
    fn timed_out(&self, service: &str, waited: Duration) -> ReceiveError {
        let publishers = (self.publishers)();
        if publishers > 0 {
            return ReceiveError::NoMessagesYet(NoMessages {
                service: service.to_string(),
                publishers,
                waited,
            });
        }
        match self.shared.no_service(service) {
            Ok(n) => ReceiveError::NoService(Box::new(n)),
            Err(p) => ReceiveError::PermissionDenied(p),
        }
    }
}

/// Waits on `wait` until `ready` holds or `timeout` passes (true: ready).
/// `Duration::MAX` waits forever.
fn wait_until(
    timeout: Duration,
    mut ready: impl FnMut() -> Result<bool, IpcError>,
    mut wait: impl FnMut(Duration) -> Result<WaitOutcome, IpcError>,
) -> Result<bool, IpcError> {
    let deadline = Instant::now().checked_add(timeout);
    loop {
        if ready()? {
            return Ok(true);
        }
        let left = match deadline {
            Some(d) => d.saturating_duration_since(Instant::now()),
            None => MAX_WAIT,
        };
        if left.is_zero() {
            return Ok(false);
        }
        match wait(left.min(MAX_WAIT))? {
            WaitOutcome::Ready | WaitOutcome::TimedOut => {}
            WaitOutcome::Interrupted | WaitOutcome::TerminationRequested => {
                return Err(IpcError::Interrupted)
            }
        }
    }
}

/// A subscriber of a fixed-size message (pose, layout, alignment status).
#[derive(Debug)]
pub struct Subscriber<T: core::fmt::Debug + ZeroCopySend + 'static> {
    inner: IpcStructSubscriber<IpcService, T>,
    watch: Watch,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> Subscriber<T> {
    /// The full service name (`ROOT/pose`).
    pub fn service_name(&self) -> &str {
        self.inner.service_name()
    }

    /// Publishers attached now.
    pub fn publishers(&self) -> usize {
        (self.watch.publishers)()
    }

    /// Waits until a publisher is attached (or a sample is queued), up to
    /// `timeout` (`Duration::MAX`: forever); else [`ReceiveError::NoService`]
    /// with the services that are there.
    pub fn wait_for_publisher(&self, timeout: Duration) -> Result<(), ReceiveError> {
        let t0 = Instant::now();
        let ready = wait_until(
            timeout,
            || Ok(self.publishers() > 0 || self.inner.has_samples()?),
            |left| self.inner.wait(left),
        )
        .map_err(|e| self.watch.shared.receive_error(e))?;
        if ready {
            Ok(())
        } else {
            Err(self.watch.timed_out(self.service_name(), t0.elapsed()))
        }
    }

    /// Takes the oldest queued message without waiting.
    pub fn try_receive(&self) -> Result<Option<T>, ReceiveError> {
        self.inner
            .receive()
            .map(|s| s.map(|s| *s.payload()))
            .map_err(|e| self.watch.shared.receive_error(e))
    }

    /// Receives the next message, waiting up to `timeout` (`Duration::MAX`:
    /// forever). Nothing in time: [`ReceiveError::NoService`] when no
    /// publisher is attached, [`ReceiveError::NoMessagesYet`] when one is.
    pub fn receive(&self, timeout: Duration) -> Result<T, ReceiveError> {
        self.receive_with(timeout, |m| *m)
    }

    /// Receives the next message and hands it, read in place in shared
    /// memory, to `read` (no copy through the stack: layouts are 31 KiB);
    /// waits as [`Self::receive`].
    pub fn receive_with<R>(
        &self,
        timeout: Duration,
        mut read: impl FnMut(&T) -> R,
    ) -> Result<R, ReceiveError> {
        let t0 = Instant::now();
        let mut got = None;
        let ready = wait_until(
            timeout,
            || {
                if let Some(s) = self.inner.receive()? {
                    got = Some(read(s.payload()));
                }
                Ok(got.is_some())
            },
            |left| self.inner.wait(left),
        )
        .map_err(|e| self.watch.shared.receive_error(e))?;
        match got {
            Some(r) if ready => Ok(r),
            _ => Err(self.watch.timed_out(self.service_name(), t0.elapsed())),
        }
    }
}

/// A subscriber of a header plus a slice (scans, labels).
#[derive(Debug)]
pub struct SliceSubscriber<
    H: core::fmt::Debug + ZeroCopySend + 'static,
    E: core::fmt::Debug + ZeroCopySend + 'static,
> {
    inner: IpcSliceSubscriber<IpcService, H, E>,
    watch: Watch,
}

/// Subscriber of LiDAR revolutions.
pub type ScanSubscriber = SliceSubscriber<ScanHeader, LidarSample>;
/// Subscriber of segmentation labels (one byte per pixel, row-major).
pub type LabelsSubscriber = SliceSubscriber<LabelsHeader, u8>;

/// A received header and its elements, copied out of shared memory.
#[derive(Debug, Clone, PartialEq)]
pub struct SliceMessage<H, E> {
    /// The header.
    pub header: H,
    /// The elements (exactly as many as were published).
    pub items: Vec<E>,
}

impl<H, E> SliceSubscriber<H, E>
where
    H: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    E: core::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    /// The full service name.
    pub fn service_name(&self) -> &str {
        self.inner.service_name()
    }

    /// Publishers attached now.
    pub fn publishers(&self) -> usize {
        (self.watch.publishers)()
    }

    /// As [`Subscriber::wait_for_publisher`].
    pub fn wait_for_publisher(&self, timeout: Duration) -> Result<(), ReceiveError> {
        let t0 = Instant::now();
        let ready = wait_until(
            timeout,
            || Ok(self.publishers() > 0 || self.inner.has_samples()?),
            |left| self.inner.wait(left),
        )
        .map_err(|e| self.watch.shared.receive_error(e))?;
        if ready {
            Ok(())
        } else {
            Err(self.watch.timed_out(self.service_name(), t0.elapsed()))
        }
    }

    /// Receives the next message and hands its header and elements, read in
    /// place in shared memory, to `read`; waits as [`Subscriber::receive`].
    pub fn receive_with<R>(
        &self,
        timeout: Duration,
        mut read: impl FnMut(&H, &[E]) -> R,
    ) -> Result<R, ReceiveError> {
        let t0 = Instant::now();
        let mut got = None;
        let ready = wait_until(
            timeout,
            || {
                if let Some(s) = self.inner.receive()? {
                    got = Some(read(s.user_header(), s.payload()));
                }
                Ok(got.is_some())
            },
            |left| self.inner.wait(left),
        )
        .map_err(|e| self.watch.shared.receive_error(e))?;
        match got {
            Some(r) if ready => Ok(r),
            _ => Err(self.watch.timed_out(self.service_name(), t0.elapsed())),
        }
    }

    /// Receives the next message, copied out.
    pub fn receive(&self, timeout: Duration) -> Result<SliceMessage<H, E>, ReceiveError> {
        self.receive_with(timeout, |h, e| SliceMessage {
            header: *h,
            items: e.to_vec(),
        })
    }
}
