//! Position adjustment as an assignment problem (paper eq. 4–10).
//!
//! Vehicles at `positions` (the paper's L¹) are given new slots (L²) so that a chosen objective
//! is minimal. The paper minimises the total straight-line distance (eq. 7), which at constant
//! speed and power is the same as minimising the "invalid energy" (eq. 6). Two more objectives are
//! offered: the bottleneck (shortest possible longest leg, so the formation is complete soonest)
//! and energy in joules at a given cruise speed.
//!
//! Rectangular problems are allowed both ways: with more vehicles than slots some vehicles stay
//! unassigned, with more slots than vehicles some slots stay empty; `min(vehicles, slots)` pairs
//! are returned either way.
//!
//! Solvers ([`AssignmentSolver`]), all exact:
//! - `Lsap`: the `lsap` crate (a port of scipy's `linear_sum_assignment`) on the dense matrix;
//!   the reference.
//! - `Dense`: Jonker–Volgenant with its full initialisation (column reduction, reduction
//!   transfer, bounded augmenting row reduction) on the dense matrix. Exact, but slower than
//!   `Lsap` on the near-degenerate families (measured in `bench/runs/2026-12-18-vm-assignment.md`).
//! - `Sparse`: exploits the geometry. It solves on a sparse graph (shortest augmenting paths
//!   over a heap) and proves the result optimal for the complete problem with the dual
//!   variables (no pair may have a negative reduced cost); pairs that fail join the graph and
//!   the solve resumes. Vehicles standing exactly on a slot are paired first (some optimal
//!   assignment contains those pairs, by the triangle inequality), which takes most of the ties
//!   out of grids with coincident points. Both sides are renumbered along the Z-order curve. A
//!   square problem is first tried from the nearest-neighbours graph and
//!   zero duals, but only where a sampled vehicle's nearest slot is typically no farther than the
//!   slots are from each other (grids, interleaved sets), and only while its searches stay short
//!   (2 edges scanned per graph edge) and its work under 2 pairs per vehicle–slot pair; otherwise
//!   it solves every second point of each side along the Z-order (recursively) and starts from
//!   those duals, with each vehicle's graph made of the slots of smallest reduced cost, matching
//!   the free rows in bit-reversed order so that consecutive searches start far apart: nearest
//!   neighbours alone fail where the legs are long against the spacing of the points (a fleet
//!   leaving a few bases, points on lines). Rectangular problems start from the nearest
//!   neighbours and zero duals. Measured against scipy on ten instance families (uniform,
//!   clusters to rings, polygons and lattices, lines, curves, grids with ties, mixed scales) in
//!   `bench/runs/2026-12-23-vm-assignment-5.md`: 0.03–0.42× scipy's time per family at
//!   N = 1000 (summed over seeds), 0.004–0.13× at N = 4000, and 0.05–9.7 s at N = 10,000
//!   (mixed scales the slowest, near 10 s and above it under heavier load).
//! - `Fast` (the default): `Lsap` up to about 200 × 200 pairs, `Sparse` above.
//!
//! Solvers can differ only in which of several equally good assignments they return.
mod bottleneck;
mod dense;
pub mod families;
mod geometric;
mod sparse;

use crate::core::config::Problems;
use crate::core::geometry::Vec2;
use serde::{Deserialize, Serialize};

pub use sparse::{solve_sparse, SparseGraph, SparseSolution};

/// Zeng–Zhang fixed-wing level-flight power P(v, 0) = c1·v³ + c2/v (W, v in m/s): c1 (kg/m)
/// scales the parasite-drag term. From Zeng & Zhang, "Energy-efficient UAV communication with
/// trajectory optimization", IEEE TWC 2017. Kept here so that the assignment does not depend on
/// the energy module.
pub const ZENG_ZHANG_C1: f64 = 9.26e-4;
/// Zeng–Zhang fixed-wing level-flight power, induced-drag coefficient c2 (W·m/s, so that c2/v
/// is in watts; see [`ZENG_ZHANG_C1`]).
pub const ZENG_ZHANG_C2: f64 = 2250.0;

/// Power in watts of steady straight level flight at `speed_mps` (Zeng–Zhang P(v, 0)).
pub fn level_flight_power_w(speed_mps: f64) -> f64 {
    ZENG_ZHANG_C1 * speed_mps.powi(3) + ZENG_ZHANG_C2 / speed_mps
}

/// Energy in joules per metre flown straight and level at `speed_mps`: P(v, 0)/v.
pub fn level_flight_energy_per_metre_j(speed_mps: f64) -> f64 {
    level_flight_power_w(speed_mps) / speed_mps
}

/// What the assignment minimises.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum AssignmentCost {
    /// Total straight-line distance (paper eq. 7). `Assignment::cost` is in metres.
    #[default]
    Distance,
    /// The longest leg first, then the total distance among the assignments with that longest
    /// leg. `Assignment::cost` is the longest leg in metres.
    Bottleneck,
    /// Total energy of flying every leg straight at `speed_mps` (Zeng–Zhang P(v, 0)·d/v).
    /// At one common speed this ranks assignments exactly like `Distance` (paper eq. 6).
    /// `Assignment::cost` is in joules.
    Energy {
        /// The speed every leg is flown at, m/s.
        speed_mps: f64,
    },
}

impl AssignmentCost {
    /// Pushes one problem per bad value: the energy speed must be finite and positive.
    pub fn check(&self, key: &str, problems: &mut Problems) {
        if let AssignmentCost::Energy { speed_mps } = *self {
            problems.positive(&format!("{key}.speed_mps"), speed_mps);
        }
    }
}

/// Which algorithm solves the min-sum problem. All are exact.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum AssignmentSolver {
    /// scipy's shortest augmenting path (the `lsap` crate) on the dense matrix; the reference.
    Lsap,
    /// Jonker–Volgenant with its full initialisation on the dense matrix.
    Dense,
    /// Always the sparse graph (from a subsample's duals for square problems above 64 points,
    /// near neighbours otherwise), certified optimal by the duals against every pair and grown
    /// until the certificate holds (up to every pair if need be).
    Sparse,
    /// `Lsap` up to about 200 × 200 pairs, where the sparse set-up costs more than it saves,
    /// `Sparse` above.
    #[default]
    Fast,
}

/// Up to this many vehicle–slot pairs (about 200 × 200) the `Fast` solver goes dense: the
/// sparse method's set-up costs more than it saves there (measured crossover).
const FAST_DENSE_UP_TO_PAIRS: usize = 40_000;

/// The result of [`assign`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Assignment {
    /// (vehicle index, slot index), sorted by vehicle; `min(vehicles, slots)` entries.
    pub pairs: Vec<(usize, usize)>,
    /// Sum of the straight-line leg lengths of `pairs`, metres.
    pub total_distance_m: f64,
    /// The longest leg of `pairs`, metres (0 when there are none).
    pub longest_leg_m: f64,
    /// The objective value in the unit of the cost kind: metres for `Distance`, metres of the
    /// longest leg for `Bottleneck`, joules for `Energy`.
    pub cost: f64,
}

impl Assignment {
    /// The slot of `vehicle`, or `None` if it was left unassigned.
    pub fn slot_of(&self, vehicle: usize) -> Option<usize> {
        self.pairs
            .binary_search_by_key(&vehicle, |&(v, _)| v)
            .ok()
            .map(|k| self.pairs[k].1)
    }
}

/// Why an assignment could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssignmentError {
    #[error(
        "cost matrix has {len} entries but rows × cols = {rows} × {cols}; pass exactly rows·cols \
         entries in row-major order"
    )]
    ShapeMismatch {
        rows: usize,
        cols: usize,
        len: usize,
    },
    #[error("cost[{row}][{col}] = {value} is not finite; every cost must be a finite number")]
    NonFiniteCost { row: usize, col: usize, value: f64 },
    #[error(
        "{which}[{index}] = ({x}, {y}) is not finite; every coordinate must be a finite number"
    )]
    NonFinitePoint {
        which: &'static str,
        index: usize,
        x: f64,
        y: f64,
    },
    #[error("assignment cost energy: speed_mps = {0} must be a finite number greater than 0")]
    InvalidSpeed(f64),
    #[error(
        "row {row} cannot be matched: no assignment of every row exists among the allowed pairs; \
         allow more pairs or pass no more rows than columns"
    )]
    NoCompleteMatching { row: usize },
    /// Cannot happen for finite costs; reported instead of panicking should a solver fail.
    #[error("the solver found no complete assignment ({0}); this is a bug, please report it")]
    SolverFailed(String),
}

/// Assigns slots to vehicles minimising `cost`, with the default solver ([`AssignmentSolver::Fast`]).
pub fn assign(
    positions: &[Vec2],
    slots: &[Vec2],
    cost: AssignmentCost,
) -> Result<Assignment, AssignmentError> {
    assign_with(positions, slots, cost, AssignmentSolver::default())
}

/// [`assign`] with an explicit solver.
pub fn assign_with(
    positions: &[Vec2],
    slots: &[Vec2],
    cost: AssignmentCost,
    solver: AssignmentSolver,
) -> Result<Assignment, AssignmentError> {
    check_points("positions", positions)?;
    check_points("slots", slots)?;
    let energy_per_metre = match cost {
        AssignmentCost::Energy { speed_mps } => {
            if !(speed_mps.is_finite() && speed_mps > 0.0) {
                return Err(AssignmentError::InvalidSpeed(speed_mps));
            }
            Some(level_flight_energy_per_metre_j(speed_mps))
        }
        _ => None,
    };
    let pairs = match cost {
        // Energy is distance times one positive constant at a common speed, so the optimal
        // pairs are the distance-optimal pairs (eq. 6); solving on metres keeps one code path.
        AssignmentCost::Distance | AssignmentCost::Energy { .. } => match solver {
            AssignmentSolver::Lsap => {
                let matrix = distance_matrix(positions, slots);
                solve_min_cost(positions.len(), slots.len(), &matrix)?
            }
            AssignmentSolver::Dense => {
                let matrix = distance_matrix(positions, slots);
                solve_min_cost_jv(positions.len(), slots.len(), &matrix)?
            }
            AssignmentSolver::Sparse => geometric::min_total_distance(positions, slots)?,
            AssignmentSolver::Fast => {
                if positions.len() * slots.len() <= FAST_DENSE_UP_TO_PAIRS {
                    let matrix = distance_matrix(positions, slots);
                    solve_min_cost(positions.len(), slots.len(), &matrix)?
                } else {
                    geometric::min_total_distance(positions, slots)?
                }
            }
        },
        AssignmentCost::Bottleneck => {
            let matrix = distance_matrix(positions, slots);
            bottleneck::solve_bottleneck(positions.len(), slots.len(), &matrix, solver)?
        }
    };
    let legs = pairs.iter().map(|&(v, s)| (positions[v] - slots[s]).norm());
    let (total_distance_m, longest_leg_m) =
        legs.fold((0.0, 0.0_f64), |(sum, max), d| (sum + d, max.max(d)));
    let cost = match cost {
        AssignmentCost::Distance => total_distance_m,
        AssignmentCost::Bottleneck => longest_leg_m,
        AssignmentCost::Energy { .. } => total_distance_m * energy_per_metre.unwrap_or(0.0),
    };
    Ok(Assignment {
        pairs,
        total_distance_m,
        longest_leg_m,
        cost,
    })
}

/// Row-major matrix of straight-line distances, `positions.len()` rows × `slots.len()` columns.
pub fn distance_matrix(positions: &[Vec2], slots: &[Vec2]) -> Vec<f64> {
    let mut matrix = Vec::with_capacity(positions.len() * slots.len());
    for p in positions {
        matrix.extend(slots.iter().map(|s| (p - s).norm()));
    }
    matrix
}

fn check_points(which: &'static str, points: &[Vec2]) -> Result<(), AssignmentError> {
    match points
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        Some(index) => Err(AssignmentError::NonFinitePoint {
            which,
            index,
            x: points[index].x,
            y: points[index].y,
        }),
        None => Ok(()),
    }
}

/// Checks the shape of a row-major matrix and that every entry is finite.
pub(crate) fn check_matrix(rows: usize, cols: usize, cost: &[f64]) -> Result<(), AssignmentError> {
    if rows.checked_mul(cols) != Some(cost.len()) {
        return Err(AssignmentError::ShapeMismatch {
            rows,
            cols,
            len: cost.len(),
        });
    }
    match cost.iter().position(|c| !c.is_finite()) {
        Some(k) => Err(AssignmentError::NonFiniteCost {
            row: k / cols,
            col: k % cols,
            value: cost[k],
        }),
        None => Ok(()),
    }
}

/// Minimum-sum assignment on a dense row-major `rows × cols` matrix with the `lsap` crate
/// (scipy's algorithm). Returns `min(rows, cols)` (row, column) pairs sorted by row.
pub fn solve_min_cost(
    rows: usize,
    cols: usize,
    cost: &[f64],
) -> Result<Vec<(usize, usize)>, AssignmentError> {
    check_matrix(rows, cols, cost)?;
    if rows == 0 || cols == 0 {
        return Ok(Vec::new());
    }
    let owned = cost.to_vec();
    let (row_ids, col_ids) = lsap::solve(rows, cols, &owned, false)
        .map_err(|e| AssignmentError::SolverFailed(format!("lsap: {e:?}")))?;
    let mut pairs: Vec<(usize, usize)> = row_ids.into_iter().zip(col_ids).collect();
    pairs.sort_unstable();
    Ok(pairs)
}

/// Minimum-sum assignment on a dense row-major `rows × cols` matrix with Jonker–Volgenant.
/// Returns `min(rows, cols)` (row, column) pairs sorted by row.
pub fn solve_min_cost_jv(
    rows: usize,
    cols: usize,
    cost: &[f64],
) -> Result<Vec<(usize, usize)>, AssignmentError> {
    check_matrix(rows, cols, cost)?;
    if rows == 0 || cols == 0 {
        return Ok(Vec::new());
    }
    // A rectangular problem becomes square with rows (or columns) of zeros: every completion
    // costs the same on them, so the optimum restricted to the real ones is the optimum.
    let n = rows.max(cols);
    let col_for_row = if rows == cols {
        dense::solve_square(n, cost).col_for_row
    } else {
        let mut square = vec![0.0; n * n];
        for r in 0..rows {
            square[r * n..r * n + cols].copy_from_slice(&cost[r * cols..(r + 1) * cols]);
        }
        dense::solve_square(n, &square).col_for_row
    };
    let mut pairs: Vec<(usize, usize)> = col_for_row
        .into_iter()
        .enumerate()
        .filter(|&(r, c)| r < rows && c < cols)
        .collect();
    pairs.sort_unstable();
    Ok(pairs)
}

/// The sum of `cost` over `pairs` (row-major matrix with `cols` columns).
pub fn pairs_cost(cols: usize, cost: &[f64], pairs: &[(usize, usize)]) -> f64 {
    pairs.iter().map(|&(r, c)| cost[r * cols + c]).sum()
}

/// Exhaustive minimum-sum assignment over every injective map of the smaller side into the
/// larger one: the test oracle. Exponential — meant for `min(rows, cols) ≤ 8`. Returns the first
/// minimum found, as (row, column) pairs sorted by row. Costs should be finite.
pub fn brute_force_min_cost(rows: usize, cols: usize, cost: &[f64]) -> Vec<(usize, usize)> {
    if rows == 0 || cols == 0 || cost.len() != rows * cols {
        return Vec::new();
    }
    // Enumerate maps from the smaller side so every permutation has min(rows, cols) pairs.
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
    let mut current = vec![0usize; small];
    let mut best = current.clone();
    let mut best_cost = f64::INFINITY;
    let mut used = vec![false; large];
    #[allow(clippy::too_many_arguments)]
    fn search(
        depth: usize,
        partial: f64,
        entry: &dyn Fn(usize, usize) -> f64,
        used: &mut [bool],
        current: &mut [usize],
        best: &mut [usize],
        best_cost: &mut f64,
    ) {
        if depth == current.len() {
            if partial < *best_cost {
                *best_cost = partial;
                best.copy_from_slice(current);
            }
            return;
        }
        for l in 0..used.len() {
            if !used[l] {
                used[l] = true;
                current[depth] = l;
                let next = partial + entry(depth, l);
                search(depth + 1, next, entry, used, current, best, best_cost);
                used[l] = false;
            }
        }
    }
    search(
        0,
        0.0,
        &entry,
        &mut used,
        &mut current,
        &mut best,
        &mut best_cost,
    );
    let mut pairs: Vec<(usize, usize)> = best
        .iter()
        .enumerate()
        .map(|(s, &l)| if transposed { (l, s) } else { (s, l) })
        .collect();
    pairs.sort_unstable();
    pairs
}

/// Checks that `pairs` is a valid partial assignment of `min(rows, cols)` pairs: no row or column
/// used twice, indices in range. Used by tests and debug assertions.
pub fn is_valid_assignment(rows: usize, cols: usize, pairs: &[(usize, usize)]) -> bool {
    let mut row_used = vec![false; rows];
    let mut col_used = vec![false; cols];
    pairs.len() == rows.min(cols)
        && pairs.iter().all(|&(r, c)| {
            r < rows
                && c < cols
                && !std::mem::replace(&mut row_used[r], true)
                && !std::mem::replace(&mut col_used[c], true)
        })
}
