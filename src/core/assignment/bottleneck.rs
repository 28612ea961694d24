//! Bottleneck assignment: minimise the longest leg, then the total among the assignments that
//! achieve it.
//!
//! The optimal longest leg is one of the matrix entries, so it is found by binary search over
//! the sorted distinct entries, each probe asking whether the pairs no longer than the threshold
//! admit a matching of every row (Hopcroft–Karp). The total is then minimised over those pairs
//! only.
use super::sparse::{solve_sparse, SparseGraph, NONE};
use super::{check_matrix, solve_min_cost, solve_min_cost_jv, AssignmentError, AssignmentSolver};
use std::collections::VecDeque;

/// Bottleneck assignment on a dense row-major matrix; `min(rows, cols)` pairs sorted by row.
pub(crate) fn solve_bottleneck(
    rows: usize,
    cols: usize,
    cost: &[f64],
    solver: AssignmentSolver,
) -> Result<Vec<(usize, usize)>, AssignmentError> {
    check_matrix(rows, cols, cost)?;
    if rows == 0 || cols == 0 {
        return Ok(Vec::new());
    }
    if rows > cols {
        // Match the smaller side completely: solve the transpose and flip the pairs back.
        let mut transposed = vec![0.0; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                transposed[c * rows + r] = cost[r * cols + c];
            }
        }
        let mut pairs: Vec<(usize, usize)> = solve_bottleneck(cols, rows, &transposed, solver)?
            .into_iter()
            .map(|(c, r)| (r, c))
            .collect();
        pairs.sort_unstable();
        return Ok(pairs);
    }

    let threshold = bottleneck_threshold(rows, cols, cost);
    match solver {
        AssignmentSolver::Lsap | AssignmentSolver::Dense => {
            // Any pair above the threshold costs more than every allowed assignment together,
            // so the optimum avoids them; lsap rejects infinite entries, hence a finite penalty.
            let penalty = (rows as f64 + 1.0) * threshold + 1.0;
            let capped: Vec<f64> = cost
                .iter()
                .map(|&c| if c <= threshold { c } else { penalty })
                .collect();
            if solver == AssignmentSolver::Dense {
                solve_min_cost_jv(rows, cols, &capped)
            } else {
                solve_min_cost(rows, cols, &capped)
            }
        }
        AssignmentSolver::Sparse | AssignmentSolver::Fast => {
            let mut graph = SparseGraph::new(cols);
            for r in 0..rows {
                let row = &cost[r * cols..(r + 1) * cols];
                graph.push_row(
                    row.iter()
                        .copied()
                        .enumerate()
                        .filter(|&(_, c)| c <= threshold),
                );
            }
            Ok(solve_sparse(&graph)?.pairs())
        }
    }
}

/// The smallest threshold t such that the pairs with cost ≤ t match every row (rows ≤ cols).
fn bottleneck_threshold(rows: usize, cols: usize, cost: &[f64]) -> f64 {
    // Every row needs some pair, so the answer is at least the largest row minimum (and, for a
    // square matrix, the largest column minimum): a cheap bound that cuts the search.
    let mut lower = cost
        .chunks_exact(cols)
        .map(|row| row.iter().copied().fold(f64::INFINITY, f64::min))
        .fold(f64::NEG_INFINITY, f64::max);
    if rows == cols {
        for c in 0..cols {
            let column_min = (0..rows)
                .map(|r| cost[r * cols + c])
                .fold(f64::INFINITY, f64::min);
            lower = lower.max(column_min);
        }
    }
    let mut candidates: Vec<f64> = cost.iter().copied().filter(|&c| c >= lower).collect();
    candidates.sort_unstable_by(f64::total_cmp);
    candidates.dedup();
    // The largest entry allows every pair, so it is always feasible: search below it.
    let (mut lo, mut hi) = (0, candidates.len() - 1);
    while lo < hi {
        let mid = (lo + hi) / 2;
        if has_complete_matching(rows, cols, cost, candidates[mid]) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    candidates[lo]
}

/// Hopcroft–Karp: does the graph of pairs with cost ≤ `threshold` match every row?
fn has_complete_matching(rows: usize, cols: usize, cost: &[f64], threshold: f64) -> bool {
    let mut graph = SparseGraph::new(cols);
    for r in 0..rows {
        let row = &cost[r * cols..(r + 1) * cols];
        let edges = row.iter().enumerate().filter(|(_, &c)| c <= threshold);
        graph.push_row(edges.map(|(c, &w)| (c, w)));
    }
    maximum_matching_size(&graph) == rows
}

/// Size of a maximum matching of `graph` (Hopcroft–Karp, O(E·√V)).
pub(crate) fn maximum_matching_size(graph: &SparseGraph) -> usize {
    let rows = graph.rows();
    let mut col_for_row = vec![NONE; rows];
    let mut row_for_col = vec![NONE; graph.cols()];
    let mut layer = vec![usize::MAX; rows];
    let mut queue = VecDeque::new();
    let mut size = 0;
    // Greedy start: most rows find a free column at once.
    for (r, slot) in col_for_row.iter_mut().enumerate() {
        if let Some((c, _)) = graph.edges(r).find(|&(c, _)| row_for_col[c] == NONE) {
            *slot = c;
            row_for_col[c] = r;
            size += 1;
        }
    }
    loop {
        // BFS layers from the free rows along alternating paths.
        queue.clear();
        for r in 0..rows {
            layer[r] = if col_for_row[r] == NONE {
                queue.push_back(r);
                0
            } else {
                usize::MAX
            };
        }
        let mut reaches_free_col = false;
        while let Some(r) = queue.pop_front() {
            for (c, _) in graph.edges(r) {
                match row_for_col[c] {
                    NONE => reaches_free_col = true,
                    next if layer[next] == usize::MAX => {
                        layer[next] = layer[r] + 1;
                        queue.push_back(next);
                    }
                    _ => {}
                }
            }
        }
        if !reaches_free_col {
            return size;
        }
        let mut next_edge: Vec<usize> = (0..rows).map(|r| graph.row_start_of(r)).collect();
        for r in 0..rows {
            if col_for_row[r] == NONE
                && augment_layered(
                    graph,
                    r,
                    &mut layer,
                    &mut next_edge,
                    &mut col_for_row,
                    &mut row_for_col,
                )
            {
                size += 1;
            }
        }
    }
}

/// Depth-first search for an augmenting path along the BFS layers, iterative so that long paths
/// cannot overflow the stack.
fn augment_layered(
    graph: &SparseGraph,
    start: usize,
    layer: &mut [usize],
    next_edge: &mut [usize],
    col_for_row: &mut [usize],
    row_for_col: &mut [usize],
) -> bool {
    let mut stack = vec![start];
    while let Some(&r) = stack.last() {
        let end = graph.row_start_of(r + 1);
        let mut advanced = false;
        while next_edge[r] < end {
            let c = graph.col_at(next_edge[r]);
            let partner = row_for_col[c];
            if partner == NONE {
                // Flip the path: every row on the stack takes the column it was exploring.
                for &row in stack.iter().rev() {
                    let col = graph.col_at(next_edge[row]);
                    col_for_row[row] = col;
                    row_for_col[col] = row;
                }
                for &row in &stack {
                    layer[row] = usize::MAX;
                }
                return true;
            }
            if layer[partner] != usize::MAX && layer[partner] == layer[r] + 1 {
                stack.push(partner);
                advanced = true;
                break;
            }
            next_edge[r] += 1;
        }
        if !advanced {
            // Dead end: no augmenting path through r in this phase.
            layer[r] = usize::MAX;
            stack.pop();
            if let Some(&parent) = stack.last() {
                next_edge[parent] += 1;
            }
        }
    }
    false
}
