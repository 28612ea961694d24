//! Realtime fleets across hosts over conditioned links: a ground host and two air hosts of
//! three vehicles each, real `uavbs node --mode realtime` processes in a `Testbed`'s network
//! namespaces, every figure asserted read from the hosts' own `node.json`:
//!
//! - `rate=64kbit` on the ground host's link: the tight virtual structure (six updates and six
//!   position reports a tick) is throttled — its one-way update latency is queueing delay, far
//!   above the unconditioned figure — while loose coupling's 18 updates fit the token bucket
//!   and keep the unconditioned latency.
//! - `loss=20%` on the ground host's link over Zenoh on UDP: the run completes, and the lost
//!   counts of each direction (updates to the air hosts, reports to the ground host) match the
//!   path's loss within four binomial sigmas.
//! - `delay=50ms` on the ground host's link (the simulated link model at the Zenoh receiver
//!   where the kernel has no netem): the one-way latency p50 lies within 50–60 ms both ways.
//!
//! Only the ground host is conditioned, so every path the tests measure (ground ↔ air host)
//! crosses exactly one conditioned link. The runs take turns (one lock), so that one run's
//! processes do not skew another's latency; the harness is `tests/common/realtime.rs`.
mod common;

use std::path::Path;
use std::sync::Mutex;

use common::binaries::stderr;
use common::realtime::{
    config_of, realtime, report, ticks_of, write_fleet_file, Fleet, FleetFile, Place, AIR,
};
use common::testbeds::testbed_or_skip;
use uavbs::core::testbed::{path_loss, ConditionKind, LinkConditions, Mechanism};
use uavbs::engine::accounting::messages::MessageClass;
use uavbs::engine::net::{OneWayLatency, ReceivedCounts};
use uavbs::fleet::net::NodeReport;
use uavbs::fleet::testbed::{LinkSpecs, Testbed, TestbedSpec};

/// One run at a time: each run's latency is its own.
static ONE_RUN_AT_A_TIME: Mutex<()> = Mutex::new(());

const HOSTS: [&str; 3] = ["ground", "air-1", "air-2"];
const TIGHT: &str = "strategy.kind=tight_virtual_structure";
/// Zenoh's default link lease: keep-alives every 2.5 s, so a lossy or throttled link is not
/// taken for a dead one.
const LEASE_S: f64 = 10.0;
/// Simulated seconds per wall second: the shorter mission (487 ticks of 1 s) in about 25 s.
const SPEED: f64 = 20.0;

/// A testbed of the three hosts with `links` (`--link` values), or None (printed SKIP) where
/// namespaces cannot be made and `UAVBS_REQUIRE_TESTBED` is not set.
fn testbed(links: &[&str]) -> Option<Testbed> {
    let spec = TestbedSpec::named(&HOSTS, &LinkSpecs::parse(links).unwrap()).unwrap();
    testbed_or_skip(&spec)
}

/// What the hosts of one run wrote.
struct Flown {
    ground: NodeReport,
    air: Vec<NodeReport>,
}

impl Flown {
    /// The air hosts' one-way update latency.
    fn update_latency(&self) -> Vec<OneWayLatency> {
        self.air
            .iter()
            .map(|r| realtime(r).update_latency.clone().unwrap().one_way)
            .collect()
    }

    /// The highest p50 of the air hosts' update latency.
    fn update_p50_ms(&self) -> f64 {
        self.update_latency()
            .iter()
            .map(|l| l.p50_ms)
            .fold(0.0, f64::max)
    }
}

/// Flies `file` on `testbed` (the ground host on its first host's address, port `port`) and
/// checks that every host flew the whole mission; `in_flight` runs once the fleet has started.
fn fly(testbed: &Testbed, dir: &Path, file: FleetFile, in_flight: impl FnOnce(&Testbed)) -> Flown {
    let ground = format!("{}:{}", testbed.host(0).address, 7447);
    let config = write_fleet_file(
        dir,
        &FleetFile {
            ground: &ground,
            ..file
        },
    );
    let ticks = ticks_of(&config_of(&config));
    let fleet = Fleet::start_with_lease(Place::Testbed(testbed), config, dir, SPEED, LEASE_S);
    fleet.wait_for_start();
    in_flight(testbed);
    let outputs = fleet.wait();
    for (name, output) in &outputs {
        assert!(output.status.success(), "{name}: {}", stderr(output));
        if std::env::var_os("UAVBS_TEST_NODE_LOG").is_some() {
            println!("--- {name}:\n{}", stderr(output));
        }
    }
    let air: Vec<NodeReport> = AIR.iter().map(|(name, _)| report(dir, name)).collect();
    for host in &air {
        assert_eq!(host.ticks, ticks, "{} flew the whole mission", host.host);
    }
    Flown {
        ground: report(dir, "ground"),
        air,
    }
}

fn coordination(report: &NodeReport) -> ReceivedCounts {
    realtime(report)
        .received
        .get(MessageClass::Coordination.name())
        .copied()
        .unwrap_or_default()
}

fn sent_coordination(report: &NodeReport) -> u64 {
    report.sent.get(MessageClass::Coordination).count
}

#[test]
fn a_64kbit_link_throttles_the_tight_structure_but_not_loose_coupling() {
    let _turn = ONE_RUN_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let Some(ideal) = testbed(&[]) else { return };
    let Some(throttled) = testbed(&["ground:rate=64kbit"]) else {
        return;
    };
    let run = |testbed: &Testbed, sets: &[&str]| {
        let dir = tempfile::tempdir().unwrap();
        let file = FleetFile {
            sets,
            ..FleetFile::default()
        };
        fly(testbed, dir.path(), file, |_| {})
    };
    let loose_ideal = run(&ideal, &[]);
    let tight_ideal = run(&ideal, &[TIGHT]);
    let loose_64k = run(&throttled, &[]);
    let tight_64k = run(&throttled, &[TIGHT]);
    for (name, flown) in [
        ("loose, ideal", &loose_ideal),
        ("tight, ideal", &tight_ideal),
        ("loose, 64kbit", &loose_64k),
        ("tight, 64kbit", &tight_64k),
    ] {
        println!(
            "{name}: sent {} updates; update one-way {:?}; received {:?}; reports {:?}",
            sent_coordination(&flown.ground),
            flown.update_latency(),
            flown.air.iter().map(coordination).collect::<Vec<_>>(),
            realtime(&flown.ground).report_latency,
        );
    }
    // The paper's three laws for each of six vehicles, each sent once, whatever the link.
    assert_eq!(sent_coordination(&loose_ideal.ground), 18);
    assert_eq!(sent_coordination(&loose_64k.ground), 18);
    // The tight structure answers every vehicle every tick.
    let ticks = tight_ideal.air[0].ticks;
    assert!(sent_coordination(&tight_ideal.ground) >= 6 * (ticks - 2));
    // Its 6 updates of ~230 bytes on the wire a tick, 20 ticks a second, are about 220 kbit/s
    // offered to a 64 kbit/s link: they wait in the queues (and Zenoh drops what its queue
    // cannot take), so their latency is queueing delay.
    let ideal_ms = tight_ideal.update_p50_ms().max(loose_ideal.update_p50_ms());
    let throttled_ms = tight_64k.update_p50_ms();
    assert!(
        throttled_ms > 100.0 && throttled_ms > 10.0 * ideal_ms,
        "tight, 64kbit: update p50 {throttled_ms} ms against {ideal_ms} ms unconditioned"
    );
    // Loose coupling's bursts of at most six updates fit the token bucket (3028 bytes): the
    // latency of the unconditioned link.
    let loose_ms = loose_64k.update_p50_ms();
    assert!(
        loose_ms <= loose_ideal.update_p50_ms() + 10.0,
        "loose, 64kbit: update p50 {loose_ms} ms against {} ms unconditioned",
        loose_ideal.update_p50_ms()
    );
    for flown in [&loose_ideal, &loose_64k] {
        for air in &flown.air {
            let latency = realtime(air).update_latency.clone().unwrap();
            assert_eq!(latency.applied, 9, "{}: every update arrived", air.host);
        }
    }
}

/// `lost` against the path's loss `p`: within four binomial sigmas of `p` times the messages
/// the receiver's sequence numbers cover (received + lost), plus `before` messages sent before
/// the loss was set.
fn assert_binomial(what: &str, counts: ReceivedCounts, p: f64, before: u64) {
    let n = (counts.received + counts.lost) as f64;
    let expected = p * n;
    let sigma = (n * p * (1.0 - p)).sqrt();
    let off = (counts.lost as f64 - expected).abs();
    println!(
        "{what}: {} received, {} lost of {n}: {:.2} % (expected {:.1} ± {sigma:.1})",
        counts.received,
        counts.lost,
        100.0 * counts.lost as f64 / n,
        expected
    );
    assert!(n >= 1000.0, "{what}: too few messages ({n}) to test a rate");
    assert!(
        off <= 4.0 * sigma + p * before as f64,
        "{what}: lost {} where {expected:.1} ± {sigma:.1} were expected",
        counts.lost
    );
}

#[test]
fn over_udp_a_20_percent_loss_is_lost_messages_at_that_rate() {
    let _turn = ONE_RUN_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let Some(testbed) = testbed(&[]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let file = FleetFile {
        transport: "udp",
        sets: &[TIGHT],
        ..FleetFile::default()
    };
    // Zenoh over UDP sends the session's handshake and declarations once, unrepeated: the
    // link comes up clean and loses from the first tick on.
    let ground_link = LinkConditions::parse("loss=20%").unwrap();
    let flown = fly(&testbed, dir.path(), file, |t| {
        t.set_loss(0, ground_link.loss_percent.unwrap()).unwrap()
    });
    println!(
        "ground: sent {:?}, received {:?}, peers {:?}",
        flown.ground.sent,
        realtime(&flown.ground).received,
        realtime(&flown.ground).peers
    );
    // Ground ↔ air host crosses the ground host's link (20 %) and the air host's (none).
    let p = path_loss(&ground_link, &LinkConditions::default());
    assert!((p - 0.2).abs() < 1e-12);
    // Updates, ground → air: every air host's receivers.
    let mut covered = 0;
    for air in &flown.air {
        let counts = coordination(air);
        assert_binomial(&format!("updates to {}", air.host), counts, p, 12);
        covered += counts.received + counts.lost;
    }
    // What the sequence numbers cover is what was sent, but for the first update to each
    // vehicle (should it be lost) and the last few ticks' after an air host's last tick.
    let sent = sent_coordination(&flown.ground);
    assert!(
        covered <= sent && sent - covered <= 6 * 10,
        "{covered} of {sent}"
    );
    // Position reports, air → ground.
    let reports = coordination(&flown.ground);
    assert_binomial("reports to ground", reports, p, 12);
    let sent: u64 = flown.air.iter().map(sent_coordination).sum();
    let covered = reports.received + reports.lost;
    assert!(
        covered <= sent && sent - covered <= 6 * 10,
        "{covered} of {sent}"
    );
}

#[test]
fn a_50ms_link_delay_is_a_50_to_60ms_one_way_latency() {
    let _turn = ONE_RUN_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let Some(testbed) = testbed(&["ground:delay=50ms"]) else {
        return;
    };
    // Without netem the kernel adds no delay: the hosts' receivers hold each message for it.
    let delay = &testbed.report().hosts[0].applied[0];
    assert_eq!(delay.condition, ConditionKind::Delay);
    let simulated: &[(&str, f64)] = match delay.mechanism {
        Mechanism::Simulated => &[("ground", 50.0)],
        _ => &[],
    };
    let dir = tempfile::tempdir().unwrap();
    let file = FleetFile {
        sets: &[TIGHT],
        simulated_delay_ms: simulated,
        ..FleetFile::default()
    };
    let flown = fly(&testbed, dir.path(), file, |_| {});
    println!("delay by {:?}", delay.mechanism);
    for (air, latency) in flown.air.iter().zip(flown.update_latency()) {
        println!("updates to {}: {latency:?}", air.host);
        assert!(latency.messages > 1000, "{latency:?}");
        assert!(
            (50.0..=60.0).contains(&latency.p50_ms),
            "updates to {}: {latency:?}",
            air.host
        );
    }
    let reports = realtime(&flown.ground).report_latency.clone().unwrap();
    println!("reports to ground: {reports:?}");
    assert!(reports.messages > 1000, "{reports:?}");
    assert!((50.0..=60.0).contains(&reports.p50_ms), "{reports:?}");
}

#[test]
fn vehicle_to_vehicle_strategies_are_refused_in_realtime_by_their_key() {
    for (set, kind) in [
        ("strategy.kind=leader_follower", "leader_follower"),
        ("strategy.kind=consensus", "consensus"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let ground = format!("127.0.0.1:{}", common::realtime::free_port());
        let file = FleetFile {
            ground: &ground,
            sets: &[set],
            ..FleetFile::default()
        };
        let config = write_fleet_file(dir.path(), &file);
        let mut command = std::process::Command::new(common::binaries::UAVBS);
        command
            .args(["node", "--host", "air-1"])
            .arg(&config)
            .arg("--out")
            .arg(dir.path().join("air-1"))
            .args(["--mode", "realtime", "--speed", "20", "--patience", "5"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        let output =
            common::process::Guard::spawn(&mut command).wait_output(common::realtime::PATIENCE);
        assert!(!output.status.success(), "{kind} flew in realtime");
        let message = stderr(&output);
        assert!(
            message.contains("strategy.kind") && message.contains(kind),
            "{message}"
        );
        assert!(message.contains("lockstep"), "the fix: {message}");
    }
}
