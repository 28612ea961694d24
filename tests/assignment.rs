//! Assignment (paper eq. 4–10) against exhaustive oracles.
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use uavbs::core::assignment::families::InstanceFamily;
use uavbs::core::assignment::{
    assign, assign_with, brute_force_min_cost, distance_matrix, is_valid_assignment,
    level_flight_energy_per_metre_j, level_flight_power_w, pairs_cost, solve_min_cost, Assignment,
    AssignmentCost, AssignmentError, AssignmentSolver, ZENG_ZHANG_C1, ZENG_ZHANG_C2,
};
use uavbs::core::config::Problems;
use uavbs::core::geometry::{vec2, Vec2};

const SOLVERS: [AssignmentSolver; 3] = [
    AssignmentSolver::Lsap,
    AssignmentSolver::Sparse,
    AssignmentSolver::Fast,
];

fn random_points(rng: &mut ChaCha8Rng, n: usize, side: f64) -> Vec<Vec2> {
    (0..n)
        .map(|_| vec2(rng.gen_range(0.0..side), rng.gen_range(0.0..side)))
        .collect()
}

/// Points on a small integer grid: many coincident points and equal distances.
fn grid_points(rng: &mut ChaCha8Rng, n: usize, cells: i32) -> Vec<Vec2> {
    (0..n)
        .map(|_| {
            vec2(
                rng.gen_range(0..cells) as f64,
                rng.gen_range(0..cells) as f64,
            )
        })
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// Every injective map of the smaller side into the larger, scored lexicographically by
/// (longest leg, total): the bottleneck oracle, independent of the library's code.
fn brute_force_bottleneck(rows: usize, cols: usize, cost: &[f64]) -> (f64, f64) {
    fn search(
        depth: usize,
        small: usize,
        entry: &dyn Fn(usize, usize) -> f64,
        used: &mut Vec<bool>,
        longest: f64,
        total: f64,
        best: &mut (f64, f64),
    ) {
        if depth == small {
            if longest < best.0 || (longest == best.0 && total < best.1) {
                *best = (longest, total);
            }
            return;
        }
        for l in 0..used.len() {
            if !used[l] {
                used[l] = true;
                let c = entry(depth, l);
                search(
                    depth + 1,
                    small,
                    entry,
                    used,
                    longest.max(c),
                    total + c,
                    best,
                );
                used[l] = false;
            }
        }
    }
    let transposed = rows > cols;
    let (small, large) = if transposed {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let entry = |s: usize, l: usize| {
        if transposed {
            cost[l * cols + s]
        } else {
            cost[s * cols + l]
        }
    };
    let mut best = (f64::INFINITY, f64::INFINITY);
    search(
        0,
        small,
        &entry,
        &mut vec![false; large],
        0.0,
        0.0,
        &mut best,
    );
    best
}

fn check_consistent(result: &Assignment, positions: &[Vec2], slots: &[Vec2]) {
    assert!(is_valid_assignment(
        positions.len(),
        slots.len(),
        &result.pairs
    ));
    assert!(
        result.pairs.windows(2).all(|w| w[0].0 < w[1].0),
        "pairs sorted by vehicle"
    );
    let legs: Vec<f64> = result
        .pairs
        .iter()
        .map(|&(v, s)| (positions[v] - slots[s]).norm())
        .collect();
    assert!(close(result.total_distance_m, legs.iter().sum()));
    assert_eq!(
        result.longest_leg_m,
        legs.iter().copied().fold(0.0, f64::max)
    );
}

#[test]
fn distance_equals_brute_force_on_random_square_and_rectangular_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut shapes = [0usize; 3]; // square, more vehicles, more slots
    for trial in 0..900 {
        let vehicles = rng.gen_range(1..=8);
        let slots_n = rng.gen_range(1..=8);
        shapes[(vehicles.cmp(&slots_n) as i32 + 1) as usize] += 1;
        let positions = random_points(&mut rng, vehicles, 10_000.0);
        let slots = random_points(&mut rng, slots_n, 10_000.0);
        let matrix = distance_matrix(&positions, &slots);
        let oracle = brute_force_min_cost(vehicles, slots_n, &matrix);
        let oracle_cost = pairs_cost(slots_n, &matrix, &oracle);
        for solver in SOLVERS {
            let result = assign_with(&positions, &slots, AssignmentCost::Distance, solver).unwrap();
            check_consistent(&result, &positions, &slots);
            assert!(
                close(result.cost, oracle_cost),
                "trial {trial} {solver:?}: {} vs oracle {oracle_cost}",
                result.cost
            );
            // Continuous random points: the optimum is unique, so the pairs must agree too.
            assert_eq!(result.pairs, oracle, "trial {trial} {solver:?}");
        }
    }
    assert!(shapes.iter().all(|&n| n >= 100), "shape mix {shapes:?}");
}

#[test]
fn matrix_solver_equals_brute_force_including_rectangular() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for trial in 0..600 {
        let rows = rng.gen_range(1..=8);
        let cols = rng.gen_range(1..=8);
        // Small integer costs: heavy ties, and negative entries are allowed.
        let cost: Vec<f64> = (0..rows * cols)
            .map(|_| rng.gen_range(-5..10) as f64)
            .collect();
        let pairs = solve_min_cost(rows, cols, &cost).unwrap();
        assert!(is_valid_assignment(rows, cols, &pairs));
        let oracle = brute_force_min_cost(rows, cols, &cost);
        assert_eq!(
            pairs_cost(cols, &cost, &pairs),
            pairs_cost(cols, &cost, &oracle),
            "trial {trial}: {rows}×{cols}"
        );
    }
}

#[test]
fn tie_heavy_grid_instances_reach_the_optimal_objective() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for trial in 0..600 {
        let vehicles = rng.gen_range(1..=8);
        let slots_n = rng.gen_range(1..=8);
        let cells = rng.gen_range(1..=4);
        let positions = grid_points(&mut rng, vehicles, cells);
        let slots = grid_points(&mut rng, slots_n, cells);
        let matrix = distance_matrix(&positions, &slots);
        let oracle_cost = pairs_cost(
            slots_n,
            &matrix,
            &brute_force_min_cost(vehicles, slots_n, &matrix),
        );
        for solver in SOLVERS {
            let result = assign_with(&positions, &slots, AssignmentCost::Distance, solver).unwrap();
            check_consistent(&result, &positions, &slots);
            assert!(
                close(result.cost, oracle_cost),
                "trial {trial} {solver:?}: {} vs {oracle_cost}",
                result.cost
            );
        }
    }
}

#[test]
fn bottleneck_equals_brute_force_bottleneck() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for trial in 0..600 {
        let vehicles = rng.gen_range(1..=7);
        let slots_n = rng.gen_range(1..=7);
        let (positions, slots) = if trial % 2 == 0 {
            (
                random_points(&mut rng, vehicles, 5000.0),
                random_points(&mut rng, slots_n, 5000.0),
            )
        } else {
            (
                grid_points(&mut rng, vehicles, 3),
                grid_points(&mut rng, slots_n, 3),
            )
        };
        let matrix = distance_matrix(&positions, &slots);
        let (longest, total) = brute_force_bottleneck(vehicles, slots_n, &matrix);
        for solver in SOLVERS {
            let result =
                assign_with(&positions, &slots, AssignmentCost::Bottleneck, solver).unwrap();
            check_consistent(&result, &positions, &slots);
            assert_eq!(result.cost, longest, "trial {trial} {solver:?}");
            assert_eq!(result.longest_leg_m, longest);
            assert!(
                close(result.total_distance_m, total),
                "trial {trial} {solver:?}: total {} vs {total}",
                result.total_distance_m
            );
        }
    }
}

#[test]
fn bottleneck_trades_total_for_the_longest_leg() {
    // Three vehicles on a line at 0, 1, 2; slots at 1, 2 and just off the line near 3.5.
    // Min-sum sends the vehicle at 0 all the way (3.5014 + 0 + 0 = 3.5014) rather than shifting
    // everyone by one (1 + 1 + 1.5033 = 3.5033); the bottleneck prefers the shift.
    let positions = [vec2(0.0, 0.0), vec2(1.0, 0.0), vec2(2.0, 0.0)];
    let slots = [vec2(1.0, 0.0), vec2(2.0, 0.0), vec2(3.5, 0.1)];
    let far = (3.5f64 * 3.5 + 0.01).sqrt();
    let shifted_last = (1.5f64 * 1.5 + 0.01).sqrt();
    for solver in SOLVERS {
        let sum = assign_with(&positions, &slots, AssignmentCost::Distance, solver).unwrap();
        assert_eq!(sum.pairs, vec![(0, 2), (1, 0), (2, 1)]);
        assert!(close(sum.cost, far));
        assert!(close(sum.longest_leg_m, far));
        let worst = assign_with(&positions, &slots, AssignmentCost::Bottleneck, solver).unwrap();
        assert_eq!(worst.pairs, vec![(0, 0), (1, 1), (2, 2)]);
        assert!(close(worst.cost, shifted_last));
        assert!(close(worst.total_distance_m, 2.0 + shifted_last));
    }
    // Equal longest legs are broken by the total: {0→1, 1→2.1} (longest 1.1, total 2.1) beats
    // {0→2.1, 1→1} (longest 2.1, same total).
    let positions = [vec2(0.0, 0.0), vec2(1.0, 0.0)];
    let slots = [vec2(1.0, 0.0), vec2(2.1, 0.0)];
    let worst = assign(&positions, &slots, AssignmentCost::Bottleneck).unwrap();
    assert_eq!(worst.pairs, vec![(0, 0), (1, 1)]);
    assert!(close(worst.cost, 1.1));
}

#[test]
fn energy_ranks_like_distance_and_costs_power_times_time() {
    // At 30 m/s the Zeng–Zhang model gives 9.26e-4·27000 + 2250/30 = 25.002 + 75 = 100.002 W.
    assert!((level_flight_power_w(30.0) - 100.002).abs() < 1e-9);
    assert!((level_flight_energy_per_metre_j(30.0) - 100.002 / 30.0).abs() < 1e-12);
    assert_eq!(ZENG_ZHANG_C1, 9.26e-4);
    assert_eq!(ZENG_ZHANG_C2, 2250.0);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..200 {
        let vehicles = rng.gen_range(1..=20);
        let slots_n = rng.gen_range(1..=20);
        let speed = rng.gen_range(10.0..60.0);
        let positions = random_points(&mut rng, vehicles, 8000.0);
        let slots = random_points(&mut rng, slots_n, 8000.0);
        let by_distance = assign(&positions, &slots, AssignmentCost::Distance).unwrap();
        let by_energy = assign(
            &positions,
            &slots,
            AssignmentCost::Energy { speed_mps: speed },
        )
        .unwrap();
        assert_eq!(by_energy.pairs, by_distance.pairs);
        assert_eq!(by_energy.total_distance_m, by_distance.total_distance_m);
        let power = ZENG_ZHANG_C1 * speed.powi(3) + ZENG_ZHANG_C2 / speed;
        let expected = power * by_distance.total_distance_m / speed;
        assert!(
            close(by_energy.cost, expected),
            "{} vs {expected}",
            by_energy.cost
        );
    }
}

#[test]
fn papers_hexagon_scenario_matches_brute_force() {
    let hexagon: Vec<Vec2> = (0..6)
        .map(|k| {
            let a = k as f64 * std::f64::consts::PI / 3.0;
            vec2(1062.0 + 1500.0 * a.cos(), 1062.0 + 1500.0 * a.sin())
        })
        .collect();
    let starts = [
        vec2(-3000.0, 500.0),
        vec2(-2500.0, 2600.0),
        vec2(4200.0, -1800.0),
        vec2(-1800.0, -2200.0),
        vec2(5200.0, 3100.0),
        vec2(800.0, 5200.0),
    ];
    let matrix = distance_matrix(&starts, &hexagon);
    let oracle = brute_force_min_cost(6, 6, &matrix);
    let result = assign(&starts, &hexagon, AssignmentCost::Distance).unwrap();
    assert_eq!(result.pairs, oracle);
    assert!(close(result.cost, pairs_cost(6, &matrix, &oracle)));
    assert_eq!(result.slot_of(3), Some(oracle[3].1));
    assert_eq!(result.slot_of(6), None);
}

#[test]
fn rectangular_leaves_vehicles_or_slots_unused() {
    let positions = [vec2(0.0, 0.0), vec2(100.0, 0.0), vec2(5000.0, 0.0)];
    let slots = [vec2(90.0, 0.0), vec2(10.0, 0.0)];
    for solver in SOLVERS {
        let r = assign_with(&positions, &slots, AssignmentCost::Distance, solver).unwrap();
        assert_eq!(r.pairs, vec![(0, 1), (1, 0)], "{solver:?}");
        assert_eq!(r.slot_of(2), None);
        assert_eq!(r.cost, 20.0);
        let r = assign_with(&slots, &positions, AssignmentCost::Distance, solver).unwrap();
        assert_eq!(r.pairs, vec![(0, 1), (1, 0)], "{solver:?}");
        assert_eq!(r.cost, 20.0);
    }
}

#[test]
fn empty_inputs_give_empty_assignments() {
    let some = [vec2(1.0, 2.0)];
    for cost in [
        AssignmentCost::Distance,
        AssignmentCost::Bottleneck,
        AssignmentCost::Energy { speed_mps: 30.0 },
    ] {
        for solver in SOLVERS {
            for (p, s) in [
                (&[][..], &some[..]),
                (&some[..], &[][..]),
                (&[][..], &[][..]),
            ] {
                let r = assign_with(p, s, cost, solver).unwrap();
                assert!(r.pairs.is_empty());
                assert_eq!(
                    (r.cost, r.total_distance_m, r.longest_leg_m),
                    (0.0, 0.0, 0.0)
                );
            }
        }
    }
    assert_eq!(solve_min_cost(0, 5, &[]).unwrap(), vec![]);
    assert_eq!(solve_min_cost(5, 0, &[]).unwrap(), vec![]);
}

#[test]
fn non_finite_inputs_are_rejected_with_their_index() {
    let good = [vec2(0.0, 0.0), vec2(1.0, 1.0)];
    let bad = [vec2(0.0, 0.0), vec2(3.0, 4.0), vec2(f64::NAN, 1.0)];
    for cost in [AssignmentCost::Distance, AssignmentCost::Bottleneck] {
        for solver in SOLVERS {
            match assign_with(&bad, &good, cost, solver) {
                Err(AssignmentError::NonFinitePoint {
                    which: "positions",
                    index: 2,
                    ..
                }) => {}
                other => panic!("expected NonFinitePoint positions[2], got {other:?}"),
            }
            let infinite = [vec2(0.0, f64::INFINITY)];
            let err = assign_with(&good, &infinite, cost, solver).unwrap_err();
            assert!(matches!(
                err,
                AssignmentError::NonFinitePoint {
                    which: "slots",
                    index: 0,
                    ..
                }
            ));
            assert!(err.to_string().contains("slots[0]"), "{err}");
        }
    }
    let mut matrix = vec![1.0; 12];
    matrix[7] = f64::NAN;
    let err = solve_min_cost(3, 4, &matrix).unwrap_err();
    assert!(matches!(
        err,
        AssignmentError::NonFiniteCost { row: 1, col: 3, .. }
    ));
    assert!(err.to_string().contains("cost[1][3]"), "{err}");
    matrix[7] = f64::NEG_INFINITY;
    assert!(matches!(
        solve_min_cost(3, 4, &matrix),
        Err(AssignmentError::NonFiniteCost { row: 1, col: 3, .. })
    ));
    assert_eq!(
        solve_min_cost(3, 4, &[0.0; 11]),
        Err(AssignmentError::ShapeMismatch {
            rows: 3,
            cols: 4,
            len: 11
        })
    );
}

#[test]
fn energy_speed_must_be_positive() {
    let p = [vec2(0.0, 0.0)];
    for speed in [0.0, -3.0, f64::NAN, f64::INFINITY] {
        let cost = AssignmentCost::Energy { speed_mps: speed };
        assert!(matches!(
            assign(&p, &p, cost),
            Err(AssignmentError::InvalidSpeed(_))
        ));
        let mut problems = Problems::default();
        cost.check("mission.assignment", &mut problems);
        assert_eq!(problems.0.len(), 1);
        assert_eq!(problems.0[0].key, "mission.assignment.speed_mps");
    }
    let mut problems = Problems::default();
    AssignmentCost::Energy { speed_mps: 30.0 }.check("a", &mut problems);
    AssignmentCost::Distance.check("a", &mut problems);
    assert!(problems.0.is_empty());
}

#[test]
fn cost_kinds_have_the_documented_config_form() {
    #[derive(serde::Deserialize, serde::Serialize, Debug, PartialEq)]
    struct Wrapper {
        assignment: AssignmentCost,
        #[serde(default)]
        solver: AssignmentSolver,
    }
    let parse = |text: &str| toml::from_str::<Wrapper>(text);
    assert_eq!(
        parse("assignment = { kind = \"distance\" }")
            .unwrap()
            .assignment,
        AssignmentCost::Distance
    );
    assert_eq!(
        parse("assignment = { kind = \"bottleneck\" }\nsolver = \"lsap\"").unwrap(),
        Wrapper {
            assignment: AssignmentCost::Bottleneck,
            solver: AssignmentSolver::Lsap
        }
    );
    assert_eq!(
        parse("assignment = { kind = \"energy\", speed_mps = 30 }")
            .unwrap()
            .assignment,
        AssignmentCost::Energy { speed_mps: 30.0 }
    );
    assert!(parse("assignment = { kind = \"energy\", speed_mps = 30, extra = 1 }").is_err());
    assert!(parse("assignment = { kind = \"hungarian\" }").is_err());
    let text = toml::to_string(&Wrapper {
        assignment: AssignmentCost::Energy { speed_mps: 25.0 },
        solver: AssignmentSolver::Fast,
    })
    .unwrap();
    assert!(
        text.contains("kind = \"energy\"") && text.contains("solver = \"fast\""),
        "{text}"
    );
    assert_eq!(AssignmentCost::default(), AssignmentCost::Distance);
    assert_eq!(AssignmentSolver::default(), AssignmentSolver::Fast);
}

/// A layout family for the solver-equality tests: (vehicles, slots).
fn layout(
    rng: &mut ChaCha8Rng,
    kind: usize,
    vehicles: usize,
    slots: usize,
) -> (Vec<Vec2>, Vec<Vec2>) {
    match kind {
        // Uniform in a 10 km square: the geometric solver's home ground.
        0 => (
            random_points(rng, vehicles, 10_000.0),
            random_points(rng, slots, 10_000.0),
        ),
        // Vehicles bunched in a corner (a fleet taking off from one field), slots spread.
        1 => (
            random_points(rng, vehicles, 500.0),
            random_points(rng, slots, 10_000.0),
        ),
        // Integer grid: heavy ties and coincident points.
        2 => (grid_points(rng, vehicles, 6), grid_points(rng, slots, 6)),
        // Vehicles over the left half only: mass must travel across the square.
        3 => {
            let mut p = random_points(rng, vehicles, 10_000.0);
            p.iter_mut().for_each(|q| q.x *= 0.5);
            (p, random_points(rng, slots, 10_000.0))
        }
        // The whole fleet far from the formation: all legs nearly equal.
        _ => {
            let p = random_points(rng, vehicles, 2000.0);
            let far: Vec<Vec2> = p.iter().map(|q| q + vec2(40_000.0, 25_000.0)).collect();
            (far, random_points(rng, slots, 3000.0))
        }
    }
}

fn assert_solvers_agree(positions: &[Vec2], slots: &[Vec2], label: &str) {
    let reference = assign_with(
        positions,
        slots,
        AssignmentCost::Distance,
        AssignmentSolver::Lsap,
    )
    .unwrap();
    for solver in [AssignmentSolver::Sparse, AssignmentSolver::Fast] {
        let result = assign_with(positions, slots, AssignmentCost::Distance, solver).unwrap();
        check_consistent(&result, positions, slots);
        assert!(
            close(result.cost, reference.cost),
            "{label} {solver:?} ({}×{}): {} vs lsap {}",
            positions.len(),
            slots.len(),
            result.cost,
            reference.cost
        );
    }
}

#[test]
fn sparse_and_fast_equal_lsap_on_thousands_of_small_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for trial in 0..3000 {
        let vehicles = rng.gen_range(1..=60);
        let slots_n = match trial % 3 {
            0 => vehicles,
            1 => rng.gen_range(1..=vehicles),
            _ => rng.gen_range(vehicles..=80),
        };
        let (positions, slots) = layout(&mut rng, trial % 5, vehicles, slots_n);
        assert_solvers_agree(&positions, &slots, &format!("trial {trial}"));
    }
}

#[test]
fn sparse_and_fast_equal_lsap_on_larger_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for trial in 0..60 {
        let kind = trial % 5;
        // The adversarial layouts drive the always-sparse solver towards the dense problem,
        // where it is slow: keep those smaller.
        let vehicles = if kind == 0 || kind == 2 {
            rng.gen_range(100..=400)
        } else {
            rng.gen_range(60..=150)
        };
        let slots_n = match trial % 3 {
            0 => vehicles,
            1 => rng.gen_range(vehicles / 2..=vehicles),
            _ => rng.gen_range(vehicles..=2 * vehicles),
        };
        let (positions, slots) = layout(&mut rng, kind, vehicles, slots_n);
        assert_solvers_agree(&positions, &slots, &format!("trial {trial}"));
    }
}

#[test]
fn degenerate_layouts_are_solved_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let same = |n: usize, p: Vec2| vec![p; n];
    let line = |rng: &mut ChaCha8Rng, n: usize| -> Vec<Vec2> {
        (0..n)
            .map(|_| vec2(rng.gen_range(0.0..1000.0), 0.0))
            .collect()
    };
    let cases: Vec<(&str, Vec<Vec2>, Vec<Vec2>)> = vec![
        (
            // Above Fast's dense cut-off, so that its sparse attempt and fallback both run.
            "all coincident",
            same(250, vec2(5.0, 5.0)),
            same(250, vec2(5.0, 5.0)),
        ),
        (
            "bunched fleet",
            random_points(&mut rng, 300, 50.0),
            random_points(&mut rng, 300, 10_000.0),
        ),
        (
            "two points",
            same(120, vec2(0.0, 0.0)),
            same(130, vec2(3.0, 4.0)),
        ),
        ("collinear", line(&mut rng, 200), line(&mut rng, 200)),
        (
            "collinear, rectangular",
            line(&mut rng, 90),
            line(&mut rng, 200),
        ),
        (
            "far from the origin",
            random_points(&mut rng, 200, 1000.0)
                .into_iter()
                .map(|p| p + vec2(1e9, -1e9))
                .collect(),
            random_points(&mut rng, 200, 1000.0)
                .into_iter()
                .map(|p| p + vec2(1e9, -1e9))
                .collect(),
        ),
        (
            "millimetre scale",
            random_points(&mut rng, 200, 1e-3),
            random_points(&mut rng, 200, 1e-3),
        ),
        ("single pair", vec![vec2(1.0, 1.0)], vec![vec2(-2.0, 5.0)]),
    ];
    for (label, positions, slots) in cases {
        assert_solvers_agree(&positions, &slots, label);
        assert_solvers_agree(&slots, &positions, label);
    }
}

#[test]
fn every_family_equals_brute_force_at_small_sizes() {
    // Square and rectangular (slots dropped from the end), ties included: the grid families
    // have many equal optima, so only the objective is compared.
    let mut checked = 0;
    for family in InstanceFamily::ALL {
        for n in 1..=7 {
            for seed in 0..6 {
                let instance = family.instance(n, seed);
                let slots_n = n - (seed as usize % 3).min(n - 1);
                let (positions, slots) = (&instance.positions, &instance.slots[..slots_n]);
                let matrix = distance_matrix(positions, slots);
                let oracle =
                    pairs_cost(slots_n, &matrix, &brute_force_min_cost(n, slots_n, &matrix));
                for solver in SOLVERS {
                    let result =
                        assign_with(positions, slots, AssignmentCost::Distance, solver).unwrap();
                    check_consistent(&result, positions, slots);
                    assert!(
                        close(result.cost, oracle),
                        "{} n {n} seed {seed} {solver:?}: {} vs oracle {oracle}",
                        family.name(),
                        result.cost
                    );
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 10 * 7 * 6);
}

#[test]
fn every_family_equals_lsap_where_the_sparse_solver_warm_starts() {
    // Above 64 points a square problem starts from the duals of a subsample (recursively:
    // 300 → 150 → 75 → 38); the answer must still be the dense optimum on every family.
    for family in InstanceFamily::ALL {
        for (n, seed) in [(65, 0), (97, 1), (150, 2), (300, 3)] {
            let instance = family.instance(n, seed);
            assert_solvers_agree(
                &instance.positions,
                &instance.slots,
                &format!("{} n {n} seed {seed}", family.name()),
            );
        }
    }
}

#[test]
fn families_are_reproducible_and_distinct() {
    for family in InstanceFamily::ALL {
        let a = family.instance(50, 7);
        assert_eq!(a, family.instance(50, 7), "{}", family.name());
        assert_eq!((a.positions.len(), a.slots.len()), (50, 50));
        assert!(a
            .positions
            .iter()
            .chain(&a.slots)
            .all(|p| p.x.is_finite() && p.y.is_finite()));
        assert_ne!(a, family.instance(50, 8), "{}", family.name());
    }
    // The shapes the names promise: slots on a 3 km ring, lines 1 m apart, grid cells.
    let ring = InstanceFamily::FiveClustersToRing.instance(40, 0);
    assert!(ring.slots.iter().all(|s| (s.norm() - 3000.0).abs() < 1e-9));
    let lines = InstanceFamily::ParallelLines.instance(40, 0);
    assert!(lines.positions.iter().all(|p| p.y == 0.0));
    assert!(lines.slots.iter().all(|s| s.y == 1.0));
    let grid = InstanceFamily::GridHalfShift.instance(36, 0);
    let optimum = assign_with(
        &grid.positions,
        &grid.slots,
        AssignmentCost::Distance,
        AssignmentSolver::Lsap,
    )
    .unwrap();
    // Every vehicle has a slot half a metre away.
    assert!(close(optimum.cost, 18.0), "{}", optimum.cost);
}

/// Vehicles from three groups listed in turn (a 10 m cluster, a 1 km square, a 100 km square,
/// as mixed scales lists them), a share of them standing exactly on slots, the rest of the
/// slots on a 10 m lattice and a 50 km ring: periodic input order, exact coincidences and
/// near-identical rows at once.
fn interleaved_with_coincidences(
    rng: &mut ChaCha8Rng,
    vehicles: usize,
    slots_n: usize,
    on_slots: usize,
) -> (Vec<Vec2>, Vec<Vec2>) {
    let slots: Vec<Vec2> = (0..slots_n)
        .map(|k| {
            if k % 2 == 0 {
                vec2(2000.0 + 10.0 * (k % 20) as f64, 10.0 * (k / 20) as f64)
            } else {
                let angle = k as f64 * 0.618;
                vec2(50_000.0 * angle.cos(), 50_000.0 * angle.sin())
            }
        })
        .collect();
    let positions = (0..vehicles)
        .map(|k| {
            if k < on_slots {
                return slots[rng.gen_range(0..slots_n)];
            }
            let side = [10.0, 1000.0, 100_000.0][k % 3];
            vec2(
                rng.gen_range(-0.5..0.5) * side,
                rng.gen_range(-0.5..0.5) * side,
            )
        })
        .collect();
    (positions, slots)
}

#[test]
fn interleaved_groups_with_coincident_points_equal_lsap() {
    // Above Fast's dense cut-off, square and rectangular both ways; some vehicles share a
    // slot's place with other vehicles (more vehicles than slots at that place).
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for (vehicles, slots_n, on_slots) in [
        (300, 300, 0),
        (300, 300, 60),
        (333, 333, 150),
        (240, 320, 40),
        (320, 240, 100),
        (400, 400, 400),
    ] {
        let (positions, slots) =
            interleaved_with_coincidences(&mut rng, vehicles, slots_n, on_slots);
        assert_solvers_agree(
            &positions,
            &slots,
            &format!("{vehicles}×{slots_n}, {on_slots} on slots"),
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn coincident_and_tied_points_equal_brute_force(
        positions in prop::collection::vec((0..3i32, 0..3i32), 1..7),
        slots in prop::collection::vec((0..3i32, 0..3i32), 1..7),
        scale in prop::sample::select(vec![1.0, 0.5, 1000.0]),
    ) {
        // A 3 × 3 grid: coincident vehicles and slots, and equal legs, in every case.
        let to_points = |cells: Vec<(i32, i32)>| -> Vec<Vec2> {
            cells.into_iter().map(|(x, y)| vec2(x as f64 * scale, y as f64 * scale)).collect()
        };
        let (positions, slots) = (to_points(positions), to_points(slots));
        let matrix = distance_matrix(&positions, &slots);
        let oracle = pairs_cost(slots.len(), &matrix, &brute_force_min_cost(positions.len(), slots.len(), &matrix));
        for solver in SOLVERS {
            let result = assign_with(&positions, &slots, AssignmentCost::Distance, solver).unwrap();
            prop_assert!(is_valid_assignment(positions.len(), slots.len(), &result.pairs));
            prop_assert!(close(result.cost, oracle), "{:?}: {} vs {}", solver, result.cost, oracle);
        }
    }

    #[test]
    fn solvers_agree_with_brute_force(
        positions in prop::collection::vec((-1000.0..1000.0f64, -1000.0..1000.0f64), 1..7),
        slots in prop::collection::vec((-1000.0..1000.0f64, -1000.0..1000.0f64), 1..7),
    ) {
        let positions: Vec<Vec2> = positions.into_iter().map(|(x, y)| vec2(x, y)).collect();
        let slots: Vec<Vec2> = slots.into_iter().map(|(x, y)| vec2(x, y)).collect();
        let matrix = distance_matrix(&positions, &slots);
        let oracle = pairs_cost(slots.len(), &matrix, &brute_force_min_cost(positions.len(), slots.len(), &matrix));
        for solver in SOLVERS {
            let result = assign_with(&positions, &slots, AssignmentCost::Distance, solver).unwrap();
            prop_assert!(is_valid_assignment(positions.len(), slots.len(), &result.pairs));
            prop_assert!(close(result.cost, oracle), "{:?}: {} vs {}", solver, result.cost, oracle);
        }
    }

    #[test]
    fn translating_everything_keeps_the_assignment(
        seed in 0u64..1000,
        dx in -1e5..1e5f64,
        dy in -1e5..1e5f64,
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let positions = random_points(&mut rng, 30, 3000.0);
        let slots = random_points(&mut rng, 30, 3000.0);
        let shift = vec2(dx, dy);
        let moved_p: Vec<Vec2> = positions.iter().map(|p| p + shift).collect();
        let moved_s: Vec<Vec2> = slots.iter().map(|s| s + shift).collect();
        let a = assign(&positions, &slots, AssignmentCost::Distance).unwrap();
        let b = assign(&moved_p, &moved_s, AssignmentCost::Distance).unwrap();
        prop_assert!((a.cost - b.cost).abs() <= 1e-6 * a.cost.max(1.0));
    }
}
