//! Instance families for benchmarking and testing the assignment solvers (issue 22).
//!
//! Uniform points are the easy case for a geometric solver; a real fleet leaves a few bases for a
//! ring, a polygon or a lattice, flies along roads and coasts, or sits on a survey grid. Each
//! family here builds `n` vehicle positions and `n` slots, deterministically from a seed, so
//! that the benchmark (`examples/write_instances.rs`, `bench/scipy/`), the criterion bench and
//! the property tests all see the same shapes. Distances are in metres.
use crate::core::geometry::{vec2, Vec2};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::TAU;

/// One family of assignment instances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InstanceFamily {
    /// Vehicles and slots uniform in a 10 km square.
    Uniform,
    /// Vehicles in 5 clusters (σ = 200 m, centres in a 20 km square) to a ring of radius 3 km.
    FiveClustersToRing,
    /// Vehicles in 3 tight clusters (σ = 50 m) to the perimeter of a hexagon of circumradius 5 km.
    ThreeClustersToHexagon,
    /// Vehicles in 20 wide clusters (σ = 500 m) to a square lattice of 100 m spacing.
    TwentyClustersToLattice,
    /// The whole fleet around one base (σ = 100 m) to a ring of radius 2 km around it.
    OneBaseToRing,
    /// Vehicles on one 10 km line, slots on a parallel line 1 m away.
    ParallelLines,
    /// Vehicles on a sine curve (amplitude 2 km), slots on a circle of radius 4 km crossing it.
    CurveToCircle,
    /// An integer grid (1 m cells) to the same grid shifted half a cell along x: every vehicle
    /// has two equally near slots, so optimal assignments abound.
    GridHalfShift,
    /// Vehicles and slots drawn from the 400 cells of a 20 × 20 grid of 100 m: coincident
    /// points and ties everywhere.
    CoincidentGrid,
    /// Scales from 10 m to 100 km at once: a 10 m cluster, a 1 km square and a 100 km square of
    /// vehicles to a 10 m lattice and a 50 km ring of slots.
    MixedScales,
}

/// The two sides of one instance.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    pub positions: Vec<Vec2>,
    pub slots: Vec<Vec2>,
}

impl InstanceFamily {
    pub const ALL: [InstanceFamily; 10] = [
        InstanceFamily::Uniform,
        InstanceFamily::FiveClustersToRing,
        InstanceFamily::ThreeClustersToHexagon,
        InstanceFamily::TwentyClustersToLattice,
        InstanceFamily::OneBaseToRing,
        InstanceFamily::ParallelLines,
        InstanceFamily::CurveToCircle,
        InstanceFamily::GridHalfShift,
        InstanceFamily::CoincidentGrid,
        InstanceFamily::MixedScales,
    ];

    /// Short name used in file names and tables.
    pub fn name(self) -> &'static str {
        match self {
            InstanceFamily::Uniform => "uniform",
            InstanceFamily::FiveClustersToRing => "clusters5-ring",
            InstanceFamily::ThreeClustersToHexagon => "clusters3-hexagon",
            InstanceFamily::TwentyClustersToLattice => "clusters20-lattice",
            InstanceFamily::OneBaseToRing => "base1-ring",
            InstanceFamily::ParallelLines => "parallel-lines",
            InstanceFamily::CurveToCircle => "curve-circle",
            InstanceFamily::GridHalfShift => "grid-half-shift",
            InstanceFamily::CoincidentGrid => "grid-coincident",
            InstanceFamily::MixedScales => "mixed-scales",
        }
    }

    /// `n` vehicles and `n` slots of this family, the same for the same `seed`.
    pub fn instance(self, n: usize, seed: u64) -> Instance {
        // Mixing the family into the seed keeps families independent at equal seeds.
        let family_index = InstanceFamily::ALL
            .iter()
            .position(|&f| f == self)
            .unwrap_or(0) as u64;
        let mut rng =
            ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003) ^ (family_index << 48));
        let rng = &mut rng;
        let (positions, slots) = match self {
            InstanceFamily::Uniform => (square(rng, n, 10_000.0), square(rng, n, 10_000.0)),
            InstanceFamily::FiveClustersToRing => {
                (clusters(rng, n, 5, 200.0, 20_000.0), ring(n, 3000.0))
            }
            InstanceFamily::ThreeClustersToHexagon => {
                (clusters(rng, n, 3, 50.0, 20_000.0), polygon(n, 6, 5000.0))
            }
            InstanceFamily::TwentyClustersToLattice => {
                (clusters(rng, n, 20, 500.0, 20_000.0), lattice(n, 100.0))
            }
            InstanceFamily::OneBaseToRing => (clusters(rng, n, 1, 100.0, 0.0), ring(n, 2000.0)),
            InstanceFamily::ParallelLines => {
                let line = |rng: &mut ChaCha8Rng, y: f64| -> Vec<Vec2> {
                    (0..n)
                        .map(|_| vec2(rng.gen_range(0.0..10_000.0), y))
                        .collect()
                };
                (line(rng, 0.0), line(rng, 1.0))
            }
            InstanceFamily::CurveToCircle => {
                let positions = (0..n)
                    .map(|_| {
                        let x: f64 = rng.gen_range(0.0..10_000.0);
                        vec2(x, 2000.0 * (x / 1500.0).sin())
                    })
                    .collect();
                let slots = (0..n)
                    .map(|_| {
                        let angle = rng.gen_range(0.0..TAU);
                        vec2(5000.0 + 4000.0 * angle.cos(), 4000.0 * angle.sin())
                    })
                    .collect();
                (positions, slots)
            }
            InstanceFamily::GridHalfShift => {
                // The grid is the same for every seed; the seed shuffles the order, which
                // decides among the many equal optima and the solvers' paths to them.
                let mut cells = lattice(n, 1.0);
                let mut shifted: Vec<Vec2> = cells.iter().map(|p| p + vec2(0.5, 0.0)).collect();
                cells.shuffle(rng);
                shifted.shuffle(rng);
                (cells, shifted)
            }
            InstanceFamily::CoincidentGrid => {
                let cell = |rng: &mut ChaCha8Rng| {
                    vec2(
                        100.0 * rng.gen_range(0..20) as f64,
                        100.0 * rng.gen_range(0..20) as f64,
                    )
                };
                let positions = (0..n).map(|_| cell(rng)).collect();
                let slots = (0..n).map(|_| cell(rng)).collect();
                (positions, slots)
            }
            InstanceFamily::MixedScales => {
                let small = Normal::new(0.0, 10.0).expect("finite σ");
                let positions = (0..n)
                    .map(|k| match k % 3 {
                        0 => vec2(small.sample(rng), small.sample(rng)),
                        1 => vec2(rng.gen_range(-500.0..500.0), rng.gen_range(-500.0..500.0)),
                        _ => vec2(
                            rng.gen_range(-50_000.0..50_000.0),
                            rng.gen_range(-50_000.0..50_000.0),
                        ),
                    })
                    .collect();
                let near = lattice(n / 2, 10.0);
                let far = ring(n - n / 2, 50_000.0);
                let slots = near
                    .into_iter()
                    .map(|p| p + vec2(2000.0, 0.0))
                    .chain(far)
                    .collect();
                (positions, slots)
            }
        };
        Instance { positions, slots }
    }
}

fn square(rng: &mut ChaCha8Rng, n: usize, side: f64) -> Vec<Vec2> {
    (0..n)
        .map(|_| vec2(rng.gen_range(0.0..side), rng.gen_range(0.0..side)))
        .collect()
}

/// `n` points around `count` centres uniform in a square of side `spread` centred on the
/// origin, each point normal with deviation `sigma` around a centre picked at random.
fn clusters(rng: &mut ChaCha8Rng, n: usize, count: usize, sigma: f64, spread: f64) -> Vec<Vec2> {
    let half = spread / 2.0;
    let centres: Vec<Vec2> = (0..count)
        .map(|_| {
            if half > 0.0 {
                vec2(rng.gen_range(-half..half), rng.gen_range(-half..half))
            } else {
                vec2(0.0, 0.0)
            }
        })
        .collect();
    let noise = Normal::new(0.0, sigma).expect("finite σ");
    (0..n)
        .map(|_| {
            let centre = centres[rng.gen_range(0..count)];
            centre + vec2(noise.sample(rng), noise.sample(rng))
        })
        .collect()
}

/// `n` evenly spaced points on a circle of `radius` around the origin.
fn ring(n: usize, radius: f64) -> Vec<Vec2> {
    (0..n)
        .map(|k| {
            let angle = TAU * k as f64 / n as f64;
            vec2(radius * angle.cos(), radius * angle.sin())
        })
        .collect()
}

/// `n` evenly spaced points along the perimeter of a regular polygon of `sides` sides.
fn polygon(n: usize, sides: usize, circumradius: f64) -> Vec<Vec2> {
    let corner = |k: usize| {
        let angle = TAU * k as f64 / sides as f64;
        vec2(circumradius * angle.cos(), circumradius * angle.sin())
    };
    (0..n)
        .map(|k| {
            let along = sides as f64 * k as f64 / n as f64;
            let side = along.floor() as usize;
            let fraction = along - side as f64;
            corner(side) * (1.0 - fraction) + corner(side + 1) * fraction
        })
        .collect()
}

/// The first `n` cells, row by row, of a square lattice of `spacing` with ⌈√n⌉ columns.
fn lattice(n: usize, spacing: f64) -> Vec<Vec2> {
    let columns = (n as f64).sqrt().ceil().max(1.0) as usize;
    (0..n)
        .map(|k| {
            vec2(
                (k % columns) as f64 * spacing,
                (k / columns) as f64 * spacing,
            )
        })
        .collect()
}
