//! `uavbs node --host NAME CONFIG`: one host's share of a fleet across hosts, as a user runs it
//! on each machine of a `[deployment]`.
use super::CliError;
use crate::fleet::net::node::{run_node, NodeMode, NodeOptions};
use crate::fleet::net::NodeError;
use crate::fleet::scenario::load_config;
use crate::output::run_dir::{claim_output_dir, ExistingOutput};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub struct NodeCommand<'a> {
    pub config: &'a Path,
    pub host: &'a str,
    pub out: Option<PathBuf>,
    pub run_id: Option<String>,
    pub patience_s: f64,
    pub overrides: &'a [String],
    pub existing: ExistingOutput,
    pub mode: NodeMode,
    pub lease_s: Option<f64>,
}

pub fn node(command: &NodeCommand) -> Result<(), CliError> {
    let config = load_config(Some(command.config), command.overrides)?.config;
    let out = command
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("node-{}", command.host)));
    // A restarted ground host resumes from the checkpoint its predecessor left in --out.
    let restarted = matches!(command.mode, NodeMode::Realtime(r) if r.restarted);
    if !restarted {
        claim_output_dir(&out, command.existing)?;
    }
    let report = run_node(
        &config,
        &NodeOptions {
            host: command.host.to_owned(),
            out: out.clone(),
            run_id: command.run_id.clone(),
            patience: Duration::from_secs_f64(command.patience_s),
            mode: command.mode,
            lease: command.lease_s.map(Duration::from_secs_f64),
        },
    )?;
    let what = match (report.coordinator, report.vehicles.len()) {
        (true, 0) => "the coordinator".to_owned(),
        (true, n) => format!("the coordinator and {n} vehicles"),
        (false, n) => format!("{n} vehicles"),
    };
    println!(
        "host {}: {what}, {} ticks, {} syncs in {:.3} s (run {}); output: {}",
        report.host,
        report.ticks,
        report.syncs,
        report.loop_wall_time_s,
        report.run_id,
        out.display()
    );
    Ok(())
}

impl NodeError {
    /// 2 when the configuration or the arguments must change, 1 when the run failed.
    pub fn exit_code(&self) -> u8 {
        match self {
            NodeError::NoDeployment
            | NodeError::UnknownHost { .. }
            | NodeError::NothingToRun { .. }
            | NodeError::Unsupported { .. } => 2,
            NodeError::Plan(_)
            | NodeError::Net(_)
            | NodeError::Lockstep(_)
            | NodeError::Checkpoint { .. }
            | NodeError::Io { .. } => 1,
        }
    }
}
