//! `layoutctl status` and `layoutctl realign`: requests to the running
//! daemon over its control service (iceoryx2 request-response).

use std::process::ExitCode;
use std::time::Duration;

use layoutd_ipc::transport::{Ipc, IpcError, IpcOptions};
use layoutd_ipc::{ControlCommand, CONTROL_OK};
use serde_json::json;

use super::{diagnose, json as j, Target};

/// Arguments of `layoutctl status` / `layoutctl realign`.
#[derive(Debug, clap::Args)]
pub struct ControlArgs {
    /// One JSON document instead of text.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the daemon's answer, s.
    #[arg(long, default_value_t = 2.0)]
    pub timeout_s: f64,
}

/// Sends `command` and prints the daemon's answer and status. Exit code 1
/// when the daemon refuses or fails the command.
pub fn run(
    target: &Target,
    command: ControlCommand,
    args: &ControlArgs,
) -> anyhow::Result<ExitCode> {
    let ipc = Ipc::open_with(
        &target.root,
        &IpcOptions::new("layoutctl").iceoryx2_config(target.iceoryx2_config.as_deref()),
    )
    .map_err(|e| diagnose::open_error(target, e))?;
    let client = ipc.control_client()?;
    let timeout = Duration::from_secs_f64(args.timeout_s.clamp(0.01, 3600.0));
    let r = match client.request(command, timeout) {
        Ok(r) => r,
        Err(e @ IpcError::ControlTimeout { .. }) => {
            let service = layoutd_ipc::control_service_name(&target.root);
            anyhow::bail!("{e}: {}", diagnose::explain(target, &service))
        }
        Err(e) => return Err(e.into()),
    };
    let status = j::alignment(&r.status);
    if args.json {
        println!(
            "{}",
            json!({"result": r.result, "ok": r.result == CONTROL_OK, "message": r.message(), "status": status})
        );
    } else {
        println!("{}", r.message());
        println!("{}", j::text_line(&status));
    }
    Ok(if r.result == CONTROL_OK {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
