//! Issue 4: message counting is exact, and every strategy is flown and reported.
use std::process::Command;
use uavbs::core::config::{self, PAPER_HEXAGON_TOML};
use uavbs::fleet::run::run_inprocess;
use uavbs::output::summary::Summary;

fn fly(overrides: &[&str]) -> Summary {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let config = config::parse_with_overrides("paper", PAPER_HEXAGON_TOML, &overrides)
        .unwrap()
        .config;
    let dir = tempfile::tempdir().unwrap();
    run_inprocess(&config, dir.path()).unwrap()
}

#[test]
fn event_driven_updates_count_exactly_the_law_changes() {
    let s = fly(&[]);
    // Start circles, assignment, transfer: three law changes for each of six vehicles.
    assert_eq!(s.messages["coordination"].count, 18);
    assert_eq!(
        s.messages["coordination"].bytes,
        18 * std::mem::size_of::<uavbs::roles::messages::VirtualPointMsg>() as u64
    );
    assert_eq!(s.messages["coordination"].lost, 0);
    // Sensor and actuator traffic: one state and one command per vehicle per tick.
    assert_eq!(s.messages["sensor_actuator"].count, 2 * 6 * s.ticks);
    // The coordinator is woken only at its three events (clock + acknowledgement each).
    assert_eq!(s.messages["clock"].count, 2 * 3);
}

#[test]
fn periodic_updates_count_rate_times_duration_times_vehicles() {
    for rate in [0.1, 0.5, 1.0] {
        let rate_set = format!("updates.rate_hz={rate}");
        let s = fly(&["updates.policy=periodic", &rate_set]);
        let expected = rate * s.sim_time_s * 6.0;
        let count = s.messages["coordination"].count as f64;
        assert!(
            (count - expected).abs() <= 6.0,
            "rate {rate} Hz: {count} messages, expected {expected:.1} ± one per vehicle"
        );
        // Re-sending the law in force changes nothing: vehicles extrapolate the same law.
        assert_eq!(s.formation, fly(&[]).formation, "rate {rate} Hz");
    }
}

#[test]
fn baseline_strategies_talk_every_step_as_designed() {
    let n = 6.0;
    let tight = fly(&["strategy.kind=tight_virtual_structure"]);
    // Every vehicle reports every step and the coordinator answers each one every step.
    let per_vehicle = tight.messages["coordination"].per_vehicle_per_s;
    assert!(
        (per_vehicle - 2.0).abs() < 0.01,
        "tight virtual structure: {per_vehicle}"
    );
    let lf = fly(&["strategy.kind=leader_follower"]);
    // The leader's state reaches the five followers every step (plus 18 law changes).
    let expected = (5.0 * lf.ticks as f64 + 18.0) / (n * lf.sim_time_s);
    assert!((lf.messages["coordination"].per_vehicle_per_s - expected).abs() < 1e-9);
    let ring = fly(&["strategy.kind=consensus", "strategy.graph=ring"]);
    let complete = fly(&["strategy.kind=consensus", "strategy.graph=complete"]);
    let ring_rate = ring.messages["coordination"].per_vehicle_per_s;
    let complete_rate = complete.messages["coordination"].per_vehicle_per_s;
    assert!(
        (ring_rate - 2.0).abs() < 0.01 && (complete_rate - 5.0).abs() < 0.01,
        "{ring_rate} {complete_rate}"
    );
    // The paper's structure needs three orders of magnitude less coordination traffic.
    let ours = fly(&[]).messages["coordination"].per_vehicle_per_s;
    for (name, other) in [
        ("tight", per_vehicle),
        (
            "leader-follower",
            lf.messages["coordination"].per_vehicle_per_s,
        ),
        ("ring", ring_rate),
    ] {
        assert!(other / ours > 250.0, "{name}: {other} vs ours {ours}");
    }
}

#[test]
fn compare_flies_every_strategy_over_processes_and_reports_each() {
    let out = tempfile::tempdir().unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_uavbs"))
        .args(["compare", "--out", out.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let mut reader = csv::Reader::from_path(out.path().join("comparison.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(
        rows.len(),
        uavbs::experiments::compare::default_variants().len()
    );
    // Tidy: snake_case headers with units, numbers only in number columns, empty for missing.
    assert_eq!(
        headers.iter().collect::<Vec<_>>(),
        uavbs::experiments::compare::CSV_COLUMNS
    );
    for row in &rows {
        for (name, value) in headers.iter().zip(row.iter()).skip(1) {
            match name {
                "holds_formation" => assert!(value == "true" || value == "false", "{value}"),
                _ => assert!(
                    value.is_empty() || value.parse::<f64>().is_ok(),
                    "{name} = {value:?}"
                ),
            }
        }
    }
    let holds_limit = uavbs::experiments::compare::HOLDS_FORMATION_MAX_ERROR_M;
    let mut window_samples = Vec::new();
    for row in &rows {
        let mean: f64 = row[col("formation_error_mean_m")].parse().unwrap();
        let max: f64 = row[col("formation_error_max_m")].parse().unwrap();
        let samples: u64 = row[col("window_samples")].parse().unwrap();
        let joined_max: f64 = row[col("error_max_once_joined_m")].parse().unwrap();
        let p99: f64 = row[col("coordination_latency_p99_us")].parse().unwrap();
        assert!(samples > 0, "{}: flew no transfer", &row[0]);
        assert!(
            mean.is_finite() && mean <= max && joined_max <= max && p99 > 0.0,
            "{:?}",
            row
        );
        // A strategy that cannot hold the formation is reported as such, not hidden.
        let holds: bool = row[col("holds_formation")].parse().unwrap();
        assert_eq!(holds, joined_max < holds_limit, "{:?}", row);
        window_samples.push((row[0].to_string(), samples));
    }
    // One window for every strategy: equal counts where the structure keeps the schedule.
    for (name, samples) in &window_samples {
        if !name.starts_with("tight") {
            assert_eq!(*samples, window_samples[0].1, "{name}");
        }
    }
    let mut reader = csv::Reader::from_path(out.path().join("losses.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let losses: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(
        losses.len(),
        2 * rows.len(),
        "a loss in serve and one mid-transfer each"
    );
    for row in &losses {
        // The leader under leader–follower, vehicle 0 otherwise, over processes.
        let killed: u32 = row[col("vehicle_killed")].parse().unwrap();
        let leader = row[0].starts_with("leader");
        assert_eq!(killed, 0);
        assert_eq!(row[col("killed_leader")].parse::<bool>().unwrap(), leader);
        let detected: f64 = row[col("detected_after_ms")].parse().unwrap();
        assert!(detected > 0.0 && detected < 60_000.0, "{detected}");
        let joined_max: f64 = row[col("error_max_once_joined_m")].parse().unwrap();
        assert_eq!(
            row[col("holds_formation")].parse::<bool>().unwrap(),
            joined_max < holds_limit,
            "{:?}",
            row
        );
        let recovered = &row[col("recovered_after_s")];
        let answer = &row[col("neighbours_answer")];
        if row[0].starts_with("loose coupling") {
            // The paper's strategy re-forms the survivors and serves again.
            assert_eq!(answer, "coordinator re-formed");
            let s: f64 = recovered.parse().unwrap();
            assert!(s > 0.0 && s < 300.0, "{s}");
            assert!(joined_max < holds_limit);
        } else {
            assert_ne!(answer, "coordinator re-formed", "{:?}", row);
            assert!(
                recovered.is_empty() || recovered.parse::<f64>().is_ok(),
                "{recovered}"
            );
        }
        if row[0] == *"leader-follower, elect" {
            assert!(answer.starts_with("elected v1"), "{answer}");
        }
    }
    for file in [
        "comparison.md",
        "comparison.html",
        "cost_vs_error.svg",
        "losses.csv",
    ] {
        assert!(
            out.path().join(file).metadata().unwrap().len() > 200,
            "{file}"
        );
    }
}
