//! The live view against a real fleet: while a realtime ipc run flies, the dashboard's model,
//! read from the run directory only, follows every vehicle, its stage and its message rates,
//! and draws them. No wall-clock asserts: the run is merely watched while it lasts.
mod common;

use ratatui::backend::TestBackend;
use ratatui::Terminal;
use std::time::{Duration, Instant};
use uavbs::live::snapshot::LiveLinkCounts;
use uavbs::live::state::Dashboard;

fn screen(d: &Dashboard) -> String {
    let mut terminal = Terminal::new(TestBackend::new(120, 40)).unwrap();
    terminal.draw(|f| uavbs::live::view::draw(f, d)).unwrap();
    let buffer = terminal.backend().buffer().clone();
    let width = buffer.area.width as usize;
    buffer
        .content
        .chunks(width)
        .map(|l| l.iter().map(|c| c.symbol()).collect::<String>())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_dashboard_follows_a_realtime_fleet_from_its_run_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let run =
        common::process::launch_realtime("100", &["--no-report", "--out", dir.to_str().unwrap()]);
    let mut d = Dashboard::for_run(&dir, Some(100.0));
    let mut times = Vec::new();
    let mut rates_seen = Vec::new();
    let mut mid_run_screen = None;
    let give_up = Instant::now() + Duration::from_secs(240);
    while !d.finished && Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(300));
        d.refresh(&dir);
        times.push(d.t_s);
        if d.vehicles.len() == 6 && (0..6).all(|v| d.vehicle_rate(v).is_some()) {
            rates_seen.push((
                (0..6)
                    .map(|v| d.vehicle_rate(v).unwrap())
                    .collect::<Vec<_>>(),
                d.class_rates.get("sensor_actuator").copied(),
            ));
            if mid_run_screen.is_none() && d.fraction() < 0.9 {
                mid_run_screen = Some((d.stage.clone(), screen(&d)));
            }
        }
    }
    let out = run.wait_output(Duration::from_secs(60));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(d.finished, "fleet.json says finished");
    assert_eq!(d.scenario, "paper-hexagon");
    assert_eq!(d.total_s, 1127.0);
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "time never runs back"
    );
    assert!(d.t_s >= 1126.0, "the last tick was seen: {}", d.t_s);
    assert!(
        d.group_path.len() > 10,
        "the group path from the plant's summary.json"
    );
    // Paper scenario, dt = 1 s: each vehicle sends one command per tick, no peer states; the
    // plant one state per vehicle per tick: 12 sensor/actuator messages per simulated second.
    assert!(
        rates_seen.len() >= 3,
        "rates seen {} times",
        rates_seen.len()
    );
    for (vehicle_rates, sensor) in &rates_seen {
        assert!(vehicle_rates.iter().all(|&r| r == 1.0), "{vehicle_rates:?}");
        if let Some(s) = sensor {
            assert!((s - 12.0).abs() < 1e-9, "sensor/actuator {s}");
        }
    }
    let (stage, text) = mid_run_screen.expect("a screen drawn mid-run");
    assert!(text.contains(&format!("stage {stage}")), "{text}");
    for v in 0..6 {
        assert!(text.contains(&format!("v{v} ")), "{text}");
    }
    assert!(text.contains("1.0"), "vehicle message rates on screen");
    assert!(d.link_counts.is_empty(), "ideal links: no radio counts");
    assert!(!text.contains("radio:"), "{text}");
}

/// Over a lossy radio the processes' snapshots carry the radio's counts, and the dashboard
/// sums them by kind of link: never more delivered, lost and dropped than offered, never
/// fewer offered than before, about the configured loss, and at most what summary.json says
/// at the end.
#[test]
fn the_dashboard_counts_what_the_radio_did_by_kind_of_link() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let run = common::process::launch_realtime(
        "100",
        &[
            "--no-report",
            "--out",
            dir.to_str().unwrap(),
            "--set",
            "strategy.kind=tight_virtual_structure",
            "--set",
            "links.loss.p=0.2",
        ],
    );
    let mut d = Dashboard::for_run(&dir, Some(100.0));
    let mut seen: Vec<std::collections::BTreeMap<String, LiveLinkCounts>> = Vec::new();
    let mut radio_screen = None;
    let give_up = Instant::now() + Duration::from_secs(240);
    while !d.finished && Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(300));
        d.refresh(&dir);
        if !d.link_counts.is_empty() {
            seen.push(d.link_counts.clone());
            if radio_screen.is_none() {
                radio_screen = Some(screen(&d));
            }
        }
    }
    let out = run.wait_output(Duration::from_secs(60));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(seen.len() >= 3, "link counts seen {} times", seen.len());
    for counts in &seen {
        for (kind, c) in counts {
            assert!(
                c.delivered + c.lost + c.queue_dropped <= c.offered,
                "{kind}: {c:?}"
            );
            assert_eq!(c.queue_dropped, 0, "{kind}: no rate limit, no queue");
        }
    }
    for pair in seen.windows(2) {
        for (kind, later) in &pair[1] {
            let earlier = pair[0].get(kind).map_or(0, |c| c.offered);
            assert!(later.offered >= earlier, "{kind} offered went back");
        }
    }
    let last = seen.last().unwrap();
    assert_eq!(
        last.keys().map(String::as_str).collect::<Vec<_>>(),
        ["downlink", "uplink"],
        "the tight structure's updates and reports"
    );
    let uplink = last["uplink"];
    assert!(uplink.offered > 1000, "{uplink:?}");
    let loss = uplink.lost as f64 / (uplink.lost + uplink.delivered) as f64;
    assert!(
        (0.15..0.25).contains(&loss),
        "uplink loss {loss} at p = 0.2"
    );
    let summary = common::binaries::summary(&dir);
    for (kind, c) in last {
        let total = &summary["links"]["classes"][kind];
        assert!(c.offered <= total["offered"].as_u64().unwrap(), "{kind}");
        assert!(c.lost <= total["lost"].as_u64().unwrap(), "{kind}");
    }
    let text = radio_screen.unwrap();
    assert!(text.contains(" radio: downlink "), "{text}");
    assert!(text.contains(" lost "), "{text}");
}

#[test]
fn live_without_a_terminal_or_a_run_directory_is_refused_with_exit_code_2() {
    let tmp = tempfile::tempdir().unwrap();
    let out = common::process::launch(&["live", tmp.path().to_str().unwrap()])
        .wait_output(Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a run directory (no config.toml)"));
    let out = common::process::launch(&[
        "run",
        "--engine",
        "ipc",
        "--live",
        "--out",
        tmp.path().join("r").to_str().unwrap(),
    ])
    .wait_output(Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--live needs a terminal on stdout"));
    let out = common::process::launch(&["run", "--live"]).wait_output(Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--live needs --engine ipc"));
}
