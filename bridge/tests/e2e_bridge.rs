//! The bridge between real processes: the replay (the `replay-driver` code)
//! feeds a real layoutd (the daemon's code, as the `layoutd` binary runs
//! it), both children of this test binary, on a service root of the test's
//! own; `layoutd-bridge` reads them and publishes over Zenoh; a plain Zenoh
//! session of the test receives on the far side of a TCP relay the test owns.
//!
//! - `delivers_scans_poses_and_map`: scans, poses, the map, the walls and
//!   the status arrive as CDR under rmw_zenoh's keys, with the node's and
//!   publishers' liveliness tokens; the poses' values and stamps are those
//!   layoutd published (read here from iceoryx2, the values `layoutctl echo
//!   --json pose` prints), decoded by the Python `rosbags` CDR reader when
//!   python3 and venv are there;
//! - `relay_cut_then_restored`: the relay cut, then restored: delivery
//!   resumes without a restart, the gap shows in the samples' sequence
//!   numbers and in the bridge's `unmatched` count;
//! - `three_robots_one_wildcard`: three roots, three bridges named robot1..3,
//!   one subscriber on `0/*/pose/**`: all three streams, none mixed;
//! - `control_services_over_zenoh`: a Zenoh client of the test calls the
//!   bridge's `~/status` and `~/realign` (std_srvs/srv/Trigger) as rmw_zenoh
//!   does, a query with rmw_zenoh's attachment on the service key after the
//!   `SS` tokens showed: replies carry the request's sequence number and
//!   GID, decode (here and with `rosbags`) to the status `layoutctl status
//!   --json` prints, and the realign is one the daemon performs (its
//!   hypotheses dropped, its log says so); a query without the attachment is
//!   refused with a reason;
//! - `router_mode_joins_two_clients`: the bridge as the router
//!   (`mode = "router"`): two plain Zenoh clients meet through it, and see
//!   the bridge's node.
//!
//! Waits are on conditions with deadlines, never sleeps.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use layoutd_bridge::keys::parse_attachment;
use layoutd_drivers::replay::{Pacing, ReplaySettings, Replayer};
use layoutd_ipc::transport::{Ipc, IpcOptions};
use layoutd_ipc::AlignedPose;
use zenoh::Wait;

// ---------------------------------------------------------------- children

/// A child killed when the test ends, however it ends.
struct Proc {
    child: Child,
    name: String,
}

impl Proc {
    fn term(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
    }

    fn wait_exit(&mut self, limit: Duration) {
        let t0 = Instant::now();
        while self.child.try_wait().expect("try_wait").is_none() {
            assert!(
                t0.elapsed() < limit,
                "{} did not exit in {limit:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The lines of a child's stderr, echoed with a tag, for waiting on.
fn lines(child: &mut Child, tag: String) -> Receiver<String> {
    let pipe = child.stderr.take().expect("stderr piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            eprintln!("[{tag}] {line}");
            // Keep draining the pipe when nobody waits on the lines any
            // more: a full pipe would block the child's logging.
            let _ = tx.send(line);
        }
    });
    rx
}

fn wait_line(rx: &Receiver<String>, needle: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let left = limit.saturating_sub(t0.elapsed());
        match rx.recv_timeout(left) {
            Ok(l) if l.contains(needle) => return l,
            Ok(_) => {}
            Err(e) => panic!("no line with {needle:?} within {limit:?}: {e}"),
        }
    }
}

/// A test's root and folder, with the room's dataset and a config.
struct Env {
    root: String,
    dir: PathBuf,
}

impl Env {
    fn new(name: &str, lockstep: bool) -> Env {
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("layoutd-bridge-{name}-{pid}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("state")).expect("tmp dir");
        let env = Env {
            root: format!("layoutd-bridge-test/{name}-{pid}"),
            dir,
        };
        write_room(&env.dir.join("room"), 12);
        let text = format!(
            "[ipc]\nroot = \"{}\"\n\n[log]\nlevel = \"info\"\n\n[replay]\nlockstep = {lockstep}\n\n\
             [daemon]\nstate_dir = \"state\"\nstale_sensor_timeout_s = 60.0\n\n\
             [daemon.keyframe]\ndistance_m = 0.05\n\n\
             [bridge.topics.scan]\nmax_rate_hz = 0.0\n\n\
             [bridge.topics.map]\nmax_rate_hz = 0.0\n\n\
             [bridge.topics.walls]\nmax_rate_hz = 0.0\n\n\
             [bridge.topics.diagnostics]\nmax_rate_hz = 0.0\n",
            env.root
        );
        std::fs::write(env.config(), text).expect("config");
        env
    }

    fn config(&self) -> PathBuf {
        self.dir.join("layoutd.toml")
    }

    fn layoutd(&self) -> Proc {
        let log = std::fs::File::create(self.dir.join("layoutd.log")).expect("log");
        let child = Command::new(std::env::current_exe().expect("exe"))
            .arg("--layoutd")
            .arg(self.config())
            .env_remove("NOTIFY_SOCKET")
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("spawn layoutd");
        Proc {
            child,
            name: "layoutd".into(),
        }
    }

    fn replay(&self, looping: bool) -> Proc {
        let child = Command::new(std::env::current_exe().expect("exe"))
            .arg("--replay")
            .arg(&self.root)
            .arg(self.dir.join("room"))
            .arg(if looping { "loop" } else { "lockstep" })
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn replay");
        Proc {
            child,
            name: "replay".into(),
        }
    }

    /// `layoutd-bridge` for this root, named `robot`, connecting to `connect`.
    fn bridge(&self, robot: &str, connect: &str) -> (Proc, Receiver<String>) {
        self.bridge_with(robot, &["--connect", connect])
    }

    /// `layoutd-bridge` for this root, named `robot`, with more flags.
    fn bridge_with(&self, robot: &str, flags: &[&str]) -> (Proc, Receiver<String>) {
        let mut child = Command::new(env!("CARGO_BIN_EXE_layoutd-bridge"))
            .arg("--config")
            .arg(self.config())
            .args(["--robot", robot])
            .args(flags)
            .env("RUST_LOG", "info,zenoh=warn")
            .env_remove("NOTIFY_SOCKET")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn bridge");
        let rx = lines(&mut child, format!("bridge {robot}"));
        (
            Proc {
                child,
                name: format!("bridge {robot}"),
            },
            rx,
        )
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn write_room(dir: &Path, n: usize) {
    use layoutd_sim::{Scenario, Simulator};
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("simulator");
    std::fs::create_dir_all(dir.join("lidar")).expect("lidar dir");
    std::fs::create_dir_all(dir.join("images")).expect("images dir");
    for kf in sim
        .keyframes()
        .iter()
        .filter(|k| (1..=n).contains(&k.number))
    {
        let k = kf.number;
        let scan = sim.scan_at(kf.scan_start_ns);
        std::fs::write(dir.join(format!("lidar/{k}.txt")), scan.to_dataset_text()).expect("scan");
        let frame = sim.frame_at(kf.frame_ns);
        image::save_buffer(
            dir.join(format!("images/undist{k}.png")),
            &frame.pixels,
            frame.width,
            frame.height,
            image::ExtendedColorType::L8,
        )
        .expect("image");
    }
}

/// The child modes of this binary: the daemon's and the replay's code.
fn child_main(args: &[String]) -> Option<ExitCode> {
    match args.get(1).map(String::as_str) {
        Some("--layoutd") => {
            let path = PathBuf::from(&args[2]);
            let config = layoutd_config::check_file(&path).expect("config");
            let log = layoutd::daemon::logging::init(config.log.level);
            let overrides = layoutd::daemon::Overrides::default();
            Some(
                match layoutd::daemon::run(config, &path, &overrides, &log) {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("layoutd: {e}");
                        ExitCode::FAILURE
                    }
                },
            )
        }
        Some("--replay") => {
            let ipc = Ipc::open_with(&args[2], &IpcOptions::new("bridge-test-replay"))
                .expect("replay ipc");
            let looping = args[4] == "loop";
            let settings = ReplaySettings {
                dataset: PathBuf::from(&args[3]),
                pacing: if looping {
                    Pacing::RealTime { speed: 1.0 }
                } else {
                    Pacing::Lockstep {
                        timeout: Duration::from_secs(60),
                    }
                },
                interval: Duration::from_millis(200),
                on_malformed: layoutd_config::OnMalformed::Stop,
                looping,
                device_id: 0,
            };
            Some(
                match Replayer::new(&ipc, settings, Arc::new(AtomicBool::new(false))).run() {
                    Ok(_) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("replay: {e}");
                        ExitCode::FAILURE
                    }
                },
            )
        }
        _ => None,
    }
}

// ----------------------------------------------------------------- network

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

/// A TCP relay between the bridge and the far side that the test can cut.
struct Relay {
    port: u16,
    open: Arc<AtomicBool>,
    live: Arc<Mutex<Vec<TcpStream>>>,
}

impl Relay {
    fn start(target: u16) -> Relay {
        let listener = TcpListener::bind("127.0.0.1:0").expect("relay bind");
        let port = listener.local_addr().expect("addr").port();
        let open = Arc::new(AtomicBool::new(true));
        let live: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let (o, l) = (open.clone(), live.clone());
        std::thread::spawn(move || {
            for conn in listener.incoming() {
                let Ok(inbound) = conn else { continue };
                if !o.load(Ordering::SeqCst) {
                    let _ = inbound.shutdown(Shutdown::Both);
                    continue;
                }
                let Ok(outbound) = TcpStream::connect(("127.0.0.1", target)) else {
                    continue;
                };
                let pairs = [
                    (
                        inbound.try_clone().expect("clone"),
                        outbound.try_clone().expect("clone"),
                    ),
                    (
                        outbound.try_clone().expect("clone"),
                        inbound.try_clone().expect("clone"),
                    ),
                ];
                {
                    let mut l = l.lock().expect("relay list");
                    l.push(inbound);
                    l.push(outbound);
                }
                for (mut from, mut to) in pairs {
                    std::thread::spawn(move || {
                        let _ = std::io::copy(&mut from, &mut to);
                        let _ = to.shutdown(Shutdown::Both);
                        let _ = from.shutdown(Shutdown::Both);
                    });
                }
            }
        });
        Relay { port, open, live }
    }

    fn cut(&self) {
        self.open.store(false, Ordering::SeqCst);
        for s in self.live.lock().expect("relay list").drain(..) {
            let _ = s.shutdown(Shutdown::Both);
        }
    }

    fn restore(&self) {
        self.open.store(true, Ordering::SeqCst);
    }
}

/// One received sample.
#[derive(Debug, Clone)]
struct Got {
    key: String,
    payload: Vec<u8>,
    seq: i64,
    unix_ns: i64,
}

/// The far side: a plain Zenoh peer listening on `port`, subscribed to `key`.
struct Far {
    session: zenoh::Session,
    rx: Receiver<Got>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl Far {
    fn open(port: u16, key: &str) -> Far {
        Far::open_as("peer", port, key)
    }

    /// `mode`: "peer", or "router" for a base station that several robots join.
    fn open_as(mode: &str, port: u16, key: &str) -> Far {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", &format!("\"{mode}\""))
            .expect("mode");
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
            .expect("listen");
        c.insert_json5("scouting/multicast/enabled", "false")
            .expect("scouting");
        let session = zenoh::open(c).wait().expect("far session");
        let (tx, rx) = mpsc::channel();
        let tx = Mutex::new(tx);
        let sub = session
            .declare_subscriber(key.to_string())
            .callback(move |s| {
                let att = s
                    .attachment()
                    .map(|a| a.to_bytes().to_vec())
                    .unwrap_or_default();
                let (seq, unix_ns) = parse_attachment(&att)
                    .map(|(a, b, _)| (a, b))
                    .unwrap_or((-1, 0));
                let _ = tx.lock().map(|t| {
                    t.send(Got {
                        key: s.key_expr().to_string(),
                        payload: s.payload().to_bytes().to_vec(),
                        seq,
                        unix_ns,
                    })
                });
            })
            .wait()
            .expect("far subscriber");
        Far {
            session,
            rx,
            _sub: sub,
        }
    }

    /// Collects samples until `done(all so far)` or the deadline.
    fn collect_until(
        &self,
        all: &mut Vec<Got>,
        limit: Duration,
        what: &str,
        done: impl Fn(&[Got]) -> bool,
    ) {
        let t0 = Instant::now();
        while !done(all) {
            let left = limit.saturating_sub(t0.elapsed());
            match self.rx.recv_timeout(left) {
                Ok(g) => all.push(g),
                Err(_) => panic!(
                    "{what}: not within {limit:?}; got {:#?}",
                    count_by_topic(all)
                ),
            }
        }
    }

    fn liveliness(&self) -> Vec<String> {
        let replies = self
            .session
            .liveliness()
            .get("@ros2_lv/**")
            .timeout(Duration::from_secs(2))
            .wait()
            .expect("liveliness get");
        let mut out = Vec::new();
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                out.push(s.key_expr().to_string());
            }
        }
        out.sort();
        out
    }
}

/// The ROS topic of a key `0/<ns>/<topic...>/<type>/<hash>`.
fn topic_of(key: &str) -> String {
    let parts: Vec<&str> = key.split('/').collect();
    parts[1..parts.len().saturating_sub(2)].join("/")
}

fn count_by_topic(all: &[Got]) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for g in all {
        *m.entry(topic_of(&g.key)).or_insert(0) += 1;
    }
    m
}

fn has(all: &[Got], topic: &str) -> usize {
    all.iter().filter(|g| topic_of(&g.key) == topic).count()
}

// ------------------------------------------------------------ CDR, by hand

/// Reads what a test needs of a PoseWithCovarianceStamped: (sec, nanosec,
/// frame_id, x, y, qz, qw). Independent of the bridge's encoder: offsets
/// from the CDR rules (after the 4-byte header, each primitive aligned to
/// its size).
fn read_pose(b: &[u8]) -> (i32, u32, String, f64, f64, f64, f64) {
    assert_eq!(&b[..4], &[0, 1, 0, 0], "CDR_LE header");
    let body = &b[4..];
    let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().expect("u32"));
    let f64_at = |o: usize| f64::from_le_bytes(body[o..o + 8].try_into().expect("f64"));
    let sec = u32_at(0) as i32;
    let nanosec = u32_at(4);
    let n = u32_at(8) as usize;
    let frame = String::from_utf8(body[12..12 + n - 1].to_vec()).expect("utf8");
    let mut o = 12 + n;
    o = o.div_ceil(8) * 8;
    let (x, y) = (f64_at(o), f64_at(o + 8));
    let (qz, qw) = (f64_at(o + 40), f64_at(o + 48));
    (sec, nanosec, frame, x, y, qz, qw)
}

// ------------------------------------------------------------------- tests

const LIMIT: Duration = Duration::from_secs(120);

fn delivers_scans_poses_and_map() {
    let env = Env::new("deliver", true);
    let far_port = free_port();
    let far = Far::open(far_port, "0/robot1/**");
    let relay = Relay::start(far_port);
    // What layoutd publishes, read here as `layoutctl echo pose` reads it.
    let ipc = Ipc::open_with(&env.root, &IpcOptions::new("bridge-test-reader")).expect("ipc");
    let poses = ipc.pose_subscriber().expect("pose subscriber");
    let _layoutd = env.layoutd();
    let (mut bridge, brx) = env.bridge("robot1", &format!("tcp/127.0.0.1:{}", relay.port));
    wait_line(&brx, "ready zid=", LIMIT);
    // The bridge is connected when its node's token shows on the far side.
    let t0 = Instant::now();
    while !far
        .liveliness()
        .iter()
        .any(|k| k.contains("/NN/%/%robot1/layoutd_bridge"))
    {
        assert!(
            t0.elapsed() < LIMIT,
            "the bridge's node token never arrived"
        );
    }
    // The publishers' tokens follow the node's, one by one: wait for each.
    for t in [
        "%robot1%scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_",
        "%robot1%pose/",
        "%robot1%map/nav_msgs::msg::dds_::OccupancyGrid_/",
        "%robot1%tf_static/tf2_msgs::msg::dds_::TFMessage_/",
    ] {
        let t0 = Instant::now();
        while !far
            .liveliness()
            .iter()
            .any(|k| k.contains("/MP/") && k.contains(t))
        {
            assert!(
                t0.elapsed() < LIMIT,
                "no publisher token with {t}: {:#?}",
                far.liveliness()
            );
        }
    }
    let tokens = far.liveliness();
    assert!(
        tokens
            .iter()
            .any(|k| k.contains("%robot1%tf_static/") && k.ends_with("/:1:,1:,:,:,,")),
        "tf_static is not TRANSIENT_LOCAL depth 1: {tokens:#?}"
    );

    let mut replay = env.replay(false);
    let mut all = Vec::new();
    far.collect_until(
        &mut all,
        LIMIT,
        "scans, poses, odom, tf, map, walls, diagnostics",
        |a| {
            [
                "robot1/scan",
                "robot1/pose",
                "robot1/odom",
                "robot1/tf",
                "robot1/map",
                "robot1/walls",
                "robot1/diagnostics",
            ]
            .iter()
            .all(|t| has(a, t) > 0)
                && has(a, "robot1/pose") >= 10
        },
    );
    replay.wait_exit(LIMIT);
    // The poses layoutd published, by stamp.
    let mut published: BTreeMap<u64, AlignedPose> = BTreeMap::new();
    while let Some(s) = poses.receive().expect("receive") {
        published.insert(s.payload().stamp_ns, *s.payload());
    }
    assert!(!published.is_empty());
    let mut matched = 0;
    for g in all.iter().filter(|g| topic_of(&g.key) == "robot1/pose") {
        let (sec, nanosec, frame, x, y, qz, qw) = read_pose(&g.payload);
        assert_eq!(frame, "map");
        let unix = sec as i128 * 1_000_000_000 + nanosec as i128;
        assert_eq!(unix as i64, g.unix_ns, "attachment stamp = header stamp");
        // The pose whose stamp + the daemon's offset is this ROS time.
        let Some(p) = published
            .values()
            .find(|p| p.stamp_ns as i128 + p.mono_to_unix_ns as i128 == unix)
        else {
            continue; // older than the reader's history
        };
        assert_eq!((x, y), (p.lidar_pose[0], p.lidar_pose[1]));
        let theta = 2.0 * qz.atan2(qw);
        let d = (theta - p.lidar_pose[2]).rem_euclid(std::f64::consts::TAU);
        assert!(
            d < 1e-9 || std::f64::consts::TAU - d < 1e-9,
            "theta {theta} vs {}",
            p.lidar_pose[2]
        );
        matched += 1;
    }
    assert!(matched >= 5, "only {matched} poses matched layoutd's");
    // Sequence numbers rise by one per publisher: nothing was lost here.
    let seqs: Vec<i64> = all
        .iter()
        .filter(|g| topic_of(&g.key) == "robot1/pose")
        .map(|g| g.seq)
        .collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    python_check(&env.dir, &all, &published);
    bridge.term();
    bridge.wait_exit(LIMIT);
}

/// The venv's python with `rosbags`, made once per target dir; None (and
/// why, printed) when python3 or its venv module is not there.
fn rosbags_python() -> Option<PathBuf> {
    let missing = match Command::new("python3")
        .args(["-c", "import venv, ensurepip"])
        .output()
    {
        Err(e) => Some(format!("python3 cannot be run ({e})")),
        Ok(o) if !o.status.success() => {
            Some("python3 has no venv module (install python3-venv)".into())
        }
        Ok(_) => None,
    };
    if let Some(why) = missing {
        println!("skipped the rosbags decoding: {why}");
        return None;
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bridge-rosbags-venv");
    let python = venv.join("bin/python");
    if !python.exists() {
        let ok = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(&venv)
            .status()
            .expect("venv")
            .success();
        assert!(ok, "python3 -m venv failed");
        let out = Command::new(venv.join("bin/pip"))
            .args([
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "rosbags==0.11.*",
            ])
            .env(
                "PIP_CACHE_DIR",
                Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-cache/pip"),
            )
            .output()
            .expect("pip");
        assert!(
            out.status.success(),
            "pip install rosbags: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Some(python)
}

/// Decodes every sample with the Python `rosbags` CDR reader and compares
/// the poses with layoutd's.
fn python_check(dir: &Path, all: &[Got], published: &BTreeMap<u64, AlignedPose>) {
    let Some(python) = rosbags_python() else {
        return;
    };
    // The samples (key, hex payload) and layoutd's poses as JSON lines.
    let mut text = String::new();
    for g in all {
        let hex: String = g.payload.iter().map(|b| format!("{b:02x}")).collect();
        text.push_str(&format!("{{\"key\": \"{}\", \"cdr\": \"{hex}\"}}\n", g.key));
    }
    let samples = dir.join("samples.jsonl");
    std::fs::write(&samples, text).expect("samples");
    let mut poses = String::new();
    for p in published.values() {
        poses.push_str(&format!(
            "{{\"stamp_ns\": {}, \"mono_to_unix_ns\": {}, \"lidar_pose\": [{:?}, {:?}, {:?}], \"lidar_covariance\": {:?}}}\n",
            p.stamp_ns, p.mono_to_unix_ns, p.lidar_pose[0], p.lidar_pose[1], p.lidar_pose[2], p.lidar_covariance
        ));
    }
    let poses_file = dir.join("poses.jsonl");
    std::fs::write(&poses_file, poses).expect("poses");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/decode_samples.py");
    let out = Command::new(&python)
        .arg(script)
        .arg(&samples)
        .arg(&poses_file)
        .output()
        .expect("python");
    println!("{}", String::from_utf8_lossy(&out.stdout));
    assert!(
        out.status.success(),
        "rosbags decoding failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn relay_cut_then_restored() {
    let env = Env::new("cut", false);
    let far_port = free_port();
    let far = Far::open(far_port, "0/robot1/pose/**");
    let relay = Relay::start(far_port);
    let ipc = Ipc::open_with(&env.root, &IpcOptions::new("bridge-test-cut")).expect("ipc");
    let poses = ipc.pose_subscriber().expect("pose subscriber");
    let _layoutd = env.layoutd();
    let (mut bridge, brx) = env.bridge("robot1", &format!("tcp/127.0.0.1:{}", relay.port));
    wait_line(&brx, "ready zid=", LIMIT);
    let _replay = env.replay(true);
    let mut all = Vec::new();
    far.collect_until(&mut all, LIMIT, "poses before the cut", |a| a.len() >= 3);
    relay.cut();
    let cut_at = Instant::now();
    // Hold the cut until layoutd has published 5 more poses (about 1 s at
    // the replay's 5 Hz) and at least 5 s have passed, as the issue asks.
    let mut during = 0;
    while during < 5 || cut_at.elapsed() < Duration::from_secs(5) {
        assert!(cut_at.elapsed() < LIMIT, "layoutd stopped publishing");
        if poses.receive().expect("receive").is_some() {
            during += 1;
        } else {
            let _ = poses.wait(Duration::from_millis(100)).expect("wait");
        }
    }
    // Whatever arrived before the cut took effect.
    while let Ok(g) = far.rx.try_recv() {
        all.push(g);
    }
    let before = all.len();
    relay.restore();
    far.collect_until(&mut all, LIMIT, "poses after the restore", |a| {
        a.len() >= before + 3
    });
    let seqs: Vec<i64> = all.iter().map(|g| g.seq).collect();
    let gap: i64 = seqs
        .windows(2)
        .map(|w| w[1] - w[0] - 1)
        .filter(|&d| d > 0)
        .sum();
    println!("relay cut {:.1} s: {during} poses published meanwhile; gap of {gap} in the sequence numbers", cut_at.elapsed().as_secs_f64());
    assert!(gap >= 3, "no gap counted in {seqs:?}");
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "out of order: {seqs:?}"
    );
    bridge.term();
    let line = wait_line(&brx, "exiting:", LIMIT);
    let unmatched: u64 = line
        .split("unmatched=")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("unmatched count");
    assert!(
        unmatched >= 3,
        "the bridge counted {unmatched} unmatched puts: {line}"
    );
    bridge.wait_exit(LIMIT);
}

fn three_robots_one_wildcard() {
    let far_port = free_port();
    let far = Far::open(far_port, "0/*/pose/**");
    let envs: Vec<Env> = (1..=3)
        .map(|i| Env::new(&format!("fleet{i}"), false))
        .collect();
    let mut procs = Vec::new();
    for (i, env) in envs.iter().enumerate() {
        procs.push(env.layoutd());
        let (b, rx) = env.bridge(
            &format!("robot{}", i + 1),
            &format!("tcp/127.0.0.1:{far_port}"),
        );
        wait_line(&rx, "ready zid=", LIMIT);
        procs.push(b);
        procs.push(env.replay(true));
    }
    let mut all = Vec::new();
    far.collect_until(&mut all, LIMIT, "poses of three robots", |a| {
        (1..=3).all(|i| has(a, &format!("robot{i}/pose")) >= 5)
    });
    // One publisher per robot: each stream's sequence numbers rise on their
    // own (two streams mixed under one key would interleave them).
    for i in 1..=3 {
        let topic = format!("robot{i}/pose");
        let seqs: Vec<i64> = all
            .iter()
            .filter(|g| topic_of(&g.key) == topic)
            .map(|g| g.seq)
            .collect();
        assert!(
            seqs.windows(2).all(|w| w[1] > w[0]),
            "{topic}: mixed or reordered {seqs:?}"
        );
        for g in all.iter().filter(|g| topic_of(&g.key) == topic) {
            let a = read_pose(&g.payload);
            assert_eq!(a.2, "map");
        }
    }
    assert_eq!(count_by_topic(&all).len(), 3, "{:?}", count_by_topic(&all));
    drop(procs);
}

// ------------------------------------------------------- services, router

/// A plain Zenoh client connecting to `port` on loopback.
fn client_session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").expect("mode");
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    zenoh::open(c).wait().expect("client session")
}

fn liveliness_of(session: &zenoh::Session) -> Vec<String> {
    let replies = session
        .liveliness()
        .get("@ros2_lv/**")
        .timeout(Duration::from_secs(2))
        .wait()
        .expect("liveliness get");
    let mut out = Vec::new();
    while let Ok(r) = replies.recv() {
        if let Ok(s) = r.result() {
            out.push(s.key_expr().to_string());
        }
    }
    out
}

/// One service reply: the payload and the attachment, or the error reply's text.
type Answer = Result<(Vec<u8>, Vec<u8>), String>;

/// A ROS 2 service call as rmw_zenoh's client makes it: a query on the
/// service key with the CDR request and (unless `attachment` is None) the
/// attachment; the first reply.
fn call(session: &zenoh::Session, key: &str, attachment: Option<Vec<u8>>) -> Answer {
    // std_srvs/srv/Trigger_Request: CDR_LE header and the placeholder byte.
    let mut get = session
        .get(key.to_string())
        .payload(vec![0u8, 1, 0, 0, 0])
        .timeout(Duration::from_secs(10));
    if let Some(a) = attachment {
        get = get.attachment(a);
    }
    let replies = get.wait().expect("get");
    let reply = replies
        .recv()
        .unwrap_or_else(|e| panic!("no reply from {key}: {e}"));
    match reply.result() {
        Ok(sample) => Ok((
            sample.payload().to_bytes().to_vec(),
            sample
                .attachment()
                .map(|a| a.to_bytes().to_vec())
                .unwrap_or_default(),
        )),
        Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
    }
}

/// Calls `key` with sequence number `seq` and checks the reply's attachment
/// (the request's sequence number and GID, a source time after the call
/// started); returns the serialized response and its decoding.
fn trigger(
    session: &zenoh::Session,
    key: &str,
    seq: i64,
    gid: [u8; 16],
) -> (Vec<u8>, layoutd_bridge::msgs::TriggerResponse) {
    let t0 = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos() as i64;
    let request = layoutd_bridge::keys::attachment(seq, t0, &gid).to_vec();
    let (payload, attachment) = call(session, key, Some(request)).expect("a reply, not an error");
    let (rseq, rts, rgid) =
        parse_attachment(&attachment).expect("rmw_zenoh attachment on the reply");
    assert_eq!((rseq, rgid), (seq, gid), "reply attachment of {key}");
    assert!(rts >= t0, "reply source time {rts} before the request {t0}");
    let decoded = layoutd_bridge::msgs::decode(&payload).expect("Trigger_Response");
    (payload, decoded)
}

fn control_services_over_zenoh() {
    use layoutd_bridge::idl::type_hash;
    use layoutd_ipc::ControlCommand;

    let env = Env::new("services", false);
    let port = free_port();
    // What layoutctl reads: the daemon's control service and its status topic.
    let ipc = Ipc::open_with(&env.root, &IpcOptions::new("bridge-test-services")).expect("ipc");
    let statuses = ipc.alignment_subscriber().expect("alignment subscriber");
    let control = ipc.control_client().expect("control client");
    let _layoutd = env.layoutd();
    let listen = format!("tcp/127.0.0.1:{port}");
    let (mut bridge, brx) = env.bridge_with("robot1", &["--listen", &listen]);
    wait_line(&brx, "ready zid=", LIMIT);
    let client = client_session(port);

    let hash = type_hash("std_srvs/srv/Trigger").expect("hash");
    let key =
        |name: &str| format!("0/robot1/layoutd_bridge/{name}/std_srvs::srv::dds_::Trigger_/{hash}");
    // `ros2 service list` finds the services by their SS tokens.
    for name in ["status", "realign"] {
        let want = format!(
            "/SS/%/%robot1/layoutd_bridge/%robot1%layoutd_bridge%{name}/\
             std_srvs::srv::dds_::Trigger_/{hash}/::,10:,:,:,,"
        );
        let t0 = Instant::now();
        while !liveliness_of(&client).iter().any(|k| k.ends_with(&want)) {
            assert!(
                t0.elapsed() < LIMIT,
                "no SS token ending {want}: {:#?}",
                liveliness_of(&client)
            );
        }
    }

    // A query without rmw_zenoh's attachment is refused, saying why.
    let err = call(&client, &key("status"), None).expect_err("refused");
    assert!(err.contains("attachment"), "{err}");

    // The daemon's control server is up when it answers layoutctl's request.
    let t0 = Instant::now();
    while control
        .request(ControlCommand::Status, Duration::from_secs(1))
        .is_err()
    {
        assert!(
            t0.elapsed() < LIMIT,
            "layoutd's control service never answered"
        );
    }

    let gid = [0x5au8; 16];
    let mut raw = Vec::new();
    // ~/status while the daemon has seen nothing yet.
    let (bytes, before) = trigger(&client, &key("status"), 1, gid);
    raw.push(bytes);
    assert!(before.success, "{}", before.message);
    let doc: serde_json::Value = serde_json::from_str(&before.message).expect("JSON message");
    assert_eq!(doc["ok"], true);
    let expected = layoutctl::json::alignment(
        &control
            .request(ControlCommand::Status, Duration::from_secs(5))
            .expect("status over iceoryx2")
            .status,
    );
    let keys_of = |v: &serde_json::Value| -> Vec<String> {
        v.as_object().expect("object").keys().cloned().collect()
    };
    assert_eq!(
        keys_of(&doc["status"]),
        keys_of(&expected),
        "layoutctl's keys"
    );

    // Let the daemon find an alignment (leave `searching`), then stop the replay.
    let mut replay = env.replay(true);
    let t0 = Instant::now();
    let mut found = false;
    while !found {
        assert!(t0.elapsed() < LIMIT, "the daemon never left `searching`");
        while let Some(st) = statuses.receive().expect("receive") {
            found |= st.payload().state != layoutd_ipc::AlignmentState::Searching as u32
                && st.payload().has_hypothesis != 0;
        }
        let _ = statuses.wait(Duration::from_millis(200)).expect("wait");
    }
    replay.term();
    replay.wait_exit(LIMIT);
    let (bytes, aligned) = trigger(&client, &key("status"), 2, gid);
    raw.push(bytes);
    let doc: serde_json::Value = serde_json::from_str(&aligned.message).expect("JSON message");
    let state_before = doc["status"]["state"].as_str().expect("state").to_string();
    assert!(
        state_before != "searching" && state_before != "realigning",
        "{doc}"
    );

    // ~/realign: the daemon drops its hypotheses, as for `layoutctl realign`.
    let (bytes, realign) = trigger(&client, &key("realign"), 3, gid);
    raw.push(bytes);
    assert!(realign.success, "{}", realign.message);
    let doc: serde_json::Value = serde_json::from_str(&realign.message).expect("JSON message");
    assert_eq!(doc["message"], "re-alignment started", "{doc}");
    let state = doc["status"]["state"].as_str().expect("state").to_string();
    assert!(
        state == "realigning" || state == "searching",
        "state after realign: {state} (before: {state_before})"
    );
    let t0 = Instant::now();
    while !std::fs::read_to_string(env.dir.join("layoutd.log"))
        .unwrap_or_default()
        .contains("re-alignment requested over the control service")
    {
        assert!(t0.elapsed() < LIMIT, "the daemon did not log the realign");
        std::thread::sleep(Duration::from_millis(20));
    }

    // ~/status now says what layoutctl status says: the same document but
    // for the stamps (each answer is stamped when made).
    let mut matched = false;
    for seq in 4..10 {
        let (bytes, after) = trigger(&client, &key("status"), seq, gid);
        raw.push(bytes);
        let mut doc: serde_json::Value = serde_json::from_str(&after.message).expect("JSON");
        let mut expected = layoutctl::json::alignment(
            &control
                .request(ControlCommand::Status, Duration::from_secs(5))
                .expect("status over iceoryx2")
                .status,
        );
        // Through the same JSON text as the reply (serde_json's default
        // float parser may move the last digit of a double).
        expected = serde_json::from_str(&expected.to_string()).expect("JSON");
        for v in [&mut doc["status"], &mut expected] {
            let o = v.as_object_mut().expect("object");
            o.remove("stamp_ns");
            o.remove("mono_to_unix_ns");
        }
        if doc["status"] == expected {
            assert_eq!(doc["status"]["state"], state.as_str());
            matched = true;
            break;
        }
        println!(
            "status moved between the two reads, again:\n{}\n{expected}",
            doc["status"]
        );
    }
    assert!(matched, "~/status never equalled layoutctl's status");

    // The responses decoded by rosbags: the same values.
    if let Some(python) = rosbags_python() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/decode_trigger.py");
        let hex: Vec<String> = raw
            .iter()
            .map(|b| b.iter().map(|x| format!("{x:02x}")).collect())
            .collect();
        let out = Command::new(&python)
            .arg(script)
            .args(&hex)
            .output()
            .expect("python");
        assert!(
            out.status.success(),
            "rosbags decoding failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).expect("json line"))
            .collect();
        assert_eq!(lines.len(), raw.len());
        for (line, b) in lines.iter().zip(&raw) {
            let ours: layoutd_bridge::msgs::TriggerResponse =
                layoutd_bridge::msgs::decode(b).expect("decode");
            assert_eq!(line["success"], ours.success);
            assert_eq!(line["message"], ours.message.as_str());
        }
        println!("rosbags decoded {} Trigger responses alike", lines.len());
    }

    bridge.term();
    let line = wait_line(&brx, "exiting:", LIMIT);
    assert!(line.contains(&format!("requests={}", raw.len())), "{line}");
    assert!(line.contains("refused=1"), "{line}");
    bridge.wait_exit(LIMIT);
}

fn router_mode_joins_two_clients() {
    let env = Env::new("router", false);
    let port = free_port();
    let _layoutd = env.layoutd();
    let listen = format!("tcp/127.0.0.1:{port}");
    let (mut bridge, brx) = env.bridge_with("robot1", &["--mode", "router", "--listen", &listen]);
    let ready = wait_line(&brx, "ready zid=", LIMIT);
    let zid = ready
        .split("zid=")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .expect("zid")
        .to_string();
    let a = client_session(port);
    let b = client_session(port);
    // Each client's session is joined to the bridge as to a router (a peer
    // would show among the peers, not the routers).
    for s in [&a, &b] {
        let routers: Vec<String> = s
            .info()
            .routers_zid()
            .wait()
            .map(|z| z.to_string())
            .collect();
        assert_eq!(routers, std::slice::from_ref(&zid), "the clients' routers");
    }
    let (tx, rx) = mpsc::channel();
    let tx = Mutex::new(tx);
    let _sub = a
        .declare_subscriber("router-test/**")
        .callback(move |s| {
            let _ = tx.lock().map(|t| t.send(s.payload().to_bytes().to_vec()));
        })
        .wait()
        .expect("subscriber");
    // The router propagates the subscription to b; put until one arrives.
    let t0 = Instant::now();
    let got = loop {
        assert!(
            t0.elapsed() < LIMIT,
            "the clients never met through the bridge"
        );
        b.put("router-test/hello", b"from b".to_vec())
            .wait()
            .expect("put");
        if let Ok(p) = rx.recv_timeout(Duration::from_millis(200)) {
            break p;
        }
    };
    assert_eq!(got, b"from b");
    // Both clients see the bridge's node through it, as rmw_zenoh's nodes would.
    for s in [&a, &b] {
        let t0 = Instant::now();
        while !liveliness_of(s)
            .iter()
            .any(|k| k.ends_with("/NN/%/%robot1/layoutd_bridge"))
        {
            assert!(t0.elapsed() < LIMIT, "no node token through the router");
        }
    }
    bridge.term();
    bridge.wait_exit(LIMIT);
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if let Some(code) = child_main(&args) {
        return code;
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 5] = [
        ("delivers_scans_poses_and_map", delivers_scans_poses_and_map),
        ("relay_cut_then_restored", relay_cut_then_restored),
        ("three_robots_one_wildcard", three_robots_one_wildcard),
        ("control_services_over_zenoh", control_services_over_zenoh),
        (
            "router_mode_joins_two_clients",
            router_mode_joins_two_clients,
        ),
    ];
    let mut failed = 0;
    let mut ran = 0;
    for (name, f) in tests {
        if filter.as_deref().is_some_and(|flt| !name.contains(flt)) {
            continue;
        }
        ran += 1;
        let t0 = Instant::now();
        let ok = std::panic::catch_unwind(f).is_ok();
        println!(
            "test {name} ... {} ({:.1} s)",
            if ok { "ok" } else { "FAILED" },
            t0.elapsed().as_secs_f64()
        );
        failed += usize::from(!ok);
    }
    println!("test result: {} passed; {failed} failed", ran - failed);
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
