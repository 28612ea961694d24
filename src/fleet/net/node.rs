//! One host's share of a fleet across hosts (`uavbs node --host NAME CONFIG`): its Zenoh
//! session on the endpoints its `[[deployment.hosts]]` entry lists, then its roles in lockstep
//! — the coordinator serving every plant shard (the ground host), its own plant shard and the
//! controllers of its vehicles (an air host), or both — and its output in `--out`.
use super::rows::{RowsWriter, ROWS_BIN};
use super::{io_error, NodeError, NodeReport, NODE_JSON};
use crate::core::config::{to_toml, Config};
use crate::core::deployment::{Deployment, Host};
use crate::core::mission::MissionPlan;
use crate::engine::accounting::messages::Ledger;
use crate::engine::ipc::RunScope;
use crate::engine::net::{
    AirLink, GroundLink, NetEndpoints, NetSession, PeerChange, PeerRoutes, PeerWatch, Shard,
};
use crate::output::telemetry::TelemetryWriter;
use crate::roles::lockstep::{run_lockstep, TickSink};
use crate::roles::setup::{coordinator_for, FleetShard};
use crate::roles::telemetry::TelemetryRow;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long a host waits for another by default: generous, since the hosts of a fleet start
/// one by one (by hand, on real machines).
pub const DEFAULT_PATIENCE: Duration = Duration::from_secs(60);

/// What `uavbs node` was asked to run.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The `[[deployment.hosts]]` name of this host.
    pub host: String,
    /// Where this host's output goes.
    pub out: PathBuf,
    /// The run id every host of the fleet shares; None: [`default_run_id`] of the config.
    pub run_id: Option<String>,
    /// How long any wait for another host may last.
    pub patience: Duration,
    /// Lockstep, or realtime at a speed.
    pub mode: NodeMode,
    /// The Zenoh link lease: a host silent that long is lost to the others (None: 10 s).
    pub lease: Option<Duration>,
}

/// How a host's ticks advance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeMode {
    /// Every shard syncs with the ground host at the coordinator's ticks (deterministic).
    Lockstep,
    /// Every host paces its ticks to its wall clock; nobody waits ([`super::realtime`]).
    Realtime(super::realtime::RealtimeOptions),
}

/// The run id hosts started from the same configuration agree on without being told: `net-`
/// and a hash (FNV-1a, 64 bits) of the effective configuration.
pub fn default_run_id(config: &Config) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in to_toml(config).bytes() {
        hash ^= u64::from(byte);
        hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
    format!("net-{hash:016x}")
}

/// What the hosts of a deployment can fly in `mode`, checked before any host opens its
/// session: every strategy flies (peer states cross hosts in lockstep), host faults in
/// realtime (the launcher applies them; a host ignores them), but process and update faults
/// and a radio model are refused, each by its key.
pub fn check_supported(config: &Config, mode: NodeMode) -> Result<(), NodeError> {
    if !config.faults.events.is_empty() {
        return Err(NodeError::Unsupported {
            key: "faults.events",
            value: format!("{} process or update faults", config.faults.events.len()),
            fix: "they are not injected across hosts: remove [[faults.events]] (whole hosts fail with [[faults.hosts]] in realtime), or fly it with --engine inproc or ipc",
        });
    }
    if !config.faults.hosts.is_empty() && mode == NodeMode::Lockstep {
        return Err(NodeError::Unsupported {
            key: "faults.hosts",
            value: format!("{} host faults", config.faults.hosts.len()),
            fix: "a host killed or cut off cannot answer a lockstep sync: add --mode realtime, or remove [[faults.hosts]]",
        });
    }
    if let NodeMode::Realtime(_) = mode {
        super::realtime::check_realtime_supported(config)?;
    }
    if !config.links.is_ideal() {
        return Err(NodeError::Unsupported {
            key: "links",
            value: "a radio model".into(),
            fix: "the radio model is not applied across hosts yet: leave [links] ideal, or fly it with --engine inproc or ipc",
        });
    }
    Ok(())
}

/// The deployment of `config` and this host's entry in it.
pub fn find_host<'a>(
    config: &'a Config,
    name: &str,
) -> Result<(&'a Deployment, usize, &'a Host), NodeError> {
    let deployment = config.deployment.as_ref().ok_or(NodeError::NoDeployment)?;
    let (index, host) = deployment
        .hosts
        .iter()
        .enumerate()
        .find(|(_, h)| h.name == name)
        .ok_or_else(|| NodeError::UnknownHost {
            name: name.to_owned(),
            configured: deployment
                .host_names()
                .iter()
                .map(|n| n.to_string())
                .collect(),
        })?;
    Ok((deployment, index, host))
}

/// Runs this host's share of the fleet until the end of the mission and writes its output
/// into `options.out` (created if missing).
pub fn run_node(config: &Config, options: &NodeOptions) -> Result<NodeReport, NodeError> {
    let (deployment, index, host) = find_host(config, &options.host)?;
    if !host.coordinator && host.vehicles.is_empty() {
        return Err(NodeError::NothingToRun {
            index,
            name: host.name.clone(),
        });
    }
    check_supported(config, options.mode)?;
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(io_error(out))?;
    let run_id = options
        .run_id
        .clone()
        .unwrap_or_else(|| default_run_id(config));
    let scope = RunScope::new(&run_id).map_err(crate::engine::net::NetError::from)?;
    let endpoints = NetEndpoints::of_host(deployment, host);
    let session = NetSession::open_with_lease(&scope, &host.name, &endpoints, options.lease)?;
    let mut report = NodeReport {
        host: host.name.clone(),
        pid: std::process::id(),
        run_id,
        coordinator: host.coordinator,
        vehicles: host.vehicles.clone(),
        ..NodeReport::default()
    };
    if let NodeMode::Realtime(realtime) = options.mode {
        super::realtime::run_realtime(
            config,
            &session,
            (deployment, host),
            out,
            realtime,
            options.patience,
            &mut report,
        )?;
        write_report(out, &report)?;
        drop(session);
        return Ok(report);
    }
    let plan = MissionPlan::from_config(config)?;
    let patience = options.patience;
    let ground = match host.coordinator {
        true => Some(GroundLink::new(
            &session,
            &Shard::of_deployment(deployment),
            config.strategy.coordinator_listens(),
        )?),
        false => None,
    };
    let air = match host.vehicles.is_empty() {
        true => None,
        false => Some(AirShard::new(
            config, &session, deployment, host, out, patience,
        )?),
    };
    // A host that runs the coordinator and flies vehicles serves its own shard as well, on a
    // thread of its own.
    let (ground, air) = std::thread::scope(|threads| {
        let ground = ground.map(|mut link| {
            let mut coordinator = coordinator_for(config, &plan);
            threads.spawn(move || {
                let started = Instant::now();
                let syncs = link.serve(&mut coordinator, patience)?;
                let since = link.connected_at.unwrap_or(started);
                Ok::<_, NodeError>(GroundOutcome {
                    wall_time_s: since.elapsed().as_secs_f64(),
                    link,
                    assignments: coordinator.assignments().to_vec(),
                    syncs,
                })
            })
        });
        let air = air.map(|shard| shard.fly(plan.ticks));
        let ground = ground.map(|thread| {
            thread
                .join()
                .unwrap_or_else(|_| Err(NodeError::Lockstep("the coordinator panicked".into())))
        });
        (ground.transpose(), air.transpose())
    });
    let mut sent = Ledger::default();
    if let Some(ground) = ground? {
        sent.merge(&ground.link.ledger);
        report.assignments = ground.assignments;
        report.syncs = ground.syncs;
        report.rejected_clocks = ground.link.rejected().total();
        report.loop_wall_time_s = ground.wall_time_s;
    }
    if let Some(air) = air? {
        sent.merge(&air.ledger);
        report.energy_j = air.energy_j;
        report.distance_m = air.distance_m;
        report.ticks = air.ticks;
        report.syncs = air.syncs;
        report.rejected_commands = air.rejected_commands;
        report.rejected_updates = air.rejected_updates;
        report.loop_wall_time_s = report.loop_wall_time_s.max(air.wall_time_s);
        if !host.coordinator {
            // Until the ground host has everything: it leaves once every shard's end-of-run
            // clock is in, and a session closed earlier might cut the last one off.
            if let Some(ground) = deployment.ground() {
                wait_until_lost(air.watch, &ground.name, patience);
            }
        }
    }
    report.sent = sent;
    report.latency = session.latency();
    write_report(out, &report)?;
    drop(session);
    Ok(report)
}

fn write_report(out: &Path, report: &NodeReport) -> Result<(), NodeError> {
    let path = out.join(NODE_JSON);
    let json = serde_json::to_string_pretty(report).expect("a node report serialises");
    crate::output::atomic::write_atomically(&path, json.as_bytes()).map_err(io_error(&path))
}

struct GroundOutcome {
    link: GroundLink,
    assignments: Vec<crate::roles::coordinator::AssignmentEvent>,
    syncs: u64,
    wall_time_s: f64,
}

/// An air host's roles before the flight.
struct AirShard {
    shard: FleetShard,
    link: AirLink,
    sink: ShardSink,
    watch: PeerWatch,
}

/// What an air host's flight leaves.
struct AirOutcome {
    ledger: Ledger,
    energy_j: Vec<f64>,
    distance_m: Vec<f64>,
    ticks: u64,
    syncs: u64,
    rejected_commands: u64,
    rejected_updates: u64,
    wall_time_s: f64,
    watch: PeerWatch,
}

impl AirShard {
    fn new(
        config: &Config,
        session: &NetSession,
        deployment: &Deployment,
        host: &Host,
        out: &Path,
        patience: Duration,
    ) -> Result<Self, NodeError> {
        let mut shard = FleetShard::build(config, &host.vehicles)?;
        let vehicles = std::mem::take(&mut shard.vehicles);
        let routes =
            PeerRoutes::of_deployment(&config.strategy, shard.plan.vehicles as u32, deployment);
        let link = AirLink::new(session, &host.name, vehicles, routes, patience)?;
        Ok(Self {
            sink: ShardSink::create(out, host.vehicles.clone(), config)?,
            shard,
            link,
            watch: session.watch_peers()?,
        })
    }

    fn fly(mut self, ticks: u64) -> Result<AirOutcome, NodeError> {
        let started = Instant::now();
        let plant = &mut self.shard.plant;
        run_lockstep(plant, &mut self.link, &mut self.sink, ticks, |_| true)
            .map_err(|e| NodeError::Lockstep(e.to_string()))?;
        self.link.finish(plant.tick(), plant.t_s())?;
        let since = self.link.connected_at.unwrap_or(started);
        let wall_time_s = since.elapsed().as_secs_f64();
        self.sink.finish()?;
        Ok(AirOutcome {
            ledger: self.link.ledger.clone(),
            energy_j: plant.energy_j.clone(),
            distance_m: plant.distance_m.clone(),
            ticks: plant.tick(),
            syncs: self.link.syncs,
            rejected_commands: plant.rejected_commands,
            rejected_updates: self.link.rejected().total()
                + self
                    .link
                    .vehicles
                    .iter()
                    .map(|v| v.rejected_updates)
                    .sum::<u64>(),
            wall_time_s,
            watch: self.watch,
        })
    }
}

/// Waits (up to `patience`) until `role`'s liveliness token goes; a host that does not leave
/// in time is only reported.
fn wait_until_lost(mut watch: PeerWatch, role: &str, patience: Duration) {
    let deadline = Instant::now() + patience;
    while Instant::now() < deadline {
        let left = deadline.saturating_duration_since(Instant::now());
        if let Some(event) = watch.next(left) {
            if event.role == role && event.change == PeerChange::Lost {
                return;
            }
        }
    }
    tracing::warn!(
        role,
        "the ground host did not leave after the end of the run"
    );
}

/// An air host's telemetry: rows.bin for the merge and telemetry.csv to read, each row with
/// its vehicle's global id.
pub(super) struct ShardSink {
    rows: RowsWriter,
    csv: TelemetryWriter<BufWriter<std::fs::File>>,
    csv_path: PathBuf,
    ids: Vec<u32>,
    every: crate::core::config::OutputConfig,
    ticks: u64,
    /// Write every tick out as it ends, so that a host killed in flight leaves its rows up
    /// to its last tick (realtime, where a tick's write is nothing beside its period).
    flush_each_tick: bool,
}

impl ShardSink {
    pub(super) fn create(out: &Path, ids: Vec<u32>, config: &Config) -> Result<Self, NodeError> {
        let rows_path = out.join(ROWS_BIN);
        let csv_path = out.join(crate::output::run_dir::TELEMETRY_CSV);
        let file = std::fs::File::create(&csv_path).map_err(io_error(&csv_path))?;
        Ok(Self {
            rows: RowsWriter::create(&rows_path, ids.clone()).map_err(io_error(&rows_path))?,
            csv: TelemetryWriter::new(BufWriter::new(file)).map_err(io_error(&csv_path))?,
            csv_path,
            ids,
            every: config.output,
            ticks: 0,
            flush_each_tick: false,
        })
    }

    /// Every tick written out as it ends.
    pub(super) fn flushing_each_tick(self) -> Self {
        Self {
            flush_each_tick: true,
            ..self
        }
    }

    pub(super) fn finish(self) -> Result<(), NodeError> {
        let path = self.csv_path;
        let mut csv = self.csv;
        csv.flush().map_err(io_error(&path))?;
        self.rows.finish().map_err(|source| NodeError::Io {
            path: path.with_file_name(ROWS_BIN),
            source,
        })
    }
}

impl TickSink for ShardSink {
    type Error = NodeError;

    fn on_tick(&mut self, rows: &[TelemetryRow]) -> Result<(), NodeError> {
        self.rows.on_tick(rows).map_err(|source| NodeError::Io {
            path: self.csv_path.with_file_name(ROWS_BIN),
            source,
        })?;
        if self.every.writes_tick(self.ticks) {
            for (row, &id) in rows.iter().zip(&self.ids) {
                let row = TelemetryRow {
                    vehicle: id,
                    ..*row
                };
                self.csv.write(&row).map_err(io_error(&self.csv_path))?;
            }
        }
        if self.flush_each_tick {
            self.rows.flush().map_err(|source| NodeError::Io {
                path: self.csv_path.with_file_name(ROWS_BIN),
                source,
            })?;
            self.csv.flush().map_err(io_error(&self.csv_path))?;
        }
        self.ticks += 1;
        Ok(())
    }
}
