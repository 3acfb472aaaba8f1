//! `layoutctl`: see `layoutd::ctl`.
fn main() -> std::process::ExitCode {
    layoutd::ctl::main()
}
