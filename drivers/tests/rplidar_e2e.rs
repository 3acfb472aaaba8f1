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

use layoutd_ipc::transport::{Ipc, IpcOptions, ScanSubscriber};
use layoutd_ipc::{LidarSample, ScanHeader, ScanMode, SAMPLE_FLAG_NO_RETURN};
use layoutd_rplidar_emulator::encode::varbitscale_encode;
use layoutd_rplidar_emulator::{DeviceConfig, Emulator, Faults, PolygonRoom, TruthSample};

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

// ---------------------------------------------------------------------------
// Against the emulator's truth stream: lost and corrupted capsules, and the
// stamps (docs/design.md §3.4-3.5).

/// The truth samples that went out, sorted by counter-clockwise angle.
struct Truth {
    /// (angle_ccw rad, range m, acquisition ns)
    by_angle: Vec<(f64, f64, u64)>,
}

/// Angle quantisation: the driver truncates the q16 angle to q6 (1/64 deg),
/// so its angle is within one q6 unit of the device's; half a unit more for
/// the f32 conversion.
const TOL_ANGLE_RAD: f64 = 1.5 / 64.0 * std::f64::consts::PI / 180.0;
/// Range quantisation: the driver's range is the device's q2 millimetres
/// exactly; half a millimetre covers the f32 metres.
const TOL_RANGE_M: f64 = 0.0005;

impl Truth {
    fn new(samples: Vec<TruthSample>) -> Self {
        let mut by_angle: Vec<(f64, f64, u64)> = samples
            .iter()
            .filter(|t| t.sent)
            .map(|t| (t.angle_ccw_rad(), t.range_mm / 1000.0, t.t_ns))
            .collect();
        by_angle.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self { by_angle }
    }

    /// The acquisition times of the sent samples that match this angle and
    /// range within the format's quantisation.
    fn matches(&self, angle: f64, range: f64, out: &mut Vec<u64>) {
        out.clear();
        let tau = std::f64::consts::TAU;
        for centre in [angle, angle - tau, angle + tau] {
            let lo = centre - TOL_ANGLE_RAD;
            let hi = centre + TOL_ANGLE_RAD;
            let start = self.by_angle.partition_point(|x| x.0 < lo);
            for x in &self.by_angle[start..] {
                if x.0 > hi {
                    break;
                }
                if (x.1 - range).abs() <= TOL_RANGE_M {
                    out.push(x.2);
                }
            }
        }
    }
}

/// What the published scans look like against the truth.
#[derive(Debug, Default)]
struct Verdict {
    samples: usize,
    wrong: usize,
    first_wrong: String,
    /// |stamp - acquisition| of every matched sample, ns.
    stamp_errors: Vec<f64>,
}

fn judge(truth: &Truth, scans: &[Scan]) -> Verdict {
    let mut v = Verdict::default();
    let mut m = Vec::new();
    for s in scans {
        for x in &s.samples {
            v.samples += 1;
            let r = if x.flags & SAMPLE_FLAG_NO_RETURN != 0 {
                0.0
            } else {
                x.range_m as f64
            };
            truth.matches(x.angle_rad as f64, r, &mut m);
            if m.is_empty() {
                v.wrong += 1;
                if v.first_wrong.is_empty() {
                    v.first_wrong =
                        format!("scan {} angle {} range {r}", s.header.sequence, x.angle_rad);
                }
                continue;
            }
            let stamp = s.header.stamp_start_ns + x.offset_ns as u64;
            // The same angle and range recur every revolution (the room is
            // static): the acquisition nearest the stamp is this sample's.
            let err = m
                .iter()
                .map(|&t| stamp as f64 - t as f64)
                .min_by(|a, b| a.abs().total_cmp(&b.abs()))
                .unwrap_or(f64::INFINITY);
            v.stamp_errors.push(err.abs());
        }
    }
    v
}

fn percentile(v: &[f64], p: f64) -> f64 {
    let mut a = v.to_vec();
    a.sort_by(|x, y| x.total_cmp(y));
    if a.is_empty() {
        return f64::NAN;
    }
    a[((a.len() as f64 * p) as usize).min(a.len() - 1)]
}

/// The last value of `key=N` in the driver's "decode stats" log lines.
fn logged_stat(log: &str, key: &str) -> Option<u64> {
    let pat = format!("{key}=");
    log.lines()
        .rev()
        .filter(|l| l.contains("decode stats"))
        .filter_map(|l| {
            let i = l.find(&pat)? + pat.len();
            l[i..]
                .split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        })
        .next()
}

/// Stamps rise from scan to scan, and consecutive whole scans start one
/// revolution (100 ms at 10 Hz, 1600 samples) apart.
fn assert_monotonic_and_even(scans: &[Scan]) {
    for w in scans.windows(2) {
        let (a, b) = (&w[0].header, &w[1].header);
        assert!(
            b.stamp_start_ns > a.stamp_end_ns,
            "scan {} starts at {} before scan {} ends at {}",
            b.sequence,
            b.stamp_start_ns,
            a.sequence,
            a.stamp_end_ns
        );
        // Whole revolutions only: one whose first capsules were lost starts
        // later (its revolution boundary was in the gap).
        let whole = |h: &ScanHeader| h.lost_samples == 0 && h.sample_count >= 1595;
        if b.sequence == a.sequence + 1 && whole(a) && whole(b) {
            let dt = (b.stamp_start_ns - a.stamp_start_ns) as f64 / 1e6;
            assert!(
                (dt - 100.0).abs() <= 1.5,
                "scans {} and {} start {dt:.3} ms apart",
                a.sequence,
                b.sequence
            );
        }
    }
}

fn delivered_share(scans: &[Scan]) -> f64 {
    let got: usize = scans.iter().map(|s| s.samples.len()).sum();
    got as f64 / (scans.len() as f64 * 1600.0)
}

fn capsule_fault_run(name: &str, faults: Faults) -> (Verdict, f64, u64, u64, u64) {
    let (dir, root) = setup(name);
    let (emu, link) = emulator(&dir, faults);
    emu.record_truth();
    let (_ipc, sub) = subscriber(&root);
    let driver = Driver::spawn(&link, &root, &dir);
    let _ = collect(&sub, 1, Duration::from_secs(8), &driver);
    let scans = collect(&sub, 60, Duration::from_secs(12), &driver);
    // The truth of every sample the scans hold was recorded before they
    // were published.
    let truth = Truth::new(emu.take_truth());
    let v = judge(&truth, &scans);
    let share = delivered_share(&scans);
    let c = emu.counters();
    let dropped = c.packets_dropped.load(std::sync::atomic::Ordering::Relaxed);
    let corrupted = c
        .packets_corrupted
        .load(std::sync::atomic::Ordering::Relaxed);
    drop(driver);
    let log = std::fs::read_to_string(dir.join("driver.log")).unwrap_or_default();
    let breaks = logged_stat(&log, "continuity_breaks").unwrap_or(0);
    emu.shutdown();
    assert_monotonic_and_even(&scans);
    (v, share, breaks, dropped, corrupted)
}

#[test]
fn ten_percent_of_capsules_dropped_gives_no_wrong_sample() {
    let (v, share, breaks, dropped, _) = capsule_fault_run(
        "drop10",
        Faults {
            drop_packets: 0.10,
            ..Faults::default()
        },
    );
    eprintln!(
        "10 % of capsules dropped ({dropped} dropped): {} wrong of {} published samples, \
         {:.1} % of the device's samples delivered, {breaks} discarded pairs; \
         stamp error p50 {:.2} ms p99 {:.2} ms",
        v.wrong,
        v.samples,
        100.0 * share,
        percentile(&v.stamp_errors, 0.5) / 1e6,
        percentile(&v.stamp_errors, 0.99) / 1e6,
    );
    assert!(dropped > 100, "fault injection inactive");
    assert_eq!(v.wrong, 0, "first wrong sample: {}", v.first_wrong);
    assert!(breaks > 0, "no discarded pair counted");
    assert!(share > 0.6, "only {:.1} % delivered", 100.0 * share);
}

#[test]
fn ten_percent_of_capsules_corrupted_gives_no_wrong_sample() {
    let (v, share, _, _, corrupted) = capsule_fault_run(
        "corrupt10",
        Faults {
            corrupt_packets: 0.10,
            ..Faults::default()
        },
    );
    eprintln!(
        "10 % of capsules corrupted ({corrupted} corrupted): {} wrong of {} published samples, \
         {:.1} % of the device's samples delivered",
        v.wrong,
        v.samples,
        100.0 * share
    );
    assert!(corrupted > 100, "fault injection inactive");
    assert_eq!(v.wrong, 0, "first wrong sample: {}", v.first_wrong);
    assert!(share > 0.6, "only {:.1} % delivered", 100.0 * share);
}

/// Stamps against the truth in steady state and after the driver process
/// (its reading thread with it) is stopped for 0.3 s. Wall-clock timing on
/// a shared machine is noisy: the 5 ms bound is asserted in the filter's
/// deterministic unit tests (`rplidar::timestamp`); here the stamps must be
/// monotonic and evenly spaced and within a looser bound, and the measured
/// p99 is printed.
#[test]
fn stamps_follow_the_device_clock_through_a_reader_pause() {
    let (dir, root) = setup("stamps");
    let (emu, link) = emulator(&dir, Faults::default());
    emu.record_truth();
    let (_ipc, sub) = subscriber(&root);
    let driver = Driver::spawn(&link, &root, &dir);
    let _ = collect(&sub, 10, Duration::from_secs(9), &driver);
    let steady = collect(&sub, 30, Duration::from_secs(5), &driver);
    // The fault: the driver is stopped for 0.3 s (its reader with it), then
    // reads what the device sent meanwhile in one burst.
    let pid = driver.child.id() as i32;
    // SAFETY: signals to the child this test spawned and still owns.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let resume_at = Instant::now() + Duration::from_millis(300);
    while Instant::now() < resume_at {
        std::thread::sleep(resume_at.saturating_duration_since(Instant::now()));
    }
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let after = collect(&sub, 20, Duration::from_secs(5), &driver);
    let truth = Truth::new(emu.take_truth());
    let vs = judge(&truth, &steady);
    let va = judge(&truth, &after);
    let (p99s, p99a) = (
        percentile(&vs.stamp_errors, 0.99) / 1e6,
        percentile(&va.stamp_errors, 0.99) / 1e6,
    );
    let gaps: Vec<f64> = after
        .windows(2)
        .map(|w| (w[1].header.stamp_start_ns - w[0].header.stamp_start_ns) as f64 / 1e6)
        .collect();
    let arrivals: Vec<f64> = after
        .windows(2)
        .map(|w| (w[1].received - w[0].received).as_secs_f64() * 1e3)
        .take(5)
        .collect();
    eprintln!(
        "stamp error vs truth: steady p50 {:.2} ms p99 {p99s:.2} ms; after a 0.3 s pause p50 {:.2} ms \
         p99 {p99a:.2} ms; scan-start gaps after the pause {:?} ms (arrival gaps {:?} ms)",
        percentile(&vs.stamp_errors, 0.5) / 1e6,
        percentile(&va.stamp_errors, 0.5) / 1e6,
        &gaps[..gaps.len().min(5)],
        arrivals,
    );
    drop(driver);
    emu.shutdown();
    assert_eq!(
        vs.wrong + va.wrong,
        0,
        "{} {}",
        vs.first_wrong,
        va.first_wrong
    );
    let mut all = steady;
    all.extend(after);
    assert_monotonic_and_even(&all);
    assert!(p99s <= 15.0, "steady p99 {p99s:.2} ms");
    assert!(p99a <= 15.0, "after-pause p99 {p99a:.2} ms");
}

/// A device that falls behind: its writer stops for 0.3 s every second and
/// then sends the backlog in one burst, while 5 % of its capsules are lost.
#[test]
fn writer_pauses_and_lost_capsules_keep_samples_and_stamps_right() {
    let (dir, root) = setup("wpause");
    let (emu, link) = emulator(
        &dir,
        Faults {
            drop_packets: 0.05,
            writer_pause_every: Some(Duration::from_secs(1)),
            writer_pause_for: Duration::from_millis(300),
            ..Faults::default()
        },
    );
    emu.record_truth();
    let (_ipc, sub) = subscriber(&root);
    let driver = Driver::spawn(&link, &root, &dir);
    let _ = collect(&sub, 10, Duration::from_secs(10), &driver);
    let scans = collect(&sub, 40, Duration::from_secs(8), &driver);
    let truth = Truth::new(emu.take_truth());
    let v = judge(&truth, &scans);
    drop(driver);
    emu.shutdown();
    let p99 = percentile(&v.stamp_errors, 0.99) / 1e6;
    eprintln!(
        "writer paused 0.3 s every 1 s, 5 % capsules lost: {} wrong of {} samples, {:.1} % delivered, \
         stamp error p50 {:.2} ms p99 {p99:.2} ms",
        v.wrong,
        v.samples,
        100.0 * delivered_share(&scans),
        percentile(&v.stamp_errors, 0.5) / 1e6,
    );
    assert_eq!(v.wrong, 0, "first wrong sample: {}", v.first_wrong);
    assert_monotonic_and_even(&scans);
    assert!(p99 <= 15.0, "p99 {p99:.2} ms");
}
