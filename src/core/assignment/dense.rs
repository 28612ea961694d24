//! Jonker–Volgenant (LAPJV, 1987) on a dense square row-major matrix.
//!
//! scipy's `linear_sum_assignment` (and the `lsap` crate, its port) runs one shortest augmenting
//! path per row from zero duals. LAPJV first makes most rows matched and their duals nearly
//! optimal with cheap passes (column reduction, reduction transfer, augmenting row reduction),
//! so that only a few shortest paths are left, and its path search keeps the columns in one
//! array partitioned into scanned / at the current minimum / the rest, walking each cost row
//! contiguously. Ties are the weak spot of augmenting row reduction (a row and a rival can hand
//! a column back and forth, lowering its dual by a hair each time), so its work is bounded.
use super::sparse::NONE;

/// Row scans that augmenting row reduction may spend, per row of the problem. Each pass over
/// the free rows costs about one scan per free row; near-ties make a row come back again and
/// again for a tiny dual decrease, and past this budget the shortest-path phase, which cannot
/// stall, does the rest (measured on the near-degenerate families of `families.rs`).
const ROW_REDUCTION_SCANS_PER_ROW: usize = 3;
/// Passes of augmenting row reduction (LAPJV uses two).
const ROW_REDUCTION_PASSES: usize = 2;

/// The matching and the column duals of a solved dense problem.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DenseSolution {
    /// The column of each row.
    pub col_for_row: Vec<usize>,
    /// Column duals v: with u_i = c_{i,col(i)} − v_{col(i)}, every reduced cost
    /// c_ij − u_i − v_j is ≥ 0 (up to rounding), which certifies the matching optimal.
    pub col_dual: Vec<f64>,
}

/// Minimum-sum perfect matching of the `n × n` row-major `cost` (finite entries).
pub(crate) fn solve_square(n: usize, cost: &[f64]) -> DenseSolution {
    debug_assert_eq!(cost.len(), n * n);
    let mut state = DenseState::new(n);
    if n == 0 {
        return state.into_solution();
    }
    let free = state.column_reduction(cost);
    let free = state.reduction_transfer(cost, free);
    let free = state.augmenting_row_reduction(cost, free);
    state.augment_all(cost, &free);
    state.into_solution()
}

struct DenseState {
    n: usize,
    col_for_row: Vec<usize>,
    row_for_col: Vec<usize>,
    v: Vec<f64>,
    /// Scratch of the path search: shortest distance, predecessor row, column order.
    distance: Vec<f64>,
    predecessor: Vec<usize>,
    order: Vec<usize>,
}

impl DenseState {
    fn new(n: usize) -> Self {
        DenseState {
            n,
            col_for_row: vec![NONE; n],
            row_for_col: vec![NONE; n],
            v: vec![0.0; n],
            distance: vec![0.0; n],
            predecessor: vec![0; n],
            order: (0..n).collect(),
        }
    }

    fn into_solution(self) -> DenseSolution {
        DenseSolution {
            col_for_row: self.col_for_row,
            col_dual: self.v,
        }
    }

    /// v_j = min_i c_ij; each column's minimising row takes it, the last column first, if that
    /// row has none yet. Returns the rows left free. Rows are walked one after another (one
    /// running minimum per column) so that the matrix is read in memory order.
    fn column_reduction(&mut self, cost: &[f64]) -> Vec<usize> {
        let n = self.n;
        let mut argmin = vec![0usize; n];
        self.v.copy_from_slice(&cost[..n]);
        for i in 1..n {
            let row = &cost[i * n..(i + 1) * n];
            for ((vj, aj), &c) in self.v.iter_mut().zip(argmin.iter_mut()).zip(row) {
                if c < *vj {
                    *vj = c;
                    *aj = i;
                }
            }
        }
        for j in (0..n).rev() {
            let i = argmin[j];
            if self.col_for_row[i] == NONE {
                self.col_for_row[i] = j;
                self.row_for_col[j] = i;
            }
        }
        (0..n).filter(|&i| self.col_for_row[i] == NONE).collect()
    }

    /// For every matched row, lowers its column's dual by the row's second-least reduced cost,
    /// so that the row's dual becomes positive and the column is less attractive to the free
    /// rows (LAPJV's reduction transfer). Keeps each matched row's column a least-reduced-cost
    /// column of that row. Returns `free` unchanged.
    fn reduction_transfer(&mut self, cost: &[f64], free: Vec<usize>) -> Vec<usize> {
        let n = self.n;
        for i in 0..n {
            let j1 = self.col_for_row[i];
            if j1 == NONE {
                continue;
            }
            let row = &cost[i * n..(i + 1) * n];
            let mut second = f64::INFINITY;
            for (j, (&c, &vj)) in row.iter().zip(&self.v).enumerate() {
                let h = c - vj;
                if j != j1 && h < second {
                    second = h;
                }
            }
            let own = row[j1] - self.v[j1];
            if second.is_finite() && second > own {
                self.v[j1] -= second - own;
            }
        }
        free
    }

    /// LAPJV's augmenting row reduction: each free row takes its least-reduced-cost column,
    /// lowering that column's dual to its second-least, and evicts the previous owner (which is
    /// taken next when the dual really dropped). Bounded in passes and row scans; returns the
    /// rows still free. Keeps each matched row's column a least-reduced-cost column of that row.
    fn augmenting_row_reduction(&mut self, cost: &[f64], mut free: Vec<usize>) -> Vec<usize> {
        let n = self.n;
        let mut budget = ROW_REDUCTION_SCANS_PER_ROW * n;
        for _ in 0..ROW_REDUCTION_PASSES {
            if free.is_empty() || budget == 0 {
                break;
            }
            let mut next_free = Vec::with_capacity(free.len());
            // `free` is used as a stack: an evicted row whose column got cheaper is redone at once.
            let mut pending = free;
            pending.reverse();
            while let Some(i) = pending.pop() {
                if budget == 0 {
                    next_free.push(i);
                    continue;
                }
                budget -= 1;
                let row = &cost[i * n..(i + 1) * n];
                let (mut least, mut least_col) = (f64::INFINITY, 0);
                let (mut second, mut second_col) = (f64::INFINITY, NONE);
                for (j, (&c, &vj)) in row.iter().zip(&self.v).enumerate() {
                    let h = c - vj;
                    if h < second {
                        if h >= least {
                            second = h;
                            second_col = j;
                        } else {
                            second = least;
                            second_col = least_col;
                            least = h;
                            least_col = j;
                        }
                    }
                }
                let mut col = least_col;
                let mut evicted = self.row_for_col[col];
                let dropped = least < second;
                // With a single column there is no second least to lower the dual to.
                if dropped && second.is_finite() {
                    self.v[col] -= second - least;
                } else if evicted != NONE && second_col != NONE {
                    // A tie: take the other least column instead of evicting, if it is free.
                    col = second_col;
                    evicted = self.row_for_col[col];
                }
                self.col_for_row[i] = col;
                self.row_for_col[col] = i;
                if evicted != NONE {
                    self.col_for_row[evicted] = NONE;
                    if dropped {
                        pending.push(evicted);
                    } else {
                        next_free.push(evicted);
                    }
                }
            }
            free = next_free;
        }
        free
    }

    /// A shortest augmenting path from each free row in turn, with the dual update.
    fn augment_all(&mut self, cost: &[f64], free: &[usize]) {
        for &start in free {
            let sink = self.shortest_path(cost, start);
            let mut col = sink;
            loop {
                let i = self.predecessor[col];
                self.row_for_col[col] = i;
                let previous = std::mem::replace(&mut self.col_for_row[i], col);
                if i == start {
                    break;
                }
                col = previous;
            }
        }
    }

    /// Dijkstra over the columns from row `start` (LAPJV's `find_path`): `order[..scanned]` are
    /// final, `order[scanned..ready_end]` are at the current minimum and wait to be scanned,
    /// the rest are unreached or tentative. Updates the duals of the final columns and returns
    /// the free column the path ends at (predecessors in `self.predecessor`).
    fn shortest_path(&mut self, cost: &[f64], start: usize) -> usize {
        let n = self.n;
        let DenseState {
            row_for_col,
            v,
            distance,
            predecessor,
            order,
            ..
        } = self;
        let start_row = &cost[start * n..(start + 1) * n];
        for j in 0..n {
            order[j] = j;
            distance[j] = start_row[j] - v[j];
            predecessor[j] = start;
        }
        let (mut scanned, mut ready_end) = (0, 0);
        let mut final_count = 0;
        let mut minimum = 0.0;
        let sink = 'search: loop {
            if scanned == ready_end {
                // Move every column at the least tentative distance to the front of the rest.
                final_count = scanned;
                let first_unsorted = scanned + 1;
                ready_end = first_unsorted;
                minimum = distance[order[scanned]];
                for k in first_unsorted..n {
                    let j = order[k];
                    let d = distance[j];
                    if d <= minimum {
                        if d < minimum {
                            ready_end = scanned;
                            minimum = d;
                        }
                        order[k] = order[ready_end];
                        order[ready_end] = j;
                        ready_end += 1;
                    }
                }
                for &j in &order[scanned..ready_end] {
                    if row_for_col[j] == NONE {
                        break 'search j;
                    }
                }
            }
            // Scan the row matched to the next column at the minimum.
            let j1 = order[scanned];
            scanned += 1;
            let i = row_for_col[j1];
            let row = &cost[i * n..(i + 1) * n];
            let offset = row[j1] - v[j1] - minimum;
            let mut k = ready_end;
            while k < n {
                let j = order[k];
                let reduced = row[j] - v[j] - offset;
                if reduced < distance[j] {
                    distance[j] = reduced;
                    predecessor[j] = i;
                    if reduced == minimum {
                        if row_for_col[j] == NONE {
                            break 'search j;
                        }
                        order[k] = order[ready_end];
                        order[ready_end] = j;
                        ready_end += 1;
                    }
                }
                k += 1;
            }
        };
        // Columns finalised before the last minimum moved by less than the path's length.
        for &j in &order[..final_count] {
            v[j] += distance[j] - minimum;
        }
        sink
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::assignment::{brute_force_min_cost, pairs_cost};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn certify(n: usize, cost: &[f64], solution: &DenseSolution) {
        let v = &solution.col_dual;
        for i in 0..n {
            let j = solution.col_for_row[i];
            let u = cost[i * n + j] - v[j];
            for k in 0..n {
                let reduced = cost[i * n + k] - u - v[k];
                assert!(reduced > -1e-9, "reduced cost {reduced} at ({i}, {k})");
            }
        }
    }

    #[test]
    fn matches_brute_force_with_ties_and_certifies() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        for trial in 0..400 {
            let n = rng.gen_range(1..=7);
            // Few distinct values: ties everywhere, the case that stalls row reduction.
            let cost: Vec<f64> = (0..n * n).map(|_| rng.gen_range(0..4) as f64).collect();
            let solution = solve_square(n, &cost);
            let pairs: Vec<(usize, usize)> =
                solution.col_for_row.iter().copied().enumerate().collect();
            assert!(crate::core::assignment::is_valid_assignment(n, n, &pairs));
            let oracle = brute_force_min_cost(n, n, &cost);
            assert_eq!(
                pairs_cost(n, &cost, &pairs),
                pairs_cost(n, &cost, &oracle),
                "trial {trial}"
            );
            certify(n, &cost, &solution);
        }
    }
}
