//! The distributed runtime: each role as its own OS process over iceoryx2, and the launcher
//! that starts, supervises and collects a fleet. The role logic is the same code the
//! in-process engine calls (`crate::roles`); this module only moves its messages.
//!
//! Channels of one run (all names carry the run id, see [`crate::engine::ipc::RunScope`]):
//!
//! | channel      | from → to                   | message            | when                    |
//! |--------------|-----------------------------|--------------------|-------------------------|
//! | `state/{i}`  | plant → vehicle i           | `StateMsg`         | every tick              |
//! | `cmd`        | every vehicle → plant       | `CommandMsg`       | every tick              |
//! | `vp/{i}`     | coordinator → vehicle i     | `VirtualPointMsg`  | when vehicle i's law changes |
//! | `clock`      | plant → coordinator         | `ClockMsg`         | every tick              |
//! | `clock_ack`  | coordinator → plant         | `ClockAckMsg`      | every tick              |
//! | `peer/{i}`   | vehicle i → its listeners   | `PeerStateMsg`     | baseline strategies only, every tick |
//! | `ready`      | coordinator, vehicles → plant | `ReadyMsg`       | until the run starts    |
//! | `fleet`      | plant → coordinator         | `FleetEventMsg`    | a vehicle lost or back  |
//! | `rejoin`     | restarted process → plant   | `RejoinMsg`        | until the plant takes it back |
//! | `control`    | plant, `uavbs fault` → launcher | `ControlMsg`   | a kill or restart request |
//! | `control_done` | launcher → plant, `uavbs fault` | `ControlMsg` | each action done, each unexpected exit |
//!
//! Who may speak: `state/{i}`, `clock` and `fleet` admit one publisher (the plant), `vp/{i}`
//! and `clock_ack` one (the coordinator); iceoryx2 refuses a second one. A restarted process
//! gets the slot back because iceoryx2 removes a dead node's ports when the next node of the
//! run is created (or when a peer scans for dead nodes).
pub mod cli;
pub mod coordinator;
pub mod faults;
pub mod launcher;
pub mod plant;
pub mod reference;
pub mod report;
pub mod vehicle;

use crate::core::config::{self, Config};
use crate::engine::ipc::{Capacity, IpcError, WaitMode};
use crate::engine::run::RunError;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Lockstep or paced by the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeMode {
    /// Tick k + 1 starts only once every live vehicle has answered tick k.
    Lockstep,
    /// Ticks paced at `speed` × real time; late commands are deadline misses and the last
    /// command is held.
    Realtime { speed: f64 },
}

impl TimeMode {
    pub fn name(&self) -> &'static str {
        match self {
            TimeMode::Lockstep => "lockstep",
            TimeMode::Realtime { .. } => "realtime",
        }
    }
}

/// What every role process is told on its command line.
#[derive(Debug, Clone)]
pub struct RoleArgs {
    pub run_id: String,
    pub run_dir: PathBuf,
    pub wait: WaitMode,
    /// This process replaces a dead one of the same role: a vehicle announces itself on
    /// `rejoin` to be taken back, the coordinator resumes from its snapshot.
    pub restarted: bool,
}

/// How long a process waits for its peers before it gives up with a message (generous: a
/// loaded 2-core machine may take seconds to start hundreds of processes).
pub const PEER_TIMEOUT: Duration = Duration::from_secs(60);
/// How often an idle process re-announces itself or looks for dead peers.
pub const POLL_INTERVAL: Duration = Duration::from_millis(100);

#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error("{0}")]
    Ipc(#[from] IpcError),
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Config(#[from] config::ConfigError),
    #[error("{0}")]
    Peer(String),
}

impl ProcessError {
    /// 2 for bad input (config, arguments), 1 for everything that went wrong at run time.
    pub fn exit_code(&self) -> u8 {
        match self {
            ProcessError::Config(_) => 2,
            _ => 1,
        }
    }
}

/// Reads the run's effective configuration, which the launcher (or the user, by hand) wrote.
pub fn read_run_config(run_dir: &Path) -> Result<Config, ProcessError> {
    let path = run_dir.join(crate::output::run_dir::CONFIG_TOML);
    let text = std::fs::read_to_string(&path).map_err(|source| {
        ProcessError::Config(config::ConfigError::Syntax {
            source_name: path.display().to_string(),
            message: format!("cannot read it ({source}); start `uavbs run --engine ipc` or write the config there first"),
        })
    })?;
    Ok(config::parse(&path.display().to_string(), &text)?.config)
}

/// Channel sizes, from the fleet size. Every process computes the same values.
pub struct Channels {
    pub vehicles: usize,
}

impl Channels {
    /// Room for a restarted process that overlaps its predecessor's cleanup.
    const SLACK: usize = 2;

    pub fn one_to_one(&self) -> Capacity {
        Capacity {
            publishers: Self::SLACK,
            subscribers: Self::SLACK,
            nodes: 2 * Self::SLACK,
            buffer: 16,
            history: 0,
        }
    }

    pub fn many_to_one(&self) -> Capacity {
        let n = self.vehicles + 1 + Self::SLACK;
        Capacity {
            publishers: n,
            subscribers: Self::SLACK,
            nodes: n + Self::SLACK,
            buffer: 2 * n + 8,
            history: 0,
        }
    }

    /// A vehicle's state to its peers: the coordinator and any vehicle may listen.
    pub fn fan_out(&self) -> Capacity {
        let n = self.vehicles + 1 + Self::SLACK;
        Capacity {
            publishers: Self::SLACK,
            subscribers: n,
            nodes: n + Self::SLACK,
            buffer: 16,
            history: 0,
        }
    }

    /// A channel only one process may publish on: iceoryx2 refuses a second publisher.
    pub fn sole_publisher(&self) -> Capacity {
        Capacity {
            publishers: 1,
            subscribers: Self::SLACK,
            nodes: 2 * Self::SLACK,
            buffer: 16,
            history: 0,
        }
    }

    /// Fleet changes, plant → coordinator: room for every vehicle to be lost and come back
    /// while the coordinator is down.
    pub fn fleet_events(&self) -> Capacity {
        Capacity {
            publishers: 1,
            subscribers: Self::SLACK,
            nodes: 2 * Self::SLACK,
            buffer: 4 * self.vehicles + 8,
            history: 0,
        }
    }

    /// Requests to the launcher and its reports (a few `uavbs fault` clients at once).
    pub fn control() -> Capacity {
        Capacity {
            publishers: 8,
            subscribers: 8,
            nodes: 16,
            buffer: 64,
            history: 0,
        }
    }

    pub fn peer(i: u32) -> String {
        format!("peer/{i}")
    }

    pub fn state(i: u32) -> String {
        format!("state/{i}")
    }

    pub fn vp(i: u32) -> String {
        format!("vp/{i}")
    }
}

pub const CMD: &str = "cmd";
pub const CLOCK: &str = "clock";
pub const CLOCK_ACK: &str = "clock_ack";
pub const READY: &str = "ready";
pub const FLEET: &str = "fleet";
pub const REJOIN: &str = "rejoin";
pub const CONTROL: &str = "control";
pub const CONTROL_DONE: &str = "control_done";

/// Notices that a peer process is gone without any traffic of its own: first from the
/// dead-notifier events iceoryx2 emits once someone cleans up the dead node (the launcher does
/// as soon as it reaps a child), otherwise by a node scan, at most every
/// [`Liveness::SCAN_EVERY`] and only after [`Liveness::QUIET`] of silence, so that a busy or
/// large fleet never lists nodes on its hot path.
#[derive(Debug)]
pub struct Liveness {
    node: String,
    last_heard: std::time::Instant,
    last_scan: Option<std::time::Instant>,
    seen: bool,
}

impl Liveness {
    pub const QUIET: Duration = Duration::from_millis(1500);
    pub const SCAN_EVERY: Duration = Duration::from_secs(2);

    /// Watches the node of `role` in the endpoint's run.
    pub fn new(endpoint: &crate::engine::ipc::Endpoint, role: &str) -> Liveness {
        Liveness {
            node: format!("{}{role}", endpoint.scope().node_prefix()),
            last_heard: std::time::Instant::now(),
            last_scan: None,
            seen: false,
        }
    }

    /// The peer just spoke.
    pub fn heard(&mut self) {
        self.last_heard = std::time::Instant::now();
        self.seen = true;
    }

    /// Whether the peer is known to be dead; `peer_deaths` comes from a channel that only the
    /// peer publishes on. Cheap unless a scan is due.
    pub fn is_dead(
        &mut self,
        endpoint: &crate::engine::ipc::Endpoint,
        peer_deaths: u64,
    ) -> Result<bool, ProcessError> {
        if peer_deaths > 0 {
            return Ok(true);
        }
        let quiet = self.last_heard.elapsed() >= Self::QUIET;
        let due = self
            .last_scan
            .is_none_or(|t| t.elapsed() >= Self::SCAN_EVERY);
        if !(quiet && due) {
            return Ok(false);
        }
        self.last_scan = Some(std::time::Instant::now());
        let alive = endpoint.scan_peers()?.alive.contains(&self.node);
        // Before it was ever seen, absence means "not started yet" (processes started by hand).
        let dead = self.seen && !alive;
        self.seen |= alive;
        Ok(dead)
    }
}
