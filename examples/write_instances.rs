//! Writes the assignment instance families of issue 22 and times this crate on them.
//!
//! `cargo run --release --example write_instances -- DIR [--solver fast|sparse|lsap|dense]
//! [--families a,b,...] [--seeds S] [N ...]` writes, for each family (see
//! `uavbs::core::assignment::families`), N (default 100 1000 4000 10000) and seed,
//! `DIR/{family}_n{N}_s{seed}.f64` (S seeds, default 3 up to N = 1000, 2 up to 5000, 1 above): 4·N little-endian f64, first the N vehicle positions (x, y)
//! and then the N slots (x, y). It then reads each file back, times `assign_with` (the default
//! `Fast` solver unless `--solver` says otherwise; from the points to the pairs, distances
//! included) and writes `DIR/ours.json`, which `bench/scipy/compare.py` reads to time scipy on the
//! very same numbers.
use std::fs;
use std::path::Path;
use std::time::Instant;
use uavbs::core::assignment::families::InstanceFamily;
use uavbs::core::assignment::{assign_with, AssignmentCost, AssignmentSolver};
use uavbs::core::geometry::{vec2, Vec2};

/// How many instances of one size, and how often each is timed (the best time is kept).
struct Plan {
    seeds: u64,
    repeats: usize,
}

fn plan(n: usize) -> Plan {
    match n {
        0..=1000 => Plan {
            seeds: 3,
            repeats: 5,
        },
        1001..=5000 => Plan {
            seeds: 2,
            repeats: 2,
        },
        _ => Plan {
            seeds: 1,
            repeats: 1,
        },
    }
}

fn parse_solver(name: &str) -> Result<AssignmentSolver, String> {
    match name {
        "fast" => Ok(AssignmentSolver::Fast),
        "sparse" => Ok(AssignmentSolver::Sparse),
        "lsap" => Ok(AssignmentSolver::Lsap),
        "dense" => Ok(AssignmentSolver::Dense),
        other => Err(format!(
            "unknown solver {other:?} (fast, sparse, lsap, dense)"
        )),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: write_instances DIR [--solver fast|sparse|lsap|dense] \
                 [--families a,b,...] [--seeds S] [N ...]";
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or(usage)?;
    let mut solver = AssignmentSolver::Fast;
    let mut families: Vec<InstanceFamily> = InstanceFamily::ALL.to_vec();
    let mut sizes: Vec<usize> = Vec::new();
    let mut seeds_override: Option<u64> = None;
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--seeds" => seeds_override = Some(args.next().ok_or(usage)?.parse()?),
            "--solver" => solver = parse_solver(&args.next().ok_or(usage)?)?,
            "--families" => {
                let wanted = args.next().ok_or(usage)?;
                families = wanted
                    .split(',')
                    .map(|name| {
                        InstanceFamily::ALL
                            .into_iter()
                            .find(|f| f.name() == name)
                            .ok_or(format!("unknown family {name:?}"))
                    })
                    .collect::<Result<_, _>>()?;
            }
            size => sizes.push(size.parse()?),
        }
    }
    if sizes.is_empty() {
        sizes = vec![100, 1000, 4000, 10_000];
    }
    let dir = Path::new(&dir);
    fs::create_dir_all(dir)?;
    let mut records = Vec::new();
    for &n in &sizes {
        let mut plan = plan(n);
        plan.seeds = seeds_override.unwrap_or(plan.seeds);
        for &family in &families {
            for seed in 0..plan.seeds {
                let instance = family.instance(n, seed);
                let file = dir.join(format!("{}_n{n}_s{seed}.f64", family.name()));
                let bytes: Vec<u8> = instance
                    .positions
                    .iter()
                    .chain(&instance.slots)
                    .flat_map(|p| [p.x, p.y])
                    .flat_map(f64::to_le_bytes)
                    .collect();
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
                for _ in 0..plan.repeats {
                    let start = Instant::now();
                    let result = assign_with(positions, slots, AssignmentCost::Distance, solver)?;
                    best = best.min(start.elapsed().as_secs_f64());
                    objective = result.cost;
                }
                eprintln!(
                    "{:>18} n = {n:>6} seed {seed}: ours {best:.4} s, total {objective:.6} m",
                    family.name()
                );
                records.push(format!(
                    "{{\"family\": \"{}\", \"n\": {n}, \"seed\": {seed}, \"file\": \"{}\", \
                     \"ours_s\": {best}, \"objective_m\": {objective}}}",
                    family.name(),
                    file.file_name()
                        .and_then(|f| f.to_str())
                        .unwrap_or_default()
                ));
            }
        }
    }
    fs::write(
        dir.join("ours.json"),
        format!("[\n{}\n]\n", records.join(",\n")),
    )?;
    Ok(())
}
