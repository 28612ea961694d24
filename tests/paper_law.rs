//! The paper's error controller (eq. 15 exactly, `config/paper-law.toml`) against the default
//! damped one, over one window: the moving structure (join + transfer), the window of
//! summary.json's `formation`. The paper's law does not converge along track: it swings in a
//! cycle whose period the linear theory gives, d²dx/dt² = −(γ/L)·dx, T = 2π·√(L/γ), and whose
//! size the speed envelope sets (docs/fidelity.md).
//!
//! `cargo test --profile release-tests --test paper_law -- --nocapture` prints the table of
//! docs/fidelity.md.
mod common;

use common::*;
use std::f64::consts::TAU;
use uavbs::core::config::{self, Config};
use uavbs::core::geometry::unit;
use uavbs::output::stats::{FormationFigures, FormationWindow, StatsAccumulator};
use uavbs::roles::telemetry::TelemetryRow;

const PAPER_LAW_TOML: &str = include_str!("../config/paper-law.toml");
const GAMMAS: [f64; 4] = [0.3, 1.0, 3.0, 10.0];
/// The end of the window where the damped law has settled for γ ≥ 1, s.
const LATE_S: f64 = 60.0;
/// The default speed envelope (`error_feedback.min_speed_mps`, `max_speed_mps`) and L.
const MIN_SPEED_MPS: f64 = 22.0;
const MAX_SPEED_MPS: f64 = 40.0;
const LOOKAHEAD_M: f64 = 60.0;

fn paper_law() -> Config {
    config::parse("config/paper-law.toml", PAPER_LAW_TOML)
        .expect("config/paper-law.toml is valid")
        .config
}

/// `base` with `error_feedback.gamma` set.
fn with_gamma(base: &Config, gamma: f64) -> Config {
    let mut c = base.clone();
    c.error_feedback.gamma = gamma;
    c
}

/// The formation figures over the moving structure, as summary.json computes them.
fn moving_window(rows: &[TelemetryRow], vehicles: usize) -> FormationFigures {
    let mut stats = StatsAccumulator::new(10.0);
    for tick in rows.chunks(vehicles) {
        stats.add_tick(tick);
    }
    stats.formation().moving
}

/// The along-track error dx (vehicle frame, x along the velocity: > 0 ahead of the virtual
/// point) of one vehicle over the moving window, as (t, dx). The ideal airframe in still air
/// flies along its heading.
fn along_track_error(rows: &[TelemetryRow], vehicle: u32) -> Vec<(f64, f64)> {
    let window = FormationWindow::MOVING_STRUCTURE;
    rows.iter()
        .filter(|r| r.vehicle == vehicle && window.contains(r.stage))
        .map(|r| (r.t_s, (position(r) - vp(r)).dot(&unit(r.heading_rad))))
        .collect()
}

/// An oscillation of one vehicle's dx over the second half of the window (the first holds the
/// catch-up from the serving circle, up to ≈ 450 m behind at the speed limit): half its
/// peak-to-peak swing, and its period from the upward crossings of the mean (linearly
/// interpolated), None with fewer than two.
struct Cycle {
    amplitude_m: f64,
    period_s: Option<f64>,
}

fn cycle(series: &[(f64, f64)]) -> Cycle {
    let middle = 0.5 * (series[0].0 + series[series.len() - 1].0);
    let late: Vec<(f64, f64)> = series
        .iter()
        .copied()
        .filter(|(t, _)| *t >= middle)
        .collect();
    let (lo, hi) = late
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, x)| {
            (lo.min(*x), hi.max(*x))
        });
    let centre = mean(late.iter().map(|(_, x)| *x));
    let crossings: Vec<f64> = late
        .windows(2)
        .filter(|w| w[0].1 < centre && w[1].1 >= centre)
        .map(|w| w[0].0 + (centre - w[0].1) / (w[1].1 - w[0].1) * (w[1].0 - w[0].0))
        .collect();
    let period_s = (crossings.len() >= 2)
        .then(|| (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64);
    Cycle {
        amplitude_m: 0.5 * (hi - lo),
        period_s,
    }
}

/// One row of the two-law table: both laws at one γ.
struct LawRow {
    gamma: f64,
    damped: FormationFigures,
    paper: FormationFigures,
    /// Paper law, over vehicles: the smallest and largest along-track swing (± m) and the
    /// mean measured period.
    paper_amplitude_m: (f64, f64),
    paper_period_s: Option<f64>,
    /// Damped law: the largest |dx| over vehicles in the last [`LATE_S`] of the window.
    damped_late_m: f64,
}

fn theory_period_s(gamma: f64) -> f64 {
    TAU * (LOOKAHEAD_M / gamma).sqrt()
}

/// The swing of the undamped oscillator d²dx/dt² = −(γ/L)·dx whose speed spans the speed
/// envelope, ±½(v_max − v_min) around cruise: ½(v_max − v_min)·√(L/γ).
fn envelope_swing_m(gamma: f64) -> f64 {
    0.5 * (MAX_SPEED_MPS - MIN_SPEED_MPS) * (LOOKAHEAD_M / gamma).sqrt()
}

fn law_row(gamma: f64) -> LawRow {
    let damped_config = with_gamma(&Config::paper(), gamma);
    assert_eq!(
        (
            damped_config.error_feedback.min_speed_mps,
            damped_config.error_feedback.max_speed_mps,
            damped_config.control.lookahead_m
        ),
        (MIN_SPEED_MPS, MAX_SPEED_MPS, LOOKAHEAD_M)
    );
    let paper_config = with_gamma(&paper_law(), gamma);
    let vehicles = 6;
    let (damped_rows, paper_rows) = (fly(&damped_config), fly(&paper_config));
    let paper_cycles: Vec<Cycle> = (0..vehicles as u32)
        .map(|v| cycle(&along_track_error(&paper_rows, v)))
        .collect();
    let periods: Vec<f64> = paper_cycles.iter().filter_map(|c| c.period_s).collect();
    LawRow {
        gamma,
        damped: moving_window(&damped_rows, vehicles),
        paper: moving_window(&paper_rows, vehicles),
        paper_amplitude_m: (
            paper_cycles
                .iter()
                .map(|c| c.amplitude_m)
                .fold(f64::INFINITY, f64::min),
            max(paper_cycles.iter().map(|c| c.amplitude_m)),
        ),
        paper_period_s: (!periods.is_empty()).then(|| mean(periods.iter().copied())),
        damped_late_m: max((0..vehicles as u32).map(|v| {
            let series = along_track_error(&damped_rows, v);
            let end = series[series.len() - 1].0;
            max(series
                .iter()
                .filter(|(t, _)| *t > end - LATE_S)
                .map(|(_, dx)| dx.abs()))
        })),
    }
}

fn print_table(rows: &[LawRow]) {
    println!(
        "| γ | damped (ζ = 0.7): mean / max error (m) | paper (ζ = 0): mean / max error (m) | paper: along-track swing ± (m) | ½(v_max − v_min)·√(L/γ) (m) | paper: period (s) | 2π√(L/γ) (s) | damped: max abs(dx), last {LATE_S} s (m) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let figures = |f: &FormationFigures| {
        format!(
            "{:.1} / {:.1}",
            f.mean_position_error_m.unwrap(),
            f.max_position_error_m.unwrap()
        )
    };
    for r in rows {
        println!(
            "| {} | {} | {} | {:.1}–{:.1} | {:.1} | {} | {:.1} | {:.2} |",
            r.gamma,
            figures(&r.damped),
            figures(&r.paper),
            r.paper_amplitude_m.0,
            r.paper_amplitude_m.1,
            envelope_swing_m(r.gamma),
            r.paper_period_s
                .map_or("—".to_string(), |p| format!("{p:.1}")),
            theory_period_s(r.gamma),
            r.damped_late_m
        );
    }
}

#[test]
fn the_paper_law_file_is_the_paper_scenario_with_eq_15_undamped() {
    let law = paper_law();
    assert_eq!(law.error_feedback.damping_ratio, 0.0);
    assert_eq!(law.scenario.name, "paper-law");
    let mut paper = Config::paper();
    paper.error_feedback.damping_ratio = 0.0;
    paper.scenario.name = "paper-law".into();
    assert_eq!(
        law, paper,
        "config/paper-law.toml drifted from the paper scenario"
    );
}

#[test]
fn both_laws_over_the_moving_window_and_the_paper_laws_cycle_against_the_linear_theory() {
    let rows: Vec<LawRow> = GAMMAS.iter().map(|&g| law_row(g)).collect();
    print_table(&rows);
    // γ = 0 switches both laws off: the same run, and the baseline of C3 for both.
    let off = moving_window(&fly(&with_gamma(&Config::paper(), 0.0)), 6);
    let off_paper = moving_window(&fly(&with_gamma(&paper_law(), 0.0)), 6);
    assert_eq!(off, off_paper);
    let off_mean = off.mean_position_error_m.expect("γ = 0 has join samples");
    println!(
        "γ = 0 (both laws): mean / max error {off_mean:.1} / {:.1} m over {} samples",
        off.max_position_error_m.unwrap(),
        off.samples
    );
    for r in &rows {
        let case = format!("γ = {}", r.gamma);
        let (damped, paper) = (
            r.damped.mean_position_error_m.unwrap(),
            r.paper.mean_position_error_m.unwrap(),
        );
        // C3 over the same window for both laws: the error controller lowers the error.
        assert!(
            damped < 0.5 * off_mean,
            "{case}: damped {damped} m vs off {off_mean} m"
        );
        assert!(
            paper < off_mean,
            "{case}: paper law {paper} m vs off {off_mean} m"
        );
        // The damping is what makes the difference: the paper law's error is larger.
        assert!(
            paper > damped,
            "{case}: paper {paper} m vs damped {damped} m"
        );
        // The paper law keeps swinging, every vehicle by the same amount: the envelope's.
        let (smallest, largest) = r.paper_amplitude_m;
        assert!(
            largest - smallest < 0.05 * largest,
            "{case}: swings {smallest}–{largest} m"
        );
        // The damped law has settled along track by the end of the window (γ ≥ 1).
        if r.gamma >= 1.0 {
            assert!(
                r.damped_late_m < 5.0,
                "{case}: damped |dx| {} m late",
                r.damped_late_m
            );
            assert!(
                smallest > 5.0 * r.damped_late_m.max(1.0),
                "{case}: {smallest} m"
            );
        }
    }
    // Where the acceleration limit (2 m/s²) clips little (γ ≤ 3: γ/L·swing ≤ 2.2 m/s²), the
    // cycle is the linear one: its period is 2π√(L/γ) and its swing that of a speed spanning
    // the envelope, to 10 %. At γ = 10 the demand is clipped to a bang–bang swing, slower
    // than the theory (asserted so that a change is noticed).
    for r in &rows {
        let case = format!("γ = {}", r.gamma);
        let period = r.paper_period_s.expect("a cycle in the half window");
        if r.gamma <= 3.0 {
            assert_rel(
                &format!("{case}: period vs 2π√(L/γ)"),
                period,
                theory_period_s(r.gamma),
                0.10,
            );
            assert_rel(
                &format!("{case}: swing vs the envelope's"),
                r.paper_amplitude_m.1,
                envelope_swing_m(r.gamma),
                0.10,
            );
        } else {
            assert!(
                period > 1.3 * theory_period_s(r.gamma),
                "{case}: period {period} s"
            );
        }
    }
}
