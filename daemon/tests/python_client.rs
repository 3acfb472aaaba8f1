//! The Python package (`clients/python`) against a real layoutd.
//!
//! A fresh venv made here (`python3 -m venv`, then `pip install
//! ./clients/python`, which pulls iceoryx2 and numpy from PyPI through a pip
//! cache under the target directory) runs `clients/python/tests/check_live.py`
//! against layoutd as its own process, fed the simulator's room by the
//! replay process (the `replay-driver` code in lockstep, so nothing is
//! dropped), while `layoutctl echo <topic> --json` listens to every topic
//! of the same run (segmentation on, so labels too). The script receives 10
//! poses and, meanwhile, the other topics' messages, and checks that their
//! `to_dict()` equal what layoutctl printed for the same keyframes (scans
//! and frames: sequences): every pose and the layout, and of the other
//! topics those it also has (their subscribers keep only the last few);
//! that `status()` has `layoutctl status --json`'s document; and that the
//! errors say what is wrong (empty root, foreign schema, missing or broken
//! config, publisher gone); see the script's docstring.
//!
//! Skips with a message when python3 or its venv module is missing; fails
//! when pip cannot install the package. Its own service root and folder;
//! nothing synchronises by sleeping: the test waits for the children's
//! lines ("ready", "listening on") and exits, each with a deadline.
//!
//! This binary has its own `main` (`harness = false`) so that it can also
//! be the replay process (`--replay ROOT DATASET`) and layoutctl
//! (`--layoutctl ARGS`).

use std::fs;
use std::io::Write;
use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

mod python_support;
mod support;

use python_support::{lines, piped, wait_line, write_room, Venv};
use support::{DaemonConfig, Env, Proc};

/// Poses the script and layoutctl receive.
const POSES: usize = 10;
/// Keyframes replayed, every scan a keyframe: more than the poses asked for,
/// and enough for the labels asked for, which the daemon publishes only once
/// the alignment is usable (the validity gate, docs/design.md §6.8: from
/// about the room's keyframe 13).
const KEYFRAMES: usize = 30;
/// What layoutctl echoes of each topic (`--count`): the script compares
/// every pose and the layout, and of the other topics those it also has.
const ECHOES: [(&str, usize); 6] = [
    ("pose", POSES),
    ("layout", 1),
    ("alignment", POSES),
    ("scan", 6),
    ("frame", 6),
    ("labels", 6),
];
/// Deadline of each wait.
const LIMIT: Duration = Duration::from_secs(180);

/// `layoutctl ARGS` as a child process (this binary, `--layoutctl`).
fn layoutctl(env: &Env) -> Command {
    let mut cmd = Command::new(std::env::current_exe().expect("test exe"));
    cmd.arg("--layoutctl")
        .arg("--config")
        .arg(env.config_path());
    cmd
}

fn python_package_against_layoutd() {
    if let Some(why) = python_support::python_missing() {
        println!("skipped: {why}");
        return;
    }
    let env = Env::new("py", "client");
    env.write_config(&DaemonConfig {
        lockstep: true,
        keyframe_distance_m: 0.05,
        keyframe_rotation_rad: Some(0.01),
        ..DaemonConfig::default()
    });
    // With the labels topic too (the last table of the file).
    let mut config = fs::read_to_string(env.config_path()).expect("config");
    config.push_str("\n[daemon.publish]\nsegmentation = true\n");
    fs::write(env.config_path(), config).expect("config");
    let dataset = env.dir.join("dataset");
    write_room(&dataset, KEYFRAMES);
    let venv = Venv::create(&env.dir.join("venv"));

    let _daemon = env.layoutd(1);
    // layoutctl listens to every topic of the run (started first: it creates
    // a service that is not there yet, as the labels' before the first
    // keyframe), then the Python script.
    let mut echoes = Vec::new();
    for (topic, count) in ECHOES {
        let out = fs::File::create(env.dir.join(format!("ctl_{topic}.jsonl"))).expect("out");
        let mut child = layoutctl(&env)
            .args(["echo", topic, "--json", "--count", &count.to_string()])
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn layoutctl echo");
        let err = lines(child.stderr.take().expect("stderr"), "layoutctl echo");
        wait_line(&err, "listening on", LIMIT);
        echoes.push((
            Proc {
                child,
                name: "layoutctl echo",
            },
            err,
        ));
    }
    let mut py = piped(
        Command::new(venv.bin("python"))
            .arg(python_support::package_dir().join("tests/check_live.py"))
            .arg("--config")
            .arg(env.config_path())
            .arg("--out")
            .arg(&env.dir)
            .arg("--poses")
            .arg(POSES.to_string()),
    )
    .spawn()
    .expect("spawn python");
    let py_out = lines(py.stdout.take().expect("stdout"), "python");
    let _py_err = lines(py.stderr.take().expect("stderr"), "python stderr");
    let mut py_in = py.stdin.take().expect("stdin");
    let mut py = Proc {
        child: py,
        name: "python",
    };
    wait_line(&py_out, "ready", LIMIT);

    // Everyone listens: play the keyframes.
    let mut replay = env.replay(&dataset);
    wait_line(&py_out, "received", LIMIT);
    for ((topic, _), (echo, _)) in ECHOES.iter().zip(echoes.iter_mut()) {
        assert!(
            echo.wait_exit(LIMIT).success(),
            "layoutctl echo {topic} failed"
        );
    }
    assert!(replay.wait_exit(LIMIT).success(), "the replay failed");

    let status = layoutctl(&env)
        .args(["status", "--json"])
        .output()
        .expect("layoutctl status");
    assert!(status.status.success(), "layoutctl status: {status:?}");
    fs::write(env.dir.join("ctl_status.json"), &status.stdout).expect("status file");

    writeln!(py_in, "compare").expect("write to python");
    drop(py_in);
    let seen = wait_line(&py_out, "\"ok\": true", LIMIT);
    assert!(py.wait_exit(LIMIT).success(), "check_live.py failed");
    println!("{}", seen.last().expect("a summary"));
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--replay") {
        return support::replay_child(&args[2..], "test-replay");
    }
    if args.get(1).map(String::as_str) == Some("--layoutctl") {
        return layoutctl::main_from(
            std::iter::once("layoutctl".to_string()).chain(args[2..].iter().cloned()),
        );
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 1] = [(
        "python_package_against_layoutd",
        python_package_against_layoutd,
    )];
    support::run_tests(&tests, filter.as_deref())
}
