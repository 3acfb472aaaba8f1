//! `layoutctl`: see the `layoutctl` library.
fn main() -> std::process::ExitCode {
    layoutctl::main()
}
