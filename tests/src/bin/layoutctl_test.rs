//! `layoutctl` built inside the tests crate (identical code: `layoutd::ctl`)
//! so the tests can spawn it by path.
fn main() -> std::process::ExitCode {
    layoutd::ctl::main()
}
