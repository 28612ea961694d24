//! What message accounting costs per message (count + latency histogram + the clock read), to
//! set against the lockstep tick time that `uavbs bench fleet` prints: a tick of N vehicles
//! accounts 2N messages at the plant and vehicles.
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use uavbs::engine::accounting::latency::LatencyRecorder;
use uavbs::engine::accounting::messages::{Ledger, MessageClass};
use uavbs::engine::ipc::monotonic_ns;

fn accounting(c: &mut Criterion) {
    let mut ledger = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut group = c.benchmark_group("accounting");
    group.bench_function("per message: count + clock + latency record", |b| {
        b.iter(|| {
            let sent = monotonic_ns() - 12_000;
            ledger.count(black_box(MessageClass::SensorActuator), black_box(112));
            latency.record(
                MessageClass::SensorActuator,
                black_box(sent),
                monotonic_ns(),
            );
        })
    });
    group.bench_function("clock read alone", |b| b.iter(|| black_box(monotonic_ns())));
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2));
    targets = accounting
}
criterion_main!(benches);
