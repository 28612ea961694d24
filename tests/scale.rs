//! Issue 7, engine at scale: thread count does not change results, telemetry thinning keeps the
//! statistics, sweeps write one row per run, and the nearest-slot pairs are the true k nearest.
use rand::{Rng, SeedableRng};
use std::path::Path;
use uavbs::core::config::{self, Config, PAPER_HEXAGON_TOML};
use uavbs::experiments::sweep::{run_sweep, SweepAxis, SweepOptions, SUMMARY_COLUMNS, SWEEP_CSV};
use uavbs::fleet::run::run_inprocess_threads;
use uavbs::output::run_dir::{SUMMARY_JSON, TELEMETRY_CSV};
use uavbs::output::stats::nearest_slot_pairs;
use uavbs::output::summary::Summary;
use uavbs::roles::telemetry::{Status, TelemetryRow};

fn paper(overrides: &[&str]) -> Config {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    config::parse_with_overrides("paper", PAPER_HEXAGON_TOML, &overrides)
        .unwrap()
        .config
}

/// Runs `config` on `threads` threads; returns telemetry.csv and the summary without its
/// wall-clock figures.
fn fly(config: &Config, threads: usize, dir: &Path) -> (String, Summary) {
    let mut summary = run_inprocess_threads(config, dir, threads).unwrap();
    summary.wall_time_s = 0.0;
    summary.real_time_factor = 0.0;
    (
        std::fs::read_to_string(dir.join(TELEMETRY_CSV)).unwrap(),
        summary,
    )
}

#[test]
fn thread_count_does_not_change_telemetry_or_summary() {
    let scaled = uavbs::bench::fleet::fleet_config(80, 400).unwrap();
    // Enough vehicles that the control steps and the airframes really are split across
    // threads (small fleets stay on one), flown past the assignment into transit.
    let big = uavbs::bench::fleet::fleet_config(400, 700).unwrap();
    let big_consensus = uavbs::bench::fleet::fleet_config_with(
        400,
        300,
        &["strategy.kind=consensus", "strategy.graph=ring"],
    )
    .unwrap();
    let cases = [
        ("paper", paper(&[])),
        (
            "consensus ring (peer states every step)",
            paper(&["strategy.kind=consensus", "strategy.graph=ring"]),
        ),
        ("80 vehicles", scaled),
        ("400 vehicles (parallel control steps and airframes)", big),
        (
            "400 vehicles, consensus ring (parallel, peer states heard)",
            big_consensus,
        ),
    ];
    for (name, config) in cases {
        let one = tempfile::tempdir().unwrap();
        let two = tempfile::tempdir().unwrap();
        let (t1, s1) = fly(&config, 1, one.path());
        let (t2, s2) = fly(&config, 2, two.path());
        assert!(t1.lines().count() > 1000, "{name}: telemetry has rows");
        assert!(
            t1 == t2,
            "{name}: telemetry differs between 1 and 2 threads"
        );
        assert_eq!(s1, s2, "{name}");
        assert!(s1.messages["sensor_actuator"].count > 0, "{name}");
    }
}

#[test]
fn a_whole_mission_of_300_vehicles_is_the_same_on_two_threads_and_measures_its_formation() {
    // Through the transfer, where the group-path queries run and the formation statistics pair
    // each vehicle with its nearest slots (more than 64 in transfer).
    let mut config = uavbs::bench::fleet::fleet_config(300, 1).unwrap();
    config.scenario.duration_s = None;
    config.output.telemetry_every_ticks = 50;
    let one = tempfile::tempdir().unwrap();
    let two = tempfile::tempdir().unwrap();
    let (t1, s1) = fly(&config, 1, one.path());
    let (t2, s2) = fly(&config, 2, two.path());
    assert!(t1 == t2, "telemetry differs between 1 and 2 threads");
    assert_eq!(s1, s2);
    let f = s1.formation;
    let transfer: Vec<_> = s1.stages.iter().filter(|s| s.name == "transfer").collect();
    assert_eq!(transfer.len(), 300, "every vehicle flew the transfer");
    assert_eq!(f.samples, transfer.iter().map(|s| s.samples).sum::<u64>());
    // Each of the 8 nearest slots makes a pair, each pair found from both ends at most: 4 to 8
    // pairs per vehicle in transfer once all are (4.17 measured; fewer while they join).
    assert!(
        f.pair_samples > 3 * f.samples && f.pair_samples <= 8 * f.samples,
        "{f:?}"
    );
    assert!(f.max_relative_distance_error_m.is_finite() && f.max_relative_distance_error_m > 0.0);
}

#[test]
fn the_mission_benchmark_times_each_phase_of_the_planned_mission() {
    let phases = uavbs::bench::engine::engine_mission_bench(12, 1).unwrap();
    let names: Vec<&str> = phases.iter().map(|p| p.phase).collect();
    assert_eq!(
        names,
        [
            "circling at the starts",
            "transit, serving A",
            "transfer",
            "serving B",
            "whole mission"
        ]
    );
    let mut config = uavbs::bench::fleet::fleet_config(12, 1).unwrap();
    config.scenario.duration_s = None;
    let plan = uavbs::core::mission::MissionPlan::from_config(&config).unwrap();
    let uavbs::core::mission::PlanKind::Formation(f) = &plan.kind else {
        panic!("a formation")
    };
    // 10 Hz: 60 s of circling before the assignment, then transit and serving until 600 s.
    assert_eq!(phases[0].figures.ticks, 600);
    assert_eq!(phases[1].figures.ticks, 5400);
    assert_eq!(
        phases[2].figures.ticks,
        (f.transfer_duration_s() / plan.dt_s).ceil() as u64
    );
    assert_eq!(
        phases[..4].iter().map(|p| p.figures.ticks).sum::<u64>(),
        plan.ticks
    );
    assert_eq!(phases[4].figures.ticks, plan.ticks);
    for p in &phases {
        assert!(
            p.figures.ns_per_vehicle_step > 0.0 && p.figures.real_time_factor > 0.0,
            "{p:?}"
        );
    }
}

#[test]
fn thinned_telemetry_keeps_every_tenth_tick_and_the_same_statistics() {
    let full_dir = tempfile::tempdir().unwrap();
    let thin_dir = tempfile::tempdir().unwrap();
    let (full, full_summary) = fly(&paper(&[]), 1, full_dir.path());
    let (thin, thin_summary) = fly(
        &paper(&["output.telemetry_every_ticks=10"]),
        1,
        thin_dir.path(),
    );
    let vehicles = full_summary.vehicles;
    let full_lines: Vec<&str> = full.lines().collect();
    let expected: Vec<&str> = std::iter::once(full_lines[0])
        .chain(
            full_lines[1..]
                .chunks(vehicles)
                .step_by(10)
                .flatten()
                .copied(),
        )
        .collect();
    let thin_lines: Vec<&str> = thin.lines().collect();
    assert_eq!(thin_lines, expected);
    let ticks = full_summary.ticks as usize;
    assert_eq!(thin_lines.len() - 1, ticks.div_ceil(10) * vehicles);
    assert_eq!(full_summary.stages, thin_summary.stages);
    assert_eq!(full_summary.formation, thin_summary.formation);
    assert_eq!(full_summary.loose_coupling, thin_summary.loose_coupling);
    assert_eq!(full_summary.energy_j, thin_summary.energy_j);

    let off_dir = tempfile::tempdir().unwrap();
    let (off, off_summary) = fly(
        &paper(&["output.telemetry_every_ticks=0"]),
        1,
        off_dir.path(),
    );
    assert_eq!(off.lines().collect::<Vec<_>>(), vec![full_lines[0]]);
    assert_eq!(full_summary.formation, off_summary.formation);
}

#[test]
fn sweep_writes_one_row_per_run_with_the_swept_values_and_each_runs_figures() {
    let out = tempfile::tempdir().unwrap();
    let axes = vec![
        SweepAxis {
            key: "control.lookahead_m".to_string(),
            values: vec!["50".to_string(), "80".to_string()],
        },
        SweepAxis {
            key: "updates.policy".to_string(),
            values: vec!["event".to_string()],
        },
    ];
    let text = PAPER_HEXAGON_TOML.to_string();
    let rows = run_sweep(&SweepOptions {
        config_name: "paper".to_string(),
        config_text: text,
        axes,
        seeds: 2,
        out: out.path().to_path_buf(),
        threads: 2,
    })
    .unwrap();
    assert_eq!(rows.len(), 4);
    let mut reader = csv::Reader::from_path(out.path().join(SWEEP_CSV)).unwrap();
    let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    let mut expected_header = vec![
        "run".to_string(),
        "control.lookahead_m".to_string(),
        "updates.policy".to_string(),
        "seed".to_string(),
    ];
    expected_header.extend(SUMMARY_COLUMNS.iter().map(|c| c.to_string()));
    assert_eq!(header, expected_header);
    let records: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(records.len(), 4);
    let base_seed = paper(&[]).scenario.seed;
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r[0], i.to_string());
        assert_eq!(&r[1], ["50", "50", "80", "80"][i]);
        assert_eq!(r[3].parse::<u64>().unwrap(), base_seed + (i as u64 % 2));
        // The figures are the run's own summary.json (which is written to 15 significant digits).
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
        let run_dir = Path::new(&r[header.len() - 1]);
        let summary: Summary =
            serde_json::from_str(&std::fs::read_to_string(run_dir.join(SUMMARY_JSON)).unwrap())
                .unwrap();
        let mean_position: f64 = r[4].parse().unwrap();
        assert!(close(
            mean_position,
            summary.formation.mean_position_error_m
        ));
        assert!(mean_position > 0.0);
        let fraction: f64 = r[7].parse().unwrap();
        assert!(close(
            fraction,
            summary.loose_coupling.within_epsilon_fraction
        ));
        assert!(fraction > 0.5 && fraction <= 1.0);
        let config_toml = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
        let lookahead = config::parse_with_overrides("run", &config_toml, &[])
            .unwrap()
            .config
            .control
            .lookahead_m;
        assert_eq!(lookahead, [50.0, 50.0, 80.0, 80.0][i]);
    }
    // A different look-ahead flies differently.
    assert_ne!(records[0][4], records[2][4]);
}

fn row(vehicle: u32, x: f64, y: f64) -> TelemetryRow {
    TelemetryRow {
        t_s: 0.0,
        vehicle,
        stage: uavbs::core::mission::Stage::Transfer,
        x_m: x,
        y_m: y,
        z_m: 100.0,
        heading_rad: 0.0,
        speed_mps: 30.0,
        lat_accel_mps2: 0.0,
        along_accel_mps2: 0.0,
        ref_x_m: x,
        ref_y_m: y,
        vp_x_m: x,
        vp_y_m: y,
        tracking_error_m: 0.0,
        airspeed_mps: 30.0,
        status: Status::Ok,
    }
}

#[test]
fn nearest_slot_pairs_are_the_brute_force_k_nearest() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for (n, k, clustered) in [
        (200, 8, false),
        (500, 5, true),
        (70, 8, false),
        (9, 8, false),
    ] {
        let rows: Vec<TelemetryRow> = (0..n)
            .map(|i| {
                let (x, y) = if clustered && i % 2 == 0 {
                    (rng.gen_range(0.0..50.0), rng.gen_range(0.0..50.0))
                } else {
                    (rng.gen_range(0.0..20_000.0), rng.gen_range(0.0..3_000.0))
                };
                row(i as u32, x, y)
            })
            .collect();
        let mut brute = Vec::new();
        for (i, a) in rows.iter().enumerate() {
            let mut d: Vec<(f64, usize)> = rows
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(j, b)| {
                    (
                        (a.vp_x_m - b.vp_x_m).powi(2) + (a.vp_y_m - b.vp_y_m).powi(2),
                        j,
                    )
                })
                .collect();
            d.sort_by(|p, q| p.partial_cmp(q).unwrap());
            for &(_, j) in d.iter().take(k) {
                brute.push((i.min(j) as u32, i.max(j) as u32));
            }
        }
        brute.sort_unstable();
        brute.dedup();
        let desired: Vec<[f64; 2]> = rows.iter().map(|r| [r.vp_x_m, r.vp_y_m]).collect();
        assert_eq!(nearest_slot_pairs(&desired, k), brute, "n {n}, k {k}");
    }
}

#[test]
fn repeated_mission_benchmarks_report_each_phases_fastest_run_and_median() {
    use uavbs::bench::engine::{phase_spreads, EngineBench, PhaseBench};
    let run = |ns: [f64; 2]| -> Vec<PhaseBench> {
        ["transfer", "whole mission"]
            .iter()
            .zip(ns)
            .map(|(&phase, ns)| PhaseBench {
                phase,
                figures: EngineBench {
                    vehicles: 10,
                    ticks: 100,
                    threads: 1,
                    ticks_per_s: 1e9 / (ns * 10.0),
                    ns_per_vehicle_step: ns,
                    real_time_factor: 0.1 * 1e9 / (ns * 10.0),
                },
            })
            .collect()
    };
    // The fastest transfer and the fastest whole mission come from different runs.
    let runs = vec![
        run([150.0, 104.0]),
        run([141.0, 109.0]),
        run([163.0, 101.0]),
    ];
    let spreads = phase_spreads(&runs);
    assert_eq!(spreads.len(), 2);
    assert_eq!(spreads[0].phase, "transfer");
    assert_eq!(spreads[0].fastest, runs[1][0].figures);
    assert_eq!(spreads[0].median_ns_per_vehicle_step, 150.0);
    assert_eq!(spreads[1].phase, "whole mission");
    assert_eq!(spreads[1].fastest, runs[2][1].figures);
    assert_eq!(spreads[1].median_ns_per_vehicle_step, 104.0);
    // An even count takes the mean of the middle two; none gives none.
    let even = phase_spreads(&runs[..2]);
    assert_eq!(even[1].median_ns_per_vehicle_step, 106.5);
    assert!(phase_spreads(&[]).is_empty());
}
