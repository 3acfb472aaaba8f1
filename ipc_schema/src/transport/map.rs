//! The map request-response service (`ROOT/map`: `layoutctl map ...`,
//! `layoutctl localize`), with the control service's settings and wake-up
//! scheme (an event service of the same name; see the control service),
//! its own types ([`MapRequest`], [`MapResponse`]).

use core::cell::Cell;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::{
    RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::request_response::PortFactory;

use super::error::IpcError;
use super::pubsub::{WaitOutcome, Wakeup};
use super::settings::{CONTROL_SETTINGS, EVENT_CONTROL_REQUEST, EVENT_CONTROL_RESPONSE};
use super::{port_error, schema_verifier, to_service_name, Ipc};
use crate::names::map_service_name;
use crate::{MapRequest, MapResponse};

type Factory<S> = PortFactory<S, MapRequest, (), MapResponse, ()>;

/// The opened control service: (name, factory, wake-up, notifier).
type Opened<S> = (String, Factory<S>, Wakeup<S>, Notifier<S>);

fn open<S: Service>(ipc: &Ipc<S>) -> Result<Opened<S>, IpcError> {
    let name = map_service_name(ipc.root());
    let sname = to_service_name(&name)?;
    let c = CONTROL_SETTINGS;
    let factory = ipc
        .node()
        .service_builder(&sname)
        .request_response::<MapRequest, MapResponse>()
        .max_clients(c.max_clients)
        .max_servers(c.max_servers)
        .max_active_requests_per_client(c.max_active_requests_per_client)
        .max_response_buffer_size(c.max_response_buffer)
        .max_nodes(c.max_nodes)
        .enable_safe_overflow_for_requests(true)
        .enable_safe_overflow_for_responses(true)
        .open_or_create_with_attributes(&schema_verifier()?)
        .map_err(|e| match e {
            RequestResponseOpenOrCreateError::RequestResponseOpenError(
                RequestResponseOpenError::IncompatibleAttributes
                | RequestResponseOpenError::IncompatibleRequestOrResponseType,
            ) => IpcError::SchemaMismatch(Box::new(ipc.schema_mismatch(
                &name,
                MessagingPattern::RequestResponse,
                format!(
                    "request {}, response {}",
                    // SAFETY: reading the static type name string only.
                    unsafe { <MapRequest as ZeroCopySend>::type_name() },
                    unsafe { <MapResponse as ZeroCopySend>::type_name() }
                ),
            ))),
            RequestResponseOpenOrCreateError::RequestResponseOpenError(o) => {
                IpcError::IncompatibleService {
                    service: name.clone(),
                    pattern: "request-response",
                    reason: format!(
                        "{o:?}; this process requires {} clients, {} servers, {} active requests per client, response buffer {}, {} nodes, safe overflow",
                        c.max_clients,
                        c.max_servers,
                        c.max_active_requests_per_client,
                        c.max_response_buffer,
                        c.max_nodes
                    ),
                }
            }
            other => IpcError::Service {
                service: name.clone(),
                pattern: "request-response",
                reason: format!("{other:?}"),
            },
        })?;
    let ports = c.max_clients + c.max_servers;
    let events = ipc.open_event_service(&sname, &name, ports, ports, c.max_nodes, false)?;
    let listener = events
        .listener_builder()
        .create()
        .map_err(|e| port_error(&name, "listener", format!("{e:?}")))?;
    let notifier = events
        .notifier_builder()
        .create()
        .map_err(|e| port_error(&name, "notifier", format!("{e:?}")))?;
    Ok((
        name,
        factory,
        Wakeup {
            listener,
            waitset: ipc.waitset()?,
        },
        notifier,
    ))
}

/// The daemon's end of the map service.
#[derive(Debug)]
pub struct MapServer<S: Service> {
    service: String,
    server: Server<S, MapRequest, (), MapResponse, ()>,
    wakeup: Wakeup<S>,
    notifier: Notifier<S>,
}

pub(crate) fn server<S: Service>(ipc: &Ipc<S>) -> Result<MapServer<S>, IpcError> {
    let (service, factory, wakeup, notifier) = open(ipc)?;
    let server = factory
        .server_builder()
        .create()
        .map_err(|e| port_error(&service, "server", format!("{e:?}")))?;
    Ok(MapServer {
        service,
        server,
        wakeup,
        notifier,
    })
}

impl<S: Service> MapServer<S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// The listener, to attach to the daemon's WaitSet; after a wake-up call
    /// [`Self::serve_pending`].
    pub fn listener(&self) -> &Listener<S> {
        &self.wakeup.listener
    }

    /// Sleeps until a request is announced or `timeout` passes.
    pub fn wait(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        if self.has_requests()? {
            return Ok(WaitOutcome::Ready);
        }
        let outcome = self.wakeup.wait(timeout)?;
        Ok(outcome)
    }

    fn has_requests(&self) -> Result<bool, IpcError> {
        self.server.has_requests().map_err(|e| IpcError::Receive {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })
    }

    /// Answers every queued request with `handler`, consumes the pending
    /// announcements, and returns how many were answered. A request from
    /// another schema version (by its `schema_version` field) is answered by
    /// the handler too; type names already keep foreign peers out.
    pub fn serve_pending(
        &self,
        mut handler: impl FnMut(&MapRequest) -> MapResponse,
    ) -> Result<usize, IpcError> {
        // Consume announcements first so one arriving meanwhile wakes us again.
        self.wakeup.take()?;
        let mut n = 0;
        while let Some(active) = self.server.receive().map_err(|e| IpcError::Receive {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })? {
            let response = handler(active.payload());
            active.send_copy(response).map_err(|e| IpcError::Send {
                service: self.service.clone(),
                reason: format!("{e:?}"),
            })?;
            n += 1;
        }
        if n > 0 {
            self.notifier
                .notify_with_custom_event_id(EventId::new(EVENT_CONTROL_RESPONSE))
                .map_err(|e| IpcError::Send {
                    service: self.service.clone(),
                    reason: format!("response wake-up failed ({e:?})"),
                })?;
        }
        Ok(n)
    }
}

/// A client of the map service (`layoutctl map`, `layoutctl localize`).
#[derive(Debug)]
pub struct MapClient<S: Service> {
    service: String,
    client: Client<S, MapRequest, (), MapResponse, ()>,
    wakeup: Wakeup<S>,
    notifier: Notifier<S>,
    next_id: Cell<u64>,
}

pub(crate) fn client<S: Service>(ipc: &Ipc<S>) -> Result<MapClient<S>, IpcError> {
    let (service, factory, wakeup, notifier) = open(ipc)?;
    let client = factory
        .client_builder()
        .create()
        .map_err(|e| port_error(&service, "client", format!("{e:?}")))?;
    Ok(MapClient {
        service,
        client,
        wakeup,
        notifier,
        next_id: Cell::new(u64::from(std::process::id()) << 32),
    })
}

impl<S: Service> MapClient<S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// A fresh request id (echoed in the response).
    pub fn next_request_id(&self) -> u64 {
        let id = self.next_id.get() + 1;
        self.next_id.set(id);
        id
    }

    /// Sends `request` (its id from [`Self::next_request_id`]) and waits up
    /// to `timeout` for the daemon's response.
    pub fn request(&self, request: MapRequest, timeout: Duration) -> Result<MapResponse, IpcError> {
        let id = request.request_id;
        let deadline = Instant::now() + timeout;
        let timed_out = || IpcError::ControlTimeout {
            service: self.service.clone(),
            timeout_ms: timeout.as_millis() as u64,
        };
        let pending = self.client.send_copy(request).map_err(|e| IpcError::Send {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })?;
        if pending.number_of_server_connections() == 0 {
            return Err(timed_out());
        }
        self.notifier
            .notify_with_custom_event_id(EventId::new(EVENT_CONTROL_REQUEST))
            .map_err(|e| IpcError::Send {
                service: self.service.clone(),
                reason: format!("request wake-up failed ({e:?})"),
            })?;
        loop {
            if let Some(r) = pending.receive().map_err(|e| IpcError::Receive {
                service: self.service.clone(),
                reason: format!("{e:?}"),
            })? {
                let resp = *r.payload();
                if resp.request_id == id {
                    return Ok(resp);
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(timed_out());
            }
            match self.wakeup.wait(left)? {
                WaitOutcome::Interrupted | WaitOutcome::TerminationRequested => {
                    return Err(IpcError::Interrupted)
                }
                _ => {
                    self.wakeup.take()?;
                }
            }
        }
    }
}
