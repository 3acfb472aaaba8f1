//! docs/clients.md's "by hand" commands, run verbatim as a new non-root user.
//!
//! The fenced block after the `<!-- by-hand: ... -->` marker in
//! docs/clients.md is extracted and run as it stands (`bash -e`: every
//! command must succeed), so the page and this test cannot drift apart:
//! from `python3 -m venv` and `pip install ./clients/python` through the
//! simulator, layoutd and replay-driver to the first pose printed by Python.
//! The wall time of the block and of each of its commands is printed
//! (target: under five minutes in all, the simulator included).
//!
//! "The installed binaries": the recipe of `make install` (read from
//! `make -n install`, so the same files go to the same paths under a
//! temporary DESTDIR) is run with this build's already-built binaries of
//! the test profile instead of a release build, which CI does not make:
//! its `cargo build --release` line runs without `--release` (a no-op when
//! `cargo test --workspace` has built them), its `target/release/` paths
//! read this profile's folder. The new user's PATH has that `usr/bin`.
//!
//! The user is made here (`useradd`, a unique name; removed at the end with
//! its home), so the test needs root: it skips with a message otherwise, and
//! when python3 or its venv module is missing. The block runs from a copy of
//! what it reads of the checkout (`clients/python`), which the user can read
//! wherever the clone is. The user's pip cache lives under the target
//! directory (handed to each run's user), so later runs download nothing.
//!
//! Then, as a user who is not the daemon's: a layoutd started by this test
//! (root) is out of reach for the new user, and the Python package says so
//! (`PermissionDenied`, naming the owner).
//!
//! Nothing synchronises by sleeping: the test waits for the processes' exits
//! and log lines, each with a deadline.

use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

mod python_support;
mod support;

use python_support::{lines, repo_root, run_ok};
use support::{Env, Proc};

/// The whole block may take this long before the test gives up.
const BLOCK_LIMIT: Duration = Duration::from_secs(900);

/// The marker line before the block in docs/clients.md.
const MARKER: &str = "<!-- by-hand:";

/// The by-hand block of docs/clients.md, verbatim.
fn by_hand_block() -> String {
    let path = repo_root().join("docs/clients.md");
    let text = fs::read_to_string(&path).expect("docs/clients.md");
    let mut lines = text.lines().skip_while(|l| !l.starts_with(MARKER));
    assert!(
        lines.next().is_some(),
        "{}: no {MARKER} marker before the by-hand block",
        path.display()
    );
    let fence = lines.next().unwrap_or_default();
    assert!(
        fence.starts_with("```"),
        "{}: the line after the marker is {fence:?}, not a fence",
        path.display()
    );
    let block: Vec<&str> = lines.take_while(|l| !l.starts_with("```")).collect();
    assert!(!block.is_empty(), "{}: empty by-hand block", path.display());
    block.join("\n") + "\n"
}

/// The folder of this build's binaries (target/debug for `cargo test`).
fn profile_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_layoutd"))
        .parent()
        .expect("binary folder")
        .to_path_buf()
}

/// `make install` into `destdir` with this build's binaries (module doc).
fn install(destdir: &Path) {
    let root = repo_root();
    let profile = profile_dir();
    let target_dir = profile.parent().expect("target dir");
    let release = profile.file_name().is_some_and(|n| n == "release");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| env!("CARGO").to_string());
    let out = Command::new("make")
        .args(["-n", "--no-print-directory", "install"])
        .arg(format!("DESTDIR={}", destdir.display()))
        .arg(format!("CARGO={cargo}"))
        .current_dir(&root)
        .output()
        .expect("make -n install (is make installed?)");
    assert!(
        out.status.success(),
        "make -n install: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let recipe = String::from_utf8(out.stdout).expect("recipe text");
    // A recipe line continued with a backslash is one shell command.
    let recipe = recipe.replace("\\\n", " ");
    let mut installed = 0;
    for line in recipe.lines().filter(|l| !l.trim().is_empty()) {
        let line = if line.starts_with(&cargo) {
            let mut l = if release {
                line.to_string()
            } else {
                line.replace(" --release", "")
            };
            l.push_str(&format!(" --target-dir {}", target_dir.display()));
            l
        } else {
            installed += 1;
            line.replace("target/release/", &format!("{}/", profile.display()))
        };
        run_ok(
            Command::new("sh").arg("-c").arg(&line).current_dir(&root),
            &line,
        );
    }
    assert!(installed > 0, "make -n install printed no install line");
}

/// Whether a user other than the owner may enter `path` (every folder on
/// the way has the "x" bit for others).
fn others_can_enter(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    path.ancestors()
        .all(|p| fs::metadata(p).is_ok_and(|m| !m.is_dir() || m.permissions().mode() & 0o001 != 0))
}

/// A user made for the test, removed (with its home and its shared memory)
/// when dropped.
struct TestUser {
    name: String,
    uid: u32,
    gid: u32,
    home: PathBuf,
}

impl TestUser {
    fn create(name: &str) -> TestUser {
        run_ok(
            Command::new("useradd").args([
                "--create-home",
                "--shell",
                "/bin/bash",
                "--user-group",
                name,
            ]),
            "useradd",
        );
        let id = |flag: &str| -> u32 {
            let out = Command::new("id").args([flag, name]).output().expect("id");
            String::from_utf8_lossy(&out.stdout)
                .trim()
                .parse()
                .expect("numeric id")
        };
        let (uid, gid) = (id("-u"), id("-g"));
        TestUser {
            name: name.to_string(),
            uid,
            gid,
            home: PathBuf::from(format!("/home/{name}")),
        }
    }

    /// `bash` as this user, in `dir`, with a clean environment and its own
    /// process group (so that its background jobs can be ended with it).
    fn bash(&self, dir: &Path, path: &str, pip_cache: &Path) -> Command {
        let mut cmd = Command::new("bash");
        cmd.current_dir(dir)
            .env_clear()
            .env("HOME", &self.home)
            .env("USER", &self.name)
            .env("LOGNAME", &self.name)
            .env("PATH", path)
            .env("LANG", "C.UTF-8")
            .env("PIP_CACHE_DIR", pip_cache)
            .env("PIP_DISABLE_PIP_VERSION_CHECK", "1")
            .uid(self.uid)
            .gid(self.gid)
            .process_group(0);
        cmd
    }
}

impl Drop for TestUser {
    fn drop(&mut self) {
        let _ = Command::new("userdel")
            .args(["--remove", &self.name])
            .stderr(Stdio::null())
            .status();
        // iceoryx2's shared memory of a process that did not exit cleanly.
        if let Ok(entries) = fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                let owned = std::os::unix::fs::MetadataExt::uid(&match e.metadata() {
                    Ok(m) => m,
                    Err(_) => continue,
                }) == self.uid;
                if owned {
                    let _ = fs::remove_file(e.path());
                }
            }
        }
    }
}

/// Ends a process group (the block's background jobs with it).
fn end_group(p: &mut Proc) {
    // SAFETY: kill(2) on the process group this test created.
    unsafe {
        libc::kill(-p.pid(), libc::SIGKILL);
    }
}

/// Durations of the block's commands from bash's xtrace (`PS4` stamps each
/// command with `$EPOCHREALTIME`): (seconds until the next command starts,
/// command), in time order.
fn step_times(trace: &[String], end: f64) -> Vec<(f64, String)> {
    let mut stamped: Vec<(f64, String)> = trace
        .iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("+ @")?;
            let (t, cmd) = rest.split_once(' ')?;
            Some((t.parse().ok()?, cmd.to_string()))
        })
        .collect();
    // Background jobs print their trace from their own subshell: in time
    // order, each command lasts until the next one starts.
    stamped.sort_by(|a, b| a.0.total_cmp(&b.0));
    stamped
        .iter()
        .enumerate()
        .map(|(i, (t, cmd))| {
            let next = stamped.get(i + 1).map_or(end, |n| n.0);
            (next - t, cmd.clone())
        })
        .collect()
}

fn by_hand_commands_as_a_new_user() {
    // SAFETY: geteuid(2) cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        println!("skipped: needs root to create a user (useradd); run the test as root");
        return;
    }
    if let Some(why) = python_support::python_missing() {
        println!("skipped: {why}");
        return;
    }
    let block = by_hand_block();
    let env = Env::new("bh", "block");
    let prefix = env.dir.join("prefix");
    let t_install = Instant::now();
    install(&prefix);
    eprintln!(
        "installed `make install`'s files under {} in {:.1} s",
        prefix.display(),
        t_install.elapsed().as_secs_f64()
    );
    let bin = prefix.join("usr/bin");
    for exe in ["layoutd", "layoutctl", "replay-driver"] {
        assert!(
            bin.join(exe).is_file(),
            "make install put no {exe} in {}",
            bin.display()
        );
    }

    let user = TestUser::create(&format!("layoutd-bh-{}", std::process::id()));
    let pip_cache = Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-cache/by-hand");
    fs::create_dir_all(&pip_cache).expect("pip cache");
    run_ok(
        Command::new("chown")
            .arg("-R")
            .arg(format!("{}:{}", user.uid, user.gid))
            .arg(&pip_cache),
        "chown the pip cache",
    );
    let path = format!("{}:/usr/local/bin:/usr/bin:/bin", bin.display());
    if !others_can_enter(&pip_cache) {
        eprintln!(
            "note: {} is not reachable by other users: the new user's pip downloads without a cache",
            pip_cache.display()
        );
    }
    // What the block reads of the checkout (`./clients/python`), copied where
    // the new user may read it whatever the checkout's own permissions (a
    // clone under /root is not).
    let checkout = env.dir.join("checkout");
    fs::create_dir_all(checkout.join("clients")).expect("checkout dir");
    run_ok(
        Command::new("cp")
            .arg("-r")
            .arg(python_support::package_dir())
            .arg(checkout.join("clients/python")),
        "copy clients/python",
    );

    // The block, verbatim, from the (copied) checkout's root.
    let t0 = Instant::now();
    let mut child = user
        .bash(&checkout, &path, &pip_cache)
        .env("PS4", "+ @${EPOCHREALTIME} ")
        .args(["-e", "-o", "pipefail", "-x", "-c", &block])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn bash as the new user");
    let out = lines(child.stdout.take().expect("stdout"), "by-hand");
    let err = lines(child.stderr.take().expect("stderr"), "by-hand stderr");
    let start_epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_secs_f64()
        - t0.elapsed().as_secs_f64();
    let mut block_proc = Proc {
        child,
        name: "by-hand block",
    };
    let status = loop {
        if let Some(s) = block_proc.exited() {
            break s;
        }
        if t0.elapsed() > BLOCK_LIMIT {
            end_group(&mut block_proc);
            panic!("the by-hand block did not end within {BLOCK_LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let wall = t0.elapsed();
    end_group(&mut block_proc);
    let stdout: Vec<String> = out.try_iter().collect();
    let trace: Vec<String> = err.try_iter().collect();
    assert!(
        status.success(),
        "the by-hand block failed ({status}):\n{}\n{}",
        stdout.join("\n"),
        trace.join("\n")
    );
    let pose = stdout
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["topic"] == "pose")
        .unwrap_or_else(|| panic!("no pose printed by Python:\n{}", stdout.join("\n")));
    assert_eq!(pose["schema_version"], layoutd_ipc::SCHEMA_VERSION);
    println!(
        "by-hand block as user {} (fresh venv, pip install, simulator, layoutd, replay-driver, first pose in Python): {:.1} s wall (target: under 300 s)",
        user.name,
        wall.as_secs_f64()
    );
    let steps = step_times(&trace, start_epoch + wall.as_secs_f64());
    println!("  commands in the order they started, each until the next one started:");
    for (secs, cmd) in &steps {
        let cmd: String = cmd.chars().take(70).collect();
        println!("  {secs:7.1} s  {cmd}");
    }
    // From the start of the Python line to the next command (`kill`).
    let python_s: f64 = steps
        .iter()
        .skip_while(|(_, c)| !c.contains("bin/python -c"))
        .take_while(|(_, c)| !c.starts_with("kill"))
        .map(|(s, _)| s)
        .sum();
    println!(
        "  first pose: keyframe {} ({}), {python_s:.1} s after the Python line started",
        pose["keyframe_id"], pose["alignment_state"]
    );

    // Another user's layoutd is out of reach, and the package says why. As
    // on a robot, iceoryx2's root path is in a folder only its owner may
    // enter (/run/layoutd is 0700, systemd/layoutd.tmpfiles.conf); the
    // configs stay readable, as /etc/layoutd's are.
    let env2 = Env::new("bh", "owner");
    let run = env2.dir.join("run");
    fs::create_dir_all(&run).expect("run dir");
    fs::set_permissions(&run, std::os::unix::fs::PermissionsExt::from_mode(0o700))
        .expect("chmod 0700");
    let iox = env2.dir.join("iceoryx2.toml");
    fs::write(
        &iox,
        format!("[global]\nroot-path = \"{}/iceoryx2/\"\n", run.display()),
    )
    .expect("iceoryx2.toml");
    fs::write(
        env2.config_path(),
        format!(
            "[ipc]\nroot = \"{}\"\niceoryx2_config = \"iceoryx2.toml\"\n\n[daemon]\nstate_dir = \"state\"\n",
            env2.root
        ),
    )
    .expect("layoutd.toml");
    let _daemon = env2.layoutd(1);
    env2.wait_log(1, "layoutd ready", Duration::from_secs(60));
    let python = user.home.join(".venvs/layoutd/bin/python");
    let script = format!(
        "import layoutd\ntry:\n    layoutd.connect({:?}, timeout=1)\nexcept layoutd.PermissionDenied as e:\n    print('PermissionDenied:', e)\n",
        env2.config_path().display().to_string()
    );
    let denied = user
        .bash(&env2.dir, &path, &pip_cache)
        .arg("-c")
        .arg(format!("{} -c \"$0\"", python.display()))
        .arg(&script)
        .process_group(0)
        .output()
        .expect("python as the new user");
    let said = String::from_utf8_lossy(&denied.stdout);
    assert!(
        denied.status.success()
            && said.contains(&format!(
                "PermissionDenied: permission denied: {} belongs to uid 0",
                run.display()
            )),
        "another user's layoutd: {said}\n{}",
        String::from_utf8_lossy(&denied.stderr)
    );
    println!("  as another user than the daemon's: {}", said.trim());
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 1] = [(
        "by_hand_commands_as_a_new_user",
        by_hand_commands_as_a_new_user,
    )];
    support::run_tests(&tests, filter.as_deref())
}
