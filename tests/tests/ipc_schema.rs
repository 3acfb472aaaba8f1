//! A peer built with another schema version gets an error naming both
//! versions and the service, never misread bytes.

use std::time::Duration;

use layoutd_ipc::transport::{Ipc, IpcError, IpcOptions};
use layoutd_ipc::{service_name, Topic};
use layoutd_tests::{unique_root, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_ipc-peer");
const T: Duration = Duration::from_secs(10);

#[test]
fn other_schema_version_is_named() -> anyhow::Result<()> {
    let root = unique_root("schema-v3");
    let mut foreign = Peer::spawn("v3 peer", PEER, &["foreign", &root, "attr"])?;
    foreign.expect("READY", T)?;
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-v2"))?;
    let err = ipc
        .scan_subscriber()
        .expect_err("a v2 subscriber must not open a v3 service");
    eprintln!("{err}");
    let IpcError::SchemaMismatch(m) = &err else {
        panic!("wrong error: {err}")
    };
    assert_eq!(m.ours, 2);
    assert_eq!(m.theirs.as_deref(), Some("3"));
    assert_eq!(m.service, service_name(&root, Topic::Scan));
    let text = err.to_string();
    for needle in [
        "schema version 3",
        "schema version 2",
        "layoutd.v3.ScanHeader",
        "layoutd.v2.ScanHeader",
        &m.service,
    ] {
        assert!(text.contains(needle), "{needle:?} missing in: {text}");
    }
    // A publisher is refused the same way.
    assert!(matches!(
        ipc.scan_publisher(),
        Err(IpcError::SchemaMismatch(_))
    ));
    assert!(foreign.finish(T)?.success());
    Ok(())
}

#[test]
fn other_type_under_the_same_version_is_named() -> anyhow::Result<()> {
    let root = unique_root("schema-type");
    let mut foreign = Peer::spawn("foreign-type peer", PEER, &["foreign", &root, "type"])?;
    foreign.expect("READY", T)?;
    let ipc = Ipc::open_with(&root, &IpcOptions::new("test-v2"))?;
    let err = ipc
        .scan_subscriber()
        .expect_err("mismatched types must not open");
    eprintln!("{err}");
    let IpcError::SchemaMismatch(m) = &err else {
        panic!("wrong error: {err}")
    };
    assert_eq!(m.theirs.as_deref(), Some("2"));
    let text = err.to_string();
    assert!(
        text.contains("other types") && text.contains("layoutd.v3.ScanHeader"),
        "{text}"
    );
    assert!(foreign.finish(T)?.success());
    Ok(())
}
