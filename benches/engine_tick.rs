//! One tick of the in-process engine (every vehicle's control step, the plant's integration and
//! the statistics; telemetry off) on the scaled polygon scenario at N = 1000 and 10,000.
//! `cargo bench --bench engine_tick`; prints ns per vehicle step besides criterion's time per tick.
use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};
use uavbs::bench::fleet_config;
use uavbs::engine::run::{epsilon_of, InProcessEngine};
use uavbs::output::run_dir::Recorder;

/// Ticks flown before measuring, so that vehicles have laws and path hints as in a run.
const WARM_UP_TICKS: u64 = 20;

fn engine(vehicles: usize) -> InProcessEngine {
    // Long enough that the benchmark never flies past the planned mission.
    let config = fleet_config(vehicles, 100_000).expect("the scaled scenario is valid");
    let recorder = Recorder::stats_only(epsilon_of(&config));
    let mut engine = InProcessEngine::new(&config, recorder, 1).expect("the fleet builds");
    engine
        .run_ticks(WARM_UP_TICKS)
        .expect("in-process ticks cannot fail");
    engine
}

fn engine_tick(c: &mut Criterion) {
    let mut group = c.benchmark_group("engine_tick");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    for vehicles in [1000, 10_000] {
        let mut e = engine(vehicles);
        group.bench_function(format!("{vehicles} vehicles"), |b| {
            b.iter_custom(|ticks| {
                let started = Instant::now();
                e.run_ticks(ticks).expect("in-process ticks cannot fail");
                started.elapsed()
            })
        });
        let ticks = 20;
        let started = Instant::now();
        e.run_ticks(ticks).expect("in-process ticks cannot fail");
        let ns = started.elapsed().as_secs_f64() * 1e9 / (ticks as f64 * vehicles as f64);
        println!("engine_tick/{vehicles} vehicles: {ns:.0} ns per vehicle step");
    }
    group.finish();
}

criterion_group!(benches, engine_tick);
criterion_main!(benches);
