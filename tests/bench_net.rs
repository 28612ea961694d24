//! `uavbs bench net` end to end with a few pings and ticks: every latency row the run could
//! make reaches the JSON with the pings it measured and ordered figures, a namespace row that
//! could not be made says why, and the lockstep runs count one sync per step for the tight
//! virtual structure and a handful for loose coupling. No timing is asserted.
mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::binaries::{stderr, stdout, UAVBS};
use common::process::Guard;

const ITERATIONS: u64 = 40;
const ROUNDS: u64 = 2;
const TICKS: u64 = 60;

#[test]
fn a_tiny_bench_net_reports_sane_counts_and_ordered_latencies() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench-net.json");
    let out = Guard::spawn(
        Command::new(UAVBS)
            .args(["bench", "net", "--iterations", &ITERATIONS.to_string()])
            .args(["--warmup", "5", "--rounds", &ROUNDS.to_string()])
            .args(["--ticks", &TICKS.to_string(), "--json"])
            .arg(&json)
            .env_remove("RUST_LOG")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    )
    .wait_output(Duration::from_secs(600));
    assert!(out.status.success(), "{}{}", stdout(&out), stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("target loopback: vp-channel/zenoh-raw p50 ="),
        "{text}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();

    let rows = report["latency"].as_array().unwrap();
    let links: Vec<&str> = rows.iter().map(|r| r["link"].as_str().unwrap()).collect();
    let skipped = report["skipped"].as_array().unwrap();
    let netns_made = links.contains(&"netns");
    assert!(
        netns_made || skipped.iter().any(|s| s["link"] == "netns"),
        "the namespace link is measured or skipped with a reason: {report}"
    );
    for s in skipped {
        assert!(!s["reason"].as_str().unwrap().is_empty());
        assert!(text.contains("netns: skipped:"), "{text}");
    }
    let expected_rows = 4 + if netns_made { 2 } else { 0 };
    assert_eq!(rows.len(), expected_rows, "{report}");
    for row in rows {
        let n = |key: &str| row[key].as_u64().unwrap();
        // Every measured ping of every round; iceoryx2 runs them all in one go.
        assert_eq!(n("samples"), ITERATIONS * ROUNDS, "{row}");
        assert!(n("p50_ns") > 0, "{row}");
        assert!(
            n("p50_ns") <= n("p99_ns") && n("p99_ns") <= n("max_ns"),
            "{row}"
        );
        assert!(n("bytes") >= size_of::<uavbs::roles::messages::VirtualPointMsg>() as u64);
    }

    let lockstep = report["lockstep"].as_array().unwrap();
    assert_eq!(lockstep.len(), 2);
    let row = |strategy: &str| {
        lockstep
            .iter()
            .find(|r| r["strategy"] == strategy)
            .unwrap_or_else(|| panic!("{strategy} in {report}"))
    };
    let (loose, tight) = (row("loose_coupling"), row("tight_virtual_structure"));
    for r in [loose, tight] {
        assert_eq!(r["ticks"].as_u64(), Some(TICKS), "{r}");
        assert_eq!(r["hosts"].as_u64(), Some(7), "{r}");
        assert!(r["ticks_per_s"].as_f64().unwrap() > 0.0, "{r}");
        let factor = r["real_time_factor"].as_f64().unwrap();
        let per_s = r["ticks_per_s"].as_f64().unwrap();
        // At 10 Hz a tick is 0.1 s of simulated time.
        assert!((factor - per_s * 0.1).abs() <= 0.01 * factor, "{r}");
    }
    // The tight structure syncs at every step; loose coupling only when a law changes.
    assert_eq!(tight["syncs"].as_u64(), Some(TICKS));
    assert!(loose["syncs"].as_u64().unwrap() < 5, "{loose}");
    assert!(
        tight["coordination_messages"].as_u64().unwrap()
            > loose["coordination_messages"].as_u64().unwrap()
    );
}
