//! `uavbs run --engine net --mode realtime` with `[[faults.hosts]]`: the launcher applies each
//! host fault on the wall clock (an air host killed, the ground host killed and started again,
//! an air host partitioned on test hosts) and summary.json records it with its detection and
//! recovery. Real processes; the figures asserted come from the run directory, never from the
//! test's wall clock.
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::binaries::{check_run, stderr, summary, UAVBS};
use common::process::guarded_uavbs;
use common::testbeds::test_hosts_available;

/// Generous: three hosts on a loaded 2-core machine.
const PATIENCE: Duration = Duration::from_secs(400);
/// A shorter mission than the paper's (assignment at 60 s, transfer at 200 s, 60 s in area
/// B): 487 s simulated, about 25 s of wall time at 20×.
const SHORTER: [&str; 2] = ["mission.transfer_at_s=200", "mission.serve_b_duration_s=60"];

/// The scenario with the shorter mission and `faults` (TOML tables) appended, in `dir`.
fn write_config(dir: &Path, faults: &str) -> PathBuf {
    let mut args = vec!["config", "show"];
    for s in SHORTER {
        args.extend(["--set", s]);
    }
    let shown = Command::new(UAVBS).args(&args).output().unwrap();
    assert!(shown.status.success(), "{}", stderr(&shown));
    let mut toml = String::from_utf8(shown.stdout).unwrap();
    toml.push('\n');
    toml.push_str(faults);
    let path = dir.join("fleet.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

fn uavbs(args: &[&str]) -> Output {
    guarded_uavbs(args, PATIENCE)
}

/// A realtime net run of `config` on two air hosts of three vehicles each into `out`.
fn realtime_run(config: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        config.to_str().unwrap(),
        "--engine",
        "net",
        "--mode",
        "realtime",
        "--hosts",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--no-report",
    ];
    args.extend_from_slice(extra);
    uavbs(&args)
}

/// A realtime run at 20× on 127.0.0.1 (lease 2 s) of the shorter mission with `faults`,
/// checked against the run-directory contract; its directory and summary.json.
fn loopback_run(dir: &Path, faults: &str) -> (PathBuf, serde_json::Value) {
    let config = write_config(dir, faults);
    let out = dir.join("run");
    let run = realtime_run(
        &config,
        &out,
        &["--speed", "20", "--lease", "2", "--net-hosts", "loopback"],
    );
    assert!(run.status.success(), "{}", stderr(&run));
    check_run(&out, false);
    let s = summary(&out);
    (out, s)
}

/// Each vehicle's last simulated time in telemetry.csv.
fn last_t_s(run: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let t = head.iter().position(|c| *c == "t_s").unwrap();
    let v = head.iter().position(|c| *c == "vehicle").unwrap();
    let mut last = vec![f64::NAN; 6];
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        last[fields[v].parse::<usize>().unwrap()] = fields[t].parse().unwrap();
    }
    last
}

fn faults_of(s: &serde_json::Value) -> Vec<serde_json::Value> {
    s["faults"].as_array().cloned().unwrap_or_default()
}

#[test]
fn an_air_host_killed_in_the_run_is_lost_its_vehicles_leave_and_the_rest_reform() {
    let dir = tempfile::tempdir().unwrap();
    let (out, s) = loopback_run(
        dir.path(),
        "[[faults.hosts]]\nt_s = 120.0\nhost = \"air-2\"\nkind = \"kill\"\n",
    );
    assert_eq!(s["engine"], "net");
    assert_eq!(s["mode"], "realtime");
    let faults = faults_of(&s);
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    assert_eq!(
        (f["kind"].as_str(), f["target"].as_str()),
        (Some("kill_host"), Some("host"))
    );
    assert_eq!(f["t_s"], 120.0);
    // A killed process's links close at once: seen in well under a lease.
    let detected = f["detected_after_ms"].as_f64().expect("detected");
    assert!((0.0..2000.0).contains(&detected), "{f}");
    assert!(f["recovered_after_s"].as_f64().is_some(), "{f}");
    assert!(
        f["detail"].as_str().unwrap().contains("vehicles [3, 4, 5]"),
        "{f}"
    );
    // The start's assignment, then the three survivors' re-form right after the loss.
    let assignments = s["assignments"].as_array().unwrap();
    assert_eq!(assignments.len(), 2, "{assignments:?}");
    let reform_s = assignments[1]["t_s"].as_f64().unwrap();
    assert!((120.0..125.0).contains(&reform_s), "{reform_s}");
    assert_eq!(assignments[1]["pairs"].as_array().unwrap().len(), 3);
    // air-2's vehicles leave telemetry.csv where their host died; air-1's fly to the end.
    let last = last_t_s(&out);
    let end = s["sim_time_s"].as_f64().unwrap();
    for (v, &t) in last.iter().enumerate() {
        match v {
            0..=2 => assert!((t - end).abs() < 1.5, "vehicle {v} ends at {t}"),
            _ => assert!((119.0..=122.0).contains(&t), "vehicle {v} ends at {t}"),
        }
    }
}

#[test]
fn the_ground_host_killed_and_restarted_in_the_run_takes_the_fleet_back() {
    let dir = tempfile::tempdir().unwrap();
    let (out, s) = loopback_run(
        dir.path(),
        "[[faults.hosts]]\nt_s = 100.0\nhost = \"ground\"\nkind = \"kill\"\n\n\
         [[faults.hosts]]\nt_s = 140.0\nhost = \"ground\"\nkind = \"restart\"\n",
    );
    let faults = faults_of(&s);
    let kinds: Vec<&str> = faults.iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["kill_host", "restart"], "{faults:?}");
    for f in &faults {
        assert_eq!(f["target"], "host");
        let detected = f["detected_after_ms"].as_f64().expect("detected");
        assert!((0.0..=60_000.0).contains(&detected), "{f}");
    }
    assert!(
        faults[0]["detail"]
            .as_str()
            .unwrap()
            .contains("lost by the air hosts"),
        "{}",
        faults[0]
    );
    // The restarted coordinator resumed from its checkpoint (the start's assignment) and
    // lost nobody; every vehicle flew the whole mission and transferred to area B.
    assert_eq!(s["assignments"].as_array().unwrap().len(), 1);
    let end = s["sim_time_s"].as_f64().unwrap();
    assert!(last_t_s(&out).iter().all(|t| (t - end).abs() < 1.5));
    let text = std::fs::read_to_string(out.join("telemetry.csv")).unwrap();
    let serving_b = text
        .lines()
        .filter(|l| l.contains(",serve_b,"))
        .filter_map(|l| l.split(',').nth(1))
        .collect::<std::collections::BTreeSet<_>>();
    assert_eq!(serving_b.len(), 6, "vehicles serving area B: {serving_b:?}");
    let ground: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("hosts/ground/node.json")).unwrap())
            .unwrap();
    assert_eq!(ground["realtime"]["restarted"], true, "{ground}");
    let first_s = ground["realtime"]["first_tick"].as_f64().unwrap();
    assert!(
        first_s >= 140.0,
        "the restarted host took over at tick {first_s}"
    );
}

#[test]
fn a_partitioned_air_host_is_lost_and_taken_back_on_test_hosts() {
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(
        dir.path(),
        "[[faults.hosts]]\nt_s = 100.0\nhost = \"air-2\"\nkind = \"partition\"\nduration_s = 30.0\n",
    );
    let out = dir.path().join("run");
    // 30 s simulated at 10× is 3 s of silence: three leases.
    let run = realtime_run(&config, &out, &["--speed", "10", "--lease", "1"]);
    assert!(run.status.success(), "{}", stderr(&run));
    check_run(&out, false);
    let s = summary(&out);
    assert_eq!(s["testbed"]["hosts"].as_array().unwrap().len(), 3);
    let faults = faults_of(&s);
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    assert_eq!(
        (f["kind"].as_str(), f["t_s"].as_f64()),
        (Some("partition"), Some(100.0))
    );
    // About a lease of silence, give or take a keep-alive period and two busy cores.
    let detected = f["detected_after_ms"].as_f64().expect("detected");
    assert!((500.0..=4000.0).contains(&detected), "{f}");
    let detail = f["detail"].as_str().unwrap();
    assert!(detail.contains("lost by the coordinator"), "{detail}");
    assert!(detail.contains("restored at 130 s, taken back"), "{detail}");
    // The start, the three left re-formed, all six re-formed with air-2 back.
    let pairs: Vec<usize> = s["assignments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["pairs"].as_array().unwrap().len())
        .collect();
    assert_eq!(pairs, [6, 3, 6]);
    // A partitioned host keeps flying: every vehicle's rows reach the end.
    let end = s["sim_time_s"].as_f64().unwrap();
    assert!(last_t_s(&out).iter().all(|t| (t - end).abs() < 1.5));
}

#[test]
fn host_faults_are_refused_where_they_cannot_be_applied() {
    let dir = tempfile::tempdir().unwrap();
    let refused = |faults: &str, args: &[&str]| -> String {
        let config = write_config(dir.path(), faults);
        let mut all = vec!["run", config.to_str().unwrap(), "--no-report", "--out"];
        let out = dir.path().join("refused");
        all.push(out.to_str().unwrap());
        all.extend_from_slice(args);
        let run = uavbs(&all);
        assert!(!run.status.success(), "{args:?} ran");
        let _ = std::fs::remove_dir_all(&out);
        stderr(&run)
    };
    let kill = "[[faults.hosts]]\nt_s = 100.0\nhost = \"air-1\"\nkind = \"kill\"\n";
    let lockstep = refused(kill, &["--engine", "net", "--net-hosts", "loopback"]);
    assert!(
        lockstep.contains("faults.hosts") && lockstep.contains("--mode realtime"),
        "{lockstep}"
    );
    for engine in ["inproc", "ipc"] {
        let one_host = refused(kill, &["--engine", engine]);
        assert!(
            one_host.contains("faults.hosts")
                && one_host.contains(&format!("--engine {engine} cannot apply")),
            "{one_host}"
        );
    }
    let realtime_loopback = [
        "--engine",
        "net",
        "--mode",
        "realtime",
        "--net-hosts",
        "loopback",
    ];
    let partition = refused(
        "[[faults.hosts]]\nt_s = 100.0\nhost = \"air-1\"\nkind = \"partition\"\nduration_s = 5.0\n",
        &realtime_loopback,
    );
    assert!(
        partition.contains("a partition needs test hosts"),
        "{partition}"
    );
    let air_restart = refused(
        &format!("{kill}\n[[faults.hosts]]\nt_s = 150.0\nhost = \"air-1\"\nkind = \"restart\"\n"),
        &realtime_loopback,
    );
    assert!(
        air_restart.contains("faults.hosts[1].kind")
            && air_restart.contains("only the ground host"),
        "{air_restart}"
    );
    let unknown = refused(
        "[[faults.hosts]]\nt_s = 100.0\nhost = \"air-7\"\nkind = \"kill\"\n",
        &realtime_loopback,
    );
    assert!(
        unknown.contains("faults.hosts[0].host") && unknown.contains("air-7"),
        "{unknown}"
    );
}
