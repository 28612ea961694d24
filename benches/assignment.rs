//! Assignment and formation-check timings. `cargo bench --bench assignment`.
//!
//! Instances: vehicles and slots uniform in a 10 km square (seeded ChaCha8), the setting of
//! issue 7 where scipy's `linear_sum_assignment` is the yardstick (see bench/scipy/), and the
//! instance families of issue 22 at N = 1000 (`assign_family`).
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;
use uavbs::core::assignment::families::InstanceFamily;
use uavbs::core::assignment::{assign_with, AssignmentCost, AssignmentSolver};
use uavbs::core::formation::{check_loose_coupling, FormationShape};
use uavbs::core::geometry::{vec2, Vec2};

fn random_points(seed: u64, n: usize) -> Vec<Vec2> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| vec2(rng.gen_range(0.0..10_000.0), rng.gen_range(0.0..10_000.0)))
        .collect()
}

fn assignment(c: &mut Criterion) {
    let mut group = c.benchmark_group("assign_distance");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(3));
    for n in [100usize, 1000, 4000] {
        let positions = random_points(1, n);
        let slots = random_points(2, n);
        let mut solvers = vec![AssignmentSolver::Fast];
        // The dense reference takes seconds at 4000; time it only where it is quick.
        if n <= 1000 {
            solvers.push(AssignmentSolver::Lsap);
        }
        for solver in solvers {
            group.bench_with_input(
                BenchmarkId::new(format!("{solver:?}").to_lowercase(), n),
                &n,
                |b, _| {
                    b.iter(|| {
                        assign_with(
                            black_box(&positions),
                            black_box(&slots),
                            AssignmentCost::Distance,
                            solver,
                        )
                        .unwrap()
                    })
                },
            );
        }
    }
    group.finish();
}

fn assignment_families(c: &mut Criterion) {
    let mut group = c.benchmark_group("assign_family");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for family in InstanceFamily::ALL {
        let instance = family.instance(1000, 0);
        group.bench_function(BenchmarkId::new(family.name(), 1000), |b| {
            b.iter(|| {
                assign_with(
                    black_box(&instance.positions),
                    black_box(&instance.slots),
                    AssignmentCost::Distance,
                    AssignmentSolver::Fast,
                )
                .unwrap()
            })
        });
    }
    group.finish();
}

fn loose_coupling(c: &mut Criterion) {
    let mut group = c.benchmark_group("loose_coupling");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    // 10,000 slots on a 1 km lattice with 400 m circles: no overlaps, every cell populated.
    let shape = FormationShape::Lattice {
        spacing_m: 1000.0,
        count: 10_000,
    };
    let centres = shape.offsets().unwrap();
    let radii = vec![400.0; centres.len()];
    group.bench_function("lattice_10000", |b| {
        b.iter(|| check_loose_coupling(black_box(&centres), black_box(&radii), None, 1.0))
    });
    group.bench_function("lattice_offsets_10000", |b| {
        b.iter(|| black_box(&shape).offsets())
    });
    group.finish();
}

criterion_group!(benches, assignment, assignment_families, loose_coupling);
criterion_main!(benches);
