//! Radio links (`[links]`, docs/links.md) in whole runs: ideal links change nothing, a seed
//! gives the same fates in both engines, a capped channel drops what does not fit, and what
//! 20 % loss does to the paper's formation. The loss, burst and per-second rate figures of the
//! model itself are unit tests in src/core/link.rs.
mod common;

use common::binaries::{check_run, summary};
use common::paper_with;
use common::process::launch;
use std::path::Path;
use std::time::Duration;
use uavbs::core::mission::Stage;
use uavbs::fleet::run::run_inprocess;
use uavbs::output::summary::Summary;

const GENEROUS: Duration = Duration::from_secs(240);

const STRATEGIES: [&str; 4] = [
    "loose_coupling",
    "tight_virtual_structure",
    "leader_follower",
    "consensus",
];

fn fly(dir: &Path, overrides: &[&str]) -> Summary {
    run_inprocess(&paper_with(overrides), dir).unwrap_or_else(|e| panic!("{overrides:?}: {e}"))
}

/// summary.json without its wall-clock fields (and without `links`, which only a run with a
/// radio has).
/// The rows of a run's messages.csv with the `wall_latency_ns` column (the tenth) emptied.
fn messages_without_wall_latency(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("messages.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|line| {
            let mut cells: Vec<&str> = line.split(',').collect();
            cells[9] = "";
            cells.join(",")
        })
        .collect()
}

fn comparable(dir: &Path) -> serde_json::Value {
    let mut s = summary(dir);
    for key in ["wall_time_s", "real_time_factor", "links"] {
        s.as_object_mut().unwrap().remove(key);
    }
    s
}

/// Ideal links build no radio, and a radio with zero latency and zero loss hands every message
/// on at the tick an ideal link does: every strategy flies the same telemetry, byte for byte.
#[test]
fn ideal_and_zero_links_leave_every_strategy_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    for strategy in STRATEGIES {
        let kind = format!("strategy.kind={strategy}");
        let default = tmp.path().join(format!("{strategy}-default"));
        let ideal = tmp.path().join(format!("{strategy}-ideal"));
        let zero = tmp.path().join(format!("{strategy}-zero"));
        fly(&default, &[&kind]);
        let s = fly(&ideal, &[&kind, "links.preset=ideal", "links.latency_ms=0"]);
        assert!(s.links.is_none(), "ideal links report nothing");
        // Bernoulli with p = 0 is not "no loss model": the radio runs, to no effect.
        let s = fly(&zero, &[&kind, "links.loss.p=0", "links.rate_kbit_s=0"]);
        let links = s.links.expect("a radio reports what it did");
        let telemetry = std::fs::read(default.join("telemetry.csv")).unwrap();
        for other in [&ideal, &zero] {
            assert!(
                std::fs::read(other.join("telemetry.csv")).unwrap() == telemetry,
                "{strategy}: {} differs from the default run",
                other.display()
            );
            assert_eq!(comparable(other), comparable(&default), "{strategy}");
        }
        assert!(!links.classes.is_empty(), "{strategy}: {links:?}");
        for (kind, c) in &links.classes {
            assert!(c.counts.offered > 0, "{strategy} {kind}");
            assert_eq!(c.counts.delivered, c.counts.offered, "{strategy} {kind}");
            assert_eq!(c.counts.delay_max_ms, Some(0.0), "{strategy} {kind}");
        }
        assert_eq!(links.out_of_order, 0);
    }
}

/// The same seed, the same fates: the process fleet (lockstep) offers each message to the link
/// it crosses in the process that sends or receives it, and flies the telemetry of the
/// in-process engine, where one model sees everything, byte for byte — with losses, jitter
/// that reorders messages, and (loose coupling) a rate-limited channel.
#[test]
fn a_seed_gives_the_same_fates_and_telemetry_on_both_engines() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: [&[&str]; 2] = [
        &[
            "strategy.kind=loose_coupling",
            "links.preset=telemetry_radio",
            "links.loss.p=0.2",
        ],
        // Delays reach 4.4 s here: a peer timeout above that keeps every neighbour (a ring that
        // re-forms over a neighbour taken for lost counts the states in flight to it differently
        // in the two engines, docs/links.md).
        &[
            "strategy.kind=consensus",
            "strategy.peer_timeout_s=10",
            "links.latency_ms=300",
            "links.jitter_ms=400",
            "links.loss.p=0.1",
        ],
    ];
    for (k, sets) in cases.iter().enumerate() {
        let (inproc, ipc) = (
            tmp.path().join(format!("inproc-{k}")),
            tmp.path().join(format!("ipc-{k}")),
        );
        let mut args: Vec<String> = vec!["run".into(), "--no-report".into()];
        for s in sets.iter() {
            args.push("--set".into());
            args.push(s.to_string());
        }
        let run = |dir: &Path, extra: &[&str]| {
            let mut a: Vec<&str> = args.iter().map(String::as_str).collect();
            a.extend_from_slice(extra);
            a.extend_from_slice(&["--out", dir.to_str().unwrap()]);
            let out = launch(&a).wait_output(GENEROUS);
            assert!(
                out.status.success(),
                "{sets:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        };
        run(&inproc, &[]);
        run(&ipc, &["--engine", "ipc", "--mode", "lockstep"]);
        assert!(
            std::fs::read(inproc.join("telemetry.csv")).unwrap()
                == std::fs::read(ipc.join("telemetry.csv")).unwrap(),
            "{sets:?}: telemetry differs between engines"
        );
        let (a, b) = (summary(&inproc), summary(&ipc));
        assert_eq!(a["links"], b["links"], "{sets:?}");
        let lost: u64 = a["links"]["classes"]
            .as_object()
            .unwrap()
            .values()
            .map(|c| c["lost"].as_u64().unwrap())
            .sum();
        assert!(lost > 0, "{sets:?}: the loss shows ({})", a["links"]);
        // messages.csv: the same rows on both engines but for the wall-clock latency only
        // the ipc engine measures; every message the radio lost has its row.
        let (rows_a, rows_b) = (
            messages_without_wall_latency(&inproc),
            messages_without_wall_latency(&ipc),
        );
        assert!(
            rows_a == rows_b,
            "{sets:?}: messages.csv differs between engines"
        );
        let lost_rows = rows_a.iter().filter(|r| r.ends_with(",lost")).count() as u64;
        assert_eq!(lost_rows, lost, "{sets:?}");
        assert_eq!(a["message_log"]["rows"], rows_a.len());
        check_run(&ipc, true);
    }
}

/// A channel of 4 kbit/s (500 bytes/s) offered the tight virtual structure's ≈ 1250 bytes/s:
/// what does not fit the 1 KiB queue is dropped and counted, and what is delivered never
/// exceeds the channel's rate over the run.
#[test]
fn a_capped_channel_drops_what_does_not_fit_and_never_exceeds_its_rate() {
    let tmp = tempfile::tempdir().unwrap();
    let s = fly(
        tmp.path(),
        &[
            "strategy.kind=tight_virtual_structure",
            "links.rate_kbit_s=4",
            "links.queue_bytes=1024",
        ],
    );
    let links = s.links.unwrap();
    assert_eq!(links.capacity_bytes_per_s, Some(500.0));
    assert!(
        links.offered_bytes_per_s > 2.0 * 500.0,
        "{}",
        links.offered_bytes_per_s
    );
    let (mut delivered_bytes, mut dropped, mut offered) = (0.0, 0, 0);
    for c in links.classes.values() {
        let c = c.counts;
        let size = c.bytes_offered as f64 / c.offered as f64;
        delivered_bytes += c.delivered as f64 * size;
        dropped += c.queue_dropped;
        offered += c.offered;
        assert_eq!(c.delivered + c.lost + c.queue_dropped, c.offered);
        // The queue bounds the wait: 1024 bytes ahead at most, plus its own transmission.
        let longest_ms = (1024.0 + size) / 500.0 * 1e3;
        assert!(c.delay_max_ms.unwrap() <= longest_ms * 1.001, "{c:?}");
    }
    assert!(dropped > offered / 2, "{dropped} of {offered} dropped");
    // Admitted messages still in the queue at the end finish after it: at most the queue.
    let cap = 500.0 * s.sim_time_s;
    assert!(
        delivered_bytes <= cap + 1024.0 + 112.0,
        "{delivered_bytes} > {cap}"
    );
    // The channel is busy nearly all the time: over 95 % of its capacity is used.
    assert!(delivered_bytes > 0.95 * cap, "{delivered_bytes} of {cap}");
}

/// The process engine cannot host one channel that several processes send on: it says so and
/// names the fix, before it starts anything.
#[test]
fn the_process_engine_refuses_a_capped_channel_with_several_senders() {
    let tmp = tempfile::tempdir().unwrap();
    let out = common::binaries::uavbs(&[
        "run",
        "--engine",
        "ipc",
        "--set",
        "strategy.kind=consensus",
        "--set",
        "links.preset=telemetry_radio",
        "--out",
        tmp.path().join("run").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = common::binaries::stderr(&out);
    assert!(
        err.contains("links.rate_kbit_s") && err.contains("--engine inproc"),
        "{err}"
    );
}

fn transfer(s: &Summary) -> (u64, f64) {
    let t = s
        .formation
        .stage(Stage::Transfer)
        .copied()
        .unwrap_or_default();
    (t.samples, t.max_position_error_m.unwrap_or(f64::INFINITY))
}

/// 20 % independent loss on the paper's event-driven updates (18 in all, never repeated):
/// a lost update is never repaired, so in most seeds some vehicles never receive their group-
/// path law and stay behind at area A. The vehicles that do transfer hold their slots (max
/// error under 30 m, as over ideal links), but the formation is incomplete. With the laws
/// re-sent at 1 Hz (`updates.policy = "periodic"`) every vehicle transfers and the formation
/// holds as over ideal links (vehicle-ticks in transfer within 3 % of the ideal run's).
/// Measured on seeds 1–8 (values in the asserts).
#[test]
fn under_20_percent_loss_the_paper_formation_needs_repeated_updates() {
    let tmp = tempfile::tempdir().unwrap();
    let ideal = fly(&tmp.path().join("ideal"), &[]);
    let (ideal_samples, ideal_max) = transfer(&ideal);
    assert!(ideal_max < 30.0, "{ideal_max}");
    let mut incomplete = 0;
    for seed in 1..=8 {
        let seed = format!("scenario.seed={seed}");
        let s = fly(
            &tmp.path().join(format!("event-{seed}")),
            &[&seed, "links.loss.p=0.2"],
        );
        let (samples, max) = transfer(&s);
        let downlink = s.links.unwrap().classes["downlink"].counts;
        assert_eq!(downlink.offered, 18, "{seed}");
        // The vehicles that transfer keep their slots...
        assert!(max < 30.0, "{seed}: {max}");
        // ...but vehicle-ticks in transfer fall short of the ideal run's when a law was lost.
        if samples < ideal_samples * 9 / 10 {
            incomplete += 1;
        }
        let s = fly(
            &tmp.path().join(format!("periodic-{seed}")),
            &[
                &seed,
                "links.loss.p=0.2",
                "updates.policy=periodic",
                "updates.rate_hz=1",
            ],
        );
        let (samples, max) = transfer(&s);
        assert!(max < 30.0, "{seed}, periodic: {max}");
        // Measured: 955 of 978 at worst (seed 4): a lost re-send delays a join by a second.
        assert!(
            samples >= ideal_samples * 95 / 100,
            "{seed}, periodic: {samples} of {ideal_samples}"
        );
        assert!(
            s.loose_coupling.within_epsilon_fraction > 0.98,
            "{seed}: {:?}",
            s.loose_coupling
        );
    }
    // Measured: every one of the 8 seeds leaves vehicles behind with event-only updates.
    assert_eq!(incomplete, 8, "seeds with an incomplete transfer");
}
