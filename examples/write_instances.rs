//! Writes the Euclidean assignment instances of issue 7 and times this crate on them.
//!
//! `cargo run --release --example write_instances -- DIR [N ...]` writes, for each N (default
//! 1000 4000 10000) and seed, `DIR/n{N}_s{seed}.f64`: 4·N little-endian f64, first the N
//! vehicle positions (x, y) and then the N slots (x, y), uniform in a 10 km square. It then reads
//! each file back, times `assign` (the default `Fast` solver, from the points to the pairs,
//! distances included) and writes `DIR/ours.json`, which `bench/scipy/compare.py` reads to time
//! scipy on the very same numbers.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::Path;
use std::time::Instant;
use uavbs::core::assignment::{assign_with, AssignmentCost, AssignmentSolver};
use uavbs::core::geometry::{vec2, Vec2};

/// Instances per size, and timed repetitions per instance (the best is kept).
fn plan(n: usize) -> (u64, usize) {
    match n {
        0..=2000 => (3, 5),
        2001..=5000 => (3, 3),
        _ => (2, 1),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or(
        "usage: write_instances DIR [N ...] (writes DIR/n{N}_s{seed}.f64 and DIR/ours.json)",
    )?;
    let mut sizes: Vec<usize> = args.map(|a| a.parse()).collect::<Result<_, _>>()?;
    if sizes.is_empty() {
        sizes = vec![1000, 4000, 10_000];
    }
    let dir = Path::new(&dir);
    fs::create_dir_all(dir)?;
    let mut records = Vec::new();
    for &n in &sizes {
        let (seeds, repeats) = plan(n);
        for seed in 0..seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 * n as u64 + seed);
            let values: Vec<f64> = (0..4 * n).map(|_| rng.gen_range(0.0..10_000.0)).collect();
            let file = dir.join(format!("n{n}_s{seed}.f64"));
            let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            fs::write(&file, bytes)?;

            // Time on what was written, exactly as scipy will see it.
            let read: Vec<f64> = fs::read(&file)?
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().expect("8-byte chunk")))
                .collect();
            let points: Vec<Vec2> = read.chunks_exact(2).map(|p| vec2(p[0], p[1])).collect();
            let (positions, slots) = points.split_at(n);
            let mut best = f64::INFINITY;
            let mut objective = 0.0;
            for _ in 0..repeats {
                let start = Instant::now();
                let result = assign_with(
                    positions,
                    slots,
                    AssignmentCost::Distance,
                    AssignmentSolver::Fast,
                )?;
                best = best.min(start.elapsed().as_secs_f64());
                objective = result.cost;
            }
            eprintln!("n = {n:>6} seed {seed}: ours {best:.4} s, total {objective:.6} m");
            records.push(format!(
                "{{\"n\": {n}, \"seed\": {seed}, \"file\": \"{}\", \"ours_s\": {best}, \"objective_m\": {objective}}}",
                file.file_name().and_then(|f| f.to_str()).unwrap_or_default()
            ));
        }
    }
    fs::write(
        dir.join("ours.json"),
        format!("[\n{}\n]\n", records.join(",\n")),
    )?;
    Ok(())
}
