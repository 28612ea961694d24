//! The paper's claims (section IV) as tests with numbers, on the paper scenario. Variants are
//! made the way a user makes them: `--set`-style overrides on config/paper-hexagon.toml.
mod common;

use common::*;
use itertools::Itertools;
use uavbs::core::config::{Config, Mission};
use uavbs::core::geometry::{unit, vec2, Vec2};
use uavbs::core::mission::Stage;
use uavbs::fleet::run::run_inprocess;
use uavbs::roles::telemetry::TelemetryRow;

const VEHICLES: u32 = 6;
const REALISTIC_WINDY: [&str; 3] = [
    "airframe.model=realistic",
    "airframe.wind.velocity_mps=[5.0, 3.0]",
    "airframe.wind.turbulence={ kind = \"dryden\", sigma_mps = 1.5, length_scale_m = 533.0 }",
];

/// Rows of `rows` whose time lies in [from, to].
fn between(rows: &[TelemetryRow], from: f64, to: f64) -> Vec<TelemetryRow> {
    rows.iter()
        .filter(|r| r.t_s >= from && r.t_s <= to)
        .copied()
        .collect()
}

fn max_error(rows: &[TelemetryRow]) -> f64 {
    max(rows.iter().map(|r| r.tracking_error_m))
}

fn max_accel(rows: &[TelemetryRow]) -> f64 {
    max(rows.iter().map(|r| r.lat_accel_mps2.abs()))
}

#[test]
fn c1_on_a_circle_the_direction_controller_alone_keeps_the_error_small() {
    // While serving, virtual points are fixed centres, so the error controller only holds the
    // cruise speed: tracking is guidance alone.
    let dir = tempfile::tempdir().unwrap();
    let summary = run_inprocess(&Config::paper(), dir.path()).unwrap();
    let rows = fly(&Config::paper());
    for v in 0..VEHICLES {
        let mine = of_vehicle(&rows, v);
        let entered = stage_start(&mine, v, Stage::ServeA).unwrap();
        let left = stage_end(&mine, v, Stage::ServeA).unwrap();
        // The entry turn (the vehicle arrives radially) is over within 8 s at the 1 m level;
        // allow 60 s. Afterwards the error is the ΔT = 1 s steady state of a 400 m circle,
        // 8.46 mm (tests/theory.rs derives it), on every vehicle.
        let settled: Vec<TelemetryRow> = between(&mine, entered + 60.0, left)
            .into_iter()
            .filter(|r| r.stage == Stage::ServeA)
            .collect();
        assert!(
            settled.len() > 300,
            "vehicle {v}: {} settled samples",
            settled.len()
        );
        let mean_error = mean(settled.iter().map(|r| r.tracking_error_m));
        assert!(
            (mean_error - 0.00846).abs() < 5e-4,
            "vehicle {v}: mean serve_a error {mean_error} m"
        );
        assert!(
            max_error(&settled) < 0.01,
            "vehicle {v}: max settled error {}",
            max_error(&settled)
        );
        // The direction controller's demand is the centripetal one (V²/R = 2.25, 2.2542 at ΔT = 1 s).
        let accel = mean(settled.iter().map(|r| r.lat_accel_mps2));
        assert!(
            (accel - 2.2542).abs() < 1e-3,
            "vehicle {v}: mean lateral accel {accel}"
        );
        // No along-track action beyond holding cruise speed.
        assert!(max(settled.iter().map(|r| r.along_accel_mps2.abs())) < 1e-6);
    }
    // Eq. 2 over both serving stages, entry turns included: 98.6 % of samples within ε = 10 m.
    let lc = summary.loose_coupling;
    assert_eq!(lc.epsilon_m, 10.0);
    assert!(lc.serve_samples > 4000, "{lc:?}");
    assert!(lc.within_epsilon_fraction > 0.97, "{lc:?}");
    let serve_a: Vec<_> = summary
        .stages
        .iter()
        .filter(|s| s.name == "serve_a")
        .collect();
    assert_eq!(serve_a.len(), VEHICLES as usize);
    for s in serve_a {
        // Entry transient included, the stage mean stays below half a metre (0.31–0.49 m).
        assert!(s.mean_tracking_error_m < 0.6, "{s:?}");
    }
}

#[test]
fn c2_error_and_lateral_accel_peak_at_line_circle_transitions() {
    let rows = fly(&Config::paper());
    for v in 0..VEHICLES {
        let mine = of_vehicle(&rows, v);
        let t_transit = stage_start(&mine, v, Stage::Transit).unwrap();
        let t_serve = stage_start(&mine, v, Stage::ServeA).unwrap();
        let serve_end = stage_end(&mine, v, Stage::ServeA).unwrap();
        let third = (t_serve - t_transit) / 3.0;
        let transit_middle = between(&mine, t_transit + third, t_serve - third);
        let serve_third = (serve_end - t_serve) / 3.0;
        let serve_middle = between(&mine, t_serve + serve_third, serve_end - serve_third);
        let steady_error = max_error(&transit_middle).max(max_error(&serve_middle));
        let steady_accel = max_accel(&transit_middle).max(max_accel(&serve_middle));
        // Steady: the line is flown exactly, the circle at 8.5 mm and 2.254 m/s².
        assert!(
            steady_error < 0.01,
            "vehicle {v}: steady error {steady_error}"
        );
        assert!(
            steady_accel < 2.26,
            "vehicle {v}: steady accel {steady_accel}"
        );

        // Line → circle (transit → serve_a): measured 41–57 m and 2V²/L = 30 m/s².
        let around_entry = between(&mine, t_serve - 20.0, t_serve + 20.0);
        let (entry_error, entry_accel) = (max_error(&around_entry), max_accel(&around_entry));
        assert!(
            entry_error > 1000.0 * steady_error && entry_error > 30.0,
            "vehicle {v}: {entry_error} vs {steady_error}"
        );
        assert!(
            entry_accel > 10.0 * steady_accel,
            "vehicle {v}: {entry_accel} vs {steady_accel}"
        );
        // At (or, for vehicle 5, within 0.002 % of) the law's ceiling 2V²/L = 30 m/s².
        assert!(
            entry_accel > 29.99 && entry_accel <= 30.0 + 1e-9,
            "vehicle {v}: reaches 2V²/L, got {entry_accel}"
        );

        // Circle → line (start → transit): the line starts at the start circle's centre, 100 m
        // from the vehicle; measured 41–99 m and 18–30 m/s².
        let around_exit = between(&mine, t_transit - 20.0, t_transit + 20.0);
        assert!(
            max_error(&around_exit) > 30.0,
            "vehicle {v}: {}",
            max_error(&around_exit)
        );
        assert!(
            max_accel(&around_exit) > 5.0 * steady_accel,
            "vehicle {v}: {}",
            max_accel(&around_exit)
        );
    }
}

/// Mean distance to the virtual point over the whole transfer (stages join and transfer; with
/// γ = 0 a vehicle never gets within the join tolerance, so "transfer" alone would be empty).
fn transfer_position_error(config: &Config) -> f64 {
    let rows = fly(config);
    mean(
        rows.iter()
            .filter(|r| matches!(r.stage, Stage::Join | Stage::Transfer))
            .map(|r| (position(r) - vp(r)).norm()),
    )
}

fn with_gamma(base: &[&str], gamma: f64) -> Config {
    let gamma = format!("error_feedback.gamma={gamma:?}");
    let mut overrides = base.to_vec();
    overrides.push(&gamma);
    paper_with(&overrides)
}

#[test]
fn c3_error_feedback_lowers_the_transfer_error_with_the_ideal_airframe() {
    // Measured: γ = 0: 379 m, 0.3: 119 m, 1: 87 m, 3: 72 m (the mean includes the join, which
    // starts up to 400 m from the moving virtual point).
    let errors: Vec<f64> = [0.0, 0.3, 1.0, 3.0]
        .iter()
        .map(|&g| transfer_position_error(&with_gamma(&[], g)))
        .collect();
    assert!(
        errors[2] < 0.35 * errors[0],
        "γ = 1: {} m vs γ = 0: {} m",
        errors[2],
        errors[0]
    );
    assert!(
        errors.windows(2).all(|w| w[1] < w[0]),
        "not decreasing in γ: {errors:?}"
    );
    assert_within("γ = 0 mean transfer error (m)", errors[0], 300.0, 450.0);
    assert_within("γ = 1 mean transfer error (m)", errors[2], 60.0, 110.0);
}

#[test]
fn c3_error_feedback_lowers_the_transfer_error_with_the_realistic_airframe_in_wind() {
    // Realistic airframe (45° bank limit, roll lag), 5.8 m/s wind, Dryden turbulence σ = 1.5 m/s.
    // Measured over three turbulence seeds, γ = 0 / 1 / 3:
    //   seed 1: 504 / 358 / 263 m;  seed 2: 383 / 217 / 194 m;  seed 3: 492 / 309 / 229 m.
    for seed in [1, 2, 3] {
        let seed_override = format!("scenario.seed={seed}");
        let mut base = REALISTIC_WINDY.to_vec();
        base.push(&seed_override);
        let off = transfer_position_error(&with_gamma(&base, 0.0));
        let on = transfer_position_error(&with_gamma(&base, 1.0));
        let strong = transfer_position_error(&with_gamma(&base, 3.0));
        assert!(
            on < 0.8 * off,
            "seed {seed}: γ = 1: {on} m vs γ = 0: {off} m"
        );
        assert!(
            strong < 0.65 * off,
            "seed {seed}: γ = 3: {strong} m vs γ = 0: {off} m"
        );
    }
}

#[test]
fn c3_does_not_hold_for_a_small_gamma_in_wind() {
    // The claim "γ > 0 lowers the error" fails for small γ in wind: at γ = 0.1 the loop's
    // natural period 2π·√(L/γ) = 154 s is most of the 227 s transfer, no vehicle joins, and the
    // mean error is HIGHER than with the controller off (677 vs 504 m, seed 1; likewise seeds
    // 2 and 3). Without wind γ = 0.1 still helps (269 vs 379 m). Asserted so that a change of
    // this behaviour is noticed.
    let off = transfer_position_error(&with_gamma(&REALISTIC_WINDY, 0.0));
    let weak = transfer_position_error(&with_gamma(&REALISTIC_WINDY, 0.1));
    assert!(weak > off, "γ = 0.1: {weak} m vs γ = 0: {off} m");
    let calm_off = transfer_position_error(&with_gamma(&[], 0.0));
    let calm_weak = transfer_position_error(&with_gamma(&[], 0.1));
    assert!(
        calm_weak < 0.8 * calm_off,
        "ideal, calm: γ = 0.1: {calm_weak} m vs γ = 0: {calm_off} m"
    );
}

#[test]
fn the_optimal_assignment_is_not_the_identity_and_equals_brute_force() {
    let config = Config::paper();
    let Mission::Formation(m) = &config.mission else {
        panic!("the paper scenario is a formation mission")
    };
    let starts: Vec<Vec2> = m.start_positions.iter().map(|p| vec2(p[0], p[1])).collect();
    // The hexagon built here from docs/decisions.md §2, independently of the crate's formation code:
    // vertex k at 1500 m and 60°·k from area A's centre.
    let area_a = vec2(1062.0, 1062.0);
    let slots: Vec<Vec2> = (0..6)
        .map(|k| area_a + 1500.0 * unit(std::f64::consts::FRAC_PI_3 * k as f64))
        .collect();
    let total = |perm: &[usize]| {
        perm.iter()
            .enumerate()
            .map(|(v, &s)| (starts[v] - slots[s]).norm())
            .sum::<f64>()
    };
    let mut ranked: Vec<(f64, Vec<usize>)> =
        (0..6).permutations(6).map(|p| (total(&p), p)).collect();
    assert_eq!(ranked.len(), 720);
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (best_total, best) = ranked[0].clone();
    // The optimum is unique by a clear margin, so comparing pairs is meaningful.
    assert!(
        ranked[1].0 - best_total > 1.0,
        "runner-up {} vs {best_total}",
        ranked[1].0
    );
    assert_ne!(
        best,
        (0..6).collect::<Vec<_>>(),
        "the scenario should not assign the identity"
    );
    assert!(total(&[0, 1, 2, 3, 4, 5]) > best_total + 100.0);

    let dir = tempfile::tempdir().unwrap();
    let summary = run_inprocess(&config, dir.path()).unwrap();
    assert_eq!(summary.assignments.len(), 1);
    let event = &summary.assignments[0];
    assert_eq!(event.t_s, 60.0);
    for (k, slot) in event.slots.iter().enumerate() {
        assert!(
            (vec2(slot[0], slot[1]) - slots[k]).norm() < 1e-9,
            "slot {k}: {slot:?} vs {:?}",
            slots[k]
        );
    }
    let solved: Vec<usize> = event.pairs.iter().sorted().map(|p| p[1]).collect();
    assert_eq!(
        solved, best,
        "coordinator {:?} vs brute force {best:?}",
        event.pairs
    );
    assert!(
        (event.total_distance_m - best_total).abs() < 1e-6,
        "{} vs {best_total}",
        event.total_distance_m
    );
    assert!((event.cost - best_total).abs() < 1e-6);
}

#[test]
fn two_in_process_runs_write_identical_telemetry() {
    // Turbulence exercises the random streams too.
    let config = paper_with(&REALISTIC_WINDY);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let summary_a = run_inprocess(&config, a.path()).unwrap();
    let summary_b = run_inprocess(&config, b.path()).unwrap();
    let telemetry_a = std::fs::read(a.path().join("telemetry.csv")).unwrap();
    let telemetry_b = std::fs::read(b.path().join("telemetry.csv")).unwrap();
    assert!(telemetry_a.len() > 100_000, "{} bytes", telemetry_a.len());
    assert!(
        telemetry_a == telemetry_b,
        "telemetry differs between two runs of the same config"
    );
    assert_eq!(summary_a.formation, summary_b.formation);
    assert_eq!(summary_a.energy_j, summary_b.energy_j);
    assert_eq!(
        std::fs::read(a.path().join("config.toml")).unwrap(),
        std::fs::read(b.path().join("config.toml")).unwrap()
    );
    // A different seed changes the turbulence, so the check above is not vacuous.
    let c = tempfile::tempdir().unwrap();
    let mut reseeded = config.clone();
    reseeded.scenario.seed = 2;
    run_inprocess(&reseeded, c.path()).unwrap();
    assert!(std::fs::read(c.path().join("telemetry.csv")).unwrap() != telemetry_a);
    // And the ideal paper scenario too.
    let (d, e) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run_inprocess(&Config::paper(), d.path()).unwrap();
    run_inprocess(&Config::paper(), e.path()).unwrap();
    assert!(
        std::fs::read(d.path().join("telemetry.csv")).unwrap()
            == std::fs::read(e.path().join("telemetry.csv")).unwrap()
    );
}
