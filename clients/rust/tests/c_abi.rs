//! The hand-written header `clients/c/layoutd_client.h` against the
//! library: the functions it declares are exactly the `layoutd_*` symbols
//! the cdylib exports, and a C program calling every one of them with the
//! header's types (`tests/c/abi_check.c`, built with warnings as errors)
//! links against the cdylib and gets the documented codes and messages
//! when nothing publishes under its root.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

const CRATE: &str = env!("CARGO_MANIFEST_DIR");

/// The folder of `liblayoutd_client.so`: cargo builds the crate's lib
/// target (cdylib included) next to this test binary (`target/debug/deps`);
/// `cargo build` copies it one level up.
pub fn cdylib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let deps = exe.parent().expect("exe folder").to_path_buf();
    for dir in [deps.clone(), deps.parent().unwrap_or(&deps).to_path_buf()] {
        if dir.join("liblayoutd_client.so").exists() {
            return dir;
        }
    }
    panic!(
        "liblayoutd_client.so is not in {} nor its parent: build the layoutd-client crate's lib target (cargo test -p layoutd-client, or cargo build -p layoutd-client)",
        deps.display()
    );
}

/// The function names declared in the header.
fn declared(header: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in header.lines() {
        let t = line.trim_start();
        if t.starts_with('#')
            || t.starts_with("/*")
            || t.starts_with('*')
            || t.starts_with("typedef")
        {
            continue;
        }
        let Some(open) = t.find('(') else { continue };
        let before = &t[..open];
        let name = before
            .rsplit(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .next()
            .unwrap_or_default();
        if name.starts_with("layoutd_") {
            out.insert(name.to_string());
        }
    }
    out
}

/// The `layoutd_*` functions the shared library exports.
fn exported(lib: &Path) -> BTreeSet<String> {
    let out = Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(lib)
        .output()
        .expect("run nm (binutils)");
    assert!(out.status.success(), "nm failed: {out:?}");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let mut parts = l.split_whitespace();
            let (_, kind, name) = (parts.next()?, parts.next()?, parts.next()?);
            (kind == "T" && name.starts_with("layoutd_")).then(|| name.to_string())
        })
        .collect()
}

#[test]
fn header_declares_exactly_the_exports() {
    let header = std::fs::read_to_string(Path::new(CRATE).join("../c/layoutd_client.h"))
        .expect("read the header");
    let declared = declared(&header);
    let exported = exported(&cdylib_dir().join("liblayoutd_client.so"));
    assert!(declared.len() >= 25, "parsed {declared:?}");
    assert_eq!(
        declared, exported,
        "declared in clients/c/layoutd_client.h (left) vs exported by the cdylib (right)"
    );
}

/// Compiles the C file `source` against the cdylib into `exe`.
fn compile(source: &Path, exe: &Path) {
    let lib = cdylib_dir();
    let out = Command::new("cc")
        .args([
            "-std=c11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-Wstrict-prototypes",
        ])
        .arg("-I")
        .arg(Path::new(CRATE).join("../c"))
        .arg(source)
        .arg("-o")
        .arg(exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-llayoutd_client")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .output()
        .expect("run cc");
    assert!(
        out.status.success(),
        "cc {} failed:\n{}",
        source.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn c_program_calls_every_function() {
    let dir = std::env::temp_dir().join(format!("layoutd-client-abi-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let exe = dir.join("abi_check");
    compile(&Path::new(CRATE).join("tests/c/abi_check.c"), &exe);
    let root = format!("layoutd-client-abi/run-{}", std::process::id());
    let config = dir.join("layoutd.toml");
    std::fs::write(&config, format!("[ipc]\nroot = \"{root}\"\n")).expect("config");
    let run = Command::new(&exe)
        .arg(&config)
        .arg(&root)
        .env_remove("LAYOUTD_CONFIG")
        .output()
        .expect("run abi_check");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success() && stdout.starts_with("ok "),
        "abi_check: {stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    println!("abi_check: {stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// iceoryx2's files of another user: the C example says "permission
/// denied" and that iceoryx2 grants access to the owner only, not "no
/// layoutd" (run as root, the example as nobody).
#[test]
fn another_users_files_are_a_permission_problem() {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    // SAFETY: geteuid(2) cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root to run the example as another user");
        return;
    }
    let dir = std::env::temp_dir().join(format!("layoutd-client-perm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let iox_root = format!("{}/", dir.join("iox2").display());
    let iox_config = dir.join("iceoryx2.toml");
    std::fs::write(
        &iox_config,
        format!("[global]\nroot-path = \"{iox_root}\"\n"),
    )
    .expect("iceoryx2 config");
    let root = format!("layoutd-client-perm/run-{}", std::process::id());
    let config = dir.join("layoutd.toml");
    std::fs::write(
        &config,
        format!(
            "[ipc]\nroot = \"{root}\"\niceoryx2_config = \"{}\"\n",
            iox_config.display()
        ),
    )
    .expect("config");
    let ipc = layoutd_ipc::transport::Ipc::open_with(
        &root,
        &layoutd_ipc::transport::IpcOptions::new("perm-test").iceoryx2_config(Some(&iox_config)),
    )
    .expect("ipc");
    let pose = ipc.pose_publisher().expect("publisher");
    let exe = dir.join("subscribe_poses");
    compile(&Path::new(CRATE).join("../c/subscribe_poses.c"), &exe);
    // The configs and the program are everyone's; iceoryx2's files root's own.
    for (p, mode) in [
        (&dir, 0o755),
        (&config, 0o644),
        (&iox_config, 0o644),
        (&exe, 0o755),
    ] {
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).expect("chmod");
    }
    let nobody = 65534;
    let out = Command::new(&exe)
        .uid(nobody)
        .gid(nobody)
        .arg(&config)
        .arg("1")
        .env_remove("LAYOUTD_CONFIG")
        .output()
        .expect("run the example");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("permission denied") && err.contains("owner only"),
        "{err}"
    );
    assert!(!err.contains("no layoutd under"), "{err}");
    assert!(err.contains(iox_root.trim_end_matches('/')), "{err}");
    println!("as nobody: {}", err.trim());
    drop(pose);
    drop(ipc);
    let _ = std::fs::remove_dir_all(&dir);
}
