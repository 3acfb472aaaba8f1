//! The daemon's control service (iceoryx2 request-response, the one
//! `layoutctl status` / `realign` use) as ROS 2 services of the bridge's
//! node, the rmw_zenoh way (its `docs/design.md`, "Service Servers"): one
//! Zenoh queryable per service, declared complete, on the service's key
//! `<domain>/<fully qualified name>/<pkg::srv::dds_::Type_>/<service type hash>`,
//! and an `SS` liveliness token, so `ros2 service list` shows them and
//! `ros2 service call` reaches them.
//!
//! A request is a query whose payload is the CDR request and whose
//! attachment is rmw_zenoh's (sequence number, source timestamp, client
//! GID, [`keys::attachment`]); the reply carries the CDR response and an
//! attachment with the request's sequence number and client GID (the
//! client matches replies to requests by them) and the reply's send time.
//! A query without that attachment, or with a payload that is not the
//! request type, gets an error reply saying why (rmw_zenoh's server drops
//! it; an error reply tells a plain Zenoh client what was wrong).
//!
//! Both services are `std_srvs/srv/Trigger`: `~/status` answers with
//! `success = true` and the JSON document `layoutctl status --json` prints
//! in `message`; `~/realign` asks the daemon to realign and answers with the
//! JSON `layoutctl realign --json` prints. When the daemon does not answer
//! within `[bridge.services] timeout_s` the reply is `success = false` with
//! the reason.

use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use layoutd_ipc::transport::IpcError;
use layoutd_ipc::{ControlCommand, ControlResponse, CONTROL_OK};
use serde_json::json;
use zenoh::query::Query;
use zenoh::Wait;

use crate::convert;
use crate::keys;
use crate::msgs::{self, TriggerRequest, TriggerResponse};

/// One ROS 2 service of the bridge.
#[derive(Debug, Clone)]
pub struct ServiceInfo {
    /// Its private name (`status`: `~/status`).
    pub name: &'static str,
    /// Its fully qualified name (`/robot1/layoutd_bridge/status`).
    pub fq_name: String,
    /// The queryable's key expression.
    pub key: String,
    /// Its `SS` liveliness token's key.
    pub token_key: String,
    /// What it asks the daemon.
    pub command: ControlCommand,
}

/// A request waiting for the control thread: which service, and the query.
pub(crate) type Pending = (usize, Query);

/// What went wrong with one request, for its error reply.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// No attachment, or not rmw_zenoh's.
    #[error(
        "{service}: the query has no rmw_zenoh attachment (33 bytes: sequence number i64 LE, \
         source timestamp i64 LE, 0x10, 16-byte client GID); got {len} bytes"
    )]
    Attachment {
        /// The service's name.
        service: String,
        /// Bytes of attachment received.
        len: usize,
    },
    /// The payload is not a `std_srvs/srv/Trigger` request.
    #[error("{service}: {source}")]
    Payload {
        /// The service's name.
        service: String,
        /// Why it does not decode.
        source: msgs::DecodeError,
    },
}

/// The JSON document `layoutctl status --json` / `realign --json` prints for
/// a control response.
pub fn control_json(r: &ControlResponse) -> serde_json::Value {
    json!({
        "result": r.result,
        "ok": r.result == CONTROL_OK,
        "message": r.message(),
        "status": convert::status_json(&r.status),
    })
}

/// Unix time now, ns (the replies' source timestamp).
fn unix_now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

/// The request's sequence number and client GID, after checking its
/// attachment and payload.
fn read_request(info: &ServiceInfo, query: &Query) -> Result<(i64, [u8; 16]), RequestError> {
    let attachment = query
        .attachment()
        .map(|a| a.to_bytes().to_vec())
        .unwrap_or_default();
    let Some((sequence, _source_ns, gid)) = keys::parse_attachment(&attachment) else {
        return Err(RequestError::Attachment {
            service: info.fq_name.clone(),
            len: attachment.len(),
        });
    };
    let payload = query
        .payload()
        .map(|p| p.to_bytes().to_vec())
        .unwrap_or_default();
    msgs::decode::<TriggerRequest>(&payload).map_err(|source| RequestError::Payload {
        service: info.fq_name.clone(),
        source,
    })?;
    Ok((sequence, gid))
}

/// What the bridge's control thread does with requests, one at a time (the
/// daemon answers control requests one at a time as well).
pub(crate) struct ControlLoop<'a> {
    /// The services, indexed as in [`Pending`].
    pub services: &'a [ServiceInfo],
    /// The daemon's answer time limit.
    pub timeout: Duration,
    /// Answered requests (counted).
    pub answered: &'a std::sync::atomic::AtomicU64,
    /// Refused requests (counted).
    pub refused: &'a std::sync::atomic::AtomicU64,
}

impl ControlLoop<'_> {
    /// Serves `rx` until `stop` is set; `request` asks the daemon.
    pub fn run(
        &self,
        rx: &Receiver<Pending>,
        stop: &std::sync::atomic::AtomicBool,
        slice: Duration,
        mut request: impl FnMut(ControlCommand, Duration) -> Result<ControlResponse, IpcError>,
    ) {
        while !stop.load(Ordering::Relaxed) {
            let (index, query) = match rx.recv_timeout(slice) {
                Ok(p) => p,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let Some(info) = self.services.get(index) else {
                continue;
            };
            self.answer(info, &query, &mut request);
        }
    }

    fn answer(
        &self,
        info: &ServiceInfo,
        query: &Query,
        request: &mut impl FnMut(ControlCommand, Duration) -> Result<ControlResponse, IpcError>,
    ) {
        let (sequence, gid) = match read_request(info, query) {
            Ok(r) => r,
            Err(e) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("{e}");
                if let Err(z) = query.reply_err(e.to_string()).wait() {
                    tracing::warn!("{}: error reply failed: {z}", info.fq_name);
                }
                return;
            }
        };
        let response = match request(info.command, self.timeout) {
            Ok(r) => TriggerResponse {
                success: r.result == CONTROL_OK,
                message: control_json(&r).to_string(),
            },
            Err(e) => TriggerResponse {
                success: false,
                message: format!("layoutd did not answer: {e}"),
            },
        };
        let bytes = match msgs::encode(&response) {
            Ok(b) => b,
            Err(e) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("{}: {e}", info.fq_name);
                return;
            }
        };
        let attachment = keys::attachment(sequence, unix_now_ns(), &gid).to_vec();
        match query
            .reply(info.key.clone(), bytes)
            .attachment(attachment)
            .wait()
        {
            Ok(()) => {
                self.answered.fetch_add(1, Ordering::Relaxed);
                tracing::info!(
                    "{}: request {sequence} answered, success={}",
                    info.fq_name,
                    response.success
                );
            }
            Err(e) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("{}: reply failed: {e}", info.fq_name);
            }
        }
    }
}
