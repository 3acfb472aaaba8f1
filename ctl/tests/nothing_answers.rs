//! When nothing answers, `layoutctl` says which config, root and iceoryx2
//! root path it used, and tells a missing service from a silent one and a
//! permission problem from both. Real iceoryx2 services
//! created here, `layoutctl` a spawned process; each test has its own
//! iceoryx2 root path (a temp folder) and service root.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use layoutd_ipc::transport::{Ipc, IpcOptions};

const LAYOUTCTL: &str = env!("CARGO_BIN_EXE_layoutctl");

struct Env {
    dir: PathBuf,
    iox_config: PathBuf,
    config: PathBuf,
    root: String,
}

impl Env {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("layoutctl-na-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let iox_root = dir.join("iox2");
        let iox_config = dir.join("iceoryx2.toml");
        std::fs::write(
            &iox_config,
            format!("[global]\nroot-path = \"{}/\"\n", iox_root.display()),
        )
        .expect("iceoryx2 config");
        let root = format!("na-{name}-{}", std::process::id());
        let config = dir.join("layoutd.toml");
        std::fs::write(
            &config,
            format!(
                "[ipc]\nroot = \"{root}\"\niceoryx2_config = \"{}\"\n",
                iox_config.display()
            ),
        )
        .expect("config");
        Self {
            dir,
            iox_config,
            config,
            root,
        }
    }

    fn ipc(&self, root: &str) -> Ipc {
        Ipc::open_with(
            root,
            &IpcOptions::new("na-test").iceoryx2_config(Some(&self.iox_config)),
        )
        .expect("ipc")
    }

    fn iox_root(&self) -> String {
        format!("{}/", self.dir.join("iox2").display())
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn run(cmd: &mut Command) -> (Output, String) {
    let out = cmd
        .env_remove("LAYOUTD_CONFIG")
        .env("LAYOUTD_LOG", "debug")
        .output()
        .expect("layoutctl");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out, stderr)
}

#[test]
fn missing_service_names_config_root_path_and_what_is_there() {
    let env = Env::new("missing");
    // Another root's layoutd-like service: "services there" lists it.
    let ipc = env.ipc("elsewhere");
    let _pose = ipc.pose_publisher().expect("publisher");
    let (out, err) = run(Command::new(LAYOUTCTL)
        .arg("--config")
        .arg(&env.config)
        .args(["echo", "pose", "--timeout", "0.5"]));
    assert_eq!(out.status.code(), Some(1), "{err}");
    let want = format!(
        "no layoutd under root {:?} at {}; services there: elsewhere/pose",
        env.root,
        env.iox_root()
    );
    assert!(err.contains(&want), "{err}");
    assert!(
        err.contains(&format!("config: --config {}", env.config.display())),
        "{err}"
    );
    assert!(err.contains("iceoryx2 root path"), "{err}");
    // Its log lines carry no colour codes on a pipe.
    assert!(
        err.contains("iceoryx2 node created") && !err.contains('\x1b'),
        "{err:?}"
    );

    // The same config found through $LAYOUTD_CONFIG, as the daemon would.
    let out = Command::new(LAYOUTCTL)
        .env("LAYOUTD_CONFIG", &env.config)
        .args(["status", "--timeout-s", "0.3"])
        .output()
        .expect("layoutctl");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("no layoutd under root {:?}", env.root))
            && err.contains(&format!("config: $LAYOUTD_CONFIG={}", env.config.display())),
        "{err}"
    );
}

#[test]
fn silent_service_is_not_a_missing_one() {
    let env = Env::new("silent");
    let ipc = env.ipc(&env.root);
    let _pose = ipc.pose_publisher().expect("publisher");
    let (out, err) = run(Command::new(LAYOUTCTL)
        .arg("--config")
        .arg(&env.config)
        .args(["echo", "pose", "--timeout", "0.5"]));
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "service {}/pose exists (attached: pid {}), no messages yet",
            env.root,
            std::process::id()
        )),
        "{err}"
    );
    assert!(!err.contains("no layoutd under root"), "{err}");
}

#[test]
fn another_users_files_are_a_permission_problem() {
    // SAFETY: geteuid(2) cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root to run layoutctl as another user");
        return;
    }
    let env = Env::new("perm");
    let ipc = env.ipc(&env.root);
    let _pose = ipc.pose_publisher().expect("publisher");
    // The configs are readable by everyone; iceoryx2's files are root's own.
    for p in [&env.dir, &env.config, &env.iox_config] {
        chmod(p, if p.is_dir() { 0o755 } else { 0o644 });
    }
    let nobody = 65534;
    let (out, err) = run(Command::new(LAYOUTCTL)
        .uid(nobody)
        .gid(nobody)
        .arg("--config")
        .arg(&env.config)
        .args(["echo", "pose", "--timeout", "0.5"]));
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("permission") && err.contains("owner only"),
        "{err}"
    );
    assert!(
        !err.contains("no messages yet") && !err.contains("no layoutd under"),
        "{err}"
    );
    assert!(err.contains(&env.iox_root()), "{err}");
}

fn chmod(p: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).expect("chmod");
}

use std::os::unix::process::CommandExt as _;
