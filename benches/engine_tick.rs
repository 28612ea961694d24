//! One tick of the in-process engine (every vehicle's control step, the plant's integration and
//! the statistics; telemetry off) on the scaled polygon scenario at N = 1000 and 10,000, and at
//! 10,000 on two threads, circling at the starts and in the transfer (the dearest phase: the
//! group-path queries and the formation statistics). `cargo bench --bench engine_tick`; prints
//! ns per vehicle step and the real-time factor at 10 Hz besides criterion's time per tick.
//! `uavbs bench engine --mission` times every phase of a whole mission.
use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};
use uavbs::bench::fleet::fleet_config;
use uavbs::core::mission::PlanKind;
use uavbs::fleet::run::InProcessEngine;
use uavbs::output::run_dir::Recorder;
use uavbs::roles::setup::epsilon_of;

/// Ticks flown before measuring, so that vehicles have laws and path hints as in a run.
const WARM_UP_TICKS: u64 = 20;

/// The fleet, flown `WARM_UP_TICKS` into the mission, or that far into the transfer.
fn engine(vehicles: usize, threads: usize, in_transfer: bool) -> InProcessEngine {
    // Long enough that the benchmark never flies past the planned mission.
    let config = fleet_config(vehicles, 100_000).expect("the scaled scenario is valid");
    let recorder = Recorder::stats_only(epsilon_of(&config));
    let mut engine = InProcessEngine::new(&config, recorder, threads).expect("the fleet builds");
    let start = match (&engine.plan.kind, in_transfer) {
        (PlanKind::Formation(f), true) => f.transfer_tick,
        _ => 0,
    };
    engine
        .run_ticks(start + WARM_UP_TICKS)
        .expect("in-process ticks cannot fail");
    engine
}

fn engine_tick(c: &mut Criterion) {
    let mut group = c.benchmark_group("engine_tick");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    for (vehicles, threads, in_transfer) in [
        (1000, 1, false),
        (10_000, 1, false),
        (10_000, 2, false),
        (1000, 1, true),
        (10_000, 1, true),
    ] {
        let mut e = engine(vehicles, threads, in_transfer);
        let threads_part = if threads == 1 {
            String::new()
        } else {
            format!(", {threads} threads")
        };
        let phase = if in_transfer { ", transfer" } else { "" };
        let name = format!("{vehicles} vehicles{threads_part}{phase}");
        group.bench_function(&name, |b| {
            b.iter_custom(|ticks| {
                let started = Instant::now();
                e.run_ticks(ticks).expect("in-process ticks cannot fail");
                started.elapsed()
            })
        });
        let ticks = 20;
        let started = Instant::now();
        e.run_ticks(ticks).expect("in-process ticks cannot fail");
        let wall_s = started.elapsed().as_secs_f64();
        let ns = wall_s * 1e9 / (ticks as f64 * vehicles as f64);
        let real_time = ticks as f64 * e.plan.dt_s / wall_s;
        println!("engine_tick/{name}: {ns:.0} ns per vehicle step, {real_time:.1}× real time");
    }
    group.finish();
}

criterion_group!(benches, engine_tick);
criterion_main!(benches);
