//! The real link against the simulated link model, for one condition: the tight virtual
//! structure (six updates down and six position reports up each 1 s tick) flown by
//! `uavbs run --engine net --mode realtime` on test hosts, Zenoh over UDP, with 20 % random
//! loss (nftables) on the ground host's link — every update and every report crosses it once —
//! must give a transfer position error within the spread of the simulated model's seeds for
//! the same link: `links.loss = 0.2` and `links.latency_ms` the real link's measured one-way
//! latency.
//!
//! The spread is the seeds' mean ± 3 standard deviations. That the comparison can fail is
//! checked on its own oracle: the same simulated link without the loss lies outside it.
//!
//! Where namespaces cannot be made (not root) the test prints SKIP and passes, unless
//! `UAVBS_REQUIRE_TESTBED` is set: then it fails. The refusals of `--transport` need no test
//! hosts.
mod common;

use std::path::Path;
use std::time::Duration;

use common::binaries::{stderr, stdout, summary};
use common::paper_with;
use common::process::guarded_uavbs;
use common::realtime::{write_fleet_file, FleetFile};
use common::testbeds::test_hosts_available;
use uavbs::core::mission::Stage;
use uavbs::fleet::net::NodeReport;
use uavbs::fleet::run::run_inprocess;

/// Generous: three host processes and a testbed on a loaded 2-core machine, 56 s of flight.
const PATIENCE: Duration = Duration::from_secs(600);
const TIGHT: &str = "strategy.kind=tight_virtual_structure";
const LOSS: f64 = 0.2;
/// The fleet of the comparison: a ground host and two air hosts in realtime, Zenoh over UDP,
/// `LOSS` on the ground host's link.
const LOSSY_UDP_FLEET: [&str; 13] = [
    "--engine",
    "net",
    "--mode",
    "realtime",
    "--speed",
    "20",
    "--hosts",
    "2",
    "--transport",
    "udp",
    "--link",
    "ground:loss=20%",
    "--lease=10",
];
/// Seeds of the simulated model.
const SEEDS: u64 = 16;

/// The transfer stage's mean position error of a run's summary.json.
fn transfer_error(summary: &serde_json::Value) -> f64 {
    let stages = summary["formation"]["stages"].as_array().unwrap();
    let transfer = stages.iter().find(|s| s["stage"] == "transfer").unwrap();
    transfer["mean_position_error_m"].as_f64().unwrap()
}

fn node_report(run_dir: &Path, host: &str) -> NodeReport {
    let path = run_dir.join("hosts").join(host).join("node.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    serde_json::from_str(&text).unwrap()
}

/// Received and lost coordination messages of a host's receivers (its node.json).
fn coordination_fates(report: &NodeReport) -> (u64, u64) {
    let realtime = report.realtime.as_ref().expect("a realtime host");
    let counts = realtime.received["coordination"];
    (counts.received, counts.lost)
}

/// The simulated model's transfer errors, one per seed, for `overrides` over the paper
/// scenario.
fn simulated_transfer_errors(overrides: &[String]) -> Vec<f64> {
    (1..=SEEDS)
        .map(|seed| {
            let mut all: Vec<&str> = overrides.iter().map(String::as_str).collect();
            let seed = format!("scenario.seed={seed}");
            all.push(&seed);
            let dir = tempfile::tempdir().unwrap();
            let summary = run_inprocess(&paper_with(&all), dir.path()).unwrap();
            summary
                .formation
                .stage(Stage::Transfer)
                .and_then(|s| s.mean_position_error_m)
                .unwrap()
        })
        .collect()
}

fn uavbs(args: &[&str]) -> std::process::Output {
    guarded_uavbs(args, PATIENCE)
}

fn mean_and_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[test]
fn a_20_percent_lossy_udp_link_gives_the_simulated_models_transfer_error() {
    if !test_hosts_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net");
    let mut args = vec!["run"];
    args.extend(LOSSY_UDP_FLEET);
    args.extend([
        "--set",
        TIGHT,
        "--out",
        out.to_str().unwrap(),
        "--no-report",
    ]);
    let run = uavbs(&args);
    assert!(run.status.success(), "{}{}", stdout(&run), stderr(&run));
    let s = summary(&out);
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["completed"], true);
    let ground_link = &s["testbed"]["hosts"][0];
    assert_eq!(ground_link["name"], "ground");
    assert_eq!(
        ground_link["applied"][0],
        serde_json::json!({"condition": "loss", "value": "20%", "mechanism": "nftables", "starts": "fleet_start"})
    );

    // The link lost what it was set to: each direction within four binomial sigmas.
    let ground = node_report(&out, "ground");
    let air: Vec<NodeReport> = ["air-1", "air-2"]
        .iter()
        .map(|h| node_report(&out, h))
        .collect();
    let mut directions = vec![("reports to the ground host", coordination_fates(&ground))];
    let down = air
        .iter()
        .map(coordination_fates)
        .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    directions.push(("updates to the air hosts", down));
    for (what, (received, lost)) in directions {
        let n = (received + lost) as f64;
        let sigma = (n * LOSS * (1.0 - LOSS)).sqrt();
        assert!(n > 5000.0, "{what}: {received} received, {lost} lost");
        assert!(
            (lost as f64 - n * LOSS).abs() <= 4.0 * sigma,
            "{what}: {lost} of {n} lost, where {:.0} ± {sigma:.0} were expected",
            n * LOSS
        );
    }

    // The same link in the model: the loss, and the real link's one-way latency (any latency
    // below a tick hands an update to its vehicle one tick later than an ideal link does).
    let latency_ms = air
        .iter()
        .map(|r| {
            let realtime = r.realtime.as_ref().unwrap();
            realtime.update_latency.as_ref().unwrap().one_way.p50_ms
        })
        .fold(0.0, f64::max);
    assert!(latency_ms > 0.0 && latency_ms < 50.0, "{latency_ms} ms");
    let latency = format!("links.latency_ms={latency_ms}");
    let lossy = [
        TIGHT.to_string(),
        latency.clone(),
        format!("links.loss={LOSS}"),
    ];
    let simulated = simulated_transfer_errors(&lossy);
    let (mean, sd) = mean_and_sd(&simulated);
    let (low, high) = (mean - 3.0 * sd, mean + 3.0 * sd);
    let real = transfer_error(&s);
    println!(
        "real link: transfer error {real:.3} m; simulated (latency {latency_ms:.2} ms, loss {LOSS}): {mean:.3} ± {sd:.3} m over {SEEDS} seeds, spread {low:.3}..{high:.3} m"
    );
    assert!(
        (low..=high).contains(&real),
        "the real link's transfer error {real:.3} m is outside the simulated spread {low:.3}..{high:.3} m ({simulated:?})"
    );
    // The oracle can tell: without the loss the model lies outside the spread.
    let lossless = simulated_transfer_errors(&[TIGHT.to_string(), latency]);
    assert!(
        lossless[0] < low,
        "without loss {:.3} m, inside the lossy spread {low:.3}..{high:.3} m",
        lossless[0]
    );
}

#[test]
fn the_transport_is_refused_where_it_cannot_apply_naming_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("refused");
    let out = out.to_str().unwrap();
    let refused = |args: &[&str]| -> String {
        let run = uavbs(args);
        assert!(!run.status.success(), "{args:?} flew");
        assert!(!Path::new(out).join("summary.json").exists());
        stderr(&run)
    };
    // Only the net engine's hosts have a Zenoh link.
    let inproc = refused(&["run", "--transport", "udp", "--out", out]);
    assert!(inproc.contains("add --engine net"), "{inproc}");
    // Lockstep over a lossy UDP link would stall at the first lost tick: refused before any
    // host (or test host) is made.
    let lockstep = refused(&[
        "run",
        "--engine",
        "net",
        "--transport",
        "udp",
        "--link",
        "loss=5%",
        "--out",
        out,
    ]);
    assert!(
        lockstep.contains("loss=5%") && lockstep.contains("add --mode realtime"),
        "{lockstep}"
    );
    // A partition (or a restart) would have a host set its session up again through the
    // held loss.
    let shown = uavbs(&["config", "show"]);
    let faults = "\n[[faults.hosts]]\nt_s = 100.0\nhost = \"air-1\"\nkind = \"partition\"\nduration_s = 30.0\n";
    let partitioned = dir.path().join("partitioned.toml");
    std::fs::write(&partitioned, stdout(&shown) + faults).unwrap();
    let mut args = vec!["run", partitioned.to_str().unwrap()];
    args.extend(LOSSY_UDP_FLEET);
    args.extend(["--out", out]);
    let rejoin = refused(&args);
    assert!(
        rejoin.contains("faults.hosts[0] (partition of host \"air-1\")")
            && rejoin.contains("--transport tcp"),
        "{rejoin}"
    );
    // A [deployment] names its own endpoints.
    let fleet = write_fleet_file(dir.path(), &FleetFile::default());
    let own = refused(&[
        "run",
        fleet.to_str().unwrap(),
        "--engine",
        "net",
        "--net-hosts",
        "loopback",
        "--transport",
        "udp",
        "--out",
        out,
    ]);
    assert!(own.contains("drop --transport"), "{own}");
}
