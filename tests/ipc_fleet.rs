//! The distributed runtime with real processes: the launcher spawns plant, coordinator and one
//! process per vehicle. No wall-clock asserts; every child is cleaned up by the launcher (and the
//! launcher itself is killed on drop if a test fails while it runs).
mod common;

use common::binaries::{bin, check_run, summary};
use common::process::{launch, launch_realtime};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const GENEROUS: Duration = Duration::from_secs(240);

#[test]
fn lockstep_fleet_matches_the_in_process_engine_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let (inproc, ipc) = (tmp.path().join("inproc"), tmp.path().join("ipc"));
    let out = launch(&["run", "--out", inproc.to_str().unwrap()]).wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = launch(&[
        "run",
        "--engine",
        "ipc",
        "--mode",
        "lockstep",
        "--out",
        ipc.to_str().unwrap(),
    ])
    .wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let a = std::fs::read(inproc.join("telemetry.csv")).unwrap();
    let b = std::fs::read(ipc.join("telemetry.csv")).unwrap();
    assert!(
        a.len() > 100_000,
        "telemetry of the paper scenario is substantial ({} bytes)",
        a.len()
    );
    assert!(a == b, "telemetry differs between engines");
    let (sa, sb) = (summary(&inproc), summary(&ipc));
    for key in [
        "assignments",
        "stages",
        "formation",
        "loose_coupling",
        "energy_j",
        "distance_m",
        "ticks",
        "sim_time_s",
    ] {
        assert_eq!(sa[key], sb[key], "summary.{key} differs between engines");
    }
    // Every message is counted once, by its sender, in both engines.
    for class in ["coordination", "sensor_actuator", "clock"] {
        assert_eq!(
            sa["messages"][class]["count"], sb["messages"][class]["count"],
            "messages.{class}.count"
        );
    }
    assert_eq!(sb["engine"], "ipc");
    assert_eq!(sb["completed"], true);
    // Latency comes from real cross-process sends: positive and ordered.
    for class in ["coordination", "sensor_actuator"] {
        let l = &sb["latency_ns"][class];
        let (p50, p99, max) = (
            l["p50"].as_u64().unwrap(),
            l["p99"].as_u64().unwrap(),
            l["max"].as_u64().unwrap(),
        );
        assert!(p50 > 0 && p50 <= p99 && p99 <= max, "{class}: {l}");
    }
    check_run(&ipc, true);
    // One log per process.
    let logs: Vec<_> = std::fs::read_dir(ipc.join("logs")).unwrap().collect();
    assert_eq!(logs.len(), 6 + 2);
}

/// Counts live processes whose executable is `name` and whose command line names `run_dir`.
fn count_processes(name: &str, run_dir: &Path) -> usize {
    let needle = run_dir.to_str().unwrap();
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok())
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .filter(|cmd| {
            let args: Vec<String> = cmd
                .split(|b| *b == 0)
                .map(|s| String::from_utf8_lossy(s).into_owned())
                .collect();
            args.first().is_some_and(|a| a.ends_with(name))
                && args.iter().any(|a| a.contains(needle))
        })
        .count()
}

#[test]
fn fleet_runs_one_real_process_per_vehicle_and_two_fleets_stay_apart() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    // A realtime fleet lives long enough to be counted; a lockstep one runs beside it.
    let slow = launch_realtime("100", &["--out", a.to_str().unwrap()]);
    let fast = launch(&["run", "--engine", "ipc", "--out", b.to_str().unwrap()]);
    let deadline = Instant::now() + Duration::from_secs(60);
    // The launcher starts the coordinator, the vehicles, then the plant: count once all are up
    // (the realtime fleet flies for seconds after that).
    let mut seen = (0, 0, 0);
    while Instant::now() < deadline {
        let dir = a.canonicalize().unwrap_or(a.clone());
        seen = (
            count_processes("uavbs-vehicle", &dir),
            count_processes("uavbs-plant", &dir),
            count_processes("uavbs-coordinator", &dir),
        );
        if seen == (6, 1, 1) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        seen,
        (6, 1, 1),
        "(vehicle, plant, coordinator) processes: one vehicle process per UAV of the fleet"
    );
    let out_fast = fast.wait_output(GENEROUS);
    assert!(
        out_fast.status.success(),
        "{}",
        String::from_utf8_lossy(&out_fast.stderr)
    );
    let out_slow = slow.wait_output(GENEROUS);
    assert!(
        out_slow.status.success(),
        "{}",
        String::from_utf8_lossy(&out_slow.stderr)
    );
    let (sa, sb) = (summary(&a), summary(&b));
    // Independent and correct: each fleet has its own complete run, and the lockstep one is
    // the deterministic reference result.
    assert_eq!(sa["ticks"], sb["ticks"]);
    assert_eq!(sa["assignments"][0]["pairs"], sb["assignments"][0]["pairs"]);
    assert_eq!(
        sa["messages"]["coordination"]["count"], 18,
        "3 law changes × 6 vehicles"
    );
    assert_eq!(sb["messages"]["coordination"]["count"], 18);
    assert_eq!(sa["mode"], "realtime");
    assert!(sa["deadline_misses"].as_u64().is_some());
    let inproc = tmp.path().join("ref");
    assert!(launch(&["run", "--out", inproc.to_str().unwrap()])
        .wait_output(GENEROUS)
        .status
        .success());
    assert!(
        std::fs::read(b.join("telemetry.csv")).unwrap()
            == std::fs::read(inproc.join("telemetry.csv")).unwrap()
    );
    // All children are gone once the launchers have returned.
    assert_eq!(
        count_processes("uavbs-vehicle", &a.canonicalize().unwrap()),
        0
    );
    assert_eq!(
        count_processes("uavbs-vehicle", &b.canonicalize().unwrap()),
        0
    );
}

#[test]
fn role_binaries_refuse_bad_arguments_with_exit_code_2() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_str().unwrap();
    let cases: Vec<(String, Vec<&str>)> = vec![
        (
            "uavbs-vehicle".into(),
            vec!["--run-id", "x", "--run-dir", dir],
        ),
        (
            "uavbs-vehicle".into(),
            vec!["--run-id", "x", "--run-dir", dir, "--id", "minus-one"],
        ),
        ("uavbs-plant".into(), vec!["--run-id", "x"]),
        (
            "uavbs-plant".into(),
            vec!["--run-id", "x", "--run-dir", dir, "--speed", "-3"],
        ),
        (
            "uavbs-coordinator".into(),
            vec!["--run-id", "x", "--run-dir", dir],
        ),
        (
            "uavbs-vehicle".into(),
            vec!["--run-id", "x", "--run-dir", dir, "--id", "0"],
        ),
    ];
    for (name, args) in cases {
        let out = Command::new(bin(&name)).args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name} {args:?}: {stderr}");
        assert!(
            !stderr.contains("panicked"),
            "{name} {args:?} panicked: {stderr}"
        );
        assert!(
            stderr.len() > 20,
            "{name} {args:?} says what is wrong: {stderr}"
        );
    }
    // A config in the run directory, but a vehicle id beyond the fleet.
    std::fs::write(
        tmp.path().join("config.toml"),
        uavbs::core::config::PAPER_HEXAGON_TOML,
    )
    .unwrap();
    let out = Command::new(bin("uavbs-vehicle"))
        .args(["--run-id", "x", "--run-dir", dir, "--id", "6"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("out of range"));
}

/// A fleet of 150 vehicle processes starts, flies and shuts down, and every count is exact.
/// Before the liveness scans were staggered and iceoryx2's own node scans turned off, a fleet
/// of 200 took over a minute to start (and 500 never did): this would then fail on its
/// deadline rather than pass slowly.
#[test]
fn a_fleet_of_150_vehicle_processes_flies_with_exact_counts() {
    const VEHICLES: usize = 150;
    const TICKS: u64 = 40;
    let tmp = tempfile::tempdir().unwrap();
    let config = uavbs::bench::fleet::fleet_config(VEHICLES, TICKS).unwrap();
    let file = tmp.path().join("fleet.toml");
    std::fs::write(&file, uavbs::core::config::to_toml(&config)).unwrap();
    let dir = tmp.path().join("run");
    let out = launch(&[
        "run",
        "--engine",
        "ipc",
        "--no-report",
        "--out",
        dir.to_str().unwrap(),
        file.to_str().unwrap(),
    ])
    .wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&dir);
    assert_eq!(s["completed"], true);
    assert_eq!(s["ticks"], TICKS);
    // Every vehicle's state each tick, and its command back.
    assert_eq!(
        s["messages"]["sensor_actuator"]["count"],
        2 * VEHICLES as u64 * TICKS
    );
    let reports = std::fs::read_dir(dir.join("processes"))
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            let name = name.to_string_lossy();
            name.starts_with("vehicle-") && name.ends_with(".json")
        })
        .count();
    assert_eq!(reports, VEHICLES);
    check_run(&dir, true);
}

/// A child that logs far more than a pipe holds while the test is busy elsewhere still runs to
/// its end and its whole stderr comes back (a blocked child would time out instead).
#[test]
fn a_guarded_child_that_logs_more_than_a_pipe_holds_is_waited_for() {
    let mut command = Command::new("sh");
    command
        .args([
            "-c",
            "head -c 1000000 /dev/zero | tr '\\0' x >&2; echo done",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let child = common::process::Guard::spawn(&mut command);
    std::thread::sleep(Duration::from_millis(500));
    let out = child.wait_output(Duration::from_secs(60));
    assert!(out.status.success());
    assert_eq!(out.stderr.len(), 1_000_000);
    assert_eq!(out.stdout, b"done\n");
}
