//! The cross-host transport between real processes on loopback: a child process (this test
//! binary, re-run as the ignored `child_vehicle_host`) connects to this one over TCP on
//! 127.0.0.1, sends virtual-point updates and is then SIGKILLed; this process receives the
//! updates through the vehicle's own inbox and sees the child's liveliness token go.
mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::process::{sigkill, Guard};
use uavbs::core::geometry::{vec2, Turn};
use uavbs::core::mission::VpLaw;
use uavbs::engine::accounting::messages::{Ledger, MessageClass};
use uavbs::engine::ipc::RunScope;
use uavbs::engine::net::wire::FRAME_HEADER_LEN;
use uavbs::engine::net::{NetEndpoints, NetSession, PeerChange, PeerEvent};
use uavbs::roles::inbox::Inbox;
use uavbs::roles::messages::{Header, VirtualPointMsg, COORDINATOR_ID};

/// As many updates as the paper scenario sends (3 law changes × 6 vehicles).
const UPDATES: u64 = 18;
const VEHICLE: u32 = 3;
/// Generous: a loaded 2-core machine may take seconds to start a process.
const PATIENCE: Duration = Duration::from_secs(60);

fn update(seq: u64) -> VirtualPointMsg {
    let law = VpLaw::Loiter {
        centre: vec2(100.0 * seq as f64, -50.0),
        radius_m: 300.0,
        turn: Turn::Ccw,
        stage: uavbs::core::mission::Stage::Start,
    };
    VirtualPointMsg::encode(Header::new(COORDINATOR_ID, seq, seq), VEHICLE, &law)
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn updates_cross_processes_validated_counted_and_a_killed_host_is_lost() {
    let run = format!("net-{}", std::process::id());
    let scope = RunScope::new(&run).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let ground = NetSession::open(
        &scope,
        "ground",
        &NetEndpoints {
            listen: vec![endpoint.clone()],
            ..NetEndpoints::default()
        },
    )
    .unwrap();
    let mut watch = ground.watch_peers().unwrap();
    let mut updates = ground
        .receiver::<VirtualPointMsg>(&format!("vp/{VEHICLE}"), 64)
        .unwrap();

    let child = Guard::spawn(
        Command::new(std::env::current_exe().unwrap())
            .args(["--ignored", "--exact", "child_vehicle_host", "--nocapture"])
            .env("UAVBS_NET_TEST_RUN", &run)
            .env("UAVBS_NET_TEST_CONNECT", &endpoint)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    );

    let joined = wait_for(&mut watch, "child-host", PeerChange::Joined);
    assert!(joined, "the child's liveliness token never appeared");

    let mut inbox = Inbox::new(VEHICLE);
    let mut received = Vec::new();
    while (received.len() as u64) < UPDATES {
        let Some(stamped) = updates.recv_timeout(PATIENCE).unwrap() else {
            panic!("only {} of {UPDATES} updates arrived", received.len());
        };
        assert!(inbox.admit_update(&stamped.value), "{:?}", stamped.value);
        assert_eq!(stamped.sender_pid, child.pid());
        received.push(stamped.value);
    }
    let expected: Vec<_> = (0..UPDATES).map(update).collect();
    assert_eq!(received, expected, "every field arrives as sent, in order");
    let stats = updates.stats();
    assert_eq!((stats.received, stats.lost), (UPDATES, 0));
    assert_eq!(stats.rejected.total(), 0);
    let frame = (FRAME_HEADER_LEN + size_of::<VirtualPointMsg>()) as u64;
    assert_eq!(stats.wire_bytes, UPDATES * frame);

    sigkill(child.pid());
    let lost = wait_for(&mut watch, "child-host", PeerChange::Lost);
    assert!(lost, "the killed child's liveliness token did not go");
    assert!(!watch.alive().contains("child-host"));
    assert!(watch.alive().contains("ground"), "{:?}", watch.alive());
    drop(child);
}

fn wait_for(watch: &mut uavbs::engine::net::PeerWatch, role: &str, change: PeerChange) -> bool {
    let deadline = std::time::Instant::now() + PATIENCE;
    while std::time::Instant::now() < deadline {
        if let Some(PeerEvent { role: r, change: c }) = watch.next(Duration::from_millis(500)) {
            if r == role && c == change {
                return true;
            }
        }
    }
    false
}

/// The other host: run by the test above, with its run id and endpoint in the environment.
#[test]
#[ignore = "a helper process of updates_cross_processes_validated_counted_and_a_killed_host_is_lost"]
fn child_vehicle_host() {
    let run = std::env::var("UAVBS_NET_TEST_RUN").expect("run by the parent test");
    let connect = std::env::var("UAVBS_NET_TEST_CONNECT").expect("run by the parent test");
    let scope = RunScope::new(run).unwrap();
    let session = NetSession::open(
        &scope,
        "child-host",
        &NetEndpoints {
            connect: vec![connect],
            ..NetEndpoints::default()
        },
    )
    .unwrap();
    let mut sender = session
        .sender::<VirtualPointMsg>(&format!("vp/{VEHICLE}"))
        .unwrap();
    assert!(sender.wait_for_receivers(PATIENCE).unwrap());
    let mut ledger = Ledger::default();
    for seq in 0..UPDATES {
        sender
            .send_counted(&update(seq), &mut ledger, MessageClass::Coordination)
            .unwrap();
    }
    let counted = ledger.get(MessageClass::Coordination);
    assert_eq!(counted.count, UPDATES);
    assert_eq!(counted.wire_bytes, sender.stats().wire_bytes);
    // Held until the parent kills this process (bounded, should the parent be gone).
    std::thread::sleep(PATIENCE);
}

/// The paper scenario in lockstep across two processes: the coordinator in a child process (the
/// ground host), the plant and the six controllers here (the air host), over TCP on 127.0.0.1.
/// The telemetry is the in-process engine's, row for row and bit for bit, and so are the 18
/// coordination messages; the clock crosses only at the ticks the coordinator asked for.
#[test]
fn paper_scenario_across_two_hosts_flies_as_in_process() {
    use uavbs::core::config::Config;
    use uavbs::engine::inproc::InProcessLink;
    use uavbs::engine::net::AirLink;
    use uavbs::roles::lockstep::run_lockstep;
    use uavbs::roles::setup::Fleet;

    let config = Config::paper();
    let reference = {
        let fleet = Fleet::build(&config).unwrap();
        let (mut plant, ticks) = (fleet.plant, fleet.plan.ticks);
        let mut link = InProcessLink::new(fleet.coordinator, fleet.vehicles);
        let mut rows = common::CollectRows::default();
        run_lockstep(&mut plant, &mut link, &mut rows, ticks, |_| true).unwrap();
        (rows.0, link.ledger)
    };

    let run = format!("net-paper-{}", std::process::id());
    let scope = RunScope::new(&run).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let out = tempfile::tempdir().unwrap();
    let ledger_file = out.path().join("ground-ledger.json");
    let ground = Guard::spawn(
        Command::new(std::env::current_exe().unwrap())
            .args(["--ignored", "--exact", "child_ground_host", "--nocapture"])
            .env("UAVBS_NET_TEST_RUN", &run)
            .env("UAVBS_NET_TEST_LISTEN", &endpoint)
            .env("UAVBS_NET_TEST_OUT", &ledger_file)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );

    let session = NetSession::open(
        &scope,
        "air",
        &NetEndpoints {
            connect: vec![endpoint],
            ..NetEndpoints::default()
        },
    )
    .unwrap();
    let fleet = Fleet::build(&config).unwrap();
    let (mut plant, ticks) = (fleet.plant, fleet.plan.ticks);
    let routes = air_routes(fleet.vehicles.len());
    let mut link = AirLink::new(&session, "air", fleet.vehicles, routes, PATIENCE).unwrap();
    let mut rows = common::CollectRows::default();
    run_lockstep(&mut plant, &mut link, &mut rows, ticks, |_| true).unwrap();
    link.finish(plant.tick(), plant.t_s()).unwrap();
    let output = ground.wait_output(PATIENCE);
    assert!(
        output.status.success(),
        "the ground host failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );

    let (reference_rows, reference_ledger) = reference;
    assert_eq!(rows.0.len(), reference_rows.len());
    let first_difference = rows.0.iter().zip(&reference_rows).position(|(a, b)| a != b);
    assert_eq!(
        first_difference, None,
        "rows differ from the in-process run"
    );
    assert_eq!(link.rejected().total(), 0);

    let ground_ledger: Ledger =
        serde_json::from_str(&std::fs::read_to_string(&ledger_file).unwrap()).unwrap();
    let coordination = ground_ledger.get(MessageClass::Coordination);
    assert_eq!(coordination.count, UPDATES);
    assert_eq!(
        coordination.count,
        reference_ledger.get(MessageClass::Coordination).count
    );
    let frame = (FRAME_HEADER_LEN + size_of::<VirtualPointMsg>()) as u64;
    assert_eq!(coordination.wire_bytes, UPDATES * frame);
    // In process a sync counts a clock and its acknowledgement; across hosts the air host
    // counts the clocks (one more: the end of the run) and the ground host the acknowledgements.
    let reference_syncs = reference_ledger.get(MessageClass::Clock).count / 2;
    assert_eq!(link.syncs, reference_syncs + 1);
    assert_eq!(
        ground_ledger.get(MessageClass::Clock).count,
        reference_syncs
    );
    assert_eq!(
        link.ledger.get(MessageClass::SensorActuator).count,
        reference_ledger.get(MessageClass::SensorActuator).count
    );
    eprintln!(
        "paper scenario across hosts: {} ticks, {} round trips, {} coordination messages, {} bytes on the wire",
        ticks,
        reference_syncs,
        coordination.count,
        coordination.wire_bytes + ground_ledger.get(MessageClass::Clock).wire_bytes
            + link.ledger.get(MessageClass::Clock).wire_bytes
    );
}

/// Loose coupling's routes with the whole fleet on one air host: no peer states.
fn air_routes(vehicles: usize) -> uavbs::engine::net::PeerRoutes {
    let shard = uavbs::engine::net::Shard {
        name: "air".into(),
        vehicles: (0..vehicles as u32).collect(),
    };
    let strategy = uavbs::core::config::Strategy::LooseCoupling;
    uavbs::engine::net::PeerRoutes::new(&strategy, vehicles as u32, vec![shard], Some("ground"))
}

/// The ground host of the test above: the coordinator, serving until the end-of-run clock.
#[test]
#[ignore = "a helper process of paper_scenario_across_two_hosts_flies_as_in_process"]
fn child_ground_host() {
    use uavbs::core::config::Config;
    use uavbs::engine::net::{GroundLink, Shard};
    use uavbs::roles::setup::Fleet;

    let run = std::env::var("UAVBS_NET_TEST_RUN").expect("run by the parent test");
    let listen = std::env::var("UAVBS_NET_TEST_LISTEN").expect("run by the parent test");
    let out = std::env::var("UAVBS_NET_TEST_OUT").expect("run by the parent test");
    let session = NetSession::open(
        &RunScope::new(run).unwrap(),
        "ground",
        &NetEndpoints {
            listen: vec![listen],
            ..NetEndpoints::default()
        },
    )
    .unwrap();
    let fleet = Fleet::build(&Config::paper()).unwrap();
    let mut coordinator = fleet.coordinator;
    let whole_fleet = Shard {
        name: "air".into(),
        vehicles: (0..fleet.vehicles.len() as u32).collect(),
    };
    let mut link = GroundLink::new(&session, &[whole_fleet], false).unwrap();
    link.serve(&mut coordinator, PATIENCE).unwrap();
    assert_eq!(link.rejected().total(), 0);
    std::fs::write(out, serde_json::to_string(&link.ledger).unwrap()).unwrap();
}

/// An air host whose ground host never comes says so, naming the key it waited on and where
/// the endpoints are configured, instead of waiting for ever (no network: no endpoints at all).
#[test]
fn an_air_host_without_its_ground_host_names_what_it_waited_for() {
    use uavbs::core::config::Config;
    use uavbs::engine::net::AirLink;
    use uavbs::roles::lockstep::run_lockstep;
    use uavbs::roles::setup::Fleet;

    let scope = RunScope::new(format!("net-alone-{}", std::process::id())).unwrap();
    let session = NetSession::open(&scope, "air", &NetEndpoints::default()).unwrap();
    let fleet = Fleet::build(&Config::paper()).unwrap();
    let mut plant = fleet.plant;
    let routes = air_routes(fleet.vehicles.len());
    let patience = Duration::from_millis(200);
    let mut link = AirLink::new(&session, "air", fleet.vehicles, routes, patience).unwrap();
    let mut rows = common::CollectRows::default();
    let err = run_lockstep(&mut plant, &mut link, &mut rows, 10, |_| true)
        .unwrap_err()
        .to_string();
    let key = format!("\"uavbs/{}/clock/air\"", scope.run_id());
    assert!(
        err.contains(&format!("waited 0.2 s for the coordinator on {key}")),
        "{err}"
    );
    assert!(err.contains("[[deployment.hosts]]"), "{err}");
    assert!(rows.0.is_empty(), "no tick flies without the coordinator");
}
