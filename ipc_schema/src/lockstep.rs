//! The lockstep protocol between `replay-driver --lockstep` and its consumer
//! (layoutd, or a test): deterministic replays with nothing dropped.
//!
//! - Service `ROOT/replay/ack`: publish-subscribe of [`ReplayAck`], paired
//!   with an event service of the same name (event id 0 after each ack), as
//!   every layoutd service is.
//! - The consumer opens its scan and frame subscribers first, then its ack
//!   publisher ([`Acker`]). The replay driver publishes nothing until an ack
//!   publisher exists, so the first keyframe cannot be lost.
//! - The replay driver publishes keyframe N (scan and frame, both with
//!   `sequence = N`), then waits until an ack with `sequence >= N` arrives.
//! - The consumer acks N once it has consumed both the scan and the frame of
//!   N (for layoutd: once the keyframe candidate is processed or dropped by
//!   its keyframe selection). Acks of an earlier replay are never seen: the
//!   ack service keeps no history, so only acks sent after the replay driver
//!   subscribed count.

use std::time::{Duration, Instant};

use crate::transport::{Ipc, IpcService};
use crate::SCHEMA_VERSION;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use thiserror::Error;

/// One acknowledgement: the consumer has consumed keyframe `sequence`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("layoutd.v1.ReplayAck")]
pub struct ReplayAck {
    /// `crate::SCHEMA_VERSION` of the writer.
    pub schema_version: u32,
    /// Reserved, zero.
    pub _reserved: u32,
    /// The keyframe's sequence (the scan's and frame's header `sequence`).
    pub sequence: u64,
}

/// The ack service's name under `root`.
pub fn ack_service_name(root: &str) -> String {
    format!("{root}/replay/ack")
}

/// Lockstep failures.
#[derive(Debug, Error)]
pub enum LockstepError {
    /// iceoryx2 refused a port or service.
    #[error("lockstep service {service}: {reason}")]
    Port {
        /// Service.
        service: String,
        /// Why.
        reason: String,
    },
    /// A peer of another schema.
    #[error("lockstep ack of schema v{got}, this is v{SCHEMA_VERSION}")]
    Schema {
        /// The peer's version.
        got: u32,
    },
}

fn port_err(service: &str, e: impl std::fmt::Debug) -> LockstepError {
    LockstepError::Port {
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

struct AckServices {
    name: String,
    pubsub: PubSubFactory<IpcService, ReplayAck, ()>,
    events: iceoryx2::service::port_factory::event::PortFactory<IpcService>,
}

fn open_services(ipc: &Ipc) -> Result<AckServices, LockstepError> {
    let name = ack_service_name(ipc.root());
    let sname: ServiceName = name.as_str().try_into().map_err(|e| port_err(&name, e))?;
    let pubsub = ipc
        .node()
        .service_builder(&sname)
        .publish_subscribe::<ReplayAck>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(16)
        .history_size(0)
        .max_publishers(4)
        .max_subscribers(4)
        .open_or_create()
        .map_err(|e| port_err(&name, e))?;
    let events = ipc
        .node()
        .service_builder(&sname)
        .event()
        .max_notifiers(4)
        .max_listeners(4)
        .open_or_create()
        .map_err(|e| port_err(&name, e))?;
    Ok(AckServices {
        name,
        pubsub,
        events,
    })
}

/// The replay driver's end: waits for acks.
pub struct AckWaiter {
    services: AckServices,
    subscriber: Subscriber<IpcService, ReplayAck, ()>,
    listener: Listener<IpcService>,
    latest: Option<u64>,
}

/// Outcome of [`AckWaiter::wait_for`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckWait {
    /// An ack with `sequence >= N` arrived.
    Acked,
    /// The timeout passed first.
    TimedOut,
}

impl AckWaiter {
    /// Subscribes to `ROOT/replay/ack`.
    pub fn open(ipc: &Ipc) -> Result<Self, LockstepError> {
        let services = open_services(ipc)?;
        let subscriber = services
            .pubsub
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(|e| port_err(&services.name, e))?;
        let listener = services
            .events
            .listener_builder()
            .create()
            .map_err(|e| port_err(&services.name, e))?;
        Ok(Self {
            services,
            subscriber,
            listener,
            latest: None,
        })
    }

    /// Number of consumers with an ack publisher.
    pub fn consumers(&self) -> usize {
        self.services.pubsub.dynamic_config().number_of_publishers()
    }

    fn drain(&mut self) -> Result<(), LockstepError> {
        while let Some(s) = self
            .subscriber
            .receive()
            .map_err(|e| port_err(&self.services.name, e))?
        {
            if s.schema_version != SCHEMA_VERSION {
                return Err(LockstepError::Schema {
                    got: s.schema_version,
                });
            }
            self.latest = Some(self.latest.map_or(s.sequence, |l| l.max(s.sequence)));
        }
        Ok(())
    }

    /// Sleeps until an ack publisher exists or `timeout` passes.
    pub fn wait_for_consumer(&self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while self.consumers() == 0 {
            if Instant::now() >= end {
                return false;
            }
            // Publisher appearance is not announced on this event service:
            // a short sleep, only at start-up.
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    /// Waits (in the event listener, no polling) until an ack with
    /// `sequence >= n` arrives or `timeout` passes.
    pub fn wait_for(&mut self, n: u64, timeout: Duration) -> Result<AckWait, LockstepError> {
        let end = Instant::now() + timeout;
        loop {
            self.drain()?;
            if self.latest.is_some_and(|l| l >= n) {
                return Ok(AckWait::Acked);
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(AckWait::TimedOut);
            }
            self.listener
                .timed_wait(|_| {}, left.min(Duration::from_millis(200)))
                .map_err(|e| port_err(&self.services.name, e))?;
        }
    }
}

/// The consumer's end: sends acks.
pub struct Acker {
    name: String,
    publisher: Publisher<IpcService, ReplayAck, ()>,
    notifier: Notifier<IpcService>,
}

impl Acker {
    /// Opens an ack publisher on `ROOT/replay/ack`. Open the scan and frame
    /// subscribers before this.
    pub fn open(ipc: &Ipc) -> Result<Self, LockstepError> {
        let s = open_services(ipc)?;
        let publisher = s
            .pubsub
            .publisher_builder()
            .create()
            .map_err(|e| port_err(&s.name, e))?;
        let notifier = s
            .events
            .notifier_builder()
            .create()
            .map_err(|e| port_err(&s.name, e))?;
        Ok(Self {
            name: s.name,
            publisher,
            notifier,
        })
    }

    /// Acknowledges keyframe `sequence`.
    pub fn ack(&self, sequence: u64) -> Result<(), LockstepError> {
        let ack = ReplayAck {
            schema_version: SCHEMA_VERSION,
            _reserved: 0,
            sequence,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| port_err(&self.name, e))?;
        sample
            .write_payload(ack)
            .send()
            .map_err(|e| port_err(&self.name, e))?;
        self.notifier
            .notify()
            .map_err(|e| port_err(&self.name, e))?;
        Ok(())
    }
}
