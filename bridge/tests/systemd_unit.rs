//! `systemd/layoutd-bridge.service`: passes `systemd-analyze verify`, keeps
//! a low `systemd-analyze security` exposure, is part of `layoutd.target`,
//! and carries every hardening directive of `layoutd.service` with the same
//! value, except the networking ones (the bridge speaks TCP/UDP). Skips with
//! a message when systemd-analyze is not installed.

#[path = "../../systemd/tests/side_unit.rs"]
mod side_unit;

#[test]
fn the_unit_has_the_daemons_hardening_except_networking() {
    side_unit::check_hardening_except_networking(
        "layoutd-bridge.service",
        "AF_UNIX AF_INET AF_INET6 AF_NETLINK",
    );
}

#[test]
fn the_unit_verifies_and_reports_its_exposure() {
    side_unit::check_verify_and_exposure(
        "layoutd-bridge.service",
        "/usr/bin/layoutd-bridge",
        env!("CARGO_BIN_EXE_layoutd-bridge"),
    );
}
