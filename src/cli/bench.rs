//! `uavbs bench fleet|engine|ipc|net`: run a benchmark of `crate::bench` and print its figures.
use super::CliError;
use crate::bench::engine::{
    engine_mission_bench, engine_mission_bench_with, phase_spreads, PhaseBench, PhaseSpread,
};
use crate::bench::ipc::{BenchIpcError, BenchIpcOptions};
use crate::engine::ipc::WaitMode;

pub fn bench_fleet(vehicles: usize, ticks: u64, wait: WaitMode) -> Result<(), CliError> {
    let dir = std::env::temp_dir().join(format!("uavbs-bench-fleet-{}", std::process::id()));
    let result = crate::bench::fleet::fleet(vehicles, ticks, wait, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let r = result?;
    println!(
        "fleet of {} vehicle processes, {} ticks at 10 Hz: {:.0} ticks/s ({:.0}× real time) over iceoryx2; \
         in process {:.0} ticks/s; launch to results {:.2} s",
        r.vehicles, r.ticks, r.ipc_ticks_per_s, r.ipc_real_time_factor, r.inproc_ticks_per_s, r.ipc_total_s
    );
    Ok(())
}

/// `uavbs bench engine`: the in-process engine on the scaled polygon scenario at 10 Hz, with
/// telemetry off (statistics on), ticks per second, nanoseconds per vehicle step and real-time
/// factor over `ticks` ticks after one warm-up tick; with `mission`, over the whole mission,
/// phase by phase (each stage costs differently: a polyline query is not a circle's), `repeat`
/// times, each phase's fastest and median run.
pub fn bench_engine(
    vehicles: usize,
    ticks: u64,
    threads: usize,
    mission: bool,
    repeat: usize,
) -> Result<(), CliError> {
    if mission {
        let runs = (0..repeat.max(1))
            .map(|_| engine_mission_bench(vehicles, threads))
            .collect::<Result<Vec<_>, _>>()?;
        println!(
            "in-process engine, {vehicles} vehicles at 10 Hz, {threads} thread(s), whole mission, \
             fastest and median of {} run(s):",
            runs.len()
        );
        println!(
            "{:<24} {:>7} {:>10} {:>9} {:>12} {:>14}",
            "phase", "ticks", "ticks/s", "ns/step", "× real time", "median ns/step"
        );
        for PhaseSpread {
            phase,
            fastest: f,
            median_ns_per_vehicle_step,
        } in phase_spreads(&runs)
        {
            println!(
                "{:<24} {:>7} {:>10.1} {:>9.0} {:>12.1} {:>14.0}",
                phase,
                f.ticks,
                f.ticks_per_s,
                f.ns_per_vehicle_step,
                f.real_time_factor,
                median_ns_per_vehicle_step
            );
        }
        return Ok(());
    }
    let r = crate::bench::engine::engine_bench(vehicles, ticks, threads)?;
    println!(
        "in-process engine, {} vehicles, {} ticks at 10 Hz, {} thread(s): {:.1} ticks/s, {:.0} ns per vehicle step, {:.1}× real time",
        r.vehicles, r.ticks, r.threads, r.ticks_per_s, r.ns_per_vehicle_step, r.real_time_factor
    );
    Ok(())
}

/// The overrides of the ideal run and of the radio run (the same, plus the link's).
fn ideal_and_radio<'a>(
    overrides: &'a [String],
    link: &'a [String],
) -> (Vec<&'a str>, Vec<&'a str>) {
    let ideal: Vec<&str> = overrides.iter().map(String::as_str).collect();
    let radio = ideal
        .iter()
        .copied()
        .chain(link.iter().map(String::as_str))
        .collect();
    (ideal, radio)
}

/// What `uavbs bench engine --link SPEC` measures: the scaled fleet over ideal links and over
/// the radio `link` (overrides over [links]), both with `overrides`.
pub struct RadioBench<'a> {
    pub vehicles: usize,
    /// Ticks to time; ignored with `mission`.
    pub ticks: u64,
    /// The whole mission, phase by phase, instead of `ticks` ticks.
    pub mission: bool,
    pub threads: usize,
    /// Runs of each, alternating.
    pub repeat: usize,
    pub overrides: &'a [String],
    pub link: &'a [String],
}

/// `uavbs bench engine --link SPEC`: the same fleet over ideal links and over the radio,
/// alternating, `repeat` times each; the fastest of each and what the radio costs. With
/// `mission`, over the whole mission phase by phase instead of `ticks` ticks.
pub fn bench_engine_links(bench: &RadioBench) -> Result<(), CliError> {
    let (ideal, radio) = ideal_and_radio(bench.overrides, bench.link);
    if bench.mission {
        return bench_mission_links(bench, &ideal, &radio);
    }
    let RadioBench {
        vehicles,
        ticks,
        threads,
        repeat,
        ..
    } = *bench;
    let (mut best_ideal, mut best_radio) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..repeat.max(1) {
        let a = crate::bench::engine::engine_bench_with(vehicles, ticks, threads, &ideal)?;
        let b = crate::bench::engine::engine_bench_with(vehicles, ticks, threads, &radio)?;
        best_ideal = best_ideal.min(a.ns_per_vehicle_step);
        best_radio = best_radio.min(b.ns_per_vehicle_step);
    }
    println!(
        "in-process engine, {vehicles} vehicles, {ticks} ticks at 10 Hz, {threads} thread(s), fastest of {}: \
         ideal links {best_ideal:.0} ns per vehicle step, over {} {best_radio:.0} ns ({:+.1} %)",
        repeat.max(1),
        bench.link.join(" "),
        (best_radio / best_ideal - 1.0) * 100.0
    );
    Ok(())
}

/// The whole mission with the `ideal` and the `radio` overrides, alternating, `repeat` times
/// each; per phase the fastest and median of each and the cost of the fastest.
fn bench_mission_links(bench: &RadioBench, ideal: &[&str], radio: &[&str]) -> Result<(), CliError> {
    let RadioBench {
        vehicles,
        threads,
        repeat,
        link,
        ..
    } = *bench;
    let mut ideal_runs: Vec<Vec<PhaseBench>> = Vec::new();
    let mut radio_runs: Vec<Vec<PhaseBench>> = Vec::new();
    for _ in 0..repeat.max(1) {
        ideal_runs.push(engine_mission_bench_with(vehicles, threads, ideal)?);
        radio_runs.push(engine_mission_bench_with(vehicles, threads, radio)?);
    }
    println!(
        "in-process engine, {vehicles} vehicles at 10 Hz, {threads} thread(s), whole mission, \
         ideal links against {}, alternating, fastest (median) of {} run(s) each, ns per vehicle step:",
        link.join(" "),
        ideal_runs.len()
    );
    println!(
        "{:<24} {:>7} {:>16} {:>16} {:>9}",
        "phase", "ticks", "ideal", "radio", "cost"
    );
    for (i, r) in phase_spreads(&ideal_runs)
        .iter()
        .zip(phase_spreads(&radio_runs).iter())
    {
        let cell = |s: &PhaseSpread| {
            format!(
                "{:.0} ({:.0})",
                s.fastest.ns_per_vehicle_step, s.median_ns_per_vehicle_step
            )
        };
        println!(
            "{:<24} {:>7} {:>16} {:>16} {:>+8.1}%",
            i.phase,
            i.fastest.ticks,
            cell(i),
            cell(r),
            (r.fastest.ns_per_vehicle_step / i.fastest.ns_per_vehicle_step - 1.0) * 100.0
        );
    }
    Ok(())
}

/// `uavbs bench ipc`: with `child` (`CASE MODE RUN_ID`, hidden on the command line) this process
/// is the echoing side of one case; otherwise it measures every case and prints the table.
pub fn bench_ipc(options: &BenchIpcOptions, child: Option<&[String]>) -> Result<(), BenchIpcError> {
    if let Some(child) = child {
        let arg = |i: usize| child.get(i).map(String::as_str).unwrap_or("");
        return crate::bench::ipc::run_child(arg(0), arg(1), arg(2));
    }
    print!("{}", crate::bench::ipc::preamble(options));
    let rows = crate::bench::ipc::run(options)?;
    print!("{}", crate::bench::ipc::table(&rows));
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average after: {}", load.trim());
    Ok(())
}

/// `uavbs bench net`: with `child` (hidden on the command line) this process is one end of a
/// latency link; otherwise it measures everything, prints the tables and writes the JSON.
pub fn bench_net(
    options: &crate::bench::net::BenchNetOptions,
    child: Option<&[String]>,
) -> Result<(), crate::bench::net::BenchNetError> {
    if let Some(child) = child {
        return crate::bench::net::run_child(&crate::bench::net::ChildArgs::parse(child)?);
    }
    println!(
        "one-way = RTT/2 of a VirtualPointMsg ping-pong between two processes; {} pings per case after {} warm-up, {} rounds (ABBA); cores: {}, load average before: {}",
        options.iterations,
        options.warmup,
        options.rounds,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim()
    );
    let report = crate::bench::net::run(options)?;
    print!("{}", crate::bench::net::table(&report));
    println!("JSON: {}", options.json.display());
    Ok(())
}
