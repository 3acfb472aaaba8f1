//! One driver per device and per root's scan service:
//! a second `rplidar-driver` on the same pty, or publishing the same root's
//! scans from another device, refuses to start and names the first's pid;
//! once the first is SIGKILLed a new one starts. Real processes, the
//! emulator on a pty behind a symlink, unique roots and folders per test.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use layoutd_rplidar_emulator::{DeviceConfig, Emulator, Faults, PolygonRoom};

struct Driver {
    child: Child,
    log: PathBuf,
}

impl Driver {
    fn spawn(port: &Path, root: &str, dir: &Path, n: u32) -> Self {
        let log = dir.join(format!("driver-{n}.log"));
        let f = std::fs::File::create(&log).expect("log file");
        let config = dir.join("layoutd.toml");
        std::fs::write(&config, "[rplidar]\nmodel = \"a3\"\n").expect("config");
        let child = Command::new(env!("CARGO_BIN_EXE_rplidar-driver"))
            .arg("--port")
            .arg(port)
            .arg("--root")
            .arg(root)
            .arg("--config")
            .arg(&config)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(f)
            .spawn()
            .expect("spawning rplidar-driver");
        Self { child, log }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits for a log line (a log file has no change notification: polled
    /// against a deadline).
    fn wait_log(&mut self, needle: &str, limit: Duration) {
        let t0 = Instant::now();
        while !self.log().contains(needle) {
            assert!(
                matches!(self.child.try_wait(), Ok(None)),
                "driver exited:\n{}",
                self.log()
            );
            assert!(
                t0.elapsed() < limit,
                "no {needle:?} within {limit:?}:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn wait_exit(&mut self, limit: Duration) -> std::process::ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return s;
            }
            assert!(t0.elapsed() < limit, "driver did not exit:\n{}", self.log());
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn setup(name: &str) -> (PathBuf, String) {
    let dir = std::env::temp_dir().join(format!(
        "layoutd-driver-locks-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    (dir, format!("locks{}{name}", std::process::id()))
}

fn emulator(link: &Path) -> Emulator {
    Emulator::spawn(
        DeviceConfig::a3(),
        Box::new(PolygonRoom::l_shaped()),
        Faults::default(),
        Some(link),
    )
    .expect("emulator")
}

#[test]
fn second_rplidar_driver_on_one_pty_or_one_root_is_refused() {
    let (dir, root) = setup("pty");
    let link = dir.join("rplidar");
    let emu = emulator(&link);
    let mut first = Driver::spawn(&link, &root, &dir, 1);
    first.wait_log("rplidar-driver started", Duration::from_secs(10));

    // The same pty (through the same link) under another root: the device lock.
    let mut second = Driver::spawn(&link, &format!("{root}other"), &dir, 2);
    let status = second.wait_exit(Duration::from_secs(10));
    assert_eq!(status.code(), Some(1), "{}", second.log());
    let log = second.log();
    assert!(
        log.contains("device") && log.contains(&format!("already taken by pid {}", first.pid())),
        "{log}"
    );

    // Another device, the same root: the root's scan service lock.
    let other_link = dir.join("rplidar-2");
    let emu2 = emulator(&other_link);
    let mut third = Driver::spawn(&other_link, &root, &dir, 3);
    let status = third.wait_exit(Duration::from_secs(10));
    assert_eq!(status.code(), Some(1), "{}", third.log());
    let log = third.log();
    assert!(
        log.contains("scan service")
            && log.contains(&format!("already taken by pid {}", first.pid())),
        "{log}"
    );

    // The first's log, a file: no colour codes.
    assert!(!first.log().contains('\x1b'), "{:?}", first.log());

    // SIGKILL: the kernel drops the locks with the process.
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(first.pid() as i32, libc::SIGKILL);
    }
    first.wait_exit(Duration::from_secs(5));
    let mut fourth = Driver::spawn(&link, &root, &dir, 4);
    fourth.wait_log("rplidar-driver started", Duration::from_secs(10));
    drop(fourth);
    drop(third);
    drop(second);
    emu2.shutdown();
    emu.shutdown();
    let _ = std::fs::remove_dir_all(&dir);
}
