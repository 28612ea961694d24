//! `uavbs run --engine net` on test hosts: every host in its own network namespace of a
//! testbed the launcher makes for the run, over Zenoh on the namespaces' addresses, with the
//! links conditioned by `--link` (rate by tbf, loss by netem or nftables, delay by netem or,
//! on a kernel without it, at the receiving end of each cross-host channel). Each test is a
//! real run compared with the in-process engine: lockstep makes the telemetry identical byte
//! for byte whatever the links do, only slower.
//!
//! Where namespaces cannot be made (not root) each test prints SKIP and passes, unless
//! `UAVBS_REQUIRE_TESTBED` is set (CI sets it): then it fails.
mod common;

use std::path::Path;
use std::process::Output;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::binaries::{check_run, stderr, stdout, summary};
use common::process::{
    guarded_uavbs, processes_of, sigkill, signal, uavbs_command, Guard, HostsGuard,
};
use common::testbeds::test_hosts_available;
use uavbs::fleet::testbed::testbed_namespaces;

/// Generous: seven processes and a testbed on a loaded 2-core machine.
const PATIENCE: Duration = Duration::from_secs(300);
/// The paper scenario's virtual-point updates: 3 law changes × 6 vehicles.
const UPDATES: u64 = 18;

/// One run at a time in this binary (the two-fleet test runs its two itself): the latency
/// figure is a wall-clock one, and seven hosts per run already fill two cores.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn uavbs(args: &[&str]) -> Output {
    guarded_uavbs(args, PATIENCE)
}

/// `uavbs run --engine net` of the paper scenario into `out`, with `extra` arguments.
fn net_run_args<'a>(out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        "--engine",
        "net",
        "--out",
        out.to_str().unwrap(),
        "--no-report",
    ];
    args.extend_from_slice(extra);
    args
}

/// The in-process engine's telemetry of the paper scenario.
fn inproc_telemetry(dir: &Path) -> String {
    let out = dir.join("inproc");
    let run = uavbs(&["run", "--out", out.to_str().unwrap(), "--no-report"]);
    assert!(run.status.success(), "{}", stderr(&run));
    std::fs::read_to_string(out.join("telemetry.csv")).unwrap()
}

/// Checks a finished net run in `out` against the in-process telemetry: byte-identical rows,
/// the paper's 18 updates, and a testbed of ground + 6 air hosts that is gone now.
fn check_flown_as_in_process(run: &Output, out: &Path, expected: &str) -> serde_json::Value {
    assert!(run.status.success(), "{}{}", stdout(run), stderr(run));
    let rows = std::fs::read_to_string(out.join("telemetry.csv")).unwrap();
    assert_eq!(rows.lines().count(), expected.lines().count());
    let first_difference = rows.lines().zip(expected.lines()).position(|(a, b)| a != b);
    assert_eq!(first_difference, None, "telemetry differs from in process");
    assert_eq!(rows, expected);
    let s = summary(out);
    assert_eq!(s["engine"], "net");
    assert_eq!(s["completed"], true);
    assert_eq!(
        s["messages"]["coordination"]["count"].as_u64(),
        Some(UPDATES)
    );
    let testbed = &s["testbed"];
    let hosts = testbed["hosts"]
        .as_array()
        .expect("summary.json testbed.hosts");
    let names: Vec<&str> = hosts.iter().map(|h| h["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["ground", "air-1", "air-2", "air-3", "air-4", "air-5", "air-6"]
    );
    let tag = testbed["tag"].as_str().unwrap();
    for (i, host) in hosts.iter().enumerate() {
        assert_eq!(host["namespace"], format!("{tag}-h{i}"));
    }
    // The hosts ran on the namespaces' addresses.
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let ground_address = hosts[0]["address"].as_str().unwrap();
    assert!(
        config.contains(&format!("tcp/{ground_address}:7447")),
        "{config}"
    );
    assert!(
        stdout(run).contains(&format!("test hosts {tag}: ground ({ground_address})")),
        "{}",
        stdout(run)
    );
    let left: Vec<String> = testbed_namespaces()
        .unwrap()
        .into_iter()
        .filter(|n| n.starts_with(&format!("{tag}-")))
        .collect();
    assert!(left.is_empty(), "the run left {left:?}");
    assert!(
        processes_of(out).is_empty(),
        "every host process has exited"
    );
    check_run(out, false);
    s
}

/// The mechanisms summary.json names for `condition` on every host that has it.
fn mechanisms_of(s: &serde_json::Value, condition: &str) -> Vec<String> {
    s["testbed"]["hosts"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|h| h["applied"].as_array().unwrap().iter())
        .filter(|a| a["condition"] == condition)
        .map(|a| a["mechanism"].as_str().unwrap().to_string())
        .collect()
}

fn netem(s: &serde_json::Value) -> bool {
    s["testbed"]["netem_available"].as_bool().unwrap()
}

#[test]
fn paper_scenario_on_seven_test_hosts_flies_as_in_process() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net");
    let _hosts = HostsGuard(out.clone());
    let run = uavbs(&net_run_args(&out, &[]));
    let s = check_flown_as_in_process(&run, &out, &inproc_telemetry(dir.path()));
    let hosts = s["testbed"]["hosts"].as_array().unwrap();
    assert!(hosts
        .iter()
        .all(|h| h["link"] == "ideal" && h["applied"].as_array().unwrap().is_empty()));
    // Every update's one-way latency, from its send stamp to the air host's hand-over.
    assert_eq!(
        s["latency_ns"]["coordination"]["samples"].as_u64(),
        Some(UPDATES)
    );
}

/// 5 % loss each way on every link (so about 10 % between two hosts) and a 1 Mbit/s cap: TCP
/// retransmits what is lost, and lockstep waits for it.
#[test]
fn loss_and_a_rate_cap_over_tcp_still_fly_as_in_process() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net");
    let _hosts = HostsGuard(out.clone());
    let run = uavbs(&net_run_args(&out, &["--link", "loss=5%,rate=1mbit"]));
    let s = check_flown_as_in_process(&run, &out, &inproc_telemetry(dir.path()));
    assert_eq!(mechanisms_of(&s, "rate"), vec!["tbf"; 7]);
    let loss = if netem(&s) { "netem" } else { "nftables" };
    assert_eq!(mechanisms_of(&s, "loss"), vec![loss; 7]);
    assert!(
        stdout(&run).contains("air-6 (10.")
            && stdout(&run).contains(&format!("rate=1mbit (tbf),loss=5% ({loss})")),
        "{}",
        stdout(&run)
    );
}

/// 50 ms on the ground host's link only: every update crosses the ground host's uplink (50 ms)
/// and an air host's downlink (none), so the path delay is 50 ms. Lockstep still flies the
/// in-process run; the measured one-way latency of the updates is the delay and a little.
#[test]
fn a_50_ms_path_delay_is_what_the_updates_measure() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net");
    let _hosts = HostsGuard(out.clone());
    let run = uavbs(&net_run_args(&out, &["--link", "ground:delay=50ms"]));
    let s = check_flown_as_in_process(&run, &out, &inproc_telemetry(dir.path()));
    let delay = if netem(&s) { "netem" } else { "simulated" };
    assert_eq!(mechanisms_of(&s, "delay"), [delay]);
    let vp = &s["latency_ns"]["coordination"];
    assert_eq!(vp["samples"].as_u64(), Some(UPDATES));
    let p50_ms = vp["p50"].as_f64().unwrap() / 1e6;
    assert!(
        (50.0..=60.0).contains(&p50_ms),
        "coordination p50 {p50_ms} ms, expected 50–60 ms: {vp}"
    );
    // Every clock and acknowledgement crosses the ground host's link too.
    let clock_min_ms = s["latency_histogram_ns"]["clock"][0][0].as_f64().unwrap() / 1e6;
    assert!(
        clock_min_ms >= 45.0,
        "clock latencies from {clock_min_ms} ms"
    );
    assert!(
        stdout(&run).contains("ground (10.")
            && stdout(&run).contains(&format!("delay=50ms ({delay})")),
        "{}",
        stdout(&run)
    );
    assert!(stdout(&run).contains("coordination one-way latency: p50 "));
}

/// Two launchers at once: two testbeds (their own namespaces and bridges), two Zenoh run ids,
/// and each fleet flies the in-process run as if alone. A 100 ms delay on each ground host
/// keeps both in the air long enough to be seen side by side.
#[test]
fn two_fleets_at_once_do_not_cross_talk() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let _hosts = (HostsGuard(a.clone()), HostsGuard(b.clone()));
    let slow = ["--link", "ground:delay=100ms"];
    let first = Guard::spawn(&mut uavbs_command(&net_run_args(&a, &slow)));
    let second = Guard::spawn(&mut uavbs_command(&net_run_args(&b, &slow)));
    let prefixes = [first.pid(), second.pid()].map(|pid| format!("uavbs-{pid}-"));
    let deadline = Instant::now() + PATIENCE;
    loop {
        let names = testbed_namespaces().unwrap();
        let of = |prefix: &str| names.iter().filter(|n| n.starts_with(prefix)).count();
        if prefixes.iter().all(|p| of(p) == 8) {
            break;
        }
        assert!(Instant::now() < deadline, "never saw both testbeds at once");
        std::thread::sleep(Duration::from_millis(5));
    }
    let (first, second) = (first.wait_output(PATIENCE), second.wait_output(PATIENCE));
    let expected = inproc_telemetry(dir.path());
    let sa = check_flown_as_in_process(&first, &a, &expected);
    let sb = check_flown_as_in_process(&second, &b, &expected);
    assert_ne!(sa["testbed"]["tag"], sb["testbed"]["tag"]);
    let run_id = |out: &Path| -> String {
        let node = std::fs::read_to_string(out.join("hosts/ground/node.json")).unwrap();
        let node: serde_json::Value = serde_json::from_str(&node).unwrap();
        node["run_id"].as_str().unwrap().to_string()
    };
    assert_ne!(run_id(&a), run_id(&b));
}

/// The namespaces of the testbed owned by process `owner`.
fn namespaces_of(owner: u32) -> Vec<String> {
    let prefix = format!("uavbs-{owner}-");
    testbed_namespaces()
        .unwrap()
        .into_iter()
        .filter(|n| n.starts_with(&prefix))
        .collect()
}

/// A launcher of the paper scenario into `out`, slow enough to be caught flying (every sync
/// waits 2 × 300 ms), once its testbed (the bridge and seven hosts) and its seven hosts exist.
fn launcher_caught_flying(out: &Path) -> Guard {
    let launcher = Guard::spawn(&mut uavbs_command(&net_run_args(
        out,
        &["--link", "ground:delay=300ms"],
    )));
    let deadline = Instant::now() + PATIENCE;
    // The launcher and its seven hosts.
    while namespaces_of(launcher.pid()).len() < 8 || processes_of(out).len() < 8 {
        assert!(Instant::now() < deadline, "the launcher made no test hosts");
        std::thread::sleep(Duration::from_millis(20));
    }
    launcher
}

/// A launcher killed with SIGKILL cannot remove its test hosts; its hosts die with it, and the
/// next run's testbed sweeps its namespaces (and with them their veths, qdiscs and tables).
#[test]
fn a_launcher_killed_with_sigkill_leaves_nothing_after_the_next_run() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let killed = dir.path().join("killed");
    let _hosts = HostsGuard(killed.clone());
    let launcher = launcher_caught_flying(&killed);
    let owner = launcher.pid();
    sigkill(owner);
    let status = launcher.wait_output(PATIENCE).status;
    assert!(!status.success());
    // Seven host namespaces and the bridge's, left behind by the dead owner.
    assert_eq!(namespaces_of(owner).len(), 8, "{:?}", namespaces_of(owner));
    let deadline = Instant::now() + PATIENCE;
    while !processes_of(&killed).is_empty() {
        assert!(
            Instant::now() < deadline,
            "hosts outlived their launcher: {:?}",
            processes_of(&killed)
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    let next = dir.path().join("next");
    let _next_hosts = HostsGuard(next.clone());
    let run = uavbs(&net_run_args(&next, &["--hosts", "1"]));
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        namespaces_of(owner).is_empty(),
        "left after the next run: {:?}",
        namespaces_of(owner)
    );
}

/// SIGTERM (as Ctrl-C's SIGINT) of a launcher in flight: it kills its hosts, removes its test
/// hosts itself (no sweep needed) and fails, naming the signal.
#[test]
fn sigterm_of_the_launcher_stops_the_hosts_and_removes_the_test_hosts() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stopped");
    let _hosts = HostsGuard(out.clone());
    let launcher = launcher_caught_flying(&out);
    let owner = launcher.pid();
    signal(owner, libc::SIGTERM);
    let stopped = launcher.wait_output(PATIENCE);
    assert_eq!(stopped.status.code(), Some(1), "{}", stderr(&stopped));
    assert!(
        stderr(&stopped).contains("interrupted by a signal"),
        "{}",
        stderr(&stopped)
    );
    assert_eq!(
        namespaces_of(owner),
        Vec::<String>::new(),
        "the launcher left its test hosts"
    );
    assert!(processes_of(&out).is_empty(), "hosts outlived the launcher");
}
