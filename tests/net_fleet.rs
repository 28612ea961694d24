//! Fleets across hosts as real processes on 127.0.0.1: `uavbs run --engine net --net-hosts
//! loopback` starts one `uavbs node` process per host (the ground host with the coordinator, each air host with its
//! plant shard and the controllers of its vehicles), over Zenoh on TCP, in lockstep, and merges
//! their rows into the run directory. With ideal links the telemetry is the in-process
//! engine's byte for byte, and only coordination crosses hosts: the paper's 18 updates, and a
//! clock round trip per shard at each of the coordinator's ticks. The strategies whose
//! vehicles send peer states every step fly across hosts as in process too, their states
//! crossing hosts at the same ticks.
mod common;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::binaries::{check_run, stderr, stdout, summary, UAVBS};
use common::process::{guarded_uavbs, processes_of, HostsGuard};
use uavbs::core::deployment::{Deployment, Host};
use uavbs::engine::net::wire::FRAME_HEADER_LEN;
use uavbs::fleet::net::launcher::{run_net, HostStarter, Loopback, NetLaunchOptions, Placement};
use uavbs::fleet::run::RunError;
use uavbs::roles::messages::{PeerStateMsg, VirtualPointMsg};

/// Generous: seven processes start on a loaded 2-core machine.
const PATIENCE: Duration = Duration::from_secs(300);
/// The paper scenario's virtual-point updates: 3 law changes × 6 vehicles.
const UPDATES: u64 = 18;

fn uavbs(args: &[&str]) -> Output {
    guarded_uavbs(args, PATIENCE)
}

fn node_report(run_dir: &Path, host: &str) -> serde_json::Value {
    let path = run_dir.join("hosts").join(host).join("node.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// Flies the paper scenario over `air_hosts` air hosts and a ground host, and in process, and
/// compares them.
fn paper_scenario_across_hosts(air_hosts: usize, vehicles_per_host: &[usize]) {
    let dir = tempfile::tempdir().unwrap();
    let (net, inproc) = (dir.path().join("net"), dir.path().join("inproc"));
    let _hosts = HostsGuard(net.clone());
    let k = air_hosts.to_string();
    let out = net.to_str().unwrap();
    let run = uavbs(&[
        "run",
        "--engine",
        "net",
        "--net-hosts",
        "loopback",
        "--hosts",
        &k,
        "--out",
        out,
        "--no-report",
    ]);
    assert!(run.status.success(), "{}{}", stdout(&run), stderr(&run));
    assert!(
        stdout(&run).contains(&format!(
            "{} hosts ({air_hosts} with vehicles)",
            air_hosts + 1
        )),
        "{}",
        stdout(&run)
    );
    assert!(
        stdout(&run).contains("hosts: plain processes on 127.0.0.1"),
        "{}",
        stdout(&run)
    );
    let reference = uavbs(&["run", "--out", inproc.to_str().unwrap(), "--no-report"]);
    assert!(reference.status.success(), "{}", stderr(&reference));

    let rows = std::fs::read_to_string(net.join("telemetry.csv")).unwrap();
    let expected = std::fs::read_to_string(inproc.join("telemetry.csv")).unwrap();
    assert_eq!(rows.lines().count(), expected.lines().count());
    let first_difference = rows.lines().zip(expected.lines()).position(|(a, b)| a != b);
    assert_eq!(first_difference, None, "telemetry differs from in process");
    assert_eq!(rows, expected);

    let (s, r) = (summary(&net), summary(&inproc));
    assert_eq!(s["engine"], "net");
    assert_eq!(s["completed"], true);
    assert_eq!(s["rejected"], r["rejected"]);
    assert_eq!(s["rejected"]["commands"], 0);
    // The same rows through the same recorder: the same figures, to the last bit.
    for key in [
        "ticks",
        "formation",
        "stages",
        "assignments",
        "energy_j",
        "distance_m",
    ] {
        assert_eq!(s[key], r[key], "{key}");
    }
    let count = |summary: &serde_json::Value, class: &str| {
        summary["messages"][class]["count"].as_u64().unwrap()
    };
    assert_eq!(count(&s, "coordination"), UPDATES);
    assert_eq!(count(&r, "coordination"), UPDATES);
    let frame = (FRAME_HEADER_LEN + size_of::<VirtualPointMsg>()) as u64;
    assert_eq!(
        s["messages"]["coordination"]["wire_bytes"].as_u64(),
        Some(UPDATES * frame)
    );
    assert_eq!(count(&s, "sensor_actuator"), count(&r, "sensor_actuator"));
    // In process a sync is a clock and its acknowledgement; across hosts every shard makes
    // each sync, and sends one more clock at the end of the run.
    let syncs = count(&r, "clock") / 2;
    let shards = air_hosts as u64;
    assert_eq!(count(&s, "clock"), shards * (2 * syncs + 1));
    assert!(s["messages"]["clock"]["wire_bytes"].as_u64().unwrap() > 0);

    // One process per host, each with its own share.
    let ground = node_report(&net, "ground");
    assert_eq!(ground["coordinator"], true);
    assert_eq!(ground["syncs"].as_u64(), Some(syncs));
    let mut pids = vec![ground["pid"].as_u64().unwrap()];
    let mut flown = Vec::new();
    for (h, &n) in vehicles_per_host.iter().enumerate() {
        let air = node_report(&net, &format!("air-{}", h + 1));
        let vehicles: Vec<u64> = air["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(vehicles.len(), n);
        assert_eq!(air["syncs"].as_u64(), Some(syncs + 1));
        assert_eq!(
            air["sent"]["coordination"]["count"].as_u64().unwrap_or(0),
            0
        );
        flown.extend(vehicles);
        pids.push(air["pid"].as_u64().unwrap());
    }
    flown.sort_unstable();
    assert_eq!(flown, (0..6).collect::<Vec<u64>>());
    pids.sort_unstable();
    pids.dedup();
    assert_eq!(pids.len(), air_hosts + 1, "one process per host");
    assert!(
        processes_of(&net).is_empty(),
        "every host process has exited"
    );
    check_run(&net, false);
}

#[test]
fn paper_scenario_on_seven_hosts_flies_as_in_process() {
    paper_scenario_across_hosts(6, &[1; 6]);
}

#[test]
fn paper_scenario_on_two_air_hosts_of_three_vehicles_flies_as_in_process() {
    paper_scenario_across_hosts(2, &[3, 3]);
}

/// What one strategy's run across hosts is expected to send besides the in-process messages.
struct PeerCase {
    /// `--set` overrides that choose the strategy.
    sets: &'static [&'static str],
    /// Shards that publish peer frames off their host (each a tick end per tick).
    publishing_shards: u64,
    /// Whether every peer state is heard by one vehicle or coordinator per other host, so
    /// that each counted state is one frame on the wire.
    one_listener_per_host: bool,
}

/// Flies the paper scenario with `case`'s strategy over `air_hosts` air hosts and a ground
/// host, and in process, and compares them: the same telemetry, the same coordination
/// messages (virtual-point updates and peer states, counted once per receiver).
fn strategy_across_hosts(air_hosts: usize, case: &PeerCase) {
    let dir = tempfile::tempdir().unwrap();
    let (net, inproc) = (dir.path().join("net"), dir.path().join("inproc"));
    let _hosts = HostsGuard(net.clone());
    let k = air_hosts.to_string();
    let sets: Vec<&str> = case.sets.iter().flat_map(|s| ["--set", *s]).collect();
    let run = uavbs(
        &[
            &[
                "run",
                "--engine",
                "net",
                "--net-hosts",
                "loopback",
                "--hosts",
                &k,
            ][..],
            &["--out", net.to_str().unwrap(), "--no-report"],
            &sets,
        ]
        .concat(),
    );
    assert!(run.status.success(), "{}{}", stdout(&run), stderr(&run));
    let reference = uavbs(
        &[
            &["run", "--out", inproc.to_str().unwrap(), "--no-report"][..],
            &sets,
        ]
        .concat(),
    );
    assert!(reference.status.success(), "{}", stderr(&reference));

    let rows = std::fs::read_to_string(net.join("telemetry.csv")).unwrap();
    let expected = std::fs::read_to_string(inproc.join("telemetry.csv")).unwrap();
    assert_eq!(rows.lines().count(), expected.lines().count());
    let first_difference = rows.lines().zip(expected.lines()).position(|(a, b)| a != b);
    assert_eq!(first_difference, None, "telemetry differs from in process");
    assert_eq!(rows, expected);

    let (s, r) = (summary(&net), summary(&inproc));
    assert_eq!(s["completed"], true);
    assert_eq!(s["rejected"], r["rejected"]);
    for key in ["ticks", "formation", "stages", "energy_j", "distance_m"] {
        assert_eq!(s[key], r[key], "{key}");
    }
    let field = |summary: &serde_json::Value, class: &str, field: &str| {
        summary["messages"][class][field].as_u64().unwrap_or(0)
    };
    let coordination = field(&r, "coordination", "count");
    assert_eq!(field(&s, "coordination", "count"), coordination);
    assert_eq!(
        field(&s, "coordination", "bytes"),
        field(&r, "coordination", "bytes")
    );
    assert_eq!(
        field(&s, "sensor_actuator", "count"),
        field(&r, "sensor_actuator", "count")
    );
    // Updates and peer states from the count and the bytes: u + p = count,
    // u·|update| + p·|state| = bytes.
    let (vp, peer) = (
        size_of::<VirtualPointMsg>() as u64,
        size_of::<PeerStateMsg>() as u64,
    );
    let bytes = field(&r, "coordination", "bytes");
    let peers = (coordination * vp - bytes) / (vp - peer);
    let updates = coordination - peers;
    assert_eq!(updates * vp + peers * peer, bytes);
    assert!(peers > 1000, "peer states every step: {peers}");
    let frame = FRAME_HEADER_LEN as u64;
    // A peer frame is the state behind the enum's 4-byte variant tag.
    let peer_frame = frame + 4 + peer;
    let wire = field(&s, "coordination", "wire_bytes");
    if case.one_listener_per_host {
        assert_eq!(wire, updates * (frame + vp) + peers * peer_frame);
    } else {
        assert!(wire > updates * (frame + vp), "{wire}");
    }
    let syncs = field(&r, "clock", "count") / 2;
    let ticks = s["ticks"].as_u64().unwrap();
    let shards = air_hosts as u64;
    assert_eq!(
        field(&s, "clock", "count"),
        shards * (2 * syncs + 1) + case.publishing_shards * ticks
    );
    assert_eq!(node_report(&net, "ground")["syncs"].as_u64(), Some(syncs));
    assert!(
        processes_of(&net).is_empty(),
        "every host process has exited"
    );
    check_run(&net, false);
}

const TIGHT: PeerCase = PeerCase {
    sets: &["strategy.kind=tight_virtual_structure"],
    publishing_shards: 6,
    one_listener_per_host: true,
};

#[test]
fn tight_virtual_structure_on_seven_hosts_flies_as_in_process() {
    strategy_across_hosts(6, &TIGHT);
}

#[test]
fn leader_follower_on_seven_hosts_flies_as_in_process() {
    strategy_across_hosts(
        6,
        &PeerCase {
            sets: &["strategy.kind=leader_follower"],
            // Only the leader's state leaves its host.
            publishing_shards: 1,
            one_listener_per_host: true,
        },
    );
}

#[test]
fn consensus_ring_on_seven_hosts_flies_as_in_process() {
    strategy_across_hosts(
        6,
        &PeerCase {
            sets: &["strategy.kind=consensus", "strategy.graph=ring"],
            publishing_shards: 6,
            one_listener_per_host: true,
        },
    );
}

#[test]
fn consensus_complete_on_seven_hosts_flies_as_in_process() {
    strategy_across_hosts(
        6,
        &PeerCase {
            sets: &["strategy.kind=consensus", "strategy.graph=complete"],
            publishing_shards: 6,
            one_listener_per_host: true,
        },
    );
}

/// Three vehicles a host: a ring's neighbours are partly on the host (delivered there) and
/// partly on the other one.
#[test]
fn consensus_ring_on_two_air_hosts_of_three_vehicles_flies_as_in_process() {
    strategy_across_hosts(
        2,
        &PeerCase {
            sets: &["strategy.kind=consensus", "strategy.graph=ring"],
            publishing_shards: 2,
            one_listener_per_host: false,
        },
    );
}

/// A host name that is not in the deployment is refused before any network is touched, with
/// the names that are; so is a radio model, which is not applied across hosts yet.
#[test]
fn a_node_names_the_configured_hosts_and_refuses_what_cannot_cross_hosts() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("fleet.toml");
    let paper = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-hexagon.toml"),
    )
    .unwrap();
    let deployment = r#"
[[deployment.hosts]]
name = "ground"
coordinator = true
listen = ["tcp/127.0.0.1:7447"]

[[deployment.hosts]]
name = "air-1"
vehicles = [0, 1, 2, 3, 4, 5]
connect = ["tcp/127.0.0.1:7447"]
"#;
    std::fs::write(&config, format!("{paper}\n{deployment}")).unwrap();
    let config = config.to_str().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();

    let unknown = uavbs(&["node", "--host", "air-7", config, "--out", out]);
    assert_eq!(unknown.status.code(), Some(2), "{}", stderr(&unknown));
    assert!(
        stderr(&unknown)
            .contains("--host \"air-7\" is not in deployment.hosts: choose one of ground, air-1"),
        "{}",
        stderr(&unknown)
    );

    let radio = ["--set", "links.preset=lte"];
    let refused = uavbs(
        &[
            &["node", "--host", "air-1", config, "--out", out][..],
            &radio,
        ]
        .concat(),
    );
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(
        stderr(&refused).contains("links = a radio model"),
        "{}",
        stderr(&refused)
    );
    let run = uavbs(
        &[
            &[
                "run",
                "--engine",
                "net",
                "--net-hosts",
                "loopback",
                "--out",
                out,
            ][..],
            &radio,
        ]
        .concat(),
    );
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    assert!(stderr(&run).contains("links"), "{}", stderr(&run));
}

/// A starter whose first free port is one this test holds: the ground host cannot bind it, and
/// the launcher starts the hosts again on the next port the starter gives.
struct TakenFirst {
    taken: std::net::TcpListener,
    asked: std::sync::atomic::AtomicU32,
}

impl HostStarter for TakenFirst {
    fn deployment(&self, placement: &Placement) -> Result<Deployment, RunError> {
        let asked = self.asked.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let mut deployment = Loopback.deployment(placement)?;
        if asked == 0 {
            let taken = format!("tcp/{}", self.taken.local_addr().unwrap());
            for host in &mut deployment.hosts {
                for e in host.listen.iter_mut().chain(host.connect.iter_mut()) {
                    *e = taken.clone();
                }
            }
        }
        Ok(deployment)
    }

    fn command(&self, host: &Host, program: &Path, args: &[OsString]) -> Command {
        Loopback.command(host, program, args)
    }
}

/// The ground host's port taken between the launcher's pick and the host's bind (here: from the
/// start): the launcher sees it fail to bind, starts the hosts again on another port, and the
/// run flies as in process.
#[test]
fn a_taken_ground_port_is_given_up_for_another() {
    let dir = tempfile::tempdir().unwrap();
    let (net, inproc) = (dir.path().join("net"), dir.path().join("inproc"));
    let _hosts = HostsGuard(net.clone());
    let starter = TakenFirst {
        taken: std::net::TcpListener::bind("127.0.0.1:0").unwrap(),
        asked: Default::default(),
    };
    let config = uavbs::fleet::scenario::load_config(None, &[])
        .unwrap()
        .config;
    let run = run_net(
        &config,
        &net,
        &NetLaunchOptions {
            patience: PATIENCE,
            program: Some(PathBuf::from(UAVBS)),
            ..NetLaunchOptions::default()
        },
        &starter,
    )
    .unwrap();
    assert_eq!(run.rebinds, 1);
    assert_eq!(starter.asked.load(std::sync::atomic::Ordering::SeqCst), 2);
    let ground = &run.deployment.hosts[0].listen[0];
    assert_ne!(
        ground,
        &format!("tcp/{}", starter.taken.local_addr().unwrap())
    );
    let reference = uavbs(&["run", "--out", inproc.to_str().unwrap(), "--no-report"]);
    assert!(reference.status.success(), "{}", stderr(&reference));
    assert_eq!(
        std::fs::read_to_string(net.join("telemetry.csv")).unwrap(),
        std::fs::read_to_string(inproc.join("telemetry.csv")).unwrap()
    );
    assert_eq!(run.summary.messages["coordination"].count, UPDATES);
}
