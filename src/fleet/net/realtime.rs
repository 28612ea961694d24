//! One host's share of a fleet across hosts in realtime (`uavbs node --mode realtime --speed
//! S`): the ground host's coordinator on its own clock, with a checkpoint of its state in its
//! output directory after every change (a ground host started again with `--restarted` resumes
//! from it and takes the fleet back), or an air host's shard paced to its wall clock. The
//! protocol is [`crate::engine::net::GroundRealtime`] / [`crate::engine::net::AirRealtimeLink`].
use super::node::ShardSink;
use super::{io_error, NodeError, NodeReport};
use crate::core::config::Config;
use crate::core::config::Strategy;
use crate::core::deployment::{Deployment, Host};
use crate::core::mission::MissionPlan;
use crate::engine::net::{
    AirRealtimeLink, GroundRealtime, GroundStart, NetSession, OneWayLatency, Pace, PeerRecord,
    ReceivedByClass, Shard, StartRecord, UpdateLatency,
};
use crate::roles::coordinator::{Coordinator, CoordinatorState};
use crate::roles::lockstep::run_lockstep;
use crate::roles::setup::{configure_coordinator, coordinator_for, FleetShard};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::{Duration, Instant};

/// The ground host's checkpoint of its coordinator, in its output directory.
pub const COORDINATOR_STATE: &str = "coordinator-state.json";

/// What a realtime host adds to its `node.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RealtimeReport {
    /// Simulated seconds per wall-clock second.
    pub speed: f64,
    /// Whether this host was started again (`--restarted`) and took the fleet back.
    pub restarted: bool,
    /// The tick its loop started at (0; a restarted ground host: the fleet's tick then).
    pub first_tick: u64,
    /// Other hosts lost and back as this host saw them (ground host: air hosts, each with the
    /// vehicles it made lost or took back; air host: the ground host).
    pub peers: Vec<PeerRecord>,
    /// Ground host: ticks at which it sent updates, and checkpoints written.
    pub update_ticks: u64,
    pub checkpoints: u64,
    /// Air host: the updates it applied, their latency on the wall clock and in ticks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub update_latency: Option<UpdateLatency>,
    /// Air host: how its ticks were set against the ground host's (the shared wall clock, or
    /// the start announcement's arrival).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartRecord>,
    /// Air host: ticks begun more than one period late, and the latest start of a tick.
    pub deadline_misses: u64,
    pub max_lateness_ms: f64,
    /// What this host's receivers took in from the other hosts, by message class, with the
    /// messages found missing from each sender's sequence (`lost`): the ground host's are
    /// the shards' clocks and position reports, an air host's the updates and the start.
    #[serde(default)]
    pub received: ReceivedByClass,
    /// Ground host under the tight virtual structure: one-way latency of the position
    /// reports it heard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report_latency: Option<OneWayLatency>,
}

/// How a host flies in realtime.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealtimeOptions {
    pub speed: f64,
    /// The ground host resumes from its checkpoint and takes back a fleet in flight.
    pub restarted: bool,
}

/// What realtime across hosts cannot fly, refused by its key before any session opens:
/// vehicle-to-vehicle strategies (their hosts wait on each other's tick ends in lockstep).
pub fn check_realtime_supported(config: &Config) -> Result<(), NodeError> {
    if let Strategy::LeaderFollower { .. } | Strategy::Consensus { .. } = config.strategy {
        return Err(NodeError::Unsupported {
            key: "strategy.kind",
            value: format!("{:?} in realtime", config.strategy.name()),
            fix: "vehicle-to-vehicle strategies fly across hosts in lockstep only: drop --mode realtime, or fly them with --engine inproc or ipc",
        });
    }
    Ok(())
}

/// Flies this host's share in realtime and fills `report` (written by the caller).
pub fn run_realtime(
    config: &Config,
    session: &NetSession,
    (deployment, host): (&Deployment, &Host),
    out: &Path,
    options: RealtimeOptions,
    patience: Duration,
    report: &mut NodeReport,
) -> Result<(), NodeError> {
    check_realtime_supported(config)?;
    if host.coordinator && !host.vehicles.is_empty() {
        return Err(NodeError::Unsupported {
            key: "deployment.hosts.vehicles",
            value: format!("{:?} on the coordinator's host {:?}", host.vehicles, host.name),
            fix: "in realtime the ground host flies no vehicles: move them to an air host, or fly in lockstep",
        });
    }
    let plan = MissionPlan::from_config(config)?;
    let pace = Pace {
        dt_s: plan.dt_s,
        speed: options.speed,
    };
    let mut realtime = RealtimeReport {
        speed: options.speed,
        restarted: options.restarted,
        ..RealtimeReport::default()
    };
    if host.coordinator {
        fly_ground(
            config,
            &plan,
            session,
            deployment,
            out,
            (pace, options.restarted, patience),
            report,
            &mut realtime,
        )?;
    } else {
        let ground = deployment
            .ground()
            .map(|g| g.name.clone())
            .ok_or(NodeError::NoDeployment)?;
        fly_air(
            config,
            &plan,
            session,
            host,
            &ground,
            out,
            (pace, patience),
            report,
            &mut realtime,
        )?;
    }
    report.realtime = Some(realtime);
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn fly_ground(
    config: &Config,
    plan: &MissionPlan,
    session: &NetSession,
    deployment: &Deployment,
    out: &Path,
    (pace, restarted, patience): (Pace, bool, Duration),
    report: &mut NodeReport,
    realtime: &mut RealtimeReport,
) -> Result<(), NodeError> {
    let mut coordinator = coordinator_for(config, plan);
    configure_coordinator(&mut coordinator, config);
    let state_path = out.join(COORDINATOR_STATE);
    let how = match restarted {
        true => {
            resume(&mut coordinator, &state_path)?;
            GroundStart::Restarted
        }
        false => GroundStart::Fresh,
    };
    let mut ground = GroundRealtime::new(
        session,
        &Shard::of_deployment(deployment),
        pace,
        config.strategy.coordinator_listens(),
    )?;
    let mut checkpoints = 0;
    let mut checkpoint_error = None;
    ground.serve(
        &mut coordinator,
        plan.ticks,
        how,
        patience,
        |c| match save(c, &state_path) {
            Ok(()) => checkpoints += 1,
            Err(e) => {
                tracing::error!(error = %e, "cannot save the checkpoint; a restart would lose it");
                checkpoint_error.get_or_insert(e);
            }
        },
    )?;
    if let Some(e) = checkpoint_error {
        return Err(e);
    }
    let since = ground.started_at.unwrap_or_else(Instant::now);
    report.loop_wall_time_s = since.elapsed().as_secs_f64();
    report.sent = ground.ledger.clone();
    report.assignments = coordinator.assignments().to_vec();
    report.syncs = ground.update_ticks;
    realtime.first_tick = ground.first_tick;
    realtime.peers = ground.peers.clone();
    realtime.update_ticks = ground.update_ticks;
    realtime.checkpoints = checkpoints;
    realtime.received = ground.received();
    realtime.report_latency = ground.report_latency();
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn fly_air(
    config: &Config,
    plan: &MissionPlan,
    session: &NetSession,
    host: &Host,
    ground: &str,
    out: &Path,
    (pace, patience): (Pace, Duration),
    report: &mut NodeReport,
    realtime: &mut RealtimeReport,
) -> Result<(), NodeError> {
    let mut shard = FleetShard::build(config, &host.vehicles)?;
    let vehicles = std::mem::take(&mut shard.vehicles);
    let mut link = AirRealtimeLink::new(
        session,
        &host.name,
        ground,
        vehicles,
        pace,
        config.strategy.coordinator_listens(),
    )?;
    let mut sink = ShardSink::create(out, host.vehicles.clone(), config)?.flushing_each_tick();
    let started = link.wait_for_start(patience)?;
    let plant = &mut shard.plant;
    run_lockstep(plant, &mut link, &mut sink, plan.ticks, |_| true)
        .map_err(|e| NodeError::Lockstep(e.to_string()))?;
    link.finish(plan.ticks as f64 * plan.dt_s)?;
    sink.finish()?;
    report.loop_wall_time_s = started.elapsed().as_secs_f64();
    report.sent = link.ledger.clone();
    report.energy_j = plant.energy_j.clone();
    report.distance_m = plant.distance_m.clone();
    report.ticks = plant.tick();
    report.syncs = link.clocks_sent;
    report.rejected_commands = plant.rejected_commands;
    report.rejected_updates = link.rejected().total()
        + link
            .vehicles
            .iter()
            .map(|v| v.rejected_updates)
            .sum::<u64>();
    realtime.peers = link.peers.clone();
    realtime.update_latency = Some(link.latency());
    realtime.start = link.start_record;
    realtime.deadline_misses = link.deadline_misses;
    realtime.max_lateness_ms = link.max_lateness_ms;
    realtime.received = link.received();
    Ok(())
}

/// Saves the coordinator's state (atomically: a kill at any moment leaves the previous or the
/// new checkpoint).
fn save(coordinator: &Coordinator, path: &Path) -> Result<(), NodeError> {
    let json =
        serde_json::to_vec(&coordinator.export_state()).expect("a coordinator state serialises");
    crate::output::atomic::write_atomically(path, &json).map_err(io_error(path))
}

/// Continues from the checkpoint at `path`.
fn resume(coordinator: &mut Coordinator, path: &Path) -> Result<(), NodeError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    let state: CoordinatorState =
        serde_json::from_str(&text).map_err(|e| NodeError::Checkpoint {
            path: path.to_path_buf(),
            why: e.to_string(),
        })?;
    coordinator
        .import_state(&state)
        .map_err(|why| NodeError::Checkpoint {
            path: path.to_path_buf(),
            why,
        })?;
    tracing::info!(next_event = state.next_event, "resumed from the checkpoint");
    Ok(())
}
