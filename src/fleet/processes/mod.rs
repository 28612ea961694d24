//! The distributed runtime: each role as its own OS process over iceoryx2, and the launcher
//! that starts, supervises and collects a fleet. The role logic is the same code the
//! in-process engine calls (`crate::roles`); this module only moves its messages.
//!
//! Channels of one run (all names carry the run id, see [`crate::engine::ipc::RunScope`]):
//!
//! | channel      | from → to                   | message            | when                    |
//! |--------------|-----------------------------|--------------------|-------------------------|
//! | `state/{i}`  | plant → vehicle i           | `StateMsg`         | every tick              |
//! | `cmd/{i}`    | vehicle i → plant           | `CommandMsg`       | every tick (wake-up: `cmd_wake`) |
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
//! and `clock_ack` one (the coordinator), `cmd/{i}` one (vehicle i, and the plant checks that
//! its samples come from the process the launcher started); iceoryx2 refuses a second one. A restarted process
//! gets the slot back because iceoryx2 removes a dead node's ports when the next node of the
//! run is created (or when a peer scans for dead nodes).
pub mod coordinator;
pub mod files;
pub mod launcher;
pub mod plant;
pub mod report;
pub mod vehicle;

use crate::core::config::{self, Config};
use crate::engine::ipc::{Capacity, IpcError, WaitMode};
use crate::fleet::run::RunError;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What a role process does after one wake-up (its `step`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// The run is over (its end, or termination requested).
    Done,
}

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

/// The processes the launcher started for the plant's peers; their pids are what the plant
/// trusts (a node name or a field in a message anyone of the user can forge).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StartedProcesses {
    pub coordinator: u32,
    /// Vehicle i's process.
    pub vehicles: Vec<u32>,
}

impl StartedProcesses {
    /// From `--fleet-pids`: the coordinator's pid, then vehicle 0's, 1's, … None if empty.
    pub fn from_pids(pids: &[u32]) -> Option<StartedProcesses> {
        let (&coordinator, vehicles) = pids.split_first()?;
        Some(StartedProcesses {
            coordinator,
            vehicles: vehicles.to_vec(),
        })
    }
}

/// How long a process waits for its peers before it gives up with a message (generous: a
/// loaded 2-core machine may take seconds to start hundreds of processes).
pub const PEER_TIMEOUT: Duration = Duration::from_secs(60);
/// How often an idle process re-announces itself or looks for dead peers.
pub const POLL_INTERVAL: Duration = Duration::from_millis(100);

/// What [`Liveness::wait_on`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// The channel has data.
    Data,
    /// Nothing yet; the peer is not known to be dead.
    Nothing,
    /// SIGINT or SIGTERM arrived.
    Terminated,
}
/// Longest single wait of the plant for a tick's answers. A wake-up that iceoryx2 loses (see
/// `Endpoint::wait_any`) then costs at most this, not a whole [`POLL_INTERVAL`]; the checks
/// for dead peers still wait for a whole [`POLL_INTERVAL`] of silence.
pub const ANSWER_SLICE: Duration = Duration::from_millis(2);
/// How long the plant yields the CPU, checking for commands, before it sleeps: the vehicles of
/// a lockstep tick answer within tens of microseconds, and a sleep costs the plant a wake-up
/// (on these VMs an inter-processor interrupt, half of the plant's time at N = 6). Measured with
/// `uavbs bench fleet --vehicles 6`, 4 interleaved runs each on a loaded machine: 0 µs → 8,220
/// ticks/s (median), 20 µs → 10,460, 40 µs → 10,370, 80 µs → 10,730.
pub const ANSWER_SPIN: Duration = Duration::from_micros(50);
/// A vehicle whose process lives but that has sent no command for this long (wall time, both
/// modes) is hung: the plant flies its failsafe and takes it back when it answers again. Long
/// against any scheduling hiccup of a loaded machine (a lockstep tick waits ≪ 1 s), short
/// against the [`PEER_TIMEOUT`] after which a lockstep run used to give up.
pub const HUNG_AFTER: Duration = Duration::from_secs(5);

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

    /// The launcher's reports (`control_done`): the launcher alone publishes, so that its word
    /// (a process started, killed or dead, with its pid) cannot be forged; the plant and a few
    /// `uavbs fault` clients listen.
    pub fn control_reports() -> Capacity {
        Capacity {
            publishers: 1,
            ..Self::control()
        }
    }

    /// The shared wake-up of the plant's command lanes: every vehicle notifies it (restarted
    /// ones while their predecessor's port is cleaned up, too), the plant listens.
    pub fn cmd_wake(&self) -> Capacity {
        let n = self.vehicles + 2 * Self::SLACK;
        Capacity {
            publishers: n,
            subscribers: Self::SLACK,
            nodes: n + 1,
            buffer: 1,
            history: 0,
        }
    }

    /// Vehicle i's commands: a channel only it publishes on.
    pub fn cmd(i: u32) -> String {
        format!("cmd/{i}")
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

/// The event every vehicle's command lane (`cmd/{i}`) notifies: one descriptor for the plant to
/// wait on, however many vehicles.
pub const CMD_WAKE: &str = "cmd_wake";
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
///
/// A scan lists every node of the run (≈77 ms with 500 nodes), so the watchers of one fleet must
/// not scan together: with every vehicle scanning every 2 s, a 500-vehicle fleet spent more
/// than both cores on scans while it started and never began to fly. A few "sentinel"
/// watchers scan at [`Self::SCAN_EVERY`], one after another (their quiet periods are
/// staggered by index); the first to find the peer dead removes its node, and iceoryx2 then
/// tells every other watcher through the dead-notifier event, which costs them nothing. The
/// other watchers scan only as a backstop, every [`Self::BACKSTOP_EVERY`].
#[derive(Debug)]
pub struct Liveness {
    node: String,
    last_heard: std::time::Instant,
    last_scan: Option<std::time::Instant>,
    seen: bool,
    quiet: Duration,
    scan_every: Duration,
}

impl Liveness {
    /// Silence after which the first watcher scans.
    pub const QUIET: Duration = Duration::from_millis(1500);
    /// Extra silence per watcher index, so that watchers scan one after another.
    pub const STAGGER: Duration = Duration::from_millis(20);
    /// Interval between the scans of a sentinel.
    pub const SCAN_EVERY: Duration = Duration::from_secs(2);
    /// Watchers with an index below this are sentinels.
    pub const SENTINELS: usize = 4;
    /// Interval between the scans of the other watchers.
    pub const BACKSTOP_EVERY: Duration = Duration::from_secs(30);

    /// Watches the node of `role` in the endpoint's run, as watcher number `index` (0, 1, ...;
    /// each watcher of one peer should have its own).
    pub fn new(endpoint: &crate::engine::ipc::Endpoint, role: &str, index: usize) -> Liveness {
        let node = format!("{}{role}", endpoint.scope().node_prefix());
        Self::watching(node, index, std::time::Instant::now())
    }

    fn watching(node: String, index: usize, now: std::time::Instant) -> Liveness {
        let sentinel = index < Self::SENTINELS;
        let slot = (index % 64) as u32;
        Liveness {
            node,
            last_heard: now,
            // A backstop's first scan, too, waits a whole interval: at start-up every watcher
            // is quiet at once.
            last_scan: (!sentinel).then_some(now),
            seen: false,
            quiet: Self::QUIET + Self::STAGGER * slot,
            scan_every: match sentinel {
                true => Self::SCAN_EVERY,
                false => Self::BACKSTOP_EVERY,
            },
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
        if !self.scan_due(std::time::Instant::now()) {
            return Ok(false);
        }
        self.last_scan = Some(std::time::Instant::now());
        let alive = endpoint.scan_peers()?.alive.contains(&self.node);
        // Before it was ever seen, absence means "not started yet" (processes started by hand).
        let dead = self.seen && !alive;
        self.seen |= alive;
        Ok(dead)
    }

    /// Waits up to [`POLL_INTERVAL`] on `rx`, a channel that only the watched peer publishes
    /// on (so that its dead-notifier events mean the peer's death); fails once the peer is
    /// known to be gone, naming it and `watcher`, which then exits.
    pub fn wait_on<T>(
        &mut self,
        endpoint: &crate::engine::ipc::Endpoint,
        rx: &crate::engine::ipc::Receiver<T>,
        watcher: &str,
    ) -> Result<Heard, ProcessError>
    where
        T: iceoryx2::prelude::ZeroCopySend + Copy + std::fmt::Debug + 'static,
    {
        use crate::engine::ipc::WaitOutcome;
        match endpoint.wait_any(&[rx], POLL_INTERVAL)? {
            WaitOutcome::Terminated => Ok(Heard::Terminated),
            WaitOutcome::Ready(_) => Ok(Heard::Data),
            WaitOutcome::Timeout if self.is_dead(endpoint, rx.stats().peer_deaths)? => {
                let role = self.node.rsplit('/').next().unwrap_or("peer");
                Err(ProcessError::Peer(format!(
                    "the {role} ({}) is gone: it died or was killed; {watcher} exits",
                    self.node
                )))
            }
            WaitOutcome::Timeout => Ok(Heard::Nothing),
        }
    }

    fn scan_due(&self, now: std::time::Instant) -> bool {
        let quiet = now.duration_since(self.last_heard) >= self.quiet;
        quiet
            && self
                .last_scan
                .is_none_or(|t| now.duration_since(t) >= self.scan_every)
    }
}

#[cfg(test)]
mod tests {
    use super::Liveness;
    use std::time::{Duration, Instant};

    /// Scans per second that `watchers` watchers of a silent peer make, over `span`.
    fn scans_per_s(watchers: usize, span: Duration) -> f64 {
        let start = Instant::now();
        let mut all: Vec<Liveness> = (0..watchers)
            .map(|i| Liveness::watching(format!("uavbs/r/w{i}"), i, start))
            .collect();
        let step = Duration::from_millis(10);
        let mut scans = 0;
        let mut t = start;
        while t < start + span {
            t += step;
            for w in &mut all {
                if w.scan_due(t) {
                    w.last_scan = Some(t);
                    scans += 1;
                }
            }
        }
        scans as f64 / span.as_secs_f64()
    }

    #[test]
    fn scans_of_a_silent_peer_do_not_grow_with_the_fleet() {
        // 4 sentinels every 2 s, the rest every 30 s: 500 watchers make ≈ 2 + 496/30 ≈ 18.5
        // scans/s, not the 250/s of "everyone every 2 s" that kept a 500-vehicle fleet from
        // starting.
        let small = scans_per_s(7, Duration::from_secs(120));
        let large = scans_per_s(501, Duration::from_secs(120));
        assert!((small - (4.0 / 2.0 + 3.0 / 30.0)).abs() < 0.2, "{small}");
        assert!((large - (4.0 / 2.0 + 497.0 / 30.0)).abs() < 1.0, "{large}");
    }

    #[test]
    fn no_scan_before_the_quiet_period_and_sentinels_scan_one_after_another() {
        let start = Instant::now();
        let first = Liveness::watching("a".into(), 0, start);
        let second = Liveness::watching("b".into(), 1, start);
        let backstop = Liveness::watching("c".into(), Liveness::SENTINELS, start);
        let at = |ms: u64| start + Duration::from_millis(ms);
        assert!(!first.scan_due(at(1499)));
        assert!(first.scan_due(at(1500)));
        assert!(!second.scan_due(at(1500)));
        assert!(second.scan_due(at(1520)));
        // A backstop waits a whole interval even for its first scan.
        assert!(!backstop.scan_due(at(29_999)));
        assert!(backstop.scan_due(at(30_000)));
    }

    #[test]
    fn hearing_the_peer_postpones_the_scan() {
        let start = Instant::now();
        let mut w = Liveness::watching("a".into(), 0, start);
        w.last_heard = start + Duration::from_secs(1);
        assert!(!w.scan_due(start + Duration::from_millis(2400)));
        assert!(w.scan_due(start + Duration::from_millis(2500)));
    }
}
