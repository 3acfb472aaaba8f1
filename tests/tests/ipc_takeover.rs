//! A publisher killed with SIGKILL is replaced by a new process that takes
//! the service over (stale nodes are cleaned at start; iceoryx2 issues #601
//! and #1584), and the subscriber receives from the new one.

use std::time::Duration;

use layoutd_ipc::transport::{Ipc, IpcOptions, NodeLiveness};
use layoutd_tests::{unique_root, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_ipc-peer");
const T: Duration = Duration::from_secs(10);

#[test]
fn sigkilled_publishers_are_replaced_while_the_subscriber_stays() -> anyhow::Result<()> {
    let root = unique_root("takeover");
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-subscriber"))?;
    let scans = ipc.scan_subscriber()?;
    let mut killed: Option<u32> = None;
    // Three generations: max_publishers is 2, so without cleanup the third
    // could not even create its publisher.
    for generation in 0..4u64 {
        let mut peer = Peer::spawn("publisher", PEER, &["peer", &root])?;
        let ready = peer.expect("READY", T)?;
        if let Some(pid) = killed {
            // The new process cleaned the dead node at start (or another
            // process of this machine did first: nodes are global).
            let stale = ipc
                .nodes()?
                .into_iter()
                .any(|n| n.pid == pid as i32 && n.liveness == NodeLiveness::Dead);
            assert!(
                !stale,
                "generation {generation}: dead pid {pid} still listed after {ready}"
            );
        }
        peer.send(&format!("scan 1600 {generation} {generation}"))?;
        peer.expect("SENT scan", T)?;
        let s = scans
            .receive_timeout(T)?
            .expect("scan from the current publisher");
        assert_eq!(s.user_header().sequence, generation);
        drop(s);
        if generation == 3 {
            assert!(peer.finish(T)?.success());
        } else {
            killed = Some(peer.pid());
            peer.kill()?;
        }
    }
    Ok(())
}

#[test]
fn service_owned_only_by_a_killed_process_is_recreated() -> anyhow::Result<()> {
    let root = unique_root("orphan");
    let mut first = Peer::spawn("first publisher", PEER, &["peer", &root])?;
    first.expect("READY", T)?;
    let dead_pid = first.pid() as i32;
    first.kill()?;

    // The dead node is listed as dead until someone cleans it: opening an
    // Ipc does (unless a parallel test's process did first: nodes are global).
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-subscriber"))?;
    // A parallel test's process may be cleaning the same global node list at
    // that moment and leave this node half-removed for the next cleanup:
    // clean again (bounded) before judging.
    let listed = |ipc: &Ipc| -> anyhow::Result<bool> {
        Ok(ipc
            .nodes()?
            .iter()
            .any(|n| n.pid == dead_pid && n.liveness == NodeLiveness::Dead))
    };
    for _ in 0..3 {
        if !listed(&ipc)? {
            break;
        }
        ipc.cleanup_dead_nodes();
    }
    assert!(
        !listed(&ipc)?,
        "dead pid {dead_pid} still listed after cleanup"
    );
    let scans = ipc.scan_subscriber()?;
    let mut second = Peer::spawn("second publisher", PEER, &["peer", &root])?;
    second.expect("READY", T)?;
    second.send("scan 800 1 11")?;
    second.expect("SENT scan", T)?;
    let s = scans
        .receive_timeout(T)?
        .expect("scan from the new publisher");
    assert_eq!((s.user_header().sequence, s.payload().len()), (11, 800));
    drop(s);
    assert!(second.finish(T)?.success());
    Ok(())
}
