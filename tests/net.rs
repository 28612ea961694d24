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
