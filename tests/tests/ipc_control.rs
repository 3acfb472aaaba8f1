//! The control request-response service across processes: requests wake the
//! server, responses wake the client (no polling), and a missing daemon is a
//! clear timeout.

use std::time::{Duration, Instant};

use layoutd_ipc::transport::{Ipc, IpcError, IpcOptions};
use layoutd_ipc::{ControlCommand, CONTROL_OK};
use layoutd_tests::{unique_root, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_ipc-peer");
const T: Duration = Duration::from_secs(10);

#[test]
fn status_and_realign_round_trip() -> anyhow::Result<()> {
    let root = unique_root("control");
    let mut server = Peer::spawn("control server", PEER, &["serve", &root, "2"])?;
    server.expect("READY", T)?;
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-client"))?;
    let client = ipc.control_client()?;
    let r = client.request(ControlCommand::Status, T)?;
    assert_eq!((r.result, r.status.keyframe_id), (CONTROL_OK, 1));
    assert_eq!(r.message(), "Status done");
    let r = client.request(ControlCommand::Realign, T)?;
    assert_eq!((r.result, r.status.keyframe_id), (CONTROL_OK, 2));
    assert_eq!(r.message(), "Realign done");
    assert!(server.finish(T)?.success());
    Ok(())
}

#[test]
fn no_daemon_is_a_prompt_named_error() -> anyhow::Result<()> {
    let root = unique_root("control-none");
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-client"))?;
    let client = ipc.control_client()?;
    let start = Instant::now();
    let err = client
        .request(ControlCommand::Status, Duration::from_secs(5))
        .expect_err("no server");
    assert!(matches!(err, IpcError::ControlTimeout { .. }), "{err}");
    assert!(
        err.to_string().contains(&format!("{root}/control")),
        "{err}"
    );
    // No server connected: it fails at once instead of waiting the timeout out.
    assert!(start.elapsed() < Duration::from_secs(2));
    Ok(())
}
