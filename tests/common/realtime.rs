//! The realtime fleet across hosts as real processes (`uavbs node --mode realtime`): a ground
//! host and two air hosts of three vehicles each, as plain children on 127.0.0.1 or inside a
//! `Testbed`'s namespaces, each in its own process group; a guard kills what is left. Shared
//! by `tests/net_realtime.rs` (faults) and `tests/net_realtime_links.rs` (link conditions).
use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use super::binaries::{stderr, UAVBS};
use super::process::Guard;
use uavbs::core::config::Config;
use uavbs::fleet::net::faults::HostControl;
use uavbs::fleet::net::realtime::{RealtimeReport, COORDINATOR_STATE};
use uavbs::fleet::net::rows::{RowsReader, ROWS_BIN};
use uavbs::fleet::net::NodeReport;
use uavbs::fleet::testbed::{Partition, Testbed};
use uavbs::roles::telemetry::TelemetryRow;

/// Generous: three processes on a loaded 2-core machine.
pub const PATIENCE: Duration = Duration::from_secs(300);
/// The link lease the hosts are started with: a silent host is lost after it.
pub const LEASE_S: f64 = 2.0;
/// The hosts, their vehicles.
pub const AIR: [(&str, [u32; 3]); 2] = [("air-1", [0, 1, 2]), ("air-2", [3, 4, 5])];
/// A shorter mission than the paper's (assignment at 60 s, transfer at 200 s, 60 s in area B),
/// so that a fleet at 20× real time lands in well under a minute.
pub const SHORTER: [&str; 2] = ["mission.transfer_at_s=200", "mission.serve_b_duration_s=60"];

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The scenario with the shorter mission and a deployment of the ground host at `ground`
/// (ADDR:PORT) and the two air hosts over TCP, written to `dir/fleet.toml`.
pub fn write_fleet(dir: &Path, ground: &str) -> PathBuf {
    write_fleet_file(
        dir,
        &FleetFile {
            ground,
            ..FleetFile::default()
        },
    )
}

/// What [`write_fleet_file`] writes beyond the shorter mission.
#[derive(Debug, Clone, Copy)]
pub struct FleetFile<'a> {
    /// The ground host's ADDR:PORT; the air hosts connect to it.
    pub ground: &'a str,
    /// The Zenoh transport of every endpoint: `tcp` or `udp`.
    pub transport: &'a str,
    /// More `--set KEY=VALUE` overrides (e.g. the strategy).
    pub sets: &'a [&'a str],
    /// Hosts whose link delay the receivers simulate (`deployment.hosts.simulated_delay_ms`).
    pub simulated_delay_ms: &'a [(&'a str, f64)],
}

impl Default for FleetFile<'_> {
    fn default() -> Self {
        FleetFile {
            ground: "127.0.0.1:7447",
            transport: "tcp",
            sets: &[],
            simulated_delay_ms: &[],
        }
    }
}

/// The scenario of `file`, written to `dir/fleet.toml`.
pub fn write_fleet_file(dir: &Path, file: &FleetFile) -> PathBuf {
    let mut args = vec!["config", "show"];
    for s in SHORTER.iter().chain(file.sets) {
        args.extend(["--set", s]);
    }
    let shown = Command::new(UAVBS).args(&args).output().unwrap();
    assert!(shown.status.success(), "{}", stderr(&shown));
    let mut toml = String::from_utf8(shown.stdout).unwrap();
    let endpoint = format!("{}/{}", file.transport, file.ground);
    let delay = |host: &str| {
        file.simulated_delay_ms
            .iter()
            .find(|(h, _)| *h == host)
            .map(|(_, ms)| format!("simulated_delay_ms = {ms:?}\n"))
            .unwrap_or_default()
    };
    toml.push_str(&format!(
        "\n[[deployment.hosts]]\nname = \"ground\"\ncoordinator = true\nlisten = [\"{endpoint}\"]\n{}",
        delay("ground")
    ));
    for (name, vehicles) in AIR {
        toml.push_str(&format!(
            "\n[[deployment.hosts]]\nname = \"{name}\"\nvehicles = {vehicles:?}\nconnect = [\"{endpoint}\"]\n{}",
            delay(name)
        ));
    }
    let path = dir.join("fleet.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

/// Where the hosts run: plain children on this machine, or inside a testbed's namespaces.
pub enum Place<'t> {
    Loopback,
    Testbed(&'t Testbed),
}

/// The node processes of a fleet, each in its own process group; a guard kills what is left.
pub struct Fleet<'t> {
    place: Place<'t>,
    config: PathBuf,
    dir: PathBuf,
    speed: f64,
    lease_s: f64,
    hosts: BTreeMap<String, Guard>,
    /// The outputs of hosts that have ended (or been killed).
    ended: BTreeMap<String, Vec<Output>>,
}

impl<'t> Fleet<'t> {
    /// Starts every host with the link lease [`LEASE_S`].
    pub fn start(place: Place<'t>, config: PathBuf, dir: &Path, speed: f64) -> Fleet<'t> {
        Fleet::start_with_lease(place, config, dir, speed, LEASE_S)
    }

    pub fn start_with_lease(
        place: Place<'t>,
        config: PathBuf,
        dir: &Path,
        speed: f64,
        lease_s: f64,
    ) -> Fleet<'t> {
        let mut fleet = Fleet {
            place,
            config,
            dir: dir.to_path_buf(),
            speed,
            lease_s,
            hosts: BTreeMap::new(),
            ended: BTreeMap::new(),
        };
        for name in ["ground", "air-1", "air-2"] {
            fleet.spawn(name, false);
        }
        fleet
    }

    pub fn out(&self, host: &str) -> PathBuf {
        self.dir.join(host)
    }

    pub fn spawn(&mut self, host: &str, restarted: bool) {
        let mut command = match &self.place {
            Place::Loopback => Command::new(UAVBS),
            Place::Testbed(t) => {
                let index = ["ground", "air-1", "air-2"]
                    .iter()
                    .position(|h| *h == host)
                    .unwrap();
                t.host(index).command(UAVBS)
            }
        };
        let out = self.out(host);
        let speed = self.speed.to_string();
        let lease = self.lease_s.to_string();
        command
            .args(["node", "--host", host])
            .arg(&self.config)
            .arg("--out")
            .arg(&out)
            .args(["--mode", "realtime", "--speed", &speed, "--lease", &lease])
            .args(["--patience", "120"])
            .env_remove("RUST_LOG")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            // Its own process group: "every process of the host" is one killpg.
            .process_group(0);
        if restarted {
            command.arg("--restarted");
        }
        // The hosts' log level for a test being looked into (their stderr is in the outputs).
        if let Some(level) = std::env::var_os("UAVBS_TEST_NODE_LOG") {
            command.env("RUST_LOG", level);
        }
        self.hosts
            .insert(host.to_owned(), Guard::spawn(&mut command));
    }

    /// Waits for every host still running to end; returns each one's last output.
    pub fn wait(mut self) -> BTreeMap<String, Output> {
        for (name, guard) in std::mem::take(&mut self.hosts) {
            let output = guard.wait_output(PATIENCE);
            self.ended.entry(name).or_default().push(output);
        }
        std::mem::take(&mut self.ended)
            .into_iter()
            .map(|(name, mut outputs)| (name, outputs.pop().unwrap()))
            .collect()
    }

    /// Waits until the ground host has started the fleet (its first checkpoint, at tick 0).
    pub fn wait_for_start(&self) -> Instant {
        let state = self.out("ground").join(COORDINATOR_STATE);
        let deadline = Instant::now() + PATIENCE;
        while !state.exists() {
            assert!(Instant::now() < deadline, "the fleet did not start");
            std::thread::sleep(Duration::from_millis(5));
        }
        Instant::now()
    }
}

impl HostControl for Fleet<'_> {
    type Error = String;

    fn partition(&mut self, host: &str) -> Result<(), String> {
        match &self.place {
            Place::Testbed(t) => t
                .partition(host_index(host), Partition::Drop)
                .map_err(|e| e.to_string()),
            Place::Loopback => Err("no partition on loopback: use a testbed".into()),
        }
    }

    fn restore(&mut self, host: &str) -> Result<(), String> {
        match &self.place {
            Place::Testbed(t) => t.restore(host_index(host)).map_err(|e| e.to_string()),
            Place::Loopback => Err("no partition on loopback".into()),
        }
    }

    fn kill(&mut self, host: &str) -> Result<(), String> {
        let guard = self
            .hosts
            .remove(host)
            .ok_or(format!("{host} is not running"))?;
        // SAFETY: killpg(2) of the process group this test made for the host.
        unsafe { libc::killpg(guard.pid() as libc::pid_t, libc::SIGKILL) };
        let output = guard.wait_output(PATIENCE);
        self.ended.entry(host.to_owned()).or_default().push(output);
        Ok(())
    }

    fn restart(&mut self, host: &str) -> Result<(), String> {
        self.spawn(host, true);
        Ok(())
    }
}

pub fn host_index(host: &str) -> usize {
    ["ground", "air-1", "air-2"]
        .iter()
        .position(|h| *h == host)
        .unwrap()
}

pub fn report(dir: &Path, host: &str) -> NodeReport {
    let path = dir.join(host).join("node.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

pub fn realtime(report: &NodeReport) -> &RealtimeReport {
    report.realtime.as_ref().expect("a realtime node report")
}

/// Rows of `hosts` merged by tick (vehicle order within a tick), up to the shortest shard.
pub fn merged_rows(dir: &Path, hosts: &[&str]) -> Vec<Vec<TelemetryRow>> {
    let mut readers: Vec<RowsReader> = hosts
        .iter()
        .map(|h| RowsReader::open(&dir.join(h).join(ROWS_BIN)).unwrap())
        .collect();
    let mut ticks = Vec::new();
    let mut rows = Vec::new();
    'ticks: loop {
        let mut tick = Vec::new();
        for reader in &mut readers {
            rows.clear();
            if !reader.next_tick(&mut rows).unwrap() {
                break 'ticks;
            }
            tick.extend_from_slice(&rows);
        }
        tick.sort_by_key(|r| r.vehicle);
        ticks.push(tick);
    }
    ticks
}

pub fn config_of(path: &Path) -> Config {
    uavbs::fleet::scenario::load_config(Some(path), &[])
        .unwrap()
        .config
}

pub fn ticks_of(config: &Config) -> u64 {
    uavbs::core::mission::MissionPlan::from_config(config)
        .unwrap()
        .ticks
}

pub fn report_or_none(dir: &Path, host: &str) -> Option<NodeReport> {
    let text = std::fs::read_to_string(dir.join(host).join("node.json")).ok()?;
    serde_json::from_str(&text).ok()
}
