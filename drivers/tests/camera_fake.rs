//! Fake V4L2 device (LD_PRELOAD shim, drivers/fakev4l2) -> camera-driver
//! process -> iceoryx2 -> a subscriber in this test.
//!
//! The shim serves frame files written here (seeded random images); frame k
//! of its clock shows file `k mod n` and is stamped `t0 + k * period`, so a
//! received frame is checked against exactly the file its stamp implies.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use layoutd_ipc::transport::{FrameSubscriber, Ipc, IpcOptions};
use layoutd_ipc::{FrameHeader, FOURCC_GREY};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const W: u32 = 64;
const H: u32 = 48;
const FPS: u64 = 30;
const PERIOD_NS: u64 = 1_000_000_000 / FPS;

/// Builds the shim (a cdylib of the workspace) and returns its path.
fn shim() -> &'static Path {
    static SHIM: OnceLock<PathBuf> = OnceLock::new();
    SHIM.get_or_init(|| {
        // target/<profile>/deps/camera_fake-HASH -> target/<profile>
        let exe = std::env::current_exe().expect("test executable path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps")
            .to_path_buf();
        let so = profile_dir.join("liblayoutd_fakev4l2.so");
        let cargo = option_env!("CARGO").unwrap_or("cargo");
        let status = Command::new(cargo)
            .args(["build", "-p", "layoutd-fakev4l2", "--lib"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env(
                "CARGO_TARGET_DIR",
                profile_dir.parent().expect("target dir"),
            )
            .status()
            .expect("running cargo build -p layoutd-fakev4l2");
        assert!(status.success(), "cargo build -p layoutd-fakev4l2 failed");
        assert!(so.exists(), "{} missing after the build", so.display());
        so
    })
}

fn unique_root(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "layoutd-test-cam-{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(unique_root(tag));
        std::fs::create_dir_all(&p).expect("temp dir");
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A running camera-driver, stopped (SIGTERM, then SIGKILL) on drop.
struct Driver {
    child: Child,
}

impl Driver {
    /// `device` `/dev/video42` stands for this test's own fake device: its
    /// path is made unique per root, since tests run side by side and a
    /// camera-driver takes a lock on its device path.
    fn spawn(root: &str, format: &str, device: &str, env: &[(&str, String)]) -> Driver {
        let fake = format!("/dev/video42-{}", root.replace('/', "-"));
        let device = if device == "/dev/video42" {
            fake.as_str()
        } else {
            device
        };
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_camera-driver"));
        cmd.args(["--root", root, "--format", format, "--device", device])
            .args([
                "--width",
                &W.to_string(),
                "--height",
                &H.to_string(),
                "--fps",
                &FPS.to_string(),
            ])
            .env("LD_PRELOAD", shim())
            .env("LAYOUTD_FAKEV4L2_PATH", &fake)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        for (k, v) in env {
            cmd.env(k, v);
        }
        Driver {
            child: cmd.spawn().expect("spawning camera-driver"),
        }
    }

    /// Waits for the process to exit; its status and stderr.
    fn wait_exit(mut self, timeout: Duration) -> (Option<i32>, String) {
        let end = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                let mut err = String::new();
                if let Some(mut e) = self.child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                return (status.code(), err);
            }
            assert!(
                Instant::now() < end,
                "camera-driver did not exit within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            // SAFETY: signalling our own child.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let end = Instant::now() + Duration::from_secs(3);
            while Instant::now() < end {
                if self.child.try_wait().ok().flatten().is_some() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn subscriber(root: &str) -> (Ipc, FrameSubscriber) {
    let ipc = Ipc::open_with(root, &IpcOptions::new("camera-test")).expect("ipc");
    let sub = ipc.frame_subscriber().expect("frame subscriber");
    (ipc, sub)
}

/// A received frame.
struct Got {
    header: FrameHeader,
    pixels: Vec<u8>,
}

fn receive(sub: &FrameSubscriber, count: usize, timeout: Duration) -> Vec<Got> {
    let end = Instant::now() + timeout;
    let mut out = Vec::new();
    while out.len() < count {
        let left = end.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "only {} of {count} frames within {timeout:?}",
            out.len()
        );
        if let Some(s) = sub.receive_timeout(left).expect("receive") {
            out.push(Got {
                header: *s.user_header(),
                pixels: s.payload().to_vec(),
            });
        }
    }
    out
}

fn random_gray(rng: &mut ChaCha8Rng) -> Vec<u8> {
    (0..W * H).map(|_| rng.random()).collect()
}

fn smooth_gray(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let (a, b, c) = (
        rng.random_range(0..60u32),
        rng.random_range(1..3u32),
        rng.random_range(1..3u32),
    );
    (0..H)
        .flat_map(|y| (0..W).map(move |x| (a + b * x + c * y).min(255) as u8))
        .collect()
}

/// Checks header fields and that consecutive frames show the files their
/// stamps imply; returns the file index of each frame.
fn check_sequence(
    got: &[Got],
    expected: &[Vec<u8>],
    matches: impl Fn(&[u8], &[u8]) -> bool,
) -> Vec<usize> {
    let n = expected.len();
    let idx: Vec<usize> = got
        .iter()
        .map(|g| {
            assert_eq!(g.header.width, W);
            assert_eq!(g.header.height, H);
            assert_eq!(g.header.stride, W);
            assert_eq!(g.header.fourcc, FOURCC_GREY);
            assert_eq!(g.header.payload_len, u64::from(W * H));
            let hits: Vec<usize> = (0..n)
                .filter(|&i| matches(&g.pixels, &expected[i]))
                .collect();
            assert_eq!(
                hits.len(),
                1,
                "frame seq {} matches files {hits:?}",
                g.header.sequence
            );
            hits[0]
        })
        .collect();
    for (w, i) in got.windows(2).zip(idx.windows(2)) {
        let ticks = ((w[1].header.stamp_ns - w[0].header.stamp_ns) + PERIOD_NS / 2) / PERIOD_NS;
        assert!(ticks >= 1, "stamps must increase");
        assert_eq!(
            (i[0] + ticks as usize) % n,
            i[1],
            "content follows the frame clock"
        );
    }
    idx
}

#[test]
fn grey_frames_arrive_bit_exact_with_padded_rows() {
    let dir = TempDir::new("grey");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let files: Vec<Vec<u8>> = (0..5).map(|_| random_gray(&mut rng)).collect();
    for (i, f) in files.iter().enumerate() {
        std::fs::write(dir.0.join(format!("frame{}.grey", i + 1)), f).expect("write");
    }
    let root = unique_root("grey");
    let (_ipc, sub) = subscriber(&root);
    let env = [
        ("LAYOUTD_FAKEV4L2_SOURCE", dir.0.display().to_string()),
        ("LAYOUTD_FAKEV4L2_PAD", "12".to_string()),
        ("LAYOUTD_FAKEV4L2_WIDTH", W.to_string()),
        ("LAYOUTD_FAKEV4L2_HEIGHT", H.to_string()),
    ];
    let _driver = Driver::spawn(&root, "GREY", "/dev/video42", &env);
    let got = receive(&sub, 12, Duration::from_secs(20));
    check_sequence(&got, &files, |a, b| a == b);
}

#[test]
fn yuyv_frames_arrive_as_their_luma_bit_exact() {
    let dir = TempDir::new("yuyv");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let raw: Vec<Vec<u8>> = (0..4)
        .map(|_| (0..W * H * 2).map(|_| rng.random()).collect())
        .collect();
    for (i, f) in raw.iter().enumerate() {
        std::fs::write(dir.0.join(format!("{}.yuyv", i + 1)), f).expect("write");
    }
    let luma: Vec<Vec<u8>> = raw
        .iter()
        .map(|r| r.iter().step_by(2).copied().collect())
        .collect();
    let root = unique_root("yuyv");
    let (_ipc, sub) = subscriber(&root);
    let env = [
        ("LAYOUTD_FAKEV4L2_SOURCE", dir.0.display().to_string()),
        ("LAYOUTD_FAKEV4L2_PAD", "8".to_string()),
        ("LAYOUTD_FAKEV4L2_WIDTH", W.to_string()),
        ("LAYOUTD_FAKEV4L2_HEIGHT", H.to_string()),
    ];
    let _driver = Driver::spawn(&root, "YUYV", "/dev/video42", &env);
    let got = receive(&sub, 12, Duration::from_secs(20));
    check_sequence(&got, &luma, |a, b| a == b);
}

fn mean_abs(a: &[u8], b: &[u8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).abs())
        .sum::<f64>()
        / a.len() as f64
}

#[test]
fn mjpg_frames_decode_within_jpeg_error() {
    let dir = TempDir::new("mjpg");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let files: Vec<Vec<u8>> = (0..4).map(|_| smooth_gray(&mut rng)).collect();
    for (i, f) in files.iter().enumerate() {
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode(f, W, H, image::ExtendedColorType::L8)
            .expect("encode");
        std::fs::write(dir.0.join(format!("img{}.jpg", i + 1)), jpeg).expect("write");
    }
    let root = unique_root("mjpg");
    let (_ipc, sub) = subscriber(&root);
    let env = [("LAYOUTD_FAKEV4L2_SOURCE", dir.0.display().to_string())];
    let _driver = Driver::spawn(&root, "MJPG", "/dev/video42", &env);
    let got = receive(&sub, 10, Duration::from_secs(20));
    // Quality 90 on smooth images: about 1 gray level; the files differ by tens.
    let idx = check_sequence(&got, &files, |a, b| mean_abs(a, b) < 2.0);
    for (g, i) in got.iter().zip(idx) {
        let max = g
            .pixels
            .iter()
            .zip(&files[i])
            .map(|(&x, &y)| x.abs_diff(y))
            .max()
            .unwrap_or(0);
        assert!(max <= 12, "max JPEG error {max}");
    }
}

#[test]
fn unplug_mid_stream_then_replug_resumes_with_the_gap_counted() {
    const BEFORE: u64 = 8;
    const AWAY_MS: u64 = 400;
    let root = unique_root("unplug");
    let (_ipc, sub) = subscriber(&root);
    let env = [
        ("LAYOUTD_FAKEV4L2_UNPLUG_AFTER", BEFORE.to_string()),
        ("LAYOUTD_FAKEV4L2_REPLUG_MS", AWAY_MS.to_string()),
        ("LAYOUTD_FAKEV4L2_WIDTH", W.to_string()),
        ("LAYOUTD_FAKEV4L2_HEIGHT", H.to_string()),
    ];
    let mut driver = Driver::spawn(&root, "GREY", "/dev/video42", &env);
    // Frames until 6 have arrived after the sequence restarted.
    let end = Instant::now() + Duration::from_secs(30);
    let mut got: Vec<FrameHeader> = Vec::new();
    let mut after = 0;
    while after < 6 {
        assert!(
            Instant::now() < end,
            "stream did not resume: {} frames",
            got.len()
        );
        if let Some(s) = sub
            .receive_timeout(Duration::from_millis(200))
            .expect("receive")
        {
            let h = *s.user_header();
            if got
                .last()
                .is_some_and(|p| after > 0 || h.sequence < p.sequence)
            {
                after += 1;
            }
            got.push(h);
        }
    }
    assert!(
        driver.child.try_wait().expect("try_wait").is_none(),
        "camera-driver must survive the unplug"
    );
    let cut = got
        .windows(2)
        .position(|w| w[1].sequence < w[0].sequence)
        .expect("a sequence restart")
        + 1;
    let (before, resumed) = (&got[cut - 1], &got[cut]);
    // Inside a session, only sequence gaps count (the subscriber may lose
    // frames of its own, never the other way round).
    for w in got[..cut].windows(2).chain(got[cut..].windows(2)) {
        assert!(w[1].dropped_frames - w[0].dropped_frames < w[1].sequence - w[0].sequence);
    }
    let periods = (resumed.stamp_ns - before.stamp_ns + PERIOD_NS / 2) / PERIOD_NS;
    let counted = resumed.dropped_frames - before.dropped_frames;
    assert!(
        periods * PERIOD_NS >= AWAY_MS * 1_000_000,
        "the device was away {AWAY_MS} ms"
    );
    if before.sequence == BEFORE - 1 && resumed.sequence == 0 {
        // Nothing lost between driver and subscriber: the count is exact.
        println!("unplug: exact check, {counted} frames lost over {periods} periods");
        assert_eq!(counted, periods - 1, "frames lost while unplugged");
    } else {
        assert!(
            counted >= AWAY_MS * 1_000_000 / PERIOD_NS - 1 && counted < periods,
            "counted {counted}"
        );
    }
}

#[test]
fn refused_format_is_a_clear_error() {
    let root = unique_root("refuse");
    let env = [("LAYOUTD_FAKEV4L2_REFUSE", "MJPG".to_string())];
    let (code, err) =
        Driver::spawn(&root, "MJPG", "/dev/video42", &env).wait_exit(Duration::from_secs(20));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "/dev/video42-{root} refused pixel format MJPG (S_FMT returned GREY); it lists GREY, YUYV, MJPG"
        )),
        "{err}"
    );
    // A format it does not list at all.
    let env = [("LAYOUTD_FAKEV4L2_FORMATS", "GREY".to_string())];
    let (code, err) =
        Driver::spawn(&root, "YUYV", "/dev/video42", &env).wait_exit(Duration::from_secs(20));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("does not offer pixel format YUYV; it offers GREY"),
        "{err}"
    );
    // A device without streaming I/O.
    let env = [("LAYOUTD_FAKEV4L2_CAPS", "capture,readwrite".to_string())];
    let (code, err) =
        Driver::spawn(&root, "GREY", "/dev/video42", &env).wait_exit(Duration::from_secs(20));
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("lacks STREAMING"), "{err}");
}

#[test]
fn missing_device_lists_the_video_devices() {
    let root = unique_root("missing");
    let mut driver = Driver::spawn(&root, "GREY", "/dev/video-does-not-exist", &[]);
    let stderr = driver.child.stderr.take().expect("stderr");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let line = loop {
        let l = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("a log line about the missing camera");
        if l.contains("camera not found") {
            break l;
        }
    };
    assert!(
        line.contains("/dev/video-does-not-exist: no such video device; video devices here: "),
        "{line}"
    );
    assert!(
        driver.child.try_wait().expect("try_wait").is_none(),
        "it waits for the device"
    );
}

#[test]
fn stalled_device_is_reopened_and_the_stream_resumes() {
    const STALL_MS: u64 = 1500;
    let root = unique_root("stall");
    let (_ipc, sub) = subscriber(&root);
    let env = [
        ("LAYOUTD_FAKEV4L2_STALL_AFTER", "5".to_string()),
        ("LAYOUTD_FAKEV4L2_STALL_MS", STALL_MS.to_string()),
        ("LAYOUTD_FAKEV4L2_WIDTH", W.to_string()),
        ("LAYOUTD_FAKEV4L2_HEIGHT", H.to_string()),
    ];
    let mut driver = Driver::spawn(&root, "GREY", "/dev/video42", &env);
    let got: Vec<FrameHeader> = receive(&sub, 10, Duration::from_secs(30))
        .iter()
        .map(|g| g.header)
        .collect();
    let gap = got
        .windows(2)
        .find(|w| w[1].stamp_ns - w[0].stamp_ns >= STALL_MS * 1_000_000 - PERIOD_NS)
        .expect("a gap as long as the stall");
    // The driver's frame timeout (1 s) passed inside the stall: it reopened,
    // so the sequence restarted, and the stream went on.
    assert!(
        gap[1].sequence < gap[0].sequence,
        "reopened: {:?} -> {:?}",
        gap[0].sequence,
        gap[1].sequence
    );
    assert!(gap[1].dropped_frames > gap[0].dropped_frames);
    assert!(
        driver.child.try_wait().expect("try_wait").is_none(),
        "camera-driver must survive the stall"
    );
}
