//! Checks config files and prints every problem, as `layoutctl config check`
//! will: `cargo run -p layoutd-config --example check -- FILE...`.

use std::process::ExitCode;

fn main() -> ExitCode {
    let mut code = ExitCode::SUCCESS;
    for path in std::env::args().skip(1) {
        match layoutd_config::check_file(&path) {
            Ok(_) => println!("{path}: ok"),
            Err(errors) => {
                println!("{errors}");
                code = ExitCode::FAILURE;
            }
        }
    }
    code
}
