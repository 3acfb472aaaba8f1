//! `layoutctl services`: the live services under the root and the nodes
//! attached to them, plus every iceoryx2 node with its pid and liveness.

use std::collections::BTreeMap;
use std::process::ExitCode;

use layoutd_ipc::transport::{list_nodes, list_services, load_iceoryx2_config, NodeInfo};
use serde_json::json;

use super::Target;

/// Arguments of `layoutctl services`.
#[derive(Debug, clap::Args)]
pub struct ServicesArgs {
    /// One JSON document instead of text.
    #[arg(long)]
    pub json: bool,
}

fn node_json(n: &NodeInfo) -> serde_json::Value {
    json!({"name": n.name, "pid": n.pid, "executable": n.executable, "state": n.liveness.as_str(), "id": n.id})
}

/// Runs `layoutctl services`.
pub fn run(target: &Target, args: &ServicesArgs) -> anyhow::Result<ExitCode> {
    let config = load_iceoryx2_config(target.iceoryx2_config.as_deref())?;
    let services = list_services(&config, &target.root)?;
    let nodes = list_nodes(&config)?;
    if args.json {
        let doc = json!({
            "root": target.root,
            "services": services.iter().map(|s| json!({
                "name": s.name, "pattern": s.pattern, "schema": s.schema, "types": s.types,
                "nodes": s.nodes.iter().map(node_json).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "nodes": nodes.iter().map(node_json).collect::<Vec<_>>(),
        });
        println!("{doc}");
        return Ok(ExitCode::SUCCESS);
    }
    // Group the patterns of one name (a topic is a publish-subscribe and an event service).
    let mut by_name: BTreeMap<&str, Vec<&layoutd_ipc::transport::ServiceInfo>> = BTreeMap::new();
    for s in &services {
        by_name.entry(s.name.as_str()).or_default().push(s);
    }
    println!("services under \"{}\": {}", target.root, by_name.len());
    for (name, list) in &by_name {
        for s in list {
            let nodes: Vec<String> = s
                .nodes
                .iter()
                .map(|n| {
                    format!(
                        "{}[{}] {}",
                        if n.name.is_empty() { "?" } else { &n.name },
                        n.pid,
                        n.liveness.as_str()
                    )
                })
                .collect();
            println!(
                "  {name:<28} {:<17} schema {:<4} {}  nodes: {}",
                s.pattern,
                s.schema.as_deref().unwrap_or("-"),
                s.types.as_deref().unwrap_or(""),
                if nodes.is_empty() {
                    "-".to_string()
                } else {
                    nodes.join(", ")
                }
            );
        }
    }
    println!("iceoryx2 nodes: {}", nodes.len());
    for n in &nodes {
        println!(
            "  {:<20} pid {:<8} {:<12} {}",
            if n.name.is_empty() { "?" } else { &n.name },
            n.pid,
            n.liveness.as_str(),
            n.executable
        );
    }
    Ok(ExitCode::SUCCESS)
}
