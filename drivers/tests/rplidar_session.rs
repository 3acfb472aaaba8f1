//! The device session against the emulator on a real pty: the connect
//! sequence and mode enumeration, every measurement format end to end through
//! `serialport`, Protection Stop answered by RESET, a device left streaming,
//! wrong baud rates, stalls as distinct timeouts, and unplug as a disconnect.

use std::time::Duration;

use layoutd_drivers::rplidar::protocol::{Health, HealthStatus};
use layoutd_drivers::rplidar::session::{ModeSelect, Session, SessionConfig, SessionError};
use layoutd_rplidar_emulator::{DeviceConfig, Emulator, Faults, PolygonRoom};

fn emu(cfg: DeviceConfig, faults: Faults) -> Emulator {
    Emulator::spawn(cfg, Box::new(PolygonRoom::l_shaped()), faults, None).expect("emulator")
}

fn scfg(e: &Emulator) -> SessionConfig {
    let mut c = SessionConfig::new(e.path());
    c.baud_fallbacks.clear();
    c
}

#[test]
fn connect_enumerates_modes_and_streams_every_format() {
    let e = emu(DeviceConfig::a3_with_dense(), Faults::default());
    let room = PolygonRoom::l_shaped();
    for (mode, samples_per_rev) in [
        ("Standard", 400),
        ("Express", 800),
        ("Boost", 1600),
        ("DenseBoost", 1600),
    ] {
        let mut c = scfg(&e);
        c.mode = ModeSelect::Name(mode.into());
        let s = Session::connect(&c).expect("connect");
        let r = s.report().clone();
        assert_eq!(r.model.name(), "A3M1");
        assert_eq!(r.info.firmware_string(), "1.29");
        let names: Vec<&str> = r.modes.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "Standard",
                "Express",
                "Boost",
                "Sensitivity",
                "Stability",
                "DenseBoost"
            ]
        );
        assert_eq!(r.typical_mode, 3);
        assert_eq!(r.modes[3].us_per_sample, 62.5);
        assert_eq!(r.modes[3].answer_type, 0x84);
        assert_eq!(r.modes[3].max_distance_m, 25.0);
        assert!(r.describe().contains("Sensitivity") && r.describe().contains("[typical]"));
        let mut s = s.start_scan().expect("scan");
        for _ in 0..2 {
            let rev = s.next_revolution().expect("revolution");
            let n = rev.revolution.nodes.len() as i64;
            assert!((n - samples_per_rev).abs() <= 2, "{mode}: {n} samples");
            for x in &rev.revolution.nodes {
                if x.node.dist_q2 == 0 {
                    continue;
                }
                let a = x.node.angle_ccw_rad() as f64;
                let truth = room.raycast(room.heading + a).expect("hit");
                // Loose here (the e2e test checks the exact quantisation).
                assert!(
                    (x.node.range_m() as f64 - truth).abs() < 0.02 + truth * 0.01,
                    "{mode}"
                );
            }
        }
        s.stop().expect("stop");
    }
}

#[test]
fn protection_stop_is_answered_by_reset() {
    let mut cfg = DeviceConfig::a3();
    cfg.health = Health {
        status: HealthStatus::Error,
        error_code: 4,
    };
    let e = emu(cfg.clone(), Faults::default());
    let s = Session::connect(&scfg(&e)).expect("connect after RESET");
    let r = s.report();
    assert!(r.was_reset);
    assert_eq!(r.health.status, HealthStatus::Good);
    drop(s);
    cfg.persistent_fault = true;
    let e = emu(cfg, Faults::default());
    match Session::connect(&scfg(&e)) {
        Err(SessionError::HardwareFault { error_code: 4 }) => {}
        other => panic!("expected a hardware fault, got {:?}", other.err()),
    }
}

#[test]
fn device_left_streaming_is_recovered() {
    let e = emu(DeviceConfig::a3(), Faults::default());
    let c = scfg(&e);
    let s = Session::connect(&c).expect("connect");
    let mut s = s.start_scan().expect("scan");
    s.next_revolution().expect("revolution");
    // A crashed process: the port closes without STOP; the device keeps streaming.
    drop(s);
    let s = Session::connect(&c).expect("reconnect to a streaming device");
    let mut s = s.start_scan().expect("scan");
    s.next_revolution().expect("revolution");
}

#[test]
fn wrong_baud_is_reported_as_such_and_fallback_finds_the_rate() {
    let mut cfg = DeviceConfig::a3();
    cfg.baud = 115_200;
    let e = emu(cfg, Faults::default());
    let c = scfg(&e);
    let err = Session::connect(&c).err().expect("must fail at 256000");
    assert!(matches!(err, SessionError::WrongBaud { .. }), "{err}");
    assert!(err.to_string().contains("wrong baud rate"), "{err}");
    let mut c = scfg(&e);
    c.baud_fallbacks = vec![115_200];
    let s = Session::connect(&c).expect("fallback");
    assert_eq!(s.report().baud, 115_200);
}

#[test]
fn stall_is_a_revolution_timeout_and_unplug_a_disconnect() {
    let faults = Faults {
        stall_every: Some(Duration::from_millis(600)),
        stall_for: Duration::from_millis(900),
        ..Faults::default()
    };
    let e = emu(DeviceConfig::a3(), faults);
    let mut c = scfg(&e);
    c.timeouts.revolution = Duration::from_millis(500);
    let s = Session::connect(&c).expect("connect");
    let mut s = s.start_scan().expect("scan");
    let mut saw_timeout = false;
    for _ in 0..20 {
        match s.next_revolution() {
            Ok(_) => {}
            Err(err) => {
                assert!(err.is_timeout(), "{err}");
                assert!(matches!(err, SessionError::NoRevolution { .. }));
                saw_timeout = true;
                break;
            }
        }
    }
    assert!(saw_timeout);
    drop(s);
    let e = emu(DeviceConfig::a3(), Faults::default());
    let s = Session::connect(&scfg(&e)).expect("connect");
    let mut s = s.start_scan().expect("scan");
    s.next_revolution().expect("revolution");
    e.disconnect();
    let err = loop {
        match s.next_revolution() {
            Ok(_) => continue,
            Err(err) => break err,
        }
    };
    assert!(matches!(err, SessionError::Disconnected(_)), "{err}");
    assert!(!err.is_timeout() && !err.is_permanent());
}

#[test]
fn missing_port_and_permission_messages() {
    let c = SessionConfig::new("/dev/serial/by-id/layoutd-does-not-exist");
    let err = Session::connect(&c).err().expect("no such port");
    assert!(err.is_absent(), "{err}");
    // Permission denied cannot be provoked as root; check the message instead.
    let p = layoutd_drivers::rplidar::session::OpenError::PermissionDenied {
        path: "/dev/ttyUSB0".into(),
    };
    assert!(p.to_string().contains("dialout"));
}
