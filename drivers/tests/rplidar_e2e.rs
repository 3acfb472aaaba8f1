//! End to end: emulator (ultra capsules, 10 Hz, 1600 samples a revolution,
//! on a pty behind a symlink) -> `rplidar-driver` (a spawned process) ->
//! iceoryx2 -> a subscriber here, which checks every sample against the
//! emulator's world.
//!
//! Each test uses its own service root and symlink, waits for events with
//! deadlines (never sleeps for results), and kills only the driver it spawned.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use layoutd_drivers::rplidar::decode::varbitscale_encode;
use layoutd_drivers::rplidar::emulator::{DeviceConfig, Emulator, Faults, PolygonRoom};
use layoutd_ipc::transport::{Ipc, IpcOptions, ScanSubscriber};
use layoutd_ipc::{LidarSample, ScanHeader, ScanMode, SAMPLE_FLAG_NO_RETURN};

struct Driver {
    child: Child,
    log: PathBuf,
}

impl Driver {
    fn spawn(port: &Path, root: &str, dir: &Path) -> Self {
        let log = dir.join("driver.log");
        let f = std::fs::File::create(&log).expect("log file");
        let child = Command::new(env!("CARGO_BIN_EXE_rplidar-driver"))
            .arg("--port")
            .arg(port)
            .arg("--root")
            .arg(root)
            .arg("--config")
            .arg(write_config(dir))
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(f)
            .spawn()
            .expect("spawning rplidar-driver");
        Self { child, log }
    }

    fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        // SIGTERM first so the driver sends STOP and leaves cleanly.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let end = Instant::now() + Duration::from_secs(3);
        while Instant::now() < end {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn write_config(dir: &Path) -> PathBuf {
    let p = dir.join("layoutd.toml");
    // The shipped defaults plus a quick reconnect; port, root come from flags.
    std::fs::write(
        &p,
        "[rplidar]\nmodel = \"a3\"\n[rplidar.reconnect]\ninitial_s = 0.1\nmax_s = 0.5\n",
    )
    .expect("config");
    p
}

fn setup(name: &str) -> (PathBuf, String) {
    let dir =
        std::env::temp_dir().join(format!("layoutd-rplidar-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    (dir, format!("e2e{}{name}", std::process::id()))
}

fn subscriber(root: &str) -> (Ipc, ScanSubscriber) {
    let ipc = Ipc::open_with(root, &IpcOptions::new("rplidar-e2e-test")).expect("ipc");
    let sub = ipc.scan_subscriber().expect("subscriber");
    (ipc, sub)
}

struct Scan {
    header: ScanHeader,
    samples: Vec<LidarSample>,
    received: Instant,
}

fn next_scan(sub: &ScanSubscriber, timeout: Duration) -> Option<Scan> {
    let s = sub.receive_timeout(timeout).expect("receive")?;
    Some(Scan {
        header: *s.user_header(),
        samples: s.payload().to_vec(),
        received: Instant::now(),
    })
}

fn collect(sub: &ScanSubscriber, n: usize, deadline: Duration, driver: &Driver) -> Vec<Scan> {
    let end = Instant::now() + deadline;
    let mut v = Vec::new();
    while v.len() < n {
        let left = end.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "only {} of {n} scans in {deadline:?}\n{}",
            v.len(),
            driver.log()
        );
        if let Some(s) = next_scan(sub, left) {
            v.push(s);
        }
    }
    v
}

/// Quantisation tolerance of an ultra-capsule sample at `r` metres along
/// `a`: the distance step of its scale level, plus what 1/64 deg of angle
/// truncation (and the compensation's dependence on the quantised distance)
/// moves the range along this ray.
fn tolerance_m(room: &PolygonRoom, a: f64, r: f64) -> f64 {
    let lvl = varbitscale_encode((r * 1000.0) as u32).1;
    let step = (1u32 << lvl) as f64 / 1000.0;
    let da = (1.5f64 / 64.0).to_radians();
    let r0 = room.raycast(room.heading + a).unwrap_or(r);
    let slope = [da, -da]
        .iter()
        .filter_map(|d| room.raycast(room.heading + a + d))
        .map(|x| (x - r0).abs())
        .fold(0.0, f64::max);
    step + slope + 0.001
}

/// Counts samples that disagree with the world.
fn wrong_samples(room: &PolygonRoom, scans: &[Scan]) -> (usize, usize, String) {
    let mut wrong = 0;
    let mut valid = 0;
    let mut first = String::new();
    for s in scans {
        for x in &s.samples {
            assert!(x.angle_rad.is_finite() && (0.0..std::f32::consts::TAU).contains(&x.angle_rad));
            if x.flags & SAMPLE_FLAG_NO_RETURN != 0 {
                continue;
            }
            valid += 1;
            let a = x.angle_rad as f64;
            let truth = room.raycast(room.heading + a).unwrap_or(0.0);
            let tol = tolerance_m(room, a, truth);
            if (x.range_m as f64 - truth).abs() > tol {
                if first.is_empty() {
                    first = format!("angle {a} range {} truth {truth} tol {tol}", x.range_m);
                }
                wrong += 1;
            }
        }
    }
    (wrong, valid, first)
}

fn emulator(dir: &Path, faults: Faults) -> (Emulator, PathBuf) {
    let link = dir.join("rplidar");
    let emu = Emulator::spawn(
        DeviceConfig::a3(),
        Box::new(PolygonRoom::l_shaped()),
        faults,
        Some(&link),
    )
    .expect("emulator");
    (emu, link)
}

#[test]
fn scans_arrive_at_rate_and_match_the_world() {
    let (dir, root) = setup("clean");
    let (emu, link) = emulator(&dir, Faults::default());
    let (_ipc, sub) = subscriber(&root);
    let driver = Driver::spawn(&link, &root, &dir);
    // First scan within the connect + spin-up budget.
    let _ = collect(&sub, 1, Duration::from_secs(8), &driver);
    let scans = collect(&sub, 20, Duration::from_secs(4), &driver);
    let room = PolygonRoom::l_shaped();
    // Rate: device stamps and arrival times both at 10 Hz.
    let n = scans.len() as f64 - 1.0;
    let stamp_period = (scans[scans.len() - 1].header.stamp_start_ns
        - scans[0].header.stamp_start_ns) as f64
        / n
        / 1e9;
    let wall_period = (scans[scans.len() - 1].received - scans[0].received).as_secs_f64() / n;
    assert!(
        (stamp_period - 0.1).abs() < 0.003,
        "stamp period {stamp_period}"
    );
    assert!(
        (wall_period - 0.1).abs() < 0.01,
        "arrival period {wall_period}"
    );
    for (seq, s) in (scans[0].header.sequence..).zip(scans.iter()) {
        assert_eq!(s.header.scan_mode, ScanMode::Sensitivity as u32);
        assert_eq!(s.header.sequence, seq);
        assert!(
            (1595..=1605).contains(&s.header.sample_count),
            "{}",
            s.header.sample_count
        );
        assert_eq!(s.header.lost_samples, 0);
        assert!(s.header.stamp_end_ns > s.header.stamp_start_ns);
        let span = (s.header.stamp_end_ns - s.header.stamp_start_ns) as f64 / 1e9;
        assert!((span - 0.1).abs() < 0.002, "span {span}");
    }
    let (wrong, valid, first) = wrong_samples(&room, &scans);
    let total: usize = scans.iter().map(|s| s.samples.len()).sum();
    assert_eq!(wrong, 0, "{wrong} wrong samples, first: {first}");
    // Only occlusion edges of the L are unrepresentable (no return).
    assert!(
        valid as f64 > 0.99 * total as f64,
        "{valid} valid of {total}"
    );
    drop(driver);
    emu.shutdown();
}

#[test]
fn one_percent_corrupted_bytes() {
    let (dir, root) = setup("corrupt");
    // 1 % of the bytes corrupted, in bursts of 1024 bytes (an errored USB
    // transfer). Independent 1 % byte errors would leave only 0.99^264 = 7 %
    // of capsule pairs intact: no decoder of this format could keep 98 %.
    let (emu, link) = emulator(&dir, Faults::corrupted_fraction(0.01, 1024));
    let (_ipc, sub) = subscriber(&root);
    let driver = Driver::spawn(&link, &root, &dir);
    let _ = collect(&sub, 1, Duration::from_secs(8), &driver);
    let before = emu
        .counters()
        .samples
        .load(std::sync::atomic::Ordering::Relaxed);
    let scans = collect(&sub, 60, Duration::from_secs(9), &driver);
    let sent = emu
        .counters()
        .samples
        .load(std::sync::atomic::Ordering::Relaxed)
        - before;
    let corrupted = emu
        .counters()
        .bytes_corrupted
        .load(std::sync::atomic::Ordering::Relaxed);
    let out = emu
        .counters()
        .bytes_out
        .load(std::sync::atomic::Ordering::Relaxed);
    let got: usize = scans.iter().map(|s| s.samples.len()).sum();
    // 60 revolutions of 1600 samples: the samples the emulator sent meanwhile.
    let expected = 60.0 * 1600.0;
    let fraction = got as f64 / expected;
    let lost: u32 = scans.iter().map(|s| s.header.lost_samples).sum();
    eprintln!(
        "corrupted {corrupted} of {out} bytes ({:.2} %), received {got} of {expected} samples ({:.2} %), \
         {lost} reported lost, emulator generated {sent}",
        100.0 * corrupted as f64 / out as f64,
        100.0 * fraction
    );
    assert!(
        corrupted as f64 > 0.005 * out as f64,
        "fault injection inactive"
    );
    assert!(
        fraction >= 0.98,
        "only {:.2} % of samples arrived",
        100.0 * fraction
    );
    let (wrong, _, first) = wrong_samples(&PolygonRoom::l_shaped(), &scans);
    assert_eq!(wrong, 0, "{wrong} wrong samples, first: {first}");
    drop(driver);
    emu.shutdown();
}

#[test]
fn unplug_for_three_seconds_and_replug() {
    let (dir, root) = setup("replug");
    let (emu, link) = emulator(&dir, Faults::default());
    let (_ipc, sub) = subscriber(&root);
    let mut driver = Driver::spawn(&link, &root, &dir);
    let _ = collect(&sub, 3, Duration::from_secs(8), &driver);
    emu.disconnect();
    // The outage itself is fault timing, not synchronisation.
    let outage_end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < outage_end {
        let _ = next_scan(&sub, outage_end.saturating_duration_since(Instant::now()));
    }
    assert!(!link.exists(), "symlink removed while unplugged");
    emu.reconnect();
    let back = Instant::now();
    let deadline = back + Duration::from_secs(2);
    let resumed = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "no scan within 2 s of the replug\n{}",
            driver.log()
        );
        if let Some(s) = next_scan(&sub, left) {
            // A scan measured after the replug (not one queued before).
            if s.received > back && s.header.stamp_start_ns > 0 {
                break s;
            }
        }
    };
    eprintln!(
        "scans resumed {:?} after the replug",
        resumed.received - back
    );
    assert!(emu.generation() >= 2);
    assert!(
        driver.alive(),
        "the driver must not have restarted\n{}",
        driver.log()
    );
    let more = collect(&sub, 5, Duration::from_secs(2), &driver);
    assert!(more
        .iter()
        .all(|s| s.header.sequence > resumed.header.sequence - 1));
    assert!(driver.log().contains("reconnected"), "{}", driver.log());
    drop(driver);
    emu.shutdown();
}
