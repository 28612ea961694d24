//! Fleets across hosts in realtime (`uavbs node --mode realtime`), as real processes: a ground
//! host and two air hosts of three vehicles each, over Zenoh on TCP — on 127.0.0.1 where no
//! partition is needed, in network namespaces (`Testbed`) for the partition. Faults are applied
//! by the fault driver of `uavbs::fleet::net::faults` on the wall clock; the figures asserted
//! are the hosts' own (node.json, rows.bin), never the wall time of the test. The harness is
//! `tests/common/realtime.rs`.
mod common;

use std::path::Path;
use std::process::Command;

use common::binaries::{stderr, UAVBS};
use common::realtime::{
    config_of, free_port, merged_rows, realtime, report, report_or_none, ticks_of, write_fleet,
    Fleet, Place, AIR, LEASE_S, PATIENCE, SHORTER,
};
use common::testbeds::testbed_or_skip;
use uavbs::core::config::Config;
use uavbs::engine::faults::{FaultRecord, RecoveryCriteria};
use uavbs::fleet::net::faults::{
    fault_records, HostFault, HostFaultDriver, HostFaultKind, HostsSeen,
};
use uavbs::fleet::net::NodeReport;
use uavbs::fleet::testbed::TestbedSpec;

fn records(
    driver: &HostFaultDriver,
    dir: &Path,
    ground: &NodeReport,
    air: &[(&str, &NodeReport)],
    config: &Config,
) -> Vec<FaultRecord> {
    let seen = HostsSeen {
        ground_host: "ground",
        ground: ground.realtime.as_ref(),
        air: air.iter().map(|(n, r)| (*n, realtime(r))).collect(),
    };
    let names: Vec<&str> = air.iter().map(|(n, _)| *n).collect();
    let ticks = merged_rows(dir, &names);
    fault_records(
        &driver.actions,
        &seen,
        &RecoveryCriteria::of(config),
        ticks.iter().map(|t| t.as_slice()),
    )
}

#[test]
fn realtime_fleet_flies_the_mission_and_measures_update_latency() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_fleet(dir.path(), &format!("127.0.0.1:{}", free_port()));
    let plan_ticks = ticks_of(&config_of(&config));
    let fleet = Fleet::start(Place::Loopback, config.clone(), dir.path(), 40.0);
    let outputs = fleet.wait();
    for (name, output) in &outputs {
        assert!(output.status.success(), "{name}: {}", stderr(output));
    }
    let ground = report(dir.path(), "ground");
    // The paper's three law changes for each of six vehicles, each sent once.
    assert_eq!(
        ground
            .sent
            .get(uavbs::engine::accounting::messages::MessageClass::Coordination)
            .count,
        18
    );
    assert!(
        realtime(&ground).peers.is_empty(),
        "{:?}",
        realtime(&ground).peers
    );
    // The coordinator never asks where vehicles are: its assignments are in-process ones.
    let reference = dir.path().join("inproc");
    let mut args = vec!["run", "--out", reference.to_str().unwrap(), "--no-report"];
    for s in SHORTER {
        args.extend(["--set", s]);
    }
    let inproc = Command::new(UAVBS).args(&args).output().unwrap();
    assert!(inproc.status.success(), "{}", stderr(&inproc));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(reference.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        serde_json::to_value(&ground.assignments).unwrap(),
        summary["assignments"]
    );
    for (name, vehicles) in AIR {
        let air = report(dir.path(), name);
        assert_eq!(air.vehicles, vehicles);
        assert_eq!(air.ticks, plan_ticks, "{name} flew the whole mission");
        let latency = realtime(&air).update_latency.clone().unwrap();
        assert_eq!(
            latency.applied, 9,
            "{name}: three laws for each of its vehicles"
        );
        // One machine's namespaces share the wall clock: every host counts from the ground
        // host's tick 0.
        let start = realtime(&air).start.expect("an air host's start");
        assert_eq!(start.clock, uavbs::engine::net::StartClock::Shared);
        // The announcement's one-way latency: well under ten ticks at 40× on one machine.
        assert!(
            (0.0..250.0).contains(&start.announcement_age_ms),
            "{start:?}"
        );
        // An update is applied at the first tick after it arrives: on one machine at 40×
        // (25 ms a tick), within a tick or two of the coordinator's.
        assert!(latency.ticks_late_min >= -1, "{latency:?}");
        assert!(latency.ticks_late_max <= 2, "{latency:?}");
        assert_eq!(latency.ticks_late_counts.iter().sum::<u64>(), 9);
        assert!(
            latency.wall_ms_p50 > 0.0 && latency.wall_ms_p50 < 1000.0,
            "{latency:?}"
        );
        let rows = merged_rows(dir.path(), &[name]);
        assert_eq!(rows.len() as u64, plan_ticks);
    }
}

#[test]
fn air_host_killed_is_three_vehicles_lost_and_the_survivors_reform() {
    let dir = tempfile::tempdir().unwrap();
    let config_path = write_fleet(dir.path(), &format!("127.0.0.1:{}", free_port()));
    let config = config_of(&config_path);
    let speed = 20.0;
    let mut fleet = Fleet::start(Place::Loopback, config_path, dir.path(), speed);
    let start = fleet.wait_for_start();
    let schedule = [HostFault {
        t_s: 120.0,
        host: "air-2".into(),
        kind: HostFaultKind::Kill,
    }];
    let mut driver = HostFaultDriver::new(&schedule, speed, start);
    driver.run(&mut fleet, start + PATIENCE);
    let outputs = fleet.wait();
    assert!(
        outputs["ground"].status.success(),
        "{}",
        stderr(&outputs["ground"])
    );
    assert!(
        outputs["air-1"].status.success(),
        "{}",
        stderr(&outputs["air-1"])
    );
    assert!(!outputs["air-2"].status.success());
    assert!(
        driver.actions.iter().all(|a| a.failed.is_none()),
        "{:?}",
        driver.actions
    );

    let ground = report(dir.path(), "ground");
    let peers = &realtime(&ground).peers;
    assert_eq!(peers.len(), 1, "{peers:?}");
    assert_eq!(
        (peers[0].host.as_str(), peers[0].change.as_str()),
        ("air-2", "lost")
    );
    assert_eq!(peers[0].vehicles, [3, 4, 5]);
    // A killed process's links close at once: seen well within one lease of the kill.
    let tick = peers[0].tick as f64 * config.control.dt_s;
    assert!(
        (119.0..=120.0 + (LEASE_S + 5.0) * speed).contains(&tick),
        "{tick}"
    );
    // The assignment of the start, and the re-form of the three survivors.
    assert_eq!(ground.assignments.len(), 2, "{:?}", ground.assignments);
    let reform = &ground.assignments[1];
    let mut survivors: Vec<usize> = reform.pairs.iter().map(|p| p[0]).collect();
    survivors.sort();
    assert_eq!(survivors, [0, 1, 2]);
    assert_eq!(reform.slots.len(), 3, "a triangle of the survivors");

    let air = report(dir.path(), "air-1");
    assert_eq!(air.ticks, ticks_of(&config), "air-1 flew the whole mission");
    let latency = realtime(&air).update_latency.clone().unwrap();
    // air-1 had every update but the start's and the assignment's for air-2's vehicles; the
    // re-form moved at least one survivor (a triangle keeps three of the hexagon's vertices).
    let sent = ground
        .sent
        .get(uavbs::engine::accounting::messages::MessageClass::Coordination)
        .count;
    assert_eq!(latency.applied, sent - 6, "{latency:?}");
    assert!(latency.applied > 9, "{latency:?}");

    let killed = report_or_none(dir.path(), "air-2");
    assert!(killed.is_none(), "a killed host writes no node.json");
    let faults = records(&driver, dir.path(), &ground, &[("air-1", &air)], &config);
    assert_eq!(faults.len(), 1);
    let f = &faults[0];
    assert_eq!(
        (f.kind.as_str(), f.target.as_str(), f.t_s),
        ("kill_host", "host", 120.0)
    );
    let detected = f.detected_after_ms.expect("detected");
    assert!(
        (0.0..=(LEASE_S + 5.0) * 1e3).contains(&detected),
        "{detected}"
    );
    println!("host killed: {f:?}");
}

#[test]
fn ground_host_killed_the_air_hosts_fly_on_and_a_restarted_one_takes_them_back() {
    let dir = tempfile::tempdir().unwrap();
    let config_path = write_fleet(dir.path(), &format!("127.0.0.1:{}", free_port()));
    let config = config_of(&config_path);
    let speed = 20.0;
    let mut fleet = Fleet::start(Place::Loopback, config_path, dir.path(), speed);
    let start = fleet.wait_for_start();
    let schedule = [
        HostFault {
            t_s: 100.0,
            host: "ground".into(),
            kind: HostFaultKind::Kill,
        },
        HostFault {
            t_s: 140.0,
            host: "ground".into(),
            kind: HostFaultKind::Restart,
        },
    ];
    let mut driver = HostFaultDriver::new(&schedule, speed, start);
    driver.run(&mut fleet, start + PATIENCE);
    let outputs = fleet.wait();
    for (name, output) in &outputs {
        assert!(output.status.success(), "{name}: {}", stderr(output));
    }
    let ground = report(dir.path(), "ground");
    let rt = realtime(&ground);
    assert!(rt.restarted);
    let first = rt.first_tick as f64 * config.control.dt_s;
    assert!((140.0..=140.0 + 30.0 * speed).contains(&first), "{first}");
    // The start's assignment came from the checkpoint; nobody was lost.
    assert_eq!(ground.assignments.len(), 1);
    assert!(rt.peers.is_empty(), "{:?}", rt.peers);
    let mut air_reports = Vec::new();
    for (name, _) in AIR {
        let air = report(dir.path(), name);
        assert_eq!(air.ticks, ticks_of(&config), "{name} flew on");
        let peers = &realtime(&air).peers;
        let changes: Vec<&str> = peers.iter().map(|p| p.change.as_str()).collect();
        assert_eq!(changes, ["lost", "joined"], "{peers:?}");
        // Start and assignment before the kill, the transfer from the restarted host (and
        // every law again, which a vehicle already flying it ignores).
        let latency = realtime(&air).update_latency.clone().unwrap();
        println!("{name} after the ground restart: {latency:?}");
        assert!((9..=12).contains(&latency.applied), "{name}: {latency:?}");
        assert!(air.rejected_updates == 0, "{}", air.rejected_updates);
        // The restarted coordinator took the fleet on: every vehicle of the host transfers.
        let rows = merged_rows(dir.path(), &[name]);
        for vehicle in AIR.iter().find(|(n, _)| *n == name).unwrap().1 {
            assert!(
                rows.iter()
                    .flatten()
                    .any(|r| r.vehicle == vehicle
                        && r.stage == uavbs::core::mission::Stage::Transfer),
                "vehicle {vehicle} never transferred"
            );
        }
        air_reports.push((name, air));
    }
    let air: Vec<(&str, &NodeReport)> = air_reports.iter().map(|(n, r)| (*n, r)).collect();
    let faults = records(&driver, dir.path(), &ground, &air, &config);
    assert_eq!(faults.len(), 2);
    for f in &faults {
        let detected = f.detected_after_ms.expect("detected");
        assert!((0.0..=60_000.0).contains(&detected), "{f:?}");
        println!("ground fault: {f:?}");
    }
}

#[test]
fn air_host_partitioned_keeps_flying_and_is_taken_back_after_restore() {
    let Some(testbed) = testbed_or_skip(&TestbedSpec::uniform(3, Default::default())) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let ground = format!("{}:7447", testbed.host(0).address);
    let config_path = write_fleet(dir.path(), &ground);
    let config = config_of(&config_path);
    // 30 s simulated at 5× is 6 s of silence: well past the 2 s lease.
    let speed = 5.0;
    let mut fleet = Fleet::start(Place::Testbed(&testbed), config_path, dir.path(), speed);
    let start = fleet.wait_for_start();
    let schedule = [HostFault {
        t_s: 100.0,
        host: "air-2".into(),
        kind: HostFaultKind::Partition { duration_s: 30.0 },
    }];
    let mut driver = HostFaultDriver::new(&schedule, speed, start);
    driver.run(&mut fleet, start + PATIENCE);
    let outputs = fleet.wait();
    for (name, output) in &outputs {
        assert!(output.status.success(), "{name}: {}", stderr(output));
    }
    assert!(
        driver.actions.iter().all(|a| a.failed.is_none()),
        "{:?}",
        driver.actions
    );
    let ground_report = report(dir.path(), "ground");
    let peers = &realtime(&ground_report).peers;
    let changes: Vec<(&str, &str)> = peers
        .iter()
        .map(|p| (p.host.as_str(), p.change.as_str()))
        .collect();
    assert_eq!(
        changes,
        [("air-2", "lost"), ("air-2", "joined")],
        "{peers:?}"
    );
    let lost_s = peers[0].t_s;
    let back_s = peers[1].t_s;
    // Lost after about a lease of silence, back after the restore (and a reconnection).
    assert!((100.0..130.0).contains(&lost_s), "{lost_s}");
    assert!(back_s >= 130.0, "{back_s}");
    // Start, the re-form of the three left, the re-form with air-2 back.
    assert_eq!(
        ground_report.assignments.len(),
        3,
        "{:?}",
        ground_report.assignments
    );
    assert_eq!(ground_report.assignments[1].pairs.len(), 3);
    assert_eq!(ground_report.assignments[2].pairs.len(), 6);
    let mut air = Vec::new();
    for (name, _) in AIR {
        let r = report(dir.path(), name);
        assert_eq!(r.ticks, ticks_of(&config), "{name} flew the whole mission");
        air.push((name, r));
    }
    let air_refs: Vec<(&str, &NodeReport)> = air.iter().map(|(n, r)| (*n, r)).collect();
    let faults = records(&driver, dir.path(), &ground_report, &air_refs, &config);
    assert_eq!(faults.len(), 1);
    let f = &faults[0];
    assert_eq!((f.kind.as_str(), f.t_s), ("partition", 100.0));
    let detected = f.detected_after_ms.expect("detected");
    // One lease of silence, give or take a keep-alive period and the scheduling of two busy
    // cores.
    assert!(detected >= 0.5 * LEASE_S * 1e3, "{detected}");
    assert!(detected <= 2.0 * LEASE_S * 1e3 + 2000.0, "{detected}");
    assert!(f.detail.contains("taken back"), "{}", f.detail);
    println!("partition: {f:?}");
}
