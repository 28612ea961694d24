//! Issue 5: faults, restarts and bad input. The fleet keeps flying and loses nothing.
//!
//! The first half flies fault schedules in process (the reference: a kill is "the role leaves
//! the link at tick k") and checks what the formation does. The second half runs real process
//! fleets with real signals: the same schedules give byte-identical telemetry over iceoryx2,
//! `uavbs fault` works against a running fleet, the plant's death takes every process down,
//! a SIGKILLed fleet leaves nothing that stops the next launch, a second publisher is refused,
//! corrupted messages are counted and ignored. No wall-clock asserts, except bounds the
//! programs measure themselves (the launcher's exit timestamps); every child is killed even when
//! an assertion fails.
//!
//! The soak test (`cargo test --profile release-tests --test faults -- --ignored soak --nocapture`) kills
//! random vehicles across many process fleets and prints survived/total.
mod common;

use common::binaries::{summary, uavbs};
use common::process::{launch, launch_realtime, sigkill, wait_until_flying, FleetGuard};
use common::CollectRows;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;
use uavbs::core::config::{self, Config, Mission, PAPER_HEXAGON_TOML};
use uavbs::core::faults::reformed_offsets;
use uavbs::core::geometry::{vec2, Vec2};
use uavbs::core::mission::Stage;
use uavbs::engine::faults::FaultRecord;
use uavbs::engine::inproc_faults::{FaultyInProcessLink, WithFaultLog};
use uavbs::roles::coordinator::AssignmentEvent;
use uavbs::roles::lockstep::run_lockstep;
use uavbs::roles::setup::Fleet;
use uavbs::roles::telemetry::{Status, TelemetryRow};

/// The recovery bounds this issue states (simulated seconds from the fault until the formation
/// is back in order, see `engine::faults`): a loss while serving re-forms within a
/// minute (measured 45 s in the paper scenario); a re-form in transfer within six (measured
/// 37–296 s over kill times 620–800 s: survivors still joining their moving points at the
/// kill, or moved to new offsets, catch up at most 10 m/s faster than the structure, so the
/// formation is often whole again only once it serves the new area); a restart within two.
const SERVE_RECOVERY_S: f64 = 60.0;
const TRANSFER_RECOVERY_S: f64 = 360.0;
const RESTART_RECOVERY_S: f64 = 120.0;

fn paper_text(extra: &str, overrides: &[&str]) -> String {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let text = config::apply_overrides(PAPER_HEXAGON_TOML, &overrides).unwrap();
    format!("{text}\n{extra}")
}

fn paper_config(extra: &str, overrides: &[&str]) -> Config {
    let text = paper_text(extra, overrides);
    config::parse("faults.toml", &text)
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
        .config
}

fn kill(t_s: f64, target: &str, id: Option<u32>) -> String {
    let id = id.map(|i| format!("id = {i}\n")).unwrap_or_default();
    format!("[[faults.events]]\nt_s = {t_s:?}\nkind = \"kill\"\ntarget = \"{target}\"\n{id}\n")
}

fn restart(t_s: f64, target: &str, id: Option<u32>) -> String {
    kill(t_s, target, id).replace("\"kill\"", "\"restart\"")
}

struct Flight {
    rows: Vec<TelemetryRow>,
    faults: Vec<FaultRecord>,
    assignments: Vec<AssignmentEvent>,
    coordination: u64,
    energy_j: Vec<f64>,
}

/// Flies `config` in process with its fault schedule.
fn fly(config: &Config) -> Flight {
    let fleet = Fleet::build(config).unwrap();
    let ticks = fleet.plan.ticks;
    let (mut link, mut plant) = FaultyInProcessLink::new(config, fleet);
    let mut sink = WithFaultLog {
        sink: CollectRows::default(),
        driver: link.driver.clone(),
    };
    let killed = link.plant_killed.clone();
    run_lockstep(&mut plant, &mut link, &mut sink, ticks, |_| !killed.get()).unwrap();
    let faults = link.driver.borrow().log.records().to_vec();
    Flight {
        rows: sink.sink.0,
        faults,
        assignments: link.coordinator().assignments().to_vec(),
        coordination: link
            .ledger()
            .get(uavbs::engine::accounting::messages::MessageClass::Coordination)
            .count,
        energy_j: plant.energy_j.clone(),
    }
}

fn at(rows: &[TelemetryRow], t_s: f64) -> Vec<TelemetryRow> {
    rows.iter()
        .filter(|r| (r.t_s - t_s).abs() < 1e-9)
        .copied()
        .collect()
}

fn formation(config: &Config) -> (Vec2, Vec<Vec2>, f64, f64) {
    let Mission::Formation(m) = &config.mission else {
        panic!("a formation mission")
    };
    (
        vec2(m.area_a[0], m.area_a[1]),
        m.formation.offsets().unwrap(),
        m.serve_radius_m,
        m.loose_coupling_epsilon_m,
    )
}

/// Eq. 2 over the live vehicles of one tick: |d − R| ≤ ε (the tracking error while serving)
/// and circle centres more than 2R apart.
fn eq2_holds(rows: &[TelemetryRow], radius: f64, epsilon: f64) -> bool {
    let live: Vec<&TelemetryRow> = rows.iter().filter(|r| r.status == Status::Ok).collect();
    let serving = live
        .iter()
        .all(|r| matches!(r.stage, Stage::ServeA | Stage::ServeB) && r.tracking_error_m <= epsilon);
    let apart = live.iter().enumerate().all(|(i, a)| {
        live[i + 1..]
            .iter()
            .all(|b| (vec2(a.vp_x_m, a.vp_y_m) - vec2(b.vp_x_m, b.vp_y_m)).norm() > 2.0 * radius)
    });
    serving && apart && !live.is_empty()
}

#[test]
fn a_vehicle_lost_while_serving_leaves_a_regular_pentagon_of_survivors() {
    let config = paper_config(
        &kill(300.0, "vehicle", Some(2)),
        &["mission.on_vehicle_loss=reform"],
    );
    let f = fly(&config);
    // The lost airframe circles on the failsafe from the tick it was lost.
    for r in f.rows.iter().filter(|r| r.vehicle == 2 && r.t_s >= 300.0) {
        assert_eq!(
            (r.stage, r.status),
            (Stage::Lost, Status::Failsafe),
            "{r:?}"
        );
    }
    // The survivors were re-assigned (eq. 4–10 over five vehicles) to the pentagon's vertices.
    assert_eq!(f.assignments.len(), 2);
    let solved = &f.assignments[1];
    assert_eq!(
        solved.pairs.iter().map(|p| p[0]).collect::<Vec<_>>(),
        vec![0, 1, 3, 4, 5]
    );
    let (centre, offsets, radius, epsilon) = formation(&config);
    let pentagon: Vec<Vec2> = reformed_offsets(&offsets, 5)
        .iter()
        .map(|o| centre + o)
        .collect();
    let tick = at(&f.rows, 400.0);
    for r in tick.iter().filter(|r| r.vehicle != 2) {
        let vp = vec2(r.vp_x_m, r.vp_y_m);
        assert!(
            pentagon.iter().any(|p| (p - vp).norm() < 1e-3),
            "vehicle {} circles {vp:?}, not a pentagon vertex",
            r.vehicle
        );
    }
    // Eq. 2 holds again within the bound, and from then on until the transfer.
    let record = &f.faults[0];
    assert_eq!(
        (record.kind.as_str(), record.target.as_str(), record.id),
        ("kill", "vehicle", Some(2))
    );
    let recovered = record.recovered_after_s.expect("the formation recovers");
    assert!(
        recovered > 0.0 && recovered <= SERVE_RECOVERY_S,
        "recovered after {recovered} s"
    );
    for t in (300 + recovered as u64)..600 {
        assert!(
            eq2_holds(&at(&f.rows, t as f64), radius, epsilon),
            "eq. 2 broken at t = {t}"
        );
    }
    // The run completes: every survivor serves the new area at the end.
    let last = f.rows.last().unwrap().t_s;
    for r in at(&f.rows, last).iter().filter(|r| r.vehicle != 2) {
        assert_eq!(r.stage, Stage::ServeB, "{r:?}");
    }
}

#[test]
fn keep_shape_moves_nobody_and_the_formation_is_in_order_at_once() {
    let config = paper_config(
        &kill(300.0, "vehicle", Some(2)),
        &["mission.on_vehicle_loss=keep_shape"],
    );
    let f = fly(&config);
    // Only the three law changes of the 6 (then 5) vehicles: nothing was re-sent.
    assert_eq!(f.coordination, 6 + 6 + 5);
    assert_eq!(f.faults[0].recovered_after_s, Some(0.0));
    let (centre, offsets, _, _) = formation(&config);
    let hole = centre + offsets[f.assignments[0].pairs.iter().find(|p| p[0] == 2).unwrap()[1]];
    for r in at(&f.rows, 500.0).iter().filter(|r| r.vehicle != 2) {
        assert!(
            (vec2(r.vp_x_m, r.vp_y_m) - hole).norm() > 1.0,
            "nobody fills the hole"
        );
    }
}

#[test]
fn a_vehicle_lost_in_transfer_is_replaced_by_new_offsets_on_the_moving_structure() {
    let config = paper_config(
        &kill(660.0, "vehicle", Some(4)),
        &["mission.on_vehicle_loss=reform"],
    );
    let f = fly(&config);
    let record = &f.faults[0];
    let recovered = record
        .recovered_after_s
        .expect("the formation recovers in transfer");
    assert!(
        recovered <= TRANSFER_RECOVERY_S,
        "recovered after {recovered} s"
    );
    // The new virtual points are the pentagon around the formation centre, which keeps moving.
    let (_, offsets, _, _) = formation(&config);
    let pentagon = reformed_offsets(&offsets, 5);
    let tick = at(&f.rows, 700.0);
    let vps: Vec<Vec2> = tick
        .iter()
        .filter(|r| r.vehicle != 4)
        .map(|r| vec2(r.vp_x_m, r.vp_y_m))
        .collect();
    let centre = vps.iter().sum::<Vec2>() / vps.len() as f64;
    for vp in &vps {
        assert!(
            pentagon.iter().any(|o| (centre + o - vp).norm() < 1e-3),
            "{vp:?} is not a pentagon vertex around {centre:?}"
        );
    }
    let later = at(&f.rows, 780.0);
    let centre_later = later
        .iter()
        .filter(|r| r.vehicle != 4)
        .map(|r| vec2(r.vp_x_m, r.vp_y_m))
        .sum::<Vec2>()
        / 5.0;
    assert!(
        (centre_later - centre).norm() > 1000.0,
        "the structure keeps moving along the group path"
    );
    for r in at(&f.rows, f.rows.last().unwrap().t_s)
        .iter()
        .filter(|r| r.vehicle != 4)
    {
        assert_eq!(r.stage, Stage::ServeB);
    }
}

#[test]
fn a_restarted_vehicle_gets_a_slot_back_and_the_hexagon_re_forms() {
    let schedule = kill(200.0, "vehicle", Some(1)) + &restart(260.0, "vehicle", Some(1));
    let config = paper_config(&schedule, &["mission.on_vehicle_loss=reform"]);
    let f = fly(&config);
    let of1: Vec<&TelemetryRow> = f.rows.iter().filter(|r| r.vehicle == 1).collect();
    assert!(of1
        .iter()
        .filter(|r| r.t_s >= 200.0 && r.t_s < 260.0)
        .all(|r| r.status == Status::Failsafe));
    assert!(of1
        .iter()
        .filter(|r| r.t_s >= 260.0)
        .all(|r| r.status == Status::Ok));
    // Pentagon after the loss, hexagon again after the restart.
    assert_eq!(f.assignments.len(), 3);
    assert_eq!(f.assignments[1].pairs.len(), 5);
    assert_eq!(f.assignments[2].pairs.len(), 6);
    let (centre, offsets, radius, epsilon) = formation(&config);
    for r in at(&f.rows, 590.0) {
        assert!(
            offsets
                .iter()
                .any(|o| (centre + o - vec2(r.vp_x_m, r.vp_y_m)).norm() < 1e-3),
            "{r:?}"
        );
    }
    let restart = f.faults.iter().find(|r| r.kind == "restart").unwrap();
    let recovered = restart.recovered_after_s.expect("the hexagon re-forms");
    assert!(recovered <= RESTART_RECOVERY_S, "{recovered}");
    assert!(eq2_holds(&at(&f.rows, 590.0), radius, epsilon));
}

#[test]
fn thirty_seconds_without_coordinator_keep_the_formation_and_the_restart_resumes_it() {
    // Down across the start of the transfer (due at 600 s): the structure waits in area A.
    let schedule = kill(580.0, "coordinator", None) + &restart(610.0, "coordinator", None);
    let config = paper_config(&schedule, &[]);
    let f = fly(&config);
    let reference = fly(&paper_config("", &[]));
    let (_, _, radius, epsilon) = formation(&config);
    for t in 580..610 {
        // Loose coupling: circling fixed centres needs nobody; the formation stays in order.
        assert!(
            eq2_holds(&at(&f.rows, t as f64), radius, epsilon),
            "t = {t}"
        );
    }
    // Up to the outage the run is the reference run, and the restart resets nothing: no new
    // assignment, no vehicle sent back to its start, the transfer starts at the restart.
    let before = |rows: &[TelemetryRow]| {
        rows.iter()
            .filter(|r| r.t_s < 600.0)
            .copied()
            .collect::<Vec<_>>()
    };
    assert_eq!(before(&f.rows), before(&reference.rows));
    assert_eq!(f.assignments, reference.assignments);
    assert!(f
        .rows
        .iter()
        .filter(|r| r.t_s > 60.0)
        .all(|r| r.stage != Stage::Start));
    let first_join = f.rows.iter().find(|r| r.stage == Stage::Join).unwrap().t_s;
    assert_eq!(first_join, 610.0);
    // Formation error stays bounded: within a quarter of the reference transfer's.
    let max_error = |rows: &[TelemetryRow]| {
        rows.iter()
            .filter(|r| r.stage == Stage::Transfer)
            .map(|r| r.tracking_error_m)
            .fold(0.0, f64::max)
    };
    assert!(
        max_error(&f.rows) <= 1.25 * max_error(&reference.rows),
        "{} vs {}",
        max_error(&f.rows),
        max_error(&reference.rows)
    );
    let restart = f
        .faults
        .iter()
        .find(|r| r.kind == "restart" && r.target == "coordinator")
        .unwrap();
    assert!(
        restart
            .recovered_after_s
            .is_some_and(|s| s <= RESTART_RECOVERY_S),
        "{restart:?}"
    );
    for r in at(&f.rows, f.rows.last().unwrap().t_s) {
        assert_eq!(r.stage, Stage::ServeB);
    }
}

#[test]
fn each_failsafe_flies_what_it_says() {
    let lost_rows = |failsafe: &str| {
        let config = paper_config(
            &kill(300.0, "vehicle", Some(3)),
            &[&format!("faults.failsafe={failsafe}")],
        );
        let f = fly(&config);
        (
            f.rows
                .into_iter()
                .filter(|r| r.vehicle == 3 && r.t_s >= 300.0)
                .collect::<Vec<_>>(),
            f.energy_j[3],
        )
    };
    // circle: a 150 m circle around a point beside the airframe.
    let (rows, _) = lost_rows("circle");
    let points: Vec<Vec2> = rows
        .iter()
        .filter(|r| r.t_s > 400.0)
        .map(|r| vec2(r.x_m, r.y_m))
        .collect();
    let centre = points.iter().sum::<Vec2>() / points.len() as f64;
    let radii: Vec<f64> = points.iter().map(|p| (p - centre).norm()).collect();
    let (lo, hi) = (
        radii.iter().cloned().fold(f64::MAX, f64::min),
        radii.iter().cloned().fold(0.0, f64::max),
    );
    assert!(
        lo > 140.0 && hi < 160.0,
        "circle radius between {lo} and {hi}"
    );
    assert!(rows
        .iter()
        .all(|r| r.status == Status::Failsafe && r.stage == Stage::Lost));
    // hold_last: the last command was the serve circle's: it keeps circling at that curvature.
    let (rows, _) = lost_rows("hold_last");
    let lat: Vec<f64> = rows.iter().map(|r| r.lat_accel_mps2).collect();
    assert!(
        lat.windows(2).all(|w| w[0] == w[1]),
        "the same command every tick"
    );
    assert!((lat[0] - 30.0f64.powi(2) / 400.0).abs() < 0.1, "{}", lat[0]);
    // remove: the airframe is out of the simulation and spends nothing more.
    let (rows, energy) = lost_rows("remove");
    assert!(rows.iter().all(|r| r.status == Status::Lost));
    assert!(
        rows.windows(2)
            .all(|w| (w[0].x_m, w[0].y_m) == (w[1].x_m, w[1].y_m)),
        "frozen"
    );
    let (_, energy_flying) = lost_rows("circle");
    assert!(
        energy < 0.5 * energy_flying,
        "{energy} J vs {energy_flying} J"
    );
}

#[test]
fn dropped_updates_stall_an_event_driven_fleet_and_periodic_re_sends_heal_it() {
    let drop = "[[faults.events]]\nt_s = 55.0\nkind = \"drop_updates\"\ntarget = \"coordinator\"\nduration_s = 10.0\nfraction = 1.0\n";
    let event_driven = fly(&paper_config(drop, &[]));
    // The assignment's laws (t = 60 s) were lost: nobody leaves its start circle until the
    // transfer's laws (t = 600 s) arrive; the formation never serves area A.
    assert!(event_driven
        .rows
        .iter()
        .filter(|r| r.t_s < 600.0)
        .all(|r| r.stage == Stage::Start));
    assert!(event_driven
        .rows
        .iter()
        .all(|r| r.stage != Stage::Transit && r.stage != Stage::ServeA));
    assert_eq!(event_driven.faults[0].kind, "drop_updates");
    // In order again, if at all, only once the transfer's laws have gathered the fleet.
    let stalled = event_driven.faults[0].recovered_after_s;
    assert!(stalled.is_none_or(|s| s > 545.0), "{stalled:?}");
    let periodic = fly(&paper_config(
        drop,
        &["updates.policy=periodic", "updates.rate_hz=0.1"],
    ));
    // The next re-send after the window (t = 70 s) carries the laws.
    let first_transit = periodic
        .rows
        .iter()
        .find(|r| r.stage == Stage::Transit)
        .unwrap()
        .t_s;
    assert_eq!(first_transit, 70.0);
    let healed = periodic.faults[0].recovered_after_s.unwrap();
    // ≈ the undisturbed transit (≈135 s from t = 55 s) plus the 10 s to the re-send.
    assert!(healed < 200.0, "{healed}");
    assert!(at(&periodic.rows, periodic.rows.last().unwrap().t_s)
        .iter()
        .all(|r| r.stage == Stage::ServeB));
}

#[test]
fn delayed_updates_arrive_late_but_arrive() {
    let delay = "[[faults.events]]\nt_s = 55.0\nkind = \"delay_updates\"\ntarget = \"vehicle\"\nid = 0\nduration_s = 10.0\nfraction = 1.0\ndelay_s = 20.0\n";
    let f = fly(&paper_config(delay, &[]));
    let transit = |v: u32| {
        f.rows
            .iter()
            .find(|r| r.vehicle == v && r.stage == Stage::Transit)
            .unwrap()
            .t_s
    };
    assert_eq!(transit(0), 80.0, "vehicle 0's assignment arrives 20 s late");
    assert_eq!(transit(1), 60.0, "the others are not delayed");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 12, ..Default::default() })]

    /// Any single loss (any vehicle, any time, with or without a restart, either policy):
    /// the run completes and every live vehicle ends serving the new area within ε.
    #[test]
    fn any_single_loss_ends_with_the_survivors_serving(vehicle in 0u32..6, t in 1u32..1100, back in proptest::option::of(1u32..200), reform in proptest::bool::ANY) {
        let mut schedule = kill(t as f64, "vehicle", Some(vehicle));
        if let Some(after) = back {
            schedule += &restart((t + after) as f64, "vehicle", Some(vehicle));
        }
        let policy = if reform { "mission.on_vehicle_loss=reform" } else { "mission.on_vehicle_loss=keep_shape" };
        let config = paper_config(&schedule, &[policy, "scenario.duration_s=1700"]);
        let f = fly(&config);
        let last = f.rows.last().unwrap().t_s;
        proptest::prop_assert_eq!(last, 1699.0);
        let (_, _, _, epsilon) = formation(&config);
        for r in at(&f.rows, last).iter().filter(|r| r.status == Status::Ok) {
            proptest::prop_assert!(r.stage == Stage::ServeB && r.tracking_error_m <= epsilon, "{:?}", r);
        }
        proptest::prop_assert!(f.rows.iter().all(|r| r.x_m.is_finite() && r.y_m.is_finite()));
    }
}

// ---------------------------------------------------------------------------------------
// Real processes.

const GENEROUS: Duration = Duration::from_secs(240);

fn write_config(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn faults_of(s: &serde_json::Value) -> Vec<FaultRecord> {
    serde_json::from_value(s["faults"].clone()).unwrap()
}

/// `uavbs run PATH --engine ipc --out OUT`, to its end.
fn fly_ipc(path: &Path, out: &Path) -> Output {
    launch(&[
        "run",
        path.to_str().unwrap(),
        "--engine",
        "ipc",
        "--out",
        out.to_str().unwrap(),
    ])
    .wait_output(GENEROUS)
}

/// Flies the config at `path` in process and over processes (into `dir/inproc`, `dir/ipc`),
/// asserts both succeed with byte-identical telemetry, and returns the two run directories
/// and that telemetry.
fn fly_both_engines(dir: &Path, path: &Path) -> (PathBuf, PathBuf, Vec<u8>) {
    let (inproc, ipc) = (dir.join("inproc"), dir.join("ipc"));
    let p = path.to_str().unwrap();
    assert!(launch(&["run", p, "--out", inproc.to_str().unwrap()])
        .wait_output(GENEROUS)
        .status
        .success());
    let out = fly_ipc(path, &ipc);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let telemetry = std::fs::read(ipc.join("telemetry.csv")).unwrap();
    assert!(
        std::fs::read(inproc.join("telemetry.csv")).unwrap() == telemetry,
        "telemetry differs between engines"
    );
    (inproc, ipc, telemetry)
}

#[test]
fn process_fleet_loses_vehicles_in_serve_and_in_transfer_like_the_reference() {
    let tmp = tempfile::tempdir().unwrap();
    let schedule = kill(300.0, "vehicle", Some(2)) + &kill(660.0, "vehicle", Some(4));
    let path = write_config(
        tmp.path(),
        &paper_text(&schedule, &["mission.on_vehicle_loss=reform"]),
    );
    // The kills land at their ticks: the process fleet flies the reference, byte for byte.
    let (inproc, ipc, b) = fly_both_engines(tmp.path(), &path);
    let (sa, sb) = (summary(&inproc), summary(&ipc));
    assert_eq!(sa["assignments"], sb["assignments"]);
    assert_eq!(
        sb["assignments"].as_array().unwrap().len(),
        3,
        "assigned, re-assigned twice"
    );
    assert_eq!(sb["completed"], true);
    let (fa, fb) = (faults_of(&sa), faults_of(&sb));
    assert_eq!(fb.len(), 2);
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(
            (x.t_s, &x.kind, &x.target, x.id, x.recovered_after_s),
            (y.t_s, &y.kind, &y.target, y.id, y.recovered_after_s)
        );
        // Detected through iceoryx2: a command overdue by 100 ms, then a node scan.
        let detected = y.detected_after_ms.unwrap();
        assert!(detected > 0.0 && detected < 30_000.0, "{y:?}");
    }
    assert!(fb[0].recovered_after_s.unwrap() <= SERVE_RECOVERY_S);
    assert!(fb[1].recovered_after_s.unwrap() <= TRANSFER_RECOVERY_S);
    // Two vehicle processes are gone: their telemetry rows say who flies the airframes.
    let text = String::from_utf8(b).unwrap();
    let status = column(&text, "status");
    let last: Vec<&str> = text.lines().rev().take(6).collect();
    assert_eq!(
        last.iter()
            .filter(|l| l.split(',').nth(status) == Some("failsafe"))
            .count(),
        2
    );
}

#[test]
fn process_fleet_restarts_a_vehicle_and_survives_thirty_seconds_without_coordinator() {
    let tmp = tempfile::tempdir().unwrap();
    let schedule = kill(200.0, "vehicle", Some(1))
        + &restart(260.0, "vehicle", Some(1))
        + &kill(580.0, "coordinator", None)
        + &restart(610.0, "coordinator", None);
    let path = write_config(tmp.path(), &paper_text(&schedule, &[]));
    let (inproc, ipc, _) = fly_both_engines(tmp.path(), &path);
    let s = summary(&ipc);
    let faults = faults_of(&s);
    let kinds: Vec<(&str, &str)> = faults
        .iter()
        .map(|f| (f.kind.as_str(), f.target.as_str()))
        .collect();
    assert_eq!(
        kinds,
        vec![
            ("kill", "vehicle"),
            ("restart", "vehicle"),
            ("kill", "coordinator"),
            ("restart", "coordinator")
        ]
    );
    // The restarted processes were taken back (detected_after_ms of a restart: spawn to rejoin).
    assert!(
        faults.iter().all(|f| f.detected_after_ms.is_some()),
        "{faults:?}"
    );
    // Every fault recovered, as in the reference (whose bounds the in-process tests check).
    let reference = faults_of(&summary(&inproc));
    for (x, y) in reference.iter().zip(&faults) {
        assert_eq!(
            (x.t_s, &x.kind, x.recovered_after_s),
            (y.t_s, &y.kind, y.recovered_after_s)
        );
        assert!(y.recovered_after_s.is_some(), "{y:?}");
    }
    // The restarted coordinator resumed: its report carries the assignments of the first one.
    assert_eq!(s["assignments"], summary(&inproc)["assignments"]);
    let log = std::fs::read_to_string(ipc.join("logs/coordinator.log")).unwrap();
    assert!(log.contains("resumed from the snapshot"), "{log}");
    let logs = std::fs::read_dir(ipc.join("logs")).unwrap().count();
    assert_eq!(
        logs, 8,
        "a restarted process appends to its predecessor's log"
    );
}

#[test]
fn uavbs_fault_kills_and_restarts_processes_of_a_running_fleet() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("rt");
    let r = run.to_str().unwrap();
    let fleet = launch_realtime("25", &["--set", "scenario.duration_s=400", "--out", r]);
    wait_until_flying(&run);
    // Arguments that cannot work are refused with exit code 2 and a message that says why.
    for (args, says) in [
        (
            vec!["fault", "kill", "vehicle", "--run-dir", r],
            "needs its id",
        ),
        (
            vec!["fault", "kill", "vehicle", "6", "--run-dir", r],
            "out of range",
        ),
        (
            vec!["fault", "restart", "plant", "--run-dir", r],
            "cannot be restarted",
        ),
        (
            vec!["fault", "kill", "coordinator", "3", "--run-dir", r],
            "only `vehicle` takes an id",
        ),
        (
            vec![
                "fault",
                "kill",
                "vehicle",
                "1",
                "--run-dir",
                tmp.path().to_str().unwrap(),
            ],
            "no running fleet",
        ),
    ] {
        let out = uavbs(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    let out = uavbs(&["fault", "kill", "vehicle", "3", "--run-dir", r]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("killed vehicle-3"));
    // A live process cannot be restarted; a dead one cannot be killed.
    let out = uavbs(&["fault", "kill", "vehicle", "3", "--run-dir", r]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::thread::sleep(Duration::from_millis(1500));
    let out = uavbs(&["fault", "restart", "vehicle", "3", "--run-dir", r]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = uavbs(&["fault", "restart", "vehicle", "3", "--run-dir", r]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("still running"));
    let out = fleet.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&run);
    assert_eq!(s["completed"], true);
    let faults = faults_of(&s);
    let kill = faults
        .iter()
        .find(|f| f.kind == "kill" && f.id == Some(3))
        .unwrap_or_else(|| panic!("{faults:?}"));
    let detected = kill.detected_after_ms.unwrap();
    assert!(detected > 0.0 && detected < 30_000.0, "{kill:?}");
    let restart = faults
        .iter()
        .find(|f| f.kind == "restart" && f.id == Some(3))
        .unwrap();
    assert!(restart.detail.contains("taken back"), "{restart:?}");
    // Vehicle 3 flew on its failsafe between the kill and its return, then on its own again.
    let text = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    let (vehicle, status) = (column(&text, "vehicle"), column(&text, "status"));
    let statuses: Vec<&str> = text
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(vehicle) == Some("3"))
        .map(|l| l.split(',').nth(status).unwrap())
        .collect();
    let first_failsafe = statuses.iter().position(|s| *s == "failsafe").unwrap();
    let back = first_failsafe
        + statuses[first_failsafe..]
            .iter()
            .position(|s| *s == "ok")
            .unwrap();
    assert!(statuses[back..].iter().all(|s| *s == "ok"));
}

#[test]
fn when_the_plant_dies_every_process_exits_within_two_seconds() {
    let tmp = tempfile::tempdir().unwrap();
    let path = write_config(tmp.path(), &paper_text(&kill(300.0, "plant", None), &[]));
    let run = tmp.path().join("run");
    let out = fly_ipc(&path, &run);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("the plant died"), "{stderr}");
    // The launcher's own timestamps: when the plant was reaped, when each other process went.
    let fleet = uavbs::fleet::processes::files::FleetFile::read(&run).unwrap();
    let plant = fleet.exits.iter().find(|e| e.name == "plant").unwrap();
    assert_eq!(plant.status, "signal 9");
    let others: Vec<_> = fleet.exits.iter().filter(|e| e.name != "plant").collect();
    assert_eq!(others.len(), 7, "{:?}", fleet.exits);
    for e in &others {
        assert!(
            !e.expected,
            "{} exited by itself, not stopped by the launcher",
            e.name
        );
        assert_eq!(e.status, "exit 1", "{} says why it exits", e.name);
        assert!(
            e.at_ms - plant.at_ms <= 2000.0,
            "{} exited {} ms after the plant",
            e.name,
            e.at_ms - plant.at_ms
        );
    }
    let log = std::fs::read_to_string(run.join("logs/vehicle-0.log")).unwrap();
    assert!(
        log.contains("the plant") && log.contains("is gone"),
        "{log}"
    );
    // Nothing lost: parseable telemetry up to the last completed tick, a summary that says the
    // run was cut short and names the plant's death.
    let s = summary(&run);
    assert_eq!(s["completed"], false);
    let faults = faults_of(&s);
    let death = faults.iter().find(|f| f.target == "plant").unwrap();
    assert_eq!(death.kind, "kill");
    assert!(death.detected_after_ms.unwrap() <= 2000.0);
    let text = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!((lines.len() - 1) % 6, 0, "whole ticks only");
    assert_eq!(lines.last().unwrap().split(',').next().unwrap(), "299.0");
    // No orphans.
    for e in fleet.exits {
        // SAFETY: signal 0 only checks existence.
        assert_ne!(
            unsafe { libc::kill(e.pid as libc::pid_t, 0) },
            0,
            "{} (pid {}) still runs",
            e.name,
            e.pid
        );
    }
}

/// The directories that hold a run's iceoryx2 files.
fn ipc_dirs() -> Vec<PathBuf> {
    let root = uavbs::engine::ipc::private_root();
    vec![
        PathBuf::from("/dev/shm"),
        root.join("nodes"),
        root.join("services"),
        root,
    ]
}

fn leftovers(run_id: &str) -> usize {
    let prefix = format!("uavbs_{run_id}_");
    ipc_dirs()
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flat_map(|entries| entries.flatten())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .count()
}

#[test]
fn a_fleet_killed_with_sigkill_leaves_nothing_that_stops_the_next_launch() {
    let tmp = tempfile::tempdir().unwrap();
    let doomed = tmp.path().join("doomed");
    let launcher = launch_realtime("20", &["--out", doomed.to_str().unwrap()]);
    let _cleanup = FleetGuard(doomed.clone());
    wait_until_flying(&doomed);
    let fleet = uavbs::fleet::processes::files::FleetFile::read(&doomed).unwrap();
    assert_eq!(fleet.processes.len(), 8);
    // The whole fleet at once: launcher and every process, no chance to clean anything.
    sigkill(launcher.pid());
    for pid in fleet.processes.values() {
        sigkill(*pid);
    }
    drop(launcher);
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        leftovers(&fleet.run_id) > 0,
        "SIGKILL leaves iceoryx2 resources behind"
    );
    // The next launch works without manual cleanup, and sweeps the dead fleet's leftovers once
    // they are a few seconds old.
    std::thread::sleep(Duration::from_secs(6));
    let (next, reference) = (tmp.path().join("next"), tmp.path().join("reference"));
    let out =
        launch(&["run", "--engine", "ipc", "--out", next.to_str().unwrap()]).wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(launch(&["run", "--out", reference.to_str().unwrap()])
        .wait_output(GENEROUS)
        .status
        .success());
    assert!(
        std::fs::read(next.join("telemetry.csv")).unwrap()
            == std::fs::read(reference.join("telemetry.csv")).unwrap()
    );
    assert_eq!(
        leftovers(&fleet.run_id),
        0,
        "the dead fleet's resources were swept"
    );
    // The cut-short run still has a parseable telemetry file and a summary that says so.
    assert_eq!(summary(&doomed)["completed"], false);
    let text = std::fs::read_to_string(doomed.join("telemetry.csv")).unwrap();
    let columns = text.lines().next().unwrap().split(',').count();
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.split(',').count() == columns),
        "every row is whole"
    );
}

#[test]
fn a_rogue_publisher_is_refused_and_corrupted_messages_are_counted_and_ignored() {
    use uavbs::engine::ipc::{Endpoint, RunScope};
    use uavbs::fleet::processes::{Channels, CMD_WAKE, READY, REJOIN};
    use uavbs::roles::messages::*;
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("rt");
    let fleet_proc = launch_realtime(
        "25",
        &[
            "--set",
            "scenario.duration_s=300",
            "--out",
            run.to_str().unwrap(),
        ],
    );
    wait_until_flying(&run);
    let fleet = uavbs::fleet::processes::files::FleetFile::read(&run).unwrap();
    let scope = RunScope::new(&fleet.run_id).unwrap();
    // The run's IPC resources are the owner's only, iceoryx2's per-domain management
    // segment (`…global_mgmt`) included.
    let prefix = format!("uavbs_{}_", fleet.run_id);
    let mut checked = 0;
    for dir in ipc_dirs() {
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if !name.starts_with(&prefix) {
                continue;
            }
            let mode =
                std::os::unix::fs::PermissionsExt::mode(&entry.metadata().unwrap().permissions());
            assert_eq!(
                mode & 0o077,
                0,
                "{}/{name} has mode {mode:o}",
                dir.display()
            );
            checked += 1;
        }
    }
    assert!(checked > 20, "only {checked} files of the run found");
    let rogue = Endpoint::new(&scope, "rogue").unwrap();
    let channels = Channels {
        vehicles: fleet.vehicles,
    };
    // Only the coordinator speaks on vp/i, only the plant on state/i and clock.
    let refused = rogue.publisher::<VirtualPointMsg>(&Channels::vp(0), channels.sole_publisher());
    assert!(
        refused.is_err(),
        "a second virtual-point publisher must be refused"
    );
    assert!(rogue
        .publisher::<StateMsg>(&Channels::state(0), channels.sole_publisher())
        .is_err());
    assert!(rogue
        .publisher::<ClockMsg>(uavbs::fleet::processes::CLOCK, channels.sole_publisher())
        .is_err());
    // Every vehicle's command lane has its publisher: a rogue cannot add one (the reasons a
    // corrupted command is refused for are unit-tested in src/roles/failsafe.rs).
    for i in 0..fleet.vehicles as u32 {
        assert!(rogue
            .lane_publisher::<CommandMsg>(
                &Channels::cmd(i),
                channels.sole_publisher(),
                CMD_WAKE,
                channels.cmd_wake()
            )
            .is_err());
    }
    const EACH: u64 = 5;
    let mut ready = rogue
        .publisher::<ReadyMsg>(READY, channels.many_to_one())
        .unwrap();
    let mut rejoin = rogue
        .publisher::<RejoinMsg>(REJOIN, channels.many_to_one())
        .unwrap();
    for k in 0..EACH {
        ready
            .send(&ReadyMsg {
                header: Header::new(500, k, 0),
                id: 500,
                _reserved: 0,
            })
            .unwrap();
        rejoin
            .send(&RejoinMsg {
                header: Header::new(3, k, 0),
                id: 4,
                pid: 1,
            })
            .unwrap();
    }
    // The plant reads announcements once per tick; samples go with their publisher.
    std::thread::sleep(Duration::from_millis(500));
    drop((ready, rejoin, rogue));
    let out = fleet_proc.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plant: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("processes/plant.json")).unwrap())
            .unwrap();
    let reasons = &plant["rejected_by_reason"];
    for reason in ["rejoin", "ready"] {
        assert!(
            reasons[reason].as_u64().unwrap_or(0) >= EACH,
            "{reason}: {reasons}"
        );
    }
    // Nothing was applied: no vehicle was declared lost or taken back, the run completed.
    let s = summary(&run);
    assert_eq!(s["completed"], true);
    assert!(faults_of(&s).is_empty(), "{}", s["faults"]);
}

/// The position of column `name` in the header of telemetry `text`.
#[track_caller]
fn column(text: &str, name: &str) -> usize {
    let header = text.lines().next().expect("a header line");
    header
        .split(',')
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("telemetry has no column `{name}`: {header}"))
}

/// Whether the run in `dir` survived: it completed, and every vehicle that flies itself at the
/// end serves the new area within ε.
fn survived(out: &Output, dir: &Path) -> bool {
    out.status.success() && {
        let text = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
        let (status, stage, error) = (
            column(&text, "status"),
            column(&text, "stage"),
            column(&text, "tracking_error_m"),
        );
        let last: Vec<Vec<&str>> = text
            .lines()
            .rev()
            .take(6)
            .map(|l| l.split(',').collect())
            .collect();
        last.iter()
            .filter(|f| f[status] == "ok")
            .all(|f| f[stage] == "serve_b" && f[error].parse::<f64>().unwrap() <= 10.0)
    }
}

/// Kills random vehicles across many process fleets and prints survived/total. Two kinds of
/// runs: lockstep fleets whose `[faults]` schedule kills (and sometimes restarts) 1–3 random
/// vehicles at random times (`SOAK_RUNS`, default 20), and realtime fleets (100× real time)
/// whose vehicle processes the test itself SIGKILLs at random wall-clock moments, restarting
/// some with `uavbs fault restart` (`SOAK_ASYNC_RUNS`, default 5). A run survives when it
/// completes and every vehicle that flies itself at the end serves the new area within ε.
///
/// `SOAK_RUNS=30 SOAK_ASYNC_RUNS=10 cargo test --profile release-tests --test faults -- --ignored soak --nocapture`
#[test]
#[ignore]
fn soak_random_vehicle_kills_across_many_runs() {
    use rand::{Rng, SeedableRng};
    let env = |name: &str, default: usize| {
        std::env::var(name)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (runs, async_runs) = (env("SOAK_RUNS", 20), env("SOAK_ASYNC_RUNS", 5));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let tmp = tempfile::tempdir().unwrap();
    let (mut ok_runs, mut kills) = (0, 0);
    for run in 0..runs {
        let mut schedule = String::new();
        let victims = rng.gen_range(1..=3);
        let mut ids: Vec<u32> = (0..6).collect();
        for _ in 0..victims {
            let id = ids.remove(rng.gen_range(0..ids.len()));
            let t = rng.gen_range(1..1100) as f64;
            schedule += &kill(t, "vehicle", Some(id));
            kills += 1;
            if rng.gen_bool(0.5) {
                schedule += &restart(t + rng.gen_range(5..150) as f64, "vehicle", Some(id));
            }
        }
        let policy = if rng.gen_bool(0.5) {
            "mission.on_vehicle_loss=reform"
        } else {
            "mission.on_vehicle_loss=keep_shape"
        };
        let dir = tmp.path().join(format!("run-{run}"));
        std::fs::create_dir_all(&dir).unwrap();
        let path = write_config(
            &dir,
            &paper_text(&schedule, &[policy, "scenario.duration_s=1700"]),
        );
        let out_dir = dir.join("out");
        let out = fly_ipc(&path, &out_dir);
        if survived(&out, &out_dir) {
            ok_runs += 1;
        } else {
            eprintln!(
                "run {run} did not survive: {}\n{schedule}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    let (mut async_ok, mut async_kills) = (0, 0);
    for run in 0..async_runs {
        let dir = tmp.path().join(format!("async-{run}"));
        let d = dir.to_str().unwrap().to_string();
        let fleet = launch_realtime("100", &["--set", "scenario.duration_s=1700", "--out", &d]);
        let _cleanup = FleetGuard(dir.clone());
        wait_until_flying(&dir);
        let mut ids: Vec<u32> = (0..6).collect();
        for _ in 0..rng.gen_range(1..=3) {
            std::thread::sleep(Duration::from_millis(rng.gen_range(200..3000)));
            let id = ids.remove(rng.gen_range(0..ids.len()));
            let name = format!("vehicle-{id}");
            let Some(pid) = uavbs::fleet::processes::files::FleetFile::read(&dir)
                .ok()
                .and_then(|f| f.processes.get(&name).copied())
            else {
                continue;
            };
            sigkill(pid);
            async_kills += 1;
            if rng.gen_bool(0.5) {
                std::thread::sleep(Duration::from_millis(rng.gen_range(100..1500)));
                let out = uavbs(&[
                    "fault",
                    "restart",
                    "vehicle",
                    &id.to_string(),
                    "--run-dir",
                    &d,
                ]);
                assert!(
                    out.status.success(),
                    "{}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
        }
        let out = fleet.wait_output(GENEROUS);
        if survived(&out, &dir) {
            async_ok += 1;
        } else {
            eprintln!(
                "async run {run} did not survive: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    println!("soak: scheduled kills survived {ok_runs}/{runs} runs ({kills} vehicle kills)");
    println!("soak: SIGKILLs at random moments survived {async_ok}/{async_runs} runs ({async_kills} vehicle kills)");
    assert_eq!((ok_runs, async_ok), (runs, async_runs));
}
