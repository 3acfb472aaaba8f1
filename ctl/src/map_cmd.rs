//! `layoutctl map save | export | clear | info` and `layoutctl localize`:
//! requests to the running daemon over its map service (iceoryx2
//! request-response, `ROOT/map`). The daemon writes an export itself, so
//! the output directory is made absolute here.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use layoutd_ipc::transport::{Ipc, IpcError, IpcOptions};
use layoutd_ipc::{
    LocalizationState, MapCommand, MapExportFormat, MapRequest, MapResponse, CONTROL_OK,
};
use serde_json::json;

use super::{diagnose, Target};

/// Options of every map request.
#[derive(Debug, Clone, clap::Args)]
pub struct MapArgs {
    /// One JSON document instead of text.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the daemon's answer, s.
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
}

/// `layoutctl map ...`.
#[derive(Debug, clap::Subcommand)]
pub enum MapCmd {
    /// Save the state file (alignment and map) now.
    Save(MapArgs),
    /// Write the map for other tools: nav2 (map.pgm + map.yaml for Nav2's
    /// map_server), floorplan (floorplan.json), svg (floorplan.svg).
    Export(ExportArgs),
    /// Forget the restored map: this session's own map is the map from now on.
    Clear(MapArgs),
    /// The published frame and the map's summary.
    Info(MapArgs),
}

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// map.pgm + map.yaml (Nav2 map_server, trinary, 5 cm cells).
    Nav2,
    /// floorplan.json (walls, corners, region; metres).
    Floorplan,
    /// floorplan.svg.
    Svg,
}

/// Arguments of `layoutctl map export`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// What to write.
    #[arg(long, value_enum)]
    pub format: Format,
    /// Output directory (created; written by the daemon, so it must be
    /// writable by the daemon's user).
    #[arg(long)]
    pub out: PathBuf,
    /// Request options.
    #[command(flatten)]
    pub common: MapArgs,
}

/// Arguments of `layoutctl localize`.
#[derive(Debug, Clone, clap::Args)]
pub struct LocalizeArgs {
    /// The robot's pose in the map's frame (the frame layouts are published
    /// in): `x,y,theta`, metres and radians. Searched within 1 m and
    /// 0.5 rad at the next keyframe.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    pub pose: [f64; 3],
    /// Request options.
    #[command(flatten)]
    pub common: MapArgs,
}

/// Parses `x,y,theta`.
pub fn parse_pose(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "{s:?}: expected x,y,theta (three numbers separated by commas), got {} part(s)",
            parts.len()
        ));
    }
    let mut out = [0.0; 3];
    for (i, (p, name)) in parts.iter().zip(["x", "y", "theta"]).enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|e| format!("{s:?}: {name} {p:?} is not a number ({e})"))?;
        if !v.is_finite() {
            return Err(format!("{s:?}: {name} must be finite"));
        }
        out[i] = v;
    }
    Ok(out)
}

fn state_name(code: u32) -> &'static str {
    match LocalizationState::from_code(code) {
        Some(LocalizationState::Session) => "session",
        Some(LocalizationState::Localizing) => "localizing",
        Some(LocalizationState::Localized) => "localized",
        Some(LocalizationState::Ambiguous) => "ambiguous",
        None => "unknown",
    }
}

fn request(
    target: &Target,
    args: &MapArgs,
    build: impl FnOnce(u64) -> Option<MapRequest>,
) -> anyhow::Result<ExitCode> {
    let ipc = Ipc::open_with(
        &target.root,
        &IpcOptions::new("layoutctl").iceoryx2_config(target.iceoryx2_config.as_deref()),
    )
    .map_err(|e| diagnose::open_error(target, e))?;
    let client = ipc.map_client()?;
    let timeout = Duration::from_secs_f64(args.timeout_s.clamp(0.01, 3600.0));
    let Some(req) = build(client.next_request_id()) else {
        anyhow::bail!(
            "the output directory is longer than {} bytes",
            layoutd_ipc::MAP_PATH_LEN
        );
    };
    let r: MapResponse = match client.request(req, timeout) {
        Ok(r) => r,
        Err(e @ IpcError::ControlTimeout { .. }) => {
            let service = layoutd_ipc::map_service_name(&target.root);
            anyhow::bail!("{e}: {}", diagnose::explain(target, &service))
        }
        Err(e) => return Err(e.into()),
    };
    let ok = r.result == CONTROL_OK;
    if args.json {
        println!(
            "{}",
            json!({
                "result": r.result,
                "ok": ok,
                "message": r.message(),
                "map_id": format!("{:016x}", r.map_id),
                "localization": state_name(r.localization),
                "saved_map_id": (r.saved_map_id != 0).then(|| format!("{:016x}", r.saved_map_id)),
                "map_keyframes": r.map_keyframes,
                "map_walls": r.map_walls,
            })
        );
    } else if ok {
        println!("{}", r.message());
    } else {
        eprintln!("layoutctl: {}", r.message());
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Runs `layoutctl map ...`.
pub fn run(target: &Target, cmd: &MapCmd) -> anyhow::Result<ExitCode> {
    let none = MapExportFormat::Nav2;
    match cmd {
        MapCmd::Save(a) => request(target, a, |id| {
            MapRequest::new(MapCommand::Save, id, [0.0; 3], none, "")
        }),
        MapCmd::Clear(a) => request(target, a, |id| {
            MapRequest::new(MapCommand::Clear, id, [0.0; 3], none, "")
        }),
        MapCmd::Info(a) => request(target, a, |id| {
            MapRequest::new(MapCommand::Info, id, [0.0; 3], none, "")
        }),
        MapCmd::Export(e) => {
            let out = std::path::absolute(&e.out)
                .map_err(|err| anyhow::anyhow!("--out {}: {err}", e.out.display()))?;
            let Some(path) = out.to_str() else {
                anyhow::bail!("--out {}: not UTF-8", out.display());
            };
            let format = match e.format {
                Format::Nav2 => MapExportFormat::Nav2,
                Format::Floorplan => MapExportFormat::Floorplan,
                Format::Svg => MapExportFormat::Svg,
            };
            request(target, &e.common, |id| {
                MapRequest::new(MapCommand::Export, id, [0.0; 3], format, path)
            })
        }
    }
}

/// Runs `layoutctl localize --pose x,y,theta`.
pub fn localize(target: &Target, a: &LocalizeArgs) -> anyhow::Result<ExitCode> {
    request(target, &a.common, |id| {
        MapRequest::new(MapCommand::Localize, id, a.pose, MapExportFormat::Nav2, "")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse_with_clear_errors() {
        assert_eq!(parse_pose("1.5,-2,0.3"), Ok([1.5, -2.0, 0.3]));
        assert_eq!(parse_pose(" -1 , 2 , -3.1 "), Ok([-1.0, 2.0, -3.1]));
        let e = parse_pose("1,2").expect_err("two");
        assert!(
            e.contains("expected x,y,theta") && e.contains("2 part"),
            "{e}"
        );
        let e = parse_pose("1,x,3").expect_err("x");
        assert!(e.contains("y \"x\" is not a number"), "{e}");
        assert!(parse_pose("1,2,inf").is_err());
    }
}
