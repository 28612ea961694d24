//! Shortest augmenting path assignment on a sparse bipartite graph (Crouse's variant of
//! Jonker–Volgenant, as in scipy, with a binary heap instead of a dense scan).
//!
//! The state (matching and dual variables) is kept between augmentations so that callers can add
//! edges and resume: every step keeps the reduced cost `c − u_i − v_j` non-negative on every
//! edge and zero on matched edges, column duals `v` never increase and unmatched columns keep
//! `v = 0` (as long as the state is only ever grown from [`SapState::new`]), which together
//! certify optimality for the rectangular problem too. A square problem needs only the first
//! two, so it may start from any column duals (a warm start).
use super::AssignmentError;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Marks "no partner" in the matching arrays.
pub(crate) const NONE: usize = usize::MAX;

/// A bipartite graph in compressed sparse row form: the edges of row `i` are
/// `col_index[row_start[i]..row_start[i + 1]]` with the same range of `cost`.
#[derive(Debug, Clone, Default)]
pub struct SparseGraph {
    cols: usize,
    row_start: Vec<usize>,
    col_index: Vec<u32>,
    cost: Vec<f64>,
}

impl SparseGraph {
    /// An empty graph with `cols` columns and no rows yet.
    pub fn new(cols: usize) -> Self {
        SparseGraph {
            cols,
            row_start: vec![0],
            col_index: Vec::new(),
            cost: Vec::new(),
        }
    }

    /// Appends the next row with its `(column, cost)` edges. Columns must be `< cols`, costs
    /// finite, and a column should appear once per row.
    pub fn push_row(&mut self, edges: impl IntoIterator<Item = (usize, f64)>) {
        for (col, cost) in edges {
            debug_assert!(col < self.cols);
            self.col_index.push(col as u32);
            self.cost.push(cost);
        }
        self.row_start.push(self.col_index.len());
    }

    pub fn rows(&self) -> usize {
        self.row_start.len() - 1
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn edge_count(&self) -> usize {
        self.col_index.len()
    }

    /// Index of the first edge of `row` (`row == rows()` gives the edge count).
    pub(crate) fn row_start_of(&self, row: usize) -> usize {
        self.row_start[row]
    }

    /// Column of edge number `edge`.
    pub(crate) fn col_at(&self, edge: usize) -> usize {
        self.col_index[edge] as usize
    }

    /// The `(column, cost)` edges of `row`.
    pub fn edges(&self, row: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let range = self.row_start[row]..self.row_start[row + 1];
        self.col_index[range.clone()]
            .iter()
            .zip(&self.cost[range])
            .map(|(&c, &w)| (c as usize, w))
    }
}

/// An optimal matching of every row with its certificate (the dual variables).
#[derive(Debug, Clone, PartialEq)]
pub struct SparseSolution {
    /// The column of each row.
    pub col_for_row: Vec<usize>,
    /// Row duals u: `c_ij − u_i − v_j ≥ 0` on every edge, `= 0` on matched edges.
    pub row_dual: Vec<f64>,
    /// Column duals v (≤ 0, and 0 on unmatched columns).
    pub col_dual: Vec<f64>,
}

impl SparseSolution {
    /// (row, column) pairs sorted by row.
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        self.col_for_row.iter().copied().enumerate().collect()
    }
}

/// Minimum-cost matching of every row of `graph` to a distinct column, using only its edges.
/// Fails with [`AssignmentError::NoCompleteMatching`] when no such matching exists (in
/// particular when there are more rows than columns).
pub fn solve_sparse(graph: &SparseGraph) -> Result<SparseSolution, AssignmentError> {
    for row in 0..graph.rows() {
        if let Some((col, value)) = graph.edges(row).find(|(_, c)| !c.is_finite()) {
            return Err(AssignmentError::NonFiniteCost { row, col, value });
        }
    }
    let mut state = SapState::new(graph.rows(), graph.cols());
    state.reduce_rows(graph);
    for row in 0..graph.rows() {
        if state.col_for_row[row] == NONE && !state.augment(graph, row) {
            return Err(AssignmentError::NoCompleteMatching { row });
        }
    }
    Ok(SparseSolution {
        col_for_row: state.col_for_row,
        row_dual: state.u,
        col_dual: state.v,
    })
}

/// Heap entry ordered so that `BinaryHeap` pops the smallest distance first and, among equal
/// distances, an unmatched column first (it ends the search: scipy's tie rule, which matters for
/// integer costs with many ties).
#[derive(Clone, Copy)]
struct Candidate {
    distance: f64,
    matched: bool,
    col: u32,
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .distance
            .total_cmp(&self.distance)
            .then(other.matched.cmp(&self.matched))
    }
}

/// Matching, duals and reusable scratch space of the shortest augmenting path method.
#[derive(Debug, Clone)]
pub(crate) struct SapState {
    pub col_for_row: Vec<usize>,
    pub row_for_col: Vec<usize>,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    /// Rows and columns whose dual changed since the caller last cleared these flags, so that a
    /// certificate check can skip pairs whose reduced cost cannot have changed.
    pub dual_changed_rows: Vec<bool>,
    pub dual_changed_cols: Vec<bool>,
    /// Graph edges examined by all searches so far (the work of the augmentations).
    pub edges_scanned: usize,
    distance: Vec<f64>,
    predecessor: Vec<usize>,
    scanned: Vec<bool>,
    touched_cols: Vec<usize>,
    scanned_rows: Vec<usize>,
    heap: BinaryHeap<Candidate>,
}

impl std::fmt::Debug for Candidate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {}, {})", self.distance, self.matched, self.col)
    }
}

impl SapState {
    pub fn new(rows: usize, cols: usize) -> Self {
        SapState {
            col_for_row: vec![NONE; rows],
            row_for_col: vec![NONE; cols],
            u: vec![0.0; rows],
            v: vec![0.0; cols],
            dual_changed_rows: vec![true; rows],
            dual_changed_cols: vec![true; cols],
            edges_scanned: 0,
            distance: vec![f64::INFINITY; cols],
            predecessor: vec![NONE; cols],
            scanned: vec![false; cols],
            touched_cols: Vec::new(),
            scanned_rows: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }

    /// Row reduction on a fresh matching: u_i = min_j c_ij − v_j, and each row takes its
    /// cheapest column if that column is still free. Keeps every invariant (from
    /// [`SapState::new`] v stays 0; a square problem may set v first, to start from the duals
    /// of a related problem) and saves most of the augmentations on geometric instances.
    pub fn reduce_rows(&mut self, graph: &SparseGraph) {
        for row in 0..graph.rows() {
            let best = graph
                .edges(row)
                .map(|(col, cost)| (col, cost - self.v[col]))
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            if let Some((col, cost)) = best {
                self.u[row] = cost;
                if self.row_for_col[col] == NONE {
                    self.row_for_col[col] = row;
                    self.col_for_row[row] = col;
                }
            }
        }
    }

    /// Unmatches `row` (and its column). Only valid for square problems, where an unmatched
    /// column may keep a non-zero dual.
    pub fn release_row(&mut self, row: usize) {
        let col = std::mem::replace(&mut self.col_for_row[row], NONE);
        if col != NONE {
            self.row_for_col[col] = NONE;
        }
    }

    /// Matches the free row `start` along a shortest augmenting path and updates the duals.
    /// Returns false, leaving the matching and duals unchanged, when no free column can be
    /// reached from `start` in `graph`; [`SapState::last_search_rows`] then lists the rows the
    /// search reached.
    pub fn augment(&mut self, graph: &SparseGraph, start: usize) -> bool {
        // Plain locals instead of `self.` fields: the hot loop then keeps the slice pointers in
        // registers rather than reloading them after every store.
        let SapState {
            col_for_row,
            row_for_col,
            u,
            v,
            dual_changed_rows,
            dual_changed_cols,
            edges_scanned,
            distance,
            predecessor,
            scanned,
            touched_cols,
            scanned_rows,
            heap,
        } = self;
        for &col in touched_cols.iter() {
            distance[col] = f64::INFINITY;
            scanned[col] = false;
        }
        touched_cols.clear();
        scanned_rows.clear();
        heap.clear();

        // The start row's dual is set so its cheapest reduced cost is zero: that makes the
        // search valid whatever happened to the row before (fresh, released, or given new edges).
        let mut start_dual = f64::INFINITY;
        for (col, cost) in graph.edges(start) {
            start_dual = start_dual.min(cost - v[col]);
        }
        if !start_dual.is_finite() {
            scanned_rows.push(start);
            return false;
        }
        u[start] = start_dual;
        dual_changed_rows[start] = true;

        let mut row = start;
        let mut min_val = 0.0;
        let sink = loop {
            scanned_rows.push(row);
            let row_dual = u[row];
            let range = graph.row_start[row]..graph.row_start[row + 1];
            *edges_scanned += range.len();
            for (&col, &cost) in graph.col_index[range.clone()]
                .iter()
                .zip(&graph.cost[range])
            {
                let col = col as usize;
                let reduced = min_val + cost - row_dual - v[col];
                // A scanned column's distance is final and at most `min_val`, so it fails the
                // first test unless rounding made a reduced cost a hair negative.
                if reduced < distance[col] && !scanned[col] {
                    if distance[col] == f64::INFINITY {
                        touched_cols.push(col);
                    }
                    distance[col] = reduced;
                    predecessor[col] = row;
                    heap.push(Candidate {
                        distance: reduced,
                        matched: row_for_col[col] != NONE,
                        col: col as u32,
                    });
                }
            }
            let col = loop {
                match heap.pop() {
                    None => return false,
                    Some(c) => {
                        let col = c.col as usize;
                        if !scanned[col] && c.distance == distance[col] {
                            break col;
                        }
                    }
                }
            };
            scanned[col] = true;
            min_val = distance[col];
            match row_for_col[col] {
                NONE => break col,
                next => row = next,
            }
        };

        u[start] += min_val;
        for &r in &scanned_rows[1..] {
            u[r] += min_val - distance[col_for_row[r]];
            dual_changed_rows[r] = true;
        }
        for &col in touched_cols.iter() {
            if scanned[col] {
                v[col] -= min_val - distance[col];
                dual_changed_cols[col] = true;
            }
        }

        let mut col = sink;
        loop {
            let r = predecessor[col];
            row_for_col[col] = r;
            let previous = std::mem::replace(&mut col_for_row[r], col);
            if r == start {
                break;
            }
            col = previous;
        }
        true
    }

    /// Columns reached by the last call to [`SapState::augment`] (all of them scanned when it
    /// failed).
    pub fn last_search_cols(&self) -> &[usize] {
        &self.touched_cols
    }

    /// Rows reached by the last call to [`SapState::augment`].
    pub fn last_search_rows(&self) -> &[usize] {
        &self.scanned_rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::assignment::{brute_force_min_cost, pairs_cost};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn dense_graph(rows: usize, cols: usize, cost: &[f64]) -> SparseGraph {
        let mut graph = SparseGraph::new(cols);
        for r in 0..rows {
            graph.push_row((0..cols).map(|c| (c, cost[r * cols + c])));
        }
        graph
    }

    #[test]
    fn dense_graph_matches_brute_force_and_duals_certify() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..300 {
            let rows = rng.gen_range(1..=6);
            let cols = rng.gen_range(rows..=7);
            let cost: Vec<f64> = (0..rows * cols)
                .map(|_| rng.gen_range(0..20) as f64)
                .collect();
            let solution = solve_sparse(&dense_graph(rows, cols, &cost)).unwrap();
            let pairs = solution.pairs();
            let oracle = brute_force_min_cost(rows, cols, &cost);
            assert_eq!(
                pairs_cost(cols, &cost, &pairs),
                pairs_cost(cols, &cost, &oracle)
            );
            let matched: Vec<bool> = (0..cols)
                .map(|c| solution.col_for_row.contains(&c))
                .collect();
            for r in 0..rows {
                for c in 0..cols {
                    let reduced = cost[r * cols + c] - solution.row_dual[r] - solution.col_dual[c];
                    assert!(reduced > -1e-9, "reduced cost {reduced} at ({r}, {c})");
                }
            }
            for (&dual, &is_matched) in solution.col_dual.iter().zip(&matched) {
                assert!(dual <= 1e-12);
                if !is_matched {
                    assert_eq!(dual, 0.0);
                }
            }
        }
    }

    #[test]
    fn missing_edges_are_respected_and_infeasibility_reported() {
        // Row 0 may only use column 1, which row 1 would prefer: row 1 must take column 0.
        let mut graph = SparseGraph::new(2);
        graph.push_row([(1, 5.0)]);
        graph.push_row([(0, 3.0), (1, 1.0)]);
        let solution = solve_sparse(&graph).unwrap();
        assert_eq!(solution.col_for_row, vec![1, 0]);

        let mut graph = SparseGraph::new(2);
        graph.push_row([(1, 5.0)]);
        graph.push_row([(1, 1.0)]);
        assert_eq!(
            solve_sparse(&graph),
            Err(AssignmentError::NoCompleteMatching { row: 1 })
        );
    }

    #[test]
    fn non_finite_edge_is_named() {
        let mut graph = SparseGraph::new(3);
        graph.push_row([(0, 1.0)]);
        graph.push_row([(0, 1.0), (2, f64::NAN)]);
        match solve_sparse(&graph) {
            Err(AssignmentError::NonFiniteCost {
                row: 1,
                col: 2,
                value,
            }) => {
                assert!(value.is_nan())
            }
            other => panic!("expected NonFiniteCost at (1, 2), got {other:?}"),
        }
    }
}
