//! `uavbs bench engine`: the in-process engine on the scaled polygon scenario at 10 Hz, with
//! telemetry off (statistics on): ticks per second, nanoseconds per vehicle step and real-time
//! factor, over a number of ticks or over the whole mission phase by phase.
use crate::core::config::Config;
use crate::fleet::run::{InProcessEngine, RunError};
use crate::output::run_dir::Recorder;
use crate::roles::setup::epsilon_of;

/// Figures of one `uavbs bench engine` measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineBench {
    pub vehicles: usize,
    pub ticks: u64,
    pub threads: usize,
    pub ticks_per_s: f64,
    pub ns_per_vehicle_step: f64,
    pub real_time_factor: f64,
}

/// Measures the in-process engine (see the module doc).
pub fn engine_bench(vehicles: usize, ticks: u64, threads: usize) -> Result<EngineBench, RunError> {
    engine_bench_with(vehicles, ticks, threads, &[])
}

/// [`engine_bench`] of the scaled scenario with `overrides` applied (a strategy, a radio).
pub fn engine_bench_with(
    vehicles: usize,
    ticks: u64,
    threads: usize,
    overrides: &[&str],
) -> Result<EngineBench, RunError> {
    let config = super::fleet::fleet_config_with(vehicles, ticks + 1, overrides)
        .map_err(|e| RunError::Runtime(e.to_string()))?;
    let mut engine = bench_engine_of(&config, threads)?;
    engine.run_ticks(1)?;
    let started = std::time::Instant::now();
    engine.run_ticks(ticks)?;
    Ok(EngineBench::timed(
        &engine,
        ticks,
        threads,
        started.elapsed().as_secs_f64(),
    ))
}

impl EngineBench {
    fn timed(engine: &InProcessEngine, ticks: u64, threads: usize, wall_s: f64) -> EngineBench {
        let wall_s = wall_s.max(1e-12);
        let vehicles = engine.plan.vehicles;
        EngineBench {
            vehicles,
            ticks,
            threads,
            ticks_per_s: ticks as f64 / wall_s,
            ns_per_vehicle_step: wall_s * 1e9 / (ticks as f64 * vehicles.max(1) as f64),
            real_time_factor: ticks as f64 * engine.plan.dt_s / wall_s,
        }
    }
}

/// The benchmark's engine: statistics on, telemetry off.
fn bench_engine_of(config: &Config, threads: usize) -> Result<InProcessEngine, RunError> {
    InProcessEngine::new(config, Recorder::stats_only(epsilon_of(config)), threads)
}

/// The figures of one phase of a whole-mission engine benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseBench {
    pub phase: &'static str,
    pub figures: EngineBench,
}

/// One phase over repeated mission benchmarks: its fastest run and the median time per step.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseSpread {
    pub phase: &'static str,
    pub fastest: EngineBench,
    pub median_ns_per_vehicle_step: f64,
}

/// Each phase of `runs` (results of [`engine_mission_bench`], the same phases in the same
/// order): the fastest run and the median (of the middle two for an even count). Shared hosts
/// vary by a tenth from one run to the next, so one run says little.
pub fn phase_spreads(runs: &[Vec<PhaseBench>]) -> Vec<PhaseSpread> {
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    (0..first.len())
        .map(|k| {
            let mut of_phase: Vec<&EngineBench> = runs.iter().map(|r| &r[k].figures).collect();
            of_phase.sort_by(|a, b| a.ns_per_vehicle_step.total_cmp(&b.ns_per_vehicle_step));
            let middle = of_phase.len() / 2;
            let median_ns_per_vehicle_step = if of_phase.len() % 2 == 1 {
                of_phase[middle].ns_per_vehicle_step
            } else {
                0.5 * (of_phase[middle - 1].ns_per_vehicle_step
                    + of_phase[middle].ns_per_vehicle_step)
            };
            PhaseSpread {
                phase: first[k].phase,
                fastest: *of_phase[0],
                median_ns_per_vehicle_step,
            }
        })
        .collect()
}

/// Flies the scaled polygon scenario's whole mission in process and times each phase: circling
/// at the starts (before the assignment), transit and serving area A, the transfer along the
/// group path, serving area B, and the whole mission.
pub fn engine_mission_bench(vehicles: usize, threads: usize) -> Result<Vec<PhaseBench>, RunError> {
    engine_mission_bench_with(vehicles, threads, &[])
}

/// [`engine_mission_bench`] of the scaled scenario with `overrides` applied (a strategy, a
/// radio): loose coupling talks only at its events, so only a whole mission shows its radio.
pub fn engine_mission_bench_with(
    vehicles: usize,
    threads: usize,
    overrides: &[&str],
) -> Result<Vec<PhaseBench>, RunError> {
    let mut config = super::fleet::fleet_config_with(vehicles, 1, overrides)
        .map_err(|e| RunError::Runtime(e.to_string()))?;
    // The mission's own end: the transfer's length and area B's serving time.
    config.scenario.duration_s = None;
    let mut engine = bench_engine_of(&config, threads)?;
    let plan = engine.plan.clone();
    let crate::core::mission::PlanKind::Formation(f) = &plan.kind else {
        unreachable!("the bench scenario is a formation")
    };
    let transfer_end = f.transfer_tick + (f.transfer_duration_s() / plan.dt_s).ceil() as u64;
    let phases = [
        ("circling at the starts", f.assign_tick),
        ("transit, serving A", f.transfer_tick),
        ("transfer", transfer_end.min(plan.ticks)),
        ("serving B", plan.ticks),
    ];
    let mut figures = Vec::new();
    let mut total_s = 0.0;
    for (phase, until) in phases {
        let ticks = until.saturating_sub(engine.plant.tick());
        let started = std::time::Instant::now();
        engine.run_ticks(ticks)?;
        let wall_s = started.elapsed().as_secs_f64();
        total_s += wall_s;
        figures.push(PhaseBench {
            phase,
            figures: EngineBench::timed(&engine, ticks, threads, wall_s),
        });
    }
    figures.push(PhaseBench {
        phase: "whole mission",
        figures: EngineBench::timed(&engine, engine.plant.tick(), threads, total_s),
    });
    Ok(figures)
}
