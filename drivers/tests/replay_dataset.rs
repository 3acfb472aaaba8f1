//! replay-driver process -> iceoryx2 -> subscribers in this test, in
//! lockstep (the test acks each keyframe) and in real-time pacing.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use layoutd_dataset::parse_scan;
use layoutd_drivers::replay::Acker;
use layoutd_ipc::transport::{FrameSubscriber, Ipc, IpcOptions, ScanSubscriber};
use layoutd_ipc::{FrameHeader, ScanHeader, ScanMode, FOURCC_GREY, SAMPLE_FLAG_SYNC};

const DATA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/lidar-camera-dataset"
);

fn unique_root(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "layoutd-test-replay-{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

struct Proc(Child);

impl Proc {
    fn spawn(root: &str, dataset: &Path, extra: &[&str]) -> Proc {
        let child = Command::new(env!("CARGO_BIN_EXE_replay-driver"))
            .args(["--root", root, "--dataset"])
            .arg(dataset)
            .args(extra)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawning replay-driver");
        Proc(child)
    }

    fn wait_exit(&mut self, timeout: Duration) -> (Option<i32>, String) {
        let end = Instant::now() + timeout;
        loop {
            if let Some(st) = self.0.try_wait().expect("try_wait") {
                let mut err = String::new();
                if let Some(mut e) = self.0.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                return (st.code(), err);
            }
            assert!(
                Instant::now() < end,
                "replay-driver did not exit within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

struct Consumer {
    _ipc: Ipc,
    scans: ScanSubscriber,
    frames: FrameSubscriber,
    acker: Option<Acker>,
}

impl Consumer {
    /// Subscribers first, then (lockstep) the ack publisher, as the protocol asks.
    fn new(root: &str, lockstep: bool) -> Consumer {
        let ipc = Ipc::open_with(root, &IpcOptions::new("replay-test")).expect("ipc");
        let scans = ipc.scan_subscriber().expect("scan subscriber");
        let frames = ipc.frame_subscriber().expect("frame subscriber");
        let acker = lockstep.then(|| Acker::open(&ipc).expect("acker"));
        Consumer {
            _ipc: ipc,
            scans,
            frames,
            acker,
        }
    }

    /// The next scan and frame: their headers, samples (angle, range, quality, flags), pixels.
    #[allow(clippy::type_complexity)]
    fn next(
        &self,
        timeout: Duration,
    ) -> Option<(ScanHeader, Vec<(f32, f32, u8, u8)>, FrameHeader, Vec<u8>)> {
        let s = self.scans.receive_timeout(timeout).expect("receive scan")?;
        let samples = s
            .payload()
            .iter()
            .map(|p| (p.angle_rad, p.range_m, p.quality, p.flags))
            .collect();
        let sh = *s.user_header();
        drop(s);
        let f = self
            .frames
            .receive_timeout(timeout)
            .expect("receive frame")
            .expect("a frame after each scan");
        Some((sh, samples, *f.user_header(), f.payload().to_vec()))
    }
}

#[test]
fn noncluttered_scene_in_lockstep_every_keyframe_once_in_order_with_its_pixels() {
    let scene = PathBuf::from(DATA).join("noncluttered-scene");
    if !scene.join("lidar").exists() {
        println!(
            "skipped: dataset not found at {} (the shared data is optional)",
            scene.display()
        );
        return;
    }
    let root = unique_root("nc");
    let consumer = Consumer::new(&root, true);
    let mut driver = Proc::spawn(&root, &scene, &["--lockstep", "--interval-s", "0.25"]);
    let mut first_stamp = None;
    for n in 1..=149u64 {
        let (sh, samples, fh, pixels) = consumer
            .next(Duration::from_secs(20))
            .unwrap_or_else(|| panic!("keyframe {n} did not arrive"));
        assert_eq!(sh.sequence, n, "scans in order, each once");
        assert_eq!(fh.sequence, n, "frames in order, each once");
        assert_eq!(
            sh.stamp_start_ns, fh.stamp_ns,
            "scan and frame share the keyframe's stamp"
        );
        let t0 = *first_stamp.get_or_insert(sh.stamp_start_ns);
        assert_eq!(
            sh.stamp_start_ns - t0,
            (n - 1) * 250_000_000,
            "stamps spaced by the interval"
        );
        assert_eq!(sh.scan_mode, ScanMode::Replay as u32);
        // The scan: exactly the file's returns, in SI units, CCW angles.
        let path = scene.join(format!("lidar/{n}.txt"));
        let text = std::fs::read_to_string(&path).expect("scan file");
        let want = parse_scan(&path.display().to_string(), &text).expect("dataset scans parse");
        assert_eq!(sh.sample_count as usize, want.len());
        assert_eq!(samples.len(), want.len());
        for (i, (got, w)) in samples.iter().zip(&want).enumerate() {
            assert_eq!(got.0, w.angle as f32);
            assert_eq!(got.1, w.range as f32);
            assert_eq!(got.2, w.quality);
            assert_eq!(got.3 & SAMPLE_FLAG_SYNC != 0, i == 0);
        }
        // The frame: the pixels of undistN.jpg as 8-bit gray.
        let img = image::open(scene.join(format!("images/undist{n}.jpg")))
            .expect("image")
            .to_luma8();
        assert_eq!(
            (fh.width, fh.height, fh.stride, fh.fourcc),
            (img.width(), img.height(), img.width(), FOURCC_GREY)
        );
        assert!(
            pixels == *img.as_raw(),
            "frame {n} differs from undist{n}.jpg"
        );
        consumer
            .acker
            .as_ref()
            .expect("lockstep")
            .ack(n)
            .expect("ack");
    }
    let (code, err) = driver.wait_exit(Duration::from_secs(20));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        consumer.scans.receive().expect("receive").is_none(),
        "nothing after keyframe 149"
    );
}

/// A tiny dataset in the simulator's style (PNG images), N = 1, 2, 10.
fn tiny_dataset(dir: &Path, malformed: bool) {
    std::fs::create_dir_all(dir.join("lidar")).expect("mkdir");
    std::fs::create_dir_all(dir.join("images")).expect("mkdir");
    for (k, n) in [1u32, 2, 10].into_iter().enumerate() {
        let mut text = String::from("#RPLIDAR SCAN DATA\n#Angule\tDistance\tQuality\n");
        for j in 0..20u32 {
            if malformed && n == 2 && j == 3 {
                text.push_str("12.5 abc 47\n");
            }
            text.push_str(&format!(
                "{} {} {}\n",
                (j * 18 + n) % 360,
                1000 + 10 * j,
                47
            ));
        }
        std::fs::write(dir.join(format!("lidar/{n}.txt")), text).expect("write scan");
        let img =
            image::GrayImage::from_fn(32, 24, |x, y| image::Luma([(x + y + 40 * k as u32) as u8]));
        img.save(dir.join(format!("images/undist{n}.png")))
            .expect("write image");
    }
    std::fs::write(dir.join("pose.txt"), "# x y rad\n0 0 0\n10 0 0\n20 0 0.1\n")
        .expect("write poses");
}

struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn temp(tag: &str) -> TempDir {
    let p = std::env::temp_dir().join(unique_root(tag));
    std::fs::create_dir_all(&p).expect("temp dir");
    TempDir(p)
}

#[test]
fn malformed_scan_is_reported_with_path_and_line_and_skipped_or_stops() {
    let dir = temp("bad");
    tiny_dataset(&dir.0, true);
    // skip: keyframes 1 and 10 (numeric order), never a part of 2.
    let root = unique_root("skip");
    let consumer = Consumer::new(&root, true);
    let mut p = Proc::spawn(&root, &dir.0, &["--lockstep", "--on-malformed", "skip"]);
    let mut seen = Vec::new();
    while let Some((sh, samples, fh, pixels)) = consumer.next(Duration::from_secs(10)) {
        assert_eq!(sh.sequence, fh.sequence);
        assert_eq!(samples.len(), 20);
        assert_eq!(pixels.len(), 32 * 24);
        seen.push(sh.sequence);
        consumer
            .acker
            .as_ref()
            .expect("lockstep")
            .ack(sh.sequence)
            .expect("ack");
        if seen.len() == 2 {
            break;
        }
    }
    assert_eq!(seen, vec![1, 10]);
    let (code, err) = p.wait_exit(Duration::from_secs(10));
    assert_eq!(code, Some(0), "{err}");
    let bad = dir.0.join("lidar/2.txt");
    assert!(
        err.contains(&format!(
            "{}:6: column 2: 'abc' is not a finite number",
            bad.display()
        )),
        "{err}"
    );
    assert!(consumer.scans.receive().expect("receive").is_none());

    // stop: keyframe 1, then the error and exit status 1.
    let root = unique_root("stop");
    let consumer = Consumer::new(&root, true);
    let mut p = Proc::spawn(&root, &dir.0, &["--lockstep", "--on-malformed", "stop"]);
    let (sh, ..) = consumer.next(Duration::from_secs(10)).expect("keyframe 1");
    assert_eq!(sh.sequence, 1);
    consumer
        .acker
        .as_ref()
        .expect("lockstep")
        .ack(1)
        .expect("ack");
    let (code, err) = p.wait_exit(Duration::from_secs(10));
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains(&format!("{}:6:", bad.display())), "{err}");
    assert!(
        consumer.scans.receive().expect("receive").is_none(),
        "no half-parsed scan"
    );
}

#[test]
fn real_time_pacing_spaces_stamps_by_interval_over_speed() {
    let dir = temp("rt");
    tiny_dataset(&dir.0, false);
    let root = unique_root("rt");
    let consumer = Consumer::new(&root, false);
    // The subscribers must exist before the first keyframe: they do (created above).
    let mut p = Proc::spawn(&root, &dir.0, &["--speed", "10", "--interval-s", "0.5"]);
    let mut stamps = Vec::new();
    while let Some((sh, _, fh, _)) = consumer.next(Duration::from_secs(10)) {
        assert_eq!(sh.stamp_start_ns, fh.stamp_ns);
        stamps.push((sh.sequence, sh.stamp_start_ns));
        if stamps.len() == 3 {
            break;
        }
    }
    assert_eq!(
        stamps.iter().map(|s| s.0).collect::<Vec<_>>(),
        vec![1, 2, 10]
    );
    for w in stamps.windows(2) {
        assert_eq!(w[1].1 - w[0].1, 50_000_000, "0.5 s / 10");
    }
    let (code, err) = p.wait_exit(Duration::from_secs(10));
    assert_eq!(code, Some(0), "{err}");
}
