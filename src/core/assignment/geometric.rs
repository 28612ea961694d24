//! Exact minimum total distance assignment for points in the plane, solved on a sparse graph.
//!
//! In an optimal Euclidean assignment almost every vehicle goes to one of its few nearest slots,
//! so the problem is solved on the graph of k nearest slots per vehicle (plus k nearest vehicles
//! per slot), and the dual variables of that solution are then checked against every
//! vehicle–slot pair: if no pair has a negative reduced cost the sparse optimum is the optimum of
//! the complete problem (LP duality). Pairs that fail the check join the graph and the solve
//! resumes, so the result is always exact; only the running time depends on the geometry.
//! Square problems start from the duals of a subsample (see `solve_warm`).
//! Where the graph lacks a complete matching (a bunched fleet whose neighbour lists overlap),
//! a stuck search adds, for every row it reached, the pairs leaving the reached columns with the
//! smallest reduced cost.
use super::sparse::{SapState, SparseGraph, NONE};
use super::AssignmentError;
use crate::core::geometry::Vec2;

/// Nearest slots per vehicle in the first graph. In an optimal assignment of random points a
/// vehicle's slot is typically its 10th–30th nearest (the legs are a few times the
/// nearest-neighbour distance), so fewer makes the certificate fail often and the graph grow.
const NEAREST_COLS: usize = 32;
/// Nearest vehicles per slot added to the first graph, so that every slot is well connected.
const NEAREST_ROWS: usize = 10;
/// Violated pairs added to the graph per row and certificate round.
const MAX_ADDED_PER_ROW: usize = 16;
/// Pairs added per row of a stuck search (measured: fewer means many more stuck searches on
/// bunched fleets, more bloats the graph).
const WIDEN_PER_ROW: usize = 32;

/// Minimum total distance assignment; (position index, slot index) pairs sorted by position.
pub(crate) fn min_total_distance(
    positions: &[Vec2],
    slots: &[Vec2],
) -> Result<Vec<(usize, usize)>, AssignmentError> {
    if positions.is_empty() || slots.is_empty() {
        return Ok(Vec::new());
    }
    let coincident = coincident_pairs(positions, slots);
    if !coincident.pairs.is_empty() {
        return with_coincident_pairs_matched(positions, slots, coincident);
    }
    if positions.len() <= slots.len() {
        let col_for_row = solve_rows_into_cols(positions, slots)?;
        Ok(col_for_row.into_iter().enumerate().collect())
    } else {
        // Every slot gets a vehicle: match slots (rows) to vehicles (columns) and flip.
        let vehicle_for_slot = solve_rows_into_cols(slots, positions)?;
        let mut pairs: Vec<(usize, usize)> = vehicle_for_slot
            .into_iter()
            .enumerate()
            .map(|(slot, vehicle)| (vehicle, slot))
            .collect();
        pairs.sort_unstable();
        Ok(pairs)
    }
}

/// Vehicles and slots at exactly the same place, paired, and the points left over.
struct CoincidentSplit {
    /// (position index, slot index) of points with equal coordinates, each point at most once.
    pairs: Vec<(usize, usize)>,
    unpaired_positions: Vec<usize>,
    unpaired_slots: Vec<usize>,
}

/// Pairs as many vehicles with a slot at exactly their place as the counts at each place allow.
///
/// Some optimal assignment contains all of these pairs: if vehicle `a` stands on slot `b` but
/// an assignment sends `a` to `s` and gives `b` to `p` (or leaves `b` empty, or `a`
/// unassigned), sending `a` to `b` and `p` to `s` costs `|p − s| ≤ |p − b| + |b − s| =
/// |p − b| + |a − s|`, no more. The rest is again a Euclidean problem, so the argument
/// repeats. On grids where many vehicles share a slot's cell this removes most of the
/// problem's ties before the solver sees them.
fn coincident_pairs(positions: &[Vec2], slots: &[Vec2]) -> CoincidentSplit {
    // `+ 0.0` makes −0.0 equal to 0.0, the same place.
    let key = |p: &Vec2| (p.x + 0.0, p.y + 0.0);
    let by_place = |points: &[Vec2]| {
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_unstable_by(|&a, &b| {
            let (ka, kb) = (key(&points[a]), key(&points[b]));
            ka.0.total_cmp(&kb.0)
                .then(ka.1.total_cmp(&kb.1))
                .then(a.cmp(&b))
        });
        order
    };
    let (vehicle_order, slot_order) = (by_place(positions), by_place(slots));
    let mut split = CoincidentSplit {
        pairs: Vec::new(),
        unpaired_positions: Vec::new(),
        unpaired_slots: Vec::new(),
    };
    let (mut i, mut j) = (0, 0);
    while i < vehicle_order.len() && j < slot_order.len() {
        let (a, b) = (vehicle_order[i], slot_order[j]);
        let (ka, kb) = (key(&positions[a]), key(&slots[b]));
        match ka.0.total_cmp(&kb.0).then(ka.1.total_cmp(&kb.1)) {
            std::cmp::Ordering::Equal => {
                split.pairs.push((a, b));
                i += 1;
                j += 1;
            }
            std::cmp::Ordering::Less => {
                split.unpaired_positions.push(a);
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                split.unpaired_slots.push(b);
                j += 1;
            }
        }
    }
    split.unpaired_positions.extend(&vehicle_order[i..]);
    split.unpaired_slots.extend(&slot_order[j..]);
    split.unpaired_positions.sort_unstable();
    split.unpaired_slots.sort_unstable();
    split
}

/// [`min_total_distance`] with the coincident pairs of `split` fixed and the rest solved.
fn with_coincident_pairs_matched(
    positions: &[Vec2],
    slots: &[Vec2],
    split: CoincidentSplit,
) -> Result<Vec<(usize, usize)>, AssignmentError> {
    let rest_positions: Vec<Vec2> = split
        .unpaired_positions
        .iter()
        .map(|&i| positions[i])
        .collect();
    let rest_slots: Vec<Vec2> = split.unpaired_slots.iter().map(|&j| slots[j]).collect();
    let mut pairs = split.pairs;
    // The rest has no coincident pair left, so this does not come back here.
    for (v, s) in min_total_distance(&rest_positions, &rest_slots)? {
        pairs.push((split.unpaired_positions[v], split.unpaired_slots[s]));
    }
    pairs.sort_unstable();
    Ok(pairs)
}

/// The indices of `points` along the Z-order (Morton) curve over their bounding box, ties in
/// index order.
fn z_order(points: &[Vec2]) -> Vec<usize> {
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let extent = hi - lo;
    let scale = |span: f64| {
        if span > 0.0 {
            u32::MAX as f64 / span
        } else {
            0.0
        }
    };
    let (sx, sy) = (scale(extent.x), scale(extent.y));
    let mut keyed: Vec<(u64, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let qx = ((p.x - lo.x) * sx) as u32;
            let qy = ((p.y - lo.y) * sy) as u32;
            (spread_bits(qx) | (spread_bits(qy) << 1), i)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// The bits of `x` at the even bit positions of a u64.
fn spread_bits(x: u32) -> u64 {
    let mut v = x as u64;
    v = (v | (v << 16)) & 0x0000_FFFF_0000_FFFF;
    v = (v | (v << 8)) & 0x00FF_00FF_00FF_00FF;
    v = (v | (v << 4)) & 0x0F0F_0F0F_0F0F_0F0F;
    v = (v | (v << 2)) & 0x3333_3333_3333_3333;
    v = (v | (v << 1)) & 0x5555_5555_5555_5555;
    v
}

/// Points in a planar structure-of-arrays layout, for the vectorisable dual check.
struct PointColumns {
    x: Vec<f64>,
    y: Vec<f64>,
}

impl PointColumns {
    fn new(points: &[Vec2]) -> Self {
        PointColumns {
            x: points.iter().map(|p| p.x).collect(),
            y: points.iter().map(|p| p.y).collect(),
        }
    }
}

fn distance(a: Vec2, x: f64, y: f64) -> f64 {
    let (dx, dy) = (a.x - x, a.y - y);
    (dx * dx + dy * dy).sqrt()
}

/// What a sparse solve went through (for tests that the certificate does real work).
#[derive(Debug, Default, Clone, PartialEq)]
struct SolveStats {
    /// Certificate checks against every pair (the last one passes).
    certificate_checks: usize,
    /// Pairs added because their reduced cost was negative.
    violated_pairs_added: usize,
    /// Searches that found no augmenting path and widened the neighbour lists.
    widenings: usize,
    /// Levels solved from the duals of a subsample.
    warm_starts: usize,
    /// Vehicle–slot pairs looked at: graph edges scanned by the searches, pairs checked by the
    /// certificate and by widenings. What a work budget counts.
    pairs_examined: usize,
}

/// Matches every row point to a distinct column point (rows ≤ cols) minimising the total
/// distance; returns the column of each row.
fn solve_rows_into_cols(rows: &[Vec2], cols: &[Vec2]) -> Result<Vec<usize>, AssignmentError> {
    // Renumber both sets along the Z-order curve, so that neighbours get nearby indices (the
    // solver's per-row and per-column arrays are walked with locality) and every stretch of
    // the order covers one small region at every scale, which the warm start's strided
    // subsample relies on (see `solve_warm`).
    let row_order = z_order(rows);
    let col_order = z_order(cols);
    let local_rows: Vec<Vec2> = row_order.iter().map(|&i| rows[i]).collect();
    let local_cols: Vec<Vec2> = col_order.iter().map(|&i| cols[i]).collect();
    let mut stats = SolveStats::default();
    let local = if rows.len() == cols.len() {
        solve_square(&local_rows, &local_cols, &mut stats)?
    } else {
        solve_local(&local_rows, &local_cols, &mut stats)?
    };
    let mut col_for_row = vec![0; rows.len()];
    for (r, c) in local.into_iter().enumerate() {
        col_for_row[row_order[r]] = col_order[c];
    }
    Ok(col_for_row)
}

/// A square problem in local order: where [`cold_start_promising`] says so, first from the
/// nearest-neighbour graph under a work budget; then, or if that runs out, from a subsample's
/// duals. Returns the column of each row.
fn solve_square(
    rows: &[Vec2],
    cols: &[Vec2],
    stats: &mut SolveStats,
) -> Result<Vec<usize>, AssignmentError> {
    // Where nearest neighbours are nearly the answer (ties on a grid, short legs) the cold
    // start finishes within a few certificate checks, far sooner than the warm start's
    // recursion; elsewhere it is not tried, or abandoned once its searches grow long.
    if !cold_start_promising(rows, cols) {
        return Ok(solve_warm(rows, cols, stats)?.col_for_row);
    }
    let adjacency = nearest_neighbour_graph(rows, cols);
    let graph_edges: usize = adjacency.iter().map(Vec::len).sum();
    let budget = WorkBudget {
        pairs: COLD_ATTEMPT_WORK_PER_PAIR * rows.len() * cols.len(),
        search_edges: COLD_ATTEMPT_SEARCH_EDGES_PER_GRAPH_EDGE * graph_edges,
    };
    match solve_from_graph(
        rows,
        cols,
        adjacency,
        None,
        AugmentOrder::Sequential,
        budget,
        stats,
    )? {
        Some(state) => Ok(state.col_for_row),
        None => Ok(solve_warm(rows, cols, stats)?.col_for_row),
    }
}

/// Points sampled from each side by [`cold_start_promising`].
const COLD_TEST_SAMPLE: usize = 64;

/// Whether the nearest-neighbour start is worth trying: only where a vehicle's nearest slot is
/// typically no farther than the slots are from each other (grids, interleaved sets) can the
/// nearest neighbours hold the answer; where the fleet stands apart from the slots (bases,
/// clusters, rings around them) the attempt only costs, the nearest-neighbour graph alone up to
/// a third of the solve (a ring of slots around the fleet makes every query cross the ring).
/// Compares medians over a strided sample of each side, each distance found by a pass over the
/// slots, so it costs `2 · COLD_TEST_SAMPLE` passes.
fn cold_start_promising(rows: &[Vec2], cols: &[Vec2]) -> bool {
    let col_points = PointColumns::new(cols);
    let nearest_col = |p: Vec2, skip: usize| {
        col_points
            .x
            .iter()
            .zip(&col_points.y)
            .enumerate()
            .filter(|&(j, _)| j != skip)
            .fold(f64::INFINITY, |best, (_, (&x, &y))| {
                best.min(distance(p, x, y))
            })
    };
    let median = |mut values: Vec<f64>| {
        let middle = values.len() / 2;
        values.select_nth_unstable_by(middle, f64::total_cmp);
        values[middle]
    };
    if cols.len() < 2 {
        return true;
    }
    let row_stride = rows.len().div_ceil(COLD_TEST_SAMPLE).max(1);
    let col_stride = cols.len().div_ceil(COLD_TEST_SAMPLE).max(1);
    let row_to_col = median(
        rows.iter()
            .step_by(row_stride)
            .map(|&p| nearest_col(p, usize::MAX))
            .collect(),
    );
    let col_to_col = median(
        (0..cols.len())
            .step_by(col_stride)
            .map(|j| nearest_col(cols[j], j))
            .collect(),
    );
    row_to_col <= col_to_col
}

/// [`solve_rows_into_cols`] on points already in a local order, from the nearest-neighbour
/// graph and zero duals; returns the column of each row.
fn solve_local(
    rows: &[Vec2],
    cols: &[Vec2],
    stats: &mut SolveStats,
) -> Result<Vec<usize>, AssignmentError> {
    Ok(solve_cold(rows, cols, stats)?.col_for_row)
}

/// The nearest-neighbour graph solved from zero duals: the optimal matching with its duals.
fn solve_cold(
    rows: &[Vec2],
    cols: &[Vec2],
    stats: &mut SolveStats,
) -> Result<SapState, AssignmentError> {
    let adjacency = nearest_neighbour_graph(rows, cols);
    solve_from_graph(
        rows,
        cols,
        adjacency,
        None,
        AugmentOrder::Sequential,
        WorkBudget::UNLIMITED,
        stats,
    )?
    .ok_or_else(|| AssignmentError::SolverFailed("unlimited solve ran out of work".into()))
}

/// How much a solve may do before it gives up (see `SolveStats::pairs_examined`).
#[derive(Debug, Clone, Copy)]
struct WorkBudget {
    /// Pairs examined in all: search edges, certificate and widening pairs.
    pairs: usize,
    /// Graph edges scanned by the augmenting-path searches alone.
    search_edges: usize,
}

impl WorkBudget {
    const UNLIMITED: WorkBudget = WorkBudget {
        pairs: usize::MAX,
        search_edges: usize::MAX,
    };
}

/// Each row's `NEAREST_COLS` nearest columns and each column's `NEAREST_ROWS` nearest rows, as
/// sorted column lists per row.
fn nearest_neighbour_graph(rows: &[Vec2], cols: &[Vec2]) -> Vec<Vec<u32>> {
    let (n, m) = (rows.len(), cols.len());
    let col_grid = PointGrid::new(cols);
    let mut adjacency: Vec<Vec<u32>> = Vec::with_capacity(n);
    let mut scratch = Vec::new();
    for p in rows {
        col_grid.nearest(*p, NEAREST_COLS.min(m), &mut scratch);
        adjacency.push(scratch.iter().map(|&c| c as u32).collect());
    }
    let row_grid = PointGrid::new(rows);
    for (c, p) in cols.iter().enumerate() {
        row_grid.nearest(*p, NEAREST_ROWS.min(n), &mut scratch);
        for &r in &scratch {
            adjacency[r].push(c as u32);
        }
    }
    for list in &mut adjacency {
        list.sort_unstable();
        list.dedup();
    }
    adjacency
}

/// The cold attempt of a square problem may examine this many pairs per vehicle–slot pair
/// before it gives way to the warm start (which costs about three per pair and level).
const COLD_ATTEMPT_WORK_PER_PAIR: usize = 2;
/// The cold attempt's searches may scan this many edges per edge of the nearest-neighbour
/// graph. Where that graph is nearly the answer (grids with ties: about 1.1 per edge at 1000
/// and 4000 points) the searches are short; elsewhere (clusters, rings, lines, uniform points)
/// they run to 25 and more per edge and cost up to half the whole solve before the attempt
/// gives up, so it stops here instead.
const COLD_ATTEMPT_SEARCH_EDGES_PER_GRAPH_EDGE: usize = 2;

/// Square problems (in local order) with more rows than this start from duals solved on a
/// subsample (`solve_warm`); smaller ones, the bottom of the recursion, are solved cold,
/// which at that size is quick whatever the layout.
const WARM_START_ABOVE_ROWS: usize = 64;
/// A warm start solves one point in this many of each side.
const SUBSAMPLE_STRIDE: usize = 2;
/// Columns of smallest reduced cost per row in the graph of a warm start.
const WARM_COLS_PER_ROW: usize = 32;
/// Rows of smallest reduced cost per column in the graph of a warm start, so that every column
/// is reachable from rows that want it.
const WARM_ROWS_PER_COL: usize = 8;

/// A square problem (points in local order) solved from the duals of a subsample.
///
/// The nearest-neighbour graph fails where the optimal legs are long against the spacing of
/// the points: a fleet in a few clusters shares the same few nearest slots, so the graph has
/// no complete matching and grows towards the dense problem; on a line the optimal legs skip
/// dozens of neighbours, so the certificate fails round after round. What such an instance
/// needs is the shape of the optimal dual (the transport potential), and a subsample has
/// nearly the same: every `SUBSAMPLE_STRIDE`-th point of each side in Z-order is solved
/// (recursively), its duals are extended to every point (the c-transforms
/// `v_j = min_i d_ij − u_i` over the subsample's rows, then `u_i = min_j d_ij − v_j` over all
/// columns, which keeps every reduced cost non-negative), and each row is given the columns of
/// smallest reduced cost instead of the nearest ones. The solve and the certificate then proceed
/// as from a cold start, so the result is exact whatever the quality of the extension.
fn solve_warm(
    rows: &[Vec2],
    cols: &[Vec2],
    stats: &mut SolveStats,
) -> Result<SapState, AssignmentError> {
    let n = rows.len();
    debug_assert_eq!(n, cols.len());
    if n <= WARM_START_ABOVE_ROWS {
        return solve_cold(rows, cols, stats);
    }
    // Striding through the Z-order picks an even spread of each side at every scale, so the
    // subsample's distributions, and hence its duals, follow the full sets'. (An order by
    // coarse grid cells, with the input order inside a cell, does not: where a whole cluster
    // falls in one cell and the input interleaves groups periodically, the stride picks one
    // group only. Mixed scales lists a 10 m cluster and a 1 km square as every third and every
    // third-plus-one vehicle, so the subsample got the cluster alone, its duals were wrong at
    // the top level, and N = 4000 took 25–32 s instead of 1.0–1.1 s.)
    let sample_rows: Vec<Vec2> = rows.iter().step_by(SUBSAMPLE_STRIDE).copied().collect();
    let sample_cols: Vec<Vec2> = cols.iter().step_by(SUBSAMPLE_STRIDE).copied().collect();
    let coarse = solve_warm(&sample_rows, &sample_cols, stats)?;
    let sample_row_points = PointColumns::new(&sample_rows);
    let v: Vec<f64> = cols
        .iter()
        .map(|c| {
            sample_row_points
                .x
                .iter()
                .zip(&sample_row_points.y)
                .zip(&coarse.u)
                .fold(f64::INFINITY, |best, ((&x, &y), &u)| {
                    best.min(distance(*c, x, y) - u)
                })
        })
        .collect();

    let col_points = PointColumns::new(cols);
    let mut adjacency: Vec<Vec<u32>> = Vec::with_capacity(n);
    let mut row_dual = Vec::with_capacity(n);
    let mut reduced = vec![0.0; n];
    let mut smallest = SmallestSelector::default();
    for p in rows {
        for (h, ((&x, &y), &vc)) in reduced
            .iter_mut()
            .zip(col_points.x.iter().zip(&col_points.y).zip(&v))
        {
            *h = distance(*p, x, y) - vc;
        }
        let list = smallest.select(&reduced, WARM_COLS_PER_ROW);
        row_dual.push(
            list.iter()
                .fold(f64::INFINITY, |a, &c| a.min(reduced[c as usize])),
        );
        let mut list = list.to_vec();
        list.sort_unstable();
        adjacency.push(list);
    }
    let row_points = PointColumns::new(rows);

    for (c, q) in cols.iter().enumerate() {
        for (h, ((&x, &y), &u)) in reduced
            .iter_mut()
            .zip(row_points.x.iter().zip(&row_points.y).zip(&row_dual))
        {
            *h = distance(*q, x, y) - u;
        }
        for &r in smallest.select(&reduced, WARM_ROWS_PER_COL) {
            adjacency[r as usize].push(c as u32);
        }
    }
    for list in &mut adjacency {
        list.sort_unstable();
        list.dedup();
    }
    stats.warm_starts += 1;
    solve_from_graph(
        rows,
        cols,
        adjacency,
        Some(v),
        AugmentOrder::Spread,
        WorkBudget::UNLIMITED,
        stats,
    )?
    .ok_or_else(|| AssignmentError::SolverFailed("unlimited solve ran out of work".into()))
}

/// Finds the indices of the k smallest values of a slice, reusing its buffers between calls.
#[derive(Default)]
struct SmallestSelector {
    sample: Vec<f64>,
    below: Vec<(f64, u32)>,
    chosen: Vec<u32>,
}

impl SmallestSelector {
    /// The indices of the `k` smallest `values` (any of the tied ones at the boundary), in no
    /// particular order. A full selection over every value costs far more than computing the
    /// values, so a threshold is taken from a strided sample first (its k-th smallest is at
    /// least the k-th smallest of all, so at least k values pass) and only the values below it
    /// are selected among.
    fn select(&mut self, values: &[f64], k: usize) -> &[u32] {
        self.chosen.clear();
        let n = values.len();
        if k >= n {
            self.chosen.extend(0..n as u32);
            return &self.chosen;
        }
        if k == 0 {
            return &self.chosen;
        }
        let stride = (n / (4 * k)).max(1);
        self.sample.clear();
        self.sample.extend(values.iter().step_by(stride));
        let (_, &mut threshold, _) = self.sample.select_nth_unstable_by(k - 1, f64::total_cmp);
        self.below.clear();
        self.below.extend(
            values
                .iter()
                .enumerate()
                .filter(|&(_, &h)| h <= threshold)
                .map(|(j, &h)| (h, j as u32)),
        );
        if self.below.len() > k {
            self.below
                .select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
            self.below.truncate(k);
        }
        self.chosen.extend(self.below.iter().map(|&(_, j)| j));
        &self.chosen
    }
}

/// In which order the free rows are matched by augmenting paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AugmentOrder {
    /// Row by row along the local order. Right where the graph is nearly the answer (the cold
    /// attempt on grids: each search ends at a free column next door).
    Sequential,
    /// In bit-reversed index order, so that consecutive searches start far apart along the
    /// local order. From a subsample's duals a row's search otherwise runs into the region its
    /// predecessors have just filled: on a line (parallel lines, N = 4000, seed 0) each
    /// search of the top level reached 440 rows in sequence and 6.7 spread, and the solve
    /// examined 3.1 pairs per vehicle–slot pair instead of 1.4 (seed 1: 9.6 and 1.8).
    Spread,
}

impl AugmentOrder {
    fn rows(self, n: usize) -> Vec<usize> {
        let mut rows: Vec<usize> = (0..n).collect();
        if self == AugmentOrder::Spread {
            rows.sort_unstable_by_key(|&r| (r as u64).reverse_bits());
        }
        rows
    }
}

/// Solves on `adjacency` (sorted column lists per row) and grows it until the duals certify
/// the matching against every pair. `initial_col_dual`, for square problems only, starts the
/// column duals somewhere other than zero. Gives up with `None` once more than `work_budget`
/// pairs were examined (see `SolveStats::pairs_examined`).
fn solve_from_graph(
    rows: &[Vec2],
    cols: &[Vec2],
    mut adjacency: Vec<Vec<u32>>,
    mut initial_col_dual: Option<Vec<f64>>,
    order: AugmentOrder,
    work_budget: WorkBudget,
    stats: &mut SolveStats,
) -> Result<Option<SapState>, AssignmentError> {
    let start_work = stats.pairs_examined;
    // Edges scanned by states dropped on a restart.
    let mut earlier_edges = 0;
    let (n, m) = (rows.len(), cols.len());
    // With rows < cols an unmatched column must keep a zero dual, which releasing a matched row
    // would break: such problems restart from scratch when the graph grows.
    let square = n == m;
    debug_assert!(square || initial_col_dual.is_none());
    let col_points = PointColumns::new(cols);
    let mut state = SapState::new(n, m);
    let mut fresh = true;
    let mut check_all = true;
    let mut in_row = vec![usize::MAX; m];
    let mut in_tree = vec![false; m];
    let augment_order = order.rows(n);
    loop {
        let graph = build_graph(rows, &col_points, &adjacency);
        if fresh {
            earlier_edges += state.edges_scanned;
            state = SapState::new(n, m);
            if let Some(v) = initial_col_dual.take() {
                state.v = v;
            }
            state.reduce_rows(&graph);
            fresh = false;
            check_all = true;
        }
        let mut stuck = None;
        let budget_left = |state: &SapState, stats: &SolveStats| {
            let search_edges = earlier_edges + state.edges_scanned;
            search_edges <= work_budget.search_edges
                && stats.pairs_examined - start_work + search_edges <= work_budget.pairs
        };
        for &r in &augment_order {
            if state.col_for_row[r] == NONE && !state.augment(&graph, r) {
                stuck = Some(r);
                break;
            }
            if !budget_left(&state, stats) {
                return Ok(None);
            }
        }
        if let Some(stuck_row) = stuck {
            // The graph has no augmenting path from this row: the rows the search reached (R)
            // have too few columns between them. Give each row of R the pairs leaving R's
            // columns with the smallest reduced cost, the ones the dense method would follow.
            stats.widenings += 1;
            let reached: Vec<usize> = state.last_search_rows().to_vec();
            stats.pairs_examined += reached.len() * m;
            if !budget_left(&state, stats) {
                return Ok(None);
            }
            for &c in state.last_search_cols() {
                in_tree[c] = true;
            }
            let (mut added_any, mut any_negative) = (false, false);
            for &r in &reached {
                for &c in &adjacency[r] {
                    in_row[c as usize] = r;
                }
                let p = rows[r];
                let mut found: Vec<(f64, usize)> = (0..m)
                    .filter(|&c| !in_tree[c] && in_row[c] != r)
                    .map(|c| {
                        let reduced =
                            distance(p, col_points.x[c], col_points.y[c]) - state.u[r] - state.v[c];
                        (reduced, c)
                    })
                    .collect();
                if found.len() > WIDEN_PER_ROW {
                    found.select_nth_unstable_by(WIDEN_PER_ROW - 1, |a, b| a.0.total_cmp(&b.0));
                    found.truncate(WIDEN_PER_ROW);
                }
                if found.is_empty() {
                    continue;
                }
                added_any = true;
                let negative = found.iter().any(|&(reduced, _)| reduced < 0.0);
                any_negative |= negative;
                let mut new_cols: Vec<usize> = found.into_iter().map(|(_, c)| c).collect();
                new_cols.sort_unstable();
                merge_sorted(&mut adjacency[r], &new_cols);
                if square && negative {
                    state.release_row(r);
                }
            }
            for &c in state.last_search_cols() {
                in_tree[c] = false;
            }
            if !added_any {
                return Err(AssignmentError::SolverFailed(format!(
                    "row {stuck_row} has no augmenting path in the complete graph"
                )));
            }
            // New pairs that keep every reduced cost non-negative leave the state valid as it
            // is; otherwise a rectangular problem starts again (see `square`).
            fresh |= !square && any_negative;
            continue;
        }

        let violations = dual_violations(
            rows,
            &col_points,
            &adjacency,
            &mut state,
            &mut in_row,
            check_all,
        );
        check_all = false;
        stats.certificate_checks += 1;
        stats.pairs_examined += violations.pairs_examined;
        let violations = violations.by_row;
        stats.violated_pairs_added += violations.iter().map(|(_, c)| c.len()).sum::<usize>();
        if violations.is_empty() {
            stats.pairs_examined += state.edges_scanned + earlier_edges;
            return Ok(Some(state));
        }
        if !budget_left(&state, stats) {
            return Ok(None);
        }
        for (r, new_cols) in violations {
            merge_sorted(&mut adjacency[r], &new_cols);
            if square {
                state.release_row(r);
            }
        }
        fresh |= !square;
    }
}

/// Merges the sorted, deduplicated `extra` column indices into the sorted `list`.
fn merge_sorted(list: &mut Vec<u32>, extra: &[usize]) {
    list.extend(extra.iter().map(|&c| c as u32));
    list.sort_unstable();
    list.dedup();
}

fn build_graph(rows: &[Vec2], cols: &PointColumns, adjacency: &[Vec<u32>]) -> SparseGraph {
    let mut graph = SparseGraph::new(cols.x.len());
    for (p, list) in rows.iter().zip(adjacency) {
        graph.push_row(list.iter().map(|&c| {
            let c = c as usize;
            (c, distance(*p, cols.x[c], cols.y[c]))
        }));
    }
    graph
}

/// What a certificate check found.
struct Violations {
    /// Pairs outside the graph with a negative reduced cost, the most negative few per row.
    by_row: Vec<(usize, Vec<usize>)>,
    /// Pairs whose reduced cost was tested.
    pairs_examined: usize,
}

/// Pairs outside the graph whose reduced cost `d_ij − u_i − v_j` is negative, grouped by row.
/// Empty means the sparse solution is optimal for the complete problem. Unless `check_all`, only
/// pairs whose row or column dual changed since the last call are examined (the others were
/// certified then); the change flags are cleared.
fn dual_violations(
    rows: &[Vec2],
    cols: &PointColumns,
    adjacency: &[Vec<u32>],
    state: &mut SapState,
    in_row: &mut [usize],
    check_all: bool,
) -> Violations {
    let m = cols.x.len();
    let max_abs = |values: &[f64]| values.iter().fold(0.0_f64, |a, &b| a.max(b.abs()));
    // Rounding in the accumulated duals is a few ulps of their magnitude; anything within this
    // tolerance cannot improve the objective by more than n·tolerance.
    let tolerance = 1e-11 * (max_abs(&state.u) + max_abs(&state.v)).max(1e-300);
    let changed_cols: Vec<usize> = (0..m).filter(|&c| state.dual_changed_cols[c]).collect();
    // Past a quarter of the columns the branch-free full scan is cheaper than the gather.
    let check_all = check_all || changed_cols.len() * 4 > m;
    let mut violations = Vec::new();
    let mut pairs_examined = 0;
    for (r, p) in rows.iter().enumerate() {
        let threshold = state.u[r] - tolerance;
        let full_row = check_all || state.dual_changed_rows[r];
        pairs_examined += if full_row { m } else { changed_cols.len() };
        // Quick pass first: graph edges already satisfy the condition, so a row is certified
        // when no pair at all goes below the threshold. d − v < u − tol ⇔ d < t with
        // t = u + v − tol, tested as t > 0 ∧ d² < t²: no square root, and the OR reduction
        // vectorises.
        let below = |x: f64, y: f64, v: f64| {
            let t = threshold + v;
            let (dx, dy) = (p.x - x, p.y - y);
            (t > 0.0) & (dx * dx + dy * dy < t * t)
        };
        let any_below = if full_row {
            cols.x
                .iter()
                .zip(&cols.y)
                .zip(&state.v)
                .fold(false, |any, ((&x, &y), &v)| any | below(x, y, v))
        } else {
            changed_cols.iter().fold(false, |any, &c| {
                any | below(cols.x[c], cols.y[c], state.v[c])
            })
        };
        if !any_below {
            continue;
        }
        for &c in &adjacency[r] {
            in_row[c as usize] = r;
        }
        let violation = |c: usize| {
            // The square-root-free test screens; the exact reduced cost ranks the survivors.
            if !below(cols.x[c], cols.y[c], state.v[c]) || in_row[c] == r {
                return None;
            }
            let reduced = distance(*p, cols.x[c], cols.y[c]) - state.v[c] - state.u[r];
            (reduced < -tolerance).then_some((reduced, c))
        };
        let mut found: Vec<(f64, usize)> = if full_row {
            (0..m).filter_map(violation).collect()
        } else {
            changed_cols.iter().filter_map(|&c| violation(c)).collect()
        };
        // Only the most negative few: once they are in, the duals move and most of the rest
        // stop being violated, so adding everything would bloat the graph for nothing.
        if found.len() > MAX_ADDED_PER_ROW {
            found.select_nth_unstable_by(MAX_ADDED_PER_ROW - 1, |a, b| a.0.total_cmp(&b.0));
            found.truncate(MAX_ADDED_PER_ROW);
        }
        if !found.is_empty() {
            let mut new_cols: Vec<usize> = found.into_iter().map(|(_, c)| c).collect();
            new_cols.sort_unstable();
            violations.push((r, new_cols));
        }
    }
    state.dual_changed_rows.iter_mut().for_each(|f| *f = false);
    state.dual_changed_cols.iter_mut().for_each(|f| *f = false);
    Violations {
        by_row: violations,
        pairs_examined,
    }
}

/// Uniform grid over a point set for k-nearest-neighbour queries.
struct PointGrid {
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// Points of cell k are `order[cell_start[k]..cell_start[k + 1]]`.
    cell_start: Vec<usize>,
    order: Vec<usize>,
    sorted_points: Vec<Vec2>,
}

impl PointGrid {
    fn new(points: &[Vec2]) -> Self {
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let extent = hi - lo;
        // About two points per cell; a degenerate (collinear or single) set still gets a
        // positive cell size.
        let area = (extent.x * extent.y).max(extent.x.max(extent.y).powi(2) / points.len() as f64);
        let mut cell = (2.0 * area / points.len() as f64).sqrt();
        if !(cell.is_finite() && cell > 0.0) {
            cell = 1.0;
        }
        let nx = ((extent.x / cell) as usize + 1).min(points.len() + 1);
        let ny = ((extent.y / cell) as usize + 1).min(points.len() + 1);
        let cell = cell.max(extent.x / nx as f64).max(extent.y / ny as f64);
        let mut grid = PointGrid {
            origin: lo,
            cell,
            nx,
            ny,
            cell_start: vec![0; nx * ny + 1],
            order: vec![0; points.len()],
            sorted_points: vec![Vec2::zeros(); points.len()],
        };
        let cells: Vec<usize> = points.iter().map(|p| grid.cell_of(*p)).collect();
        for &k in &cells {
            grid.cell_start[k + 1] += 1;
        }
        for k in 0..nx * ny {
            grid.cell_start[k + 1] += grid.cell_start[k];
        }
        let mut fill = grid.cell_start.clone();
        for (i, &k) in cells.iter().enumerate() {
            grid.order[fill[k]] = i;
            grid.sorted_points[fill[k]] = points[i];
            fill[k] += 1;
        }
        grid
    }

    fn cell_coords(&self, p: Vec2) -> (usize, usize) {
        let fx = ((p.x - self.origin.x) / self.cell).floor();
        let fy = ((p.y - self.origin.y) / self.cell).floor();
        let ix = fx.clamp(0.0, (self.nx - 1) as f64) as usize;
        let iy = fy.clamp(0.0, (self.ny - 1) as f64) as usize;
        (ix, iy)
    }

    fn cell_of(&self, p: Vec2) -> usize {
        let (ix, iy) = self.cell_coords(p);
        iy * self.nx + ix
    }

    /// The indices of the `k` points nearest to `q` (ties in any order), nearest first.
    fn nearest(&self, q: Vec2, k: usize, out: &mut Vec<usize>) {
        out.clear();
        let k = k.min(self.order.len());
        if k == 0 {
            return;
        }
        let (cx, cy) = self.cell_coords(q);
        let mut found: Vec<(f64, usize)> = Vec::new();
        let max_ring = self.nx.max(self.ny);
        for ring in 0..=max_ring {
            let (x0, x1) = (cx as isize - ring as isize, cx as isize + ring as isize);
            let (y0, y1) = (cy as isize - ring as isize, cy as isize + ring as isize);
            let mut visit = |ix: isize, iy: isize| {
                if ix < 0 || iy < 0 || ix >= self.nx as isize || iy >= self.ny as isize {
                    return;
                }
                let cell = iy as usize * self.nx + ix as usize;
                for s in self.cell_start[cell]..self.cell_start[cell + 1] {
                    found.push(((self.sorted_points[s] - q).norm_squared(), self.order[s]));
                }
            };
            for iy in y0.max(0)..=y1.min(self.ny as isize - 1) {
                if iy == y0 || iy == y1 {
                    for ix in x0.max(0)..=x1.min(self.nx as isize - 1) {
                        visit(ix, iy);
                    }
                } else {
                    // Between the top and bottom edges only the two side columns are in the ring.
                    visit(x0, iy);
                    if x1 != x0 {
                        visit(x1, iy);
                    }
                }
            }
            if found.len() >= k {
                if found.len() > k {
                    found.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
                    // Only the k nearest so far can be among the k nearest of all: dropping
                    // the rest keeps each later selection to k plus one ring's new points
                    // (a query far from every point, such as the centre of a ring of slots,
                    // crosses many rings before it stops).
                    found.truncate(k);
                }
                let kth = found.iter().fold(0.0_f64, |a, p| a.max(p.0));
                // Every point of ring `ring + 1` or beyond is at least `ring · cell` away.
                let bound = ring as f64 * self.cell;
                if kth <= bound * bound {
                    break;
                }
            }
        }
        found.truncate(k);
        found.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        out.extend(found.iter().map(|&(_, i)| i));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::vec2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn grid_nearest_matches_sorting_all_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..200 {
            let n = rng.gen_range(1..60);
            let points: Vec<Vec2> = (0..n)
                .map(|_| vec2(rng.gen_range(0.0..100.0), rng.gen_range(0.0..30.0)))
                .collect();
            let grid = PointGrid::new(&points);
            let q = vec2(rng.gen_range(-50.0..150.0), rng.gen_range(-50.0..80.0));
            let k = rng.gen_range(1..=n);
            let mut got = Vec::new();
            grid.nearest(q, k, &mut got);
            let mut all: Vec<f64> = points.iter().map(|p| (p - q).norm()).collect();
            all.sort_unstable_by(f64::total_cmp);
            let got_d: Vec<f64> = got.iter().map(|&i| (points[i] - q).norm()).collect();
            assert_eq!(got_d, all[..k].to_vec(), "trial {trial}");
        }
    }

    fn uniform(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec2> {
        (0..n)
            .map(|_| vec2(rng.gen_range(0.0..10_000.0), rng.gen_range(0.0..10_000.0)))
            .collect()
    }

    #[test]
    fn certificate_catches_suboptimal_sparse_solutions() {
        // On uniform points the first sparse optimum is usually not the true one: the check
        // must find violated pairs and the final answer must equal the dense optimum.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut extra_rounds = 0;
        for _ in 0..5 {
            let rows = uniform(&mut rng, 600);
            let cols = uniform(&mut rng, 600);
            let mut stats = SolveStats::default();
            let col_for_row = solve_local(&rows, &cols, &mut stats).unwrap();
            let total: f64 = col_for_row
                .iter()
                .enumerate()
                .map(|(r, &c)| (rows[r] - cols[c]).norm())
                .sum();
            let matrix = crate::core::assignment::distance_matrix(&rows, &cols);
            let dense = crate::core::assignment::solve_min_cost(600, 600, &matrix).unwrap();
            let optimum = crate::core::assignment::pairs_cost(600, &matrix, &dense);
            assert!(
                (total - optimum).abs() <= 1e-9 * optimum,
                "{total} vs {optimum}"
            );
            if stats.violated_pairs_added > 0 {
                assert!(stats.certificate_checks >= 2, "{stats:?}");
                extra_rounds += 1;
            }
        }
        assert!(
            extra_rounds >= 3,
            "the certificate found violations in only {extra_rounds} of 5"
        );
    }

    #[test]
    fn bunched_rows_widen_the_graph() {
        // 300 rows in a 50 m box against columns over 10 km: the rows' neighbour lists share a
        // few dozen columns, so the searches get stuck and the graph must grow.
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let rows: Vec<Vec2> = uniform(&mut rng, 300).iter().map(|p| p * 0.005).collect();
        let cols = uniform(&mut rng, 300);
        let mut stats = SolveStats::default();
        let col_for_row = solve_local(&rows, &cols, &mut stats).unwrap();
        assert!(stats.widenings > 0, "{stats:?}");
        let total: f64 = col_for_row
            .iter()
            .enumerate()
            .map(|(r, &c)| (rows[r] - cols[c]).norm())
            .sum();
        let matrix = crate::core::assignment::distance_matrix(&rows, &cols);
        let dense = crate::core::assignment::solve_min_cost(300, 300, &matrix).unwrap();
        let optimum = crate::core::assignment::pairs_cost(300, &matrix, &dense);
        assert!(
            (total - optimum).abs() <= 1e-9 * optimum,
            "{total} vs {optimum}"
        );
    }

    /// Asserts that `col_for_row` has the total distance of lsap's optimum, to 1e-9 relative.
    fn assert_optimal(rows: &[Vec2], cols: &[Vec2], col_for_row: &[usize], label: &str) {
        let total: f64 = col_for_row
            .iter()
            .enumerate()
            .map(|(r, &c)| (rows[r] - cols[c]).norm())
            .sum();
        let matrix = crate::core::assignment::distance_matrix(rows, cols);
        let (n, m) = (rows.len(), cols.len());
        let dense = crate::core::assignment::solve_min_cost(n, m, &matrix).unwrap();
        let optimum = crate::core::assignment::pairs_cost(m, &matrix, &dense);
        assert!(
            (total - optimum).abs() <= 1e-9 * optimum,
            "{label}: {total} vs {optimum}"
        );
    }

    #[test]
    fn warm_start_recurses_and_stays_exact_on_clustered_fleets() {
        use crate::core::assignment::families::InstanceFamily;
        for family in [
            InstanceFamily::FiveClustersToRing,
            InstanceFamily::ParallelLines,
        ] {
            let instance = family.instance(600, 1);
            let (rows, cols) = (&instance.positions, &instance.slots);
            let mut stats = SolveStats::default();
            let state = solve_warm(rows, cols, &mut stats).unwrap();
            // 600 → 300 → 150 → 75 start warm; 38 points are solved cold.
            assert_eq!(stats.warm_starts, 4, "{stats:?}");
            assert_optimal(rows, cols, &state.col_for_row, family.name());
        }
    }

    #[test]
    fn cold_attempt_solves_grids_and_gives_way_on_clusters() {
        use crate::core::assignment::families::InstanceFamily;
        // (family, whether the nearest-neighbour start is expected to finish within budget)
        for (family, cold_suffices) in [
            (InstanceFamily::GridHalfShift, true),
            (InstanceFamily::FiveClustersToRing, false),
        ] {
            let instance = family.instance(400, 3);
            let (rows, cols) = (&instance.positions, &instance.slots);
            let mut stats = SolveStats::default();
            let col_for_row = solve_square(rows, cols, &mut stats).unwrap();
            assert_eq!(
                stats.warm_starts == 0,
                cold_suffices,
                "{}: {stats:?}",
                family.name()
            );
            assert_optimal(rows, cols, &col_for_row, family.name());
        }
    }

    #[test]
    fn cold_start_is_tried_only_where_slots_are_near_the_vehicles() {
        use crate::core::assignment::families::InstanceFamily;
        for (family, promising) in [
            (InstanceFamily::GridHalfShift, true),
            (InstanceFamily::OneBaseToRing, false),
            (InstanceFamily::FiveClustersToRing, false),
            (InstanceFamily::ThreeClustersToHexagon, false),
        ] {
            let instance = family.instance(500, 2);
            assert_eq!(
                cold_start_promising(&instance.positions, &instance.slots),
                promising,
                "{}",
                family.name()
            );
        }
        // Vehicles on the slots themselves: the nearest slot is at distance 0.
        let points: Vec<Vec2> = (0..40).map(|i| vec2(i as f64 * 3.0, 0.0)).collect();
        assert!(cold_start_promising(&points, &points));
        assert!(cold_start_promising(&points[..1], &points[..1]));
    }

    #[test]
    fn z_order_strides_evenly_through_periodically_interleaved_groups() {
        // Every third vehicle from each of three groups, as mixed scales lists them: a 10 m
        // cluster, a 1 km square and a 100 km square. Every second point of the Z-order must
        // draw about a third from each group, or the subsample's duals misprice the groups.
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let n = 3000;
        let points: Vec<Vec2> = (0..n)
            .map(|k| {
                let side = [10.0, 1000.0, 100_000.0][k % 3];
                vec2(
                    rng.gen_range(-0.5..0.5) * side,
                    rng.gen_range(-0.5..0.5) * side,
                )
            })
            .collect();
        let order = z_order(&points);
        let mut seen = vec![false; n];
        for &i in &order {
            assert!(!std::mem::replace(&mut seen[i], true), "{i} twice");
        }
        assert!(seen.iter().all(|&s| s));
        let mut per_group = [0usize; 3];
        for &i in order.iter().step_by(SUBSAMPLE_STRIDE) {
            per_group[i % 3] += 1;
        }
        for count in per_group {
            assert!((450..=550).contains(&count), "{per_group:?} of 1500");
        }
        // Along one coordinate the Z-order is the sorted order.
        let line: Vec<Vec2> = (0..50).map(|i| vec2(((i * 17) % 50) as f64, 2.0)).collect();
        let along: Vec<f64> = z_order(&line).iter().map(|&i| line[i].x).collect();
        assert_eq!(along, (0..50).map(f64::from).collect::<Vec<_>>());
    }

    /// Solves `family`'s instance of `n` points warm in Z-order, checks that it is optimal,
    /// and returns the pairs examined per vehicle–slot pair with the solve's figures.
    fn warm_work_per_pair(
        family: crate::core::assignment::families::InstanceFamily,
        n: usize,
        seed: u64,
    ) -> (f64, SolveStats) {
        let instance = family.instance(n, seed);
        let (rows, cols) = (&instance.positions, &instance.slots);
        let local_rows: Vec<Vec2> = z_order(rows).iter().map(|&i| rows[i]).collect();
        let local_cols: Vec<Vec2> = z_order(cols).iter().map(|&i| cols[i]).collect();
        let mut stats = SolveStats::default();
        let state = solve_warm(&local_rows, &local_cols, &mut stats).unwrap();
        let label = format!("{family:?}, seed {seed}");
        assert_optimal(&local_rows, &local_cols, &state.col_for_row, &label);
        (stats.pairs_examined as f64 / (n * n) as f64, stats)
    }

    #[test]
    fn mixed_scales_warm_start_stays_cheap_and_exact() {
        // With the subsample drawn evenly from every group the solve costs a few pairs examined
        // per vehicle–slot pair (4.1 measured, all levels); from the grid-cell order the top
        // level alone cost 115.
        use crate::core::assignment::families::InstanceFamily;
        let (per_pair, stats) = warm_work_per_pair(InstanceFamily::MixedScales, 2000, 0);
        assert!(
            per_pair < 10.0,
            "{per_pair} pairs examined per pair: {stats:?}"
        );
    }

    #[test]
    fn spread_order_is_a_permutation_that_starts_far_apart() {
        for n in [1, 2, 7, 64, 1000] {
            for order in [AugmentOrder::Sequential, AugmentOrder::Spread] {
                let mut rows = order.rows(n);
                if order == AugmentOrder::Sequential {
                    assert_eq!(rows, (0..n).collect::<Vec<_>>());
                }
                rows.sort_unstable();
                assert_eq!(rows, (0..n).collect::<Vec<_>>(), "{order:?} n {n}");
            }
        }
        assert_eq!(AugmentOrder::Spread.rows(8), vec![0, 4, 2, 6, 1, 5, 3, 7]);
        // The first rows of 1000 spread over the whole range: each eighth gets one of eight.
        let first: Vec<usize> = AugmentOrder::Spread.rows(1000)[..8].to_vec();
        let mut eighths: Vec<usize> = first.iter().map(|&r| r * 8 / 1000).collect();
        eighths.sort_unstable();
        assert_eq!(eighths, (0..8).collect::<Vec<_>>(), "{first:?}");
    }

    #[test]
    fn parallel_lines_warm_start_is_cheap_with_spread_searches() {
        // Matching the free rows in sequence along the line cost 10.8 and 9.0 pairs examined
        // per vehicle–slot pair on these seeds; spread, 2.2 and 1.4 (measured).
        use crate::core::assignment::families::InstanceFamily;
        for seed in [0, 2] {
            let (per_pair, stats) = warm_work_per_pair(InstanceFamily::ParallelLines, 2000, seed);
            assert!(
                per_pair < 4.0,
                "seed {seed}: {per_pair} per pair, {stats:?}"
            );
        }
    }

    #[test]
    fn coincident_pairs_pair_each_place_up_to_its_smaller_count() {
        let (a, b, c) = (vec2(0.0, 0.0), vec2(-0.0, 1.0), vec2(3.0, 1.0));
        // Three vehicles at a, one at b (written with 0.0); two slots at a, two at b (−0.0),
        // one at c.
        let positions = vec![a, a, vec2(0.0, 1.0), a];
        let slots = vec![c, b, a, b, a];
        let split = coincident_pairs(&positions, &slots);
        let mut pairs = split.pairs.clone();
        pairs.sort_unstable();
        assert_eq!(pairs, vec![(0, 2), (1, 4), (2, 1)]);
        assert_eq!(split.unpaired_positions, vec![3]);
        assert_eq!(split.unpaired_slots, vec![0, 3]);
        for (&(v, s), label) in split.pairs.iter().zip(["a", "a", "b"]) {
            assert_eq!((positions[v] - slots[s]).norm(), 0.0, "{label}");
        }
    }

    #[test]
    fn coincident_grid_leaves_little_to_solve_and_stays_exact() {
        use crate::core::assignment::families::InstanceFamily;
        for (n, seed) in [(1000, 0), (2000, 1)] {
            let instance = InstanceFamily::CoincidentGrid.instance(n, seed);
            let (rows, cols) = (&instance.positions, &instance.slots);
            let split = coincident_pairs(rows, cols);
            // n/400 vehicles and slots per cell on average, so most meet a slot on the spot
            // (355 of 1000 and 501 of 2000 left, measured).
            assert!(
                split.unpaired_positions.len() * 2 < n,
                "n {n}: {} left",
                split.unpaired_positions.len()
            );
            assert_eq!(split.unpaired_positions.len(), split.unpaired_slots.len());
            let pairs = min_total_distance(rows, cols).unwrap();
            assert!(crate::core::assignment::is_valid_assignment(n, n, &pairs));
            let mut col_for_row = vec![0; n];
            for (v, s) in pairs {
                col_for_row[v] = s;
            }
            assert_optimal(rows, cols, &col_for_row, &format!("coincident grid n {n}"));
        }
    }

    #[test]
    fn selector_returns_the_k_smallest() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut selector = SmallestSelector::default();
        for trial in 0..300 {
            let n = rng.gen_range(1..400);
            // Few distinct values in half the trials: ties at the boundary.
            let distinct = if trial % 2 == 0 { 5 } else { 1_000_000 };
            let values: Vec<f64> = (0..n).map(|_| rng.gen_range(0..distinct) as f64).collect();
            let k = rng.gen_range(0..=n + 2);
            let mut got: Vec<f64> = selector
                .select(&values, k)
                .iter()
                .map(|&j| values[j as usize])
                .collect();
            got.sort_unstable_by(f64::total_cmp);
            let mut all = values.clone();
            all.sort_unstable_by(f64::total_cmp);
            assert_eq!(got, all[..k.min(n)].to_vec(), "trial {trial}");
        }
    }

    #[test]
    fn grid_handles_coincident_and_collinear_points() {
        let points = vec![vec2(5.0, 5.0); 7];
        let grid = PointGrid::new(&points);
        let mut got = Vec::new();
        grid.nearest(vec2(0.0, 0.0), 3, &mut got);
        assert_eq!(got.len(), 3);
        let line: Vec<Vec2> = (0..50).map(|i| vec2(i as f64, 0.0)).collect();
        let grid = PointGrid::new(&line);
        grid.nearest(vec2(10.2, 3.0), 3, &mut got);
        let mut sorted = got.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, vec![9, 10, 11]);
    }
}
