//! `layoutctl` built inside the tests crate (identical code: `layoutctl`)
//! so the tests can spawn it by path.
fn main() -> std::process::ExitCode {
    layoutctl::main()
}
