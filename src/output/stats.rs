//! Statistics over telemetry, accumulated tick by tick (so that nothing needs the whole run in
//! memory): per-stage tracking error and lateral acceleration (the paper's Table 5), formation
//! error over the transfer (Fig. 10), and the loose-coupling condition of eq. 2 while serving.
use crate::core::geometry::vec2;
use crate::core::mission::Stage;
use crate::roles::telemetry::TelemetryRow;
use serde::{Deserialize, Serialize};

/// One entry of `stages` in summary.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageStats {
    pub vehicle: u32,
    pub name: String,
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub samples: u64,
    pub mean_tracking_error_m: f64,
    pub max_tracking_error_m: f64,
    /// Mean of |lateral acceleration| (its sign only says which way the circle is flown).
    pub mean_lateral_accel_mps2: f64,
    pub max_lateral_accel_mps2: f64,
}

/// The stages a formation statistic is taken over. summary.json's `formation` is taken over
/// [`FormationWindow::MOVING_STRUCTURE`], and per stage of it: one window, defined once, for
/// every run and every strategy compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FormationWindow {
    /// How summary.json names it (`formation.window`).
    pub name: &'static str,
    pub stages: &'static [Stage],
}

impl FormationWindow {
    /// The whole time the structure moves: from the start of the transfer (`join`: catching
    /// the moving virtual point) to its end (`transfer`: tracking it). The join is included: a
    /// controller that never catches up never leaves it, and a window without it would be
    /// empty for the worst runs.
    pub const MOVING_STRUCTURE: FormationWindow = FormationWindow {
        name: "join+transfer",
        stages: &[Stage::Join, Stage::Transfer],
    };

    pub fn contains(&self, stage: Stage) -> bool {
        self.stages.contains(&stage)
    }
}

/// Formation figures over one window: position error = distance to the virtual point,
/// relative distance error = |‖p_i − p_j‖ − ‖vp_i − vp_j‖| over pairs both in the window.
/// Means and maxima are `null` when there are no samples, never 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct FormationFigures {
    pub samples: u64,
    pub mean_position_error_m: Option<f64>,
    pub max_position_error_m: Option<f64>,
    pub pair_samples: u64,
    pub mean_relative_distance_error_m: Option<f64>,
    pub max_relative_distance_error_m: Option<f64>,
}

/// One stage's part of `formation.stages`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct StageFormationFigures {
    pub stage: String,
    #[serde(flatten)]
    pub figures: FormationFigures,
}

/// `formation` in summary.json: the figures over the window named by `window` (the moving
/// structure, join + transfer), and the same figures per stage of it (a pair counts in a stage
/// when both vehicles are in it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FormationStats {
    pub window: String,
    #[serde(flatten)]
    pub moving: FormationFigures,
    pub stages: Vec<StageFormationFigures>,
}

/// `value` in metres with two decimals, or "n/a" where there were no samples.
pub fn metres_or_na(value: Option<f64>) -> String {
    value.map_or_else(|| "n/a".to_string(), |v| format!("{v:.2}"))
}

impl FormationFigures {
    /// "mean 12.34 m, max 56.78 m (N samples)", or "no samples".
    pub fn position_error_text(&self) -> String {
        match (self.mean_position_error_m, self.max_position_error_m) {
            (Some(mean), Some(max)) => {
                format!(
                    "mean {mean:.2} m, max {max:.2} m ({} samples)",
                    self.samples
                )
            }
            _ => "no samples".to_string(),
        }
    }
}

impl FormationStats {
    /// The figures of `stage`, if the window has it.
    pub fn stage(&self, stage: Stage) -> Option<&FormationFigures> {
        self.stages
            .iter()
            .find(|s| s.stage == stage.name())
            .map(|s| &s.figures)
    }
}

/// `loose_coupling` in summary.json: eq. 2's |d − R| ≤ ε while serving (serve_a, serve_b).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LooseCouplingStats {
    pub epsilon_m: f64,
    pub serve_samples: u64,
    pub within_epsilon: u64,
    pub within_epsilon_fraction: f64,
}

/// Up to this many vehicles in transfer, the relative distance error is measured over every pair
/// (the paper's definition; O(N²) per tick).
pub const ALL_PAIRS_UP_TO: usize = 64;
/// Beyond [`ALL_PAIRS_UP_TO`] vehicles in transfer, each vehicle of the formation (those that
/// track a slot: `join` or `transfer`) is paired with the vehicles of its this many nearest
/// slots (by desired position), and a pair counts while both are in transfer: linear in N.
/// Neighbouring slots are the pairs a formation error shows up in first; far pairs mostly
/// repeat the position errors. The pairs are chosen again only when the formation's members
/// change (a loss, the end of the transfer), not as its vehicles join one by one: a vehicle's
/// neighbours do not depend on who has caught up yet, and 10,000 vehicles do not pay a
/// nearest-neighbour search on every tick of the join.
pub const NEAREST_SLOTS: usize = 8;

/// Each point's `k` nearest points (desired positions), as deduplicated index pairs (i < j) in
/// ascending order. A uniform grid over the points, searched ring by ring, keeps it O(N·k) for
/// spread-out formations.
pub fn nearest_slot_pairs(desired: &[[f64; 2]], k: usize) -> Vec<(u32, u32)> {
    let n = desired.len();
    if n < 2 || k == 0 {
        return Vec::new();
    }
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &[x, y] in desired {
        min_x = min_x.min(x);
        min_y = min_y.min(y);
        max_x = max_x.max(x);
        max_y = max_y.max(y);
    }
    // About one slot per cell for a filled area; a ring formation leaves most cells empty.
    let span = (max_x - min_x).max(max_y - min_y).max(1e-9);
    let side = ((n as f64).sqrt().ceil() as usize).clamp(1, 4096);
    let cell = span / side as f64 * (1.0 + 1e-9);
    let cell_of = |&[x, y]: &[f64; 2]| {
        (
            (((x - min_x) / cell) as usize).min(side - 1),
            (((y - min_y) / cell) as usize).min(side - 1),
        )
    };
    // Counting sort of the points by cell.
    let mut start = vec![0u32; side * side + 1];
    for r in desired {
        let (cx, cy) = cell_of(r);
        start[cy * side + cx + 1] += 1;
    }
    for c in 0..side * side {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut members = vec![0u32; n];
    for (i, r) in desired.iter().enumerate() {
        let (cx, cy) = cell_of(r);
        let slot = &mut fill[cy * side + cx];
        members[*slot as usize] = i as u32;
        *slot += 1;
    }
    let k = k.min(n - 1);
    let mut pairs = Vec::with_capacity(n * k);
    let mut best: Vec<(f64, u32)> = Vec::with_capacity(k + 1);
    for (i, r) in desired.iter().enumerate() {
        let (cx, cy) = cell_of(r);
        best.clear();
        for ring in 0..side {
            // Cells on ring `ring` and beyond are at least (ring − 1)·cell away.
            if best.len() == k && best[k - 1].0 < ((ring as f64 - 1.0) * cell).powi(2) {
                break;
            }
            let (x0, x1) = (cx as i64 - ring as i64, cx as i64 + ring as i64);
            let (y0, y1) = (cy as i64 - ring as i64, cy as i64 + ring as i64);
            for y in y0.max(0)..=y1.min(side as i64 - 1) {
                for x in x0.max(0)..=x1.min(side as i64 - 1) {
                    let on_ring = y == y0 || y == y1 || x == x0 || x == x1;
                    if !on_ring {
                        continue;
                    }
                    let c = y as usize * side + x as usize;
                    for &j in &members[start[c] as usize..start[c + 1] as usize] {
                        if j as usize == i {
                            continue;
                        }
                        let o = &desired[j as usize];
                        let d2 = (o[0] - r[0]).powi(2) + (o[1] - r[1]).powi(2);
                        if best.len() < k || (d2, j) < best[k - 1] {
                            let at = best.partition_point(|b| *b < (d2, j));
                            best.insert(at, (d2, j));
                            best.truncate(k);
                        }
                    }
                }
            }
        }
        for &(_, j) in &best {
            let i = i as u32;
            pairs.push((i.min(j), i.max(j)));
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

#[derive(Debug, Clone, Default)]
struct StageAccumulator {
    t_start_s: f64,
    t_end_s: f64,
    samples: u64,
    sum_error: f64,
    max_error: f64,
    sum_abs_accel: f64,
    max_abs_accel: f64,
}

/// Count, sum and largest value of non-negative samples.
#[derive(Debug, Clone, Copy, Default)]
struct SampleSum {
    samples: u64,
    sum: f64,
    max: f64,
}

impl SampleSum {
    fn add(&mut self, value: f64) {
        self.samples += 1;
        self.sum += value;
        self.max = self.max.max(value);
    }

    fn mean(&self) -> Option<f64> {
        (self.samples > 0).then(|| self.sum / self.samples as f64)
    }

    fn max(&self) -> Option<f64> {
        (self.samples > 0).then_some(self.max)
    }
}

/// Position and relative distance errors over one formation window.
#[derive(Debug, Clone, Copy, Default)]
struct FormationAccumulator {
    position: SampleSum,
    pairs: SampleSum,
}

impl FormationAccumulator {
    fn figures(&self) -> FormationFigures {
        FormationFigures {
            samples: self.position.samples,
            mean_position_error_m: self.position.mean(),
            max_position_error_m: self.position.max(),
            pair_samples: self.pairs.samples,
            mean_relative_distance_error_m: self.pairs.mean(),
            max_relative_distance_error_m: self.pairs.max(),
        }
    }
}

/// Where a tick's pair errors go: the window's accumulator and its stages'.
struct PairSink<'a> {
    window: FormationWindow,
    formation: &'a mut FormationAccumulator,
    by_stage: &'a mut [FormationAccumulator],
}

impl PairSink<'_> {
    /// Adds the relative distance error of the pair (`a`, `b`), both in the window: to the
    /// window, and to their stage when they share it.
    fn add(&mut self, a: &TelemetryRow, b: &TelemetryRow) {
        // The two roots side by side, which the compiler issues as one instruction where the
        // target has it: a large formation takes sixteen per vehicle and tick here, and they
        // queue for the one unit that also divides. (norm() is norm_squared().sqrt().)
        let squares = [
            (vec2(a.x_m, a.y_m) - vec2(b.x_m, b.y_m)).norm_squared(),
            (vec2(a.vp_x_m, a.vp_y_m) - vec2(b.vp_x_m, b.vp_y_m)).norm_squared(),
        ];
        let [actual, desired] = squares.map(f64::sqrt);
        let e = (actual - desired).abs();
        self.formation.pairs.add(e);
        if a.stage == b.stage {
            if let Some(at) = self.window.stages.iter().position(|s| *s == a.stage) {
                self.by_stage[at].pairs.add(e);
            }
        }
    }
}

#[derive(Debug, Clone)]
pub struct StatsAccumulator {
    /// Per vehicle id, the stage of its last row and its accumulator (None before its first
    /// row). Inline and in id order, so that a tick's rows, which come in id order, stream
    /// through it: the stage continues on almost every row.
    current: Vec<Option<(Stage, StageAccumulator)>>,
    /// Per vehicle id, the accumulators of its other stages (a handful: a short scan beats a
    /// map lookup, and it happens only when a vehicle changes stage).
    earlier: Vec<Vec<(Stage, StageAccumulator)>>,
    window: FormationWindow,
    /// Over the whole window, and per stage of it (in the window's order).
    formation: FormationAccumulator,
    formation_by_stage: Vec<FormationAccumulator>,
    loose: LooseCouplingStats,
    /// This tick's rows (indices) in the formation window.
    in_formation: Vec<u32>,
    /// Large fleets: the pairs (indices into `in_formation`) whose distance error is measured,
    /// chosen for the vehicles in `pairs_for` (in row order) and reused while that set stands.
    nearest_pairs: Vec<(u32, u32)>,
    pairs_for: Vec<u32>,
}

impl StatsAccumulator {
    /// Formation statistics over [`FormationWindow::MOVING_STRUCTURE`]; eq. 2 with `epsilon_m`.
    pub fn new(epsilon_m: f64) -> Self {
        Self::with_formation_window(epsilon_m, FormationWindow::MOVING_STRUCTURE)
    }

    pub fn with_formation_window(epsilon_m: f64, window: FormationWindow) -> Self {
        StatsAccumulator {
            current: Vec::new(),
            earlier: Vec::new(),
            window,
            formation: FormationAccumulator::default(),
            formation_by_stage: vec![FormationAccumulator::default(); window.stages.len()],
            loose: LooseCouplingStats {
                epsilon_m,
                ..Default::default()
            },
            in_formation: Vec::new(),
            nearest_pairs: Vec::new(),
            pairs_for: Vec::new(),
        }
    }

    /// Adds one tick: the rows of every vehicle at the same time.
    pub fn add_tick(&mut self, rows: &[TelemetryRow]) {
        self.in_formation.clear();
        for (index, r) in rows.iter().enumerate() {
            let vehicle = r.vehicle as usize;
            if vehicle >= self.current.len() {
                self.current.resize_with(vehicle + 1, || None);
                self.earlier.resize_with(vehicle + 1, Vec::new);
            }
            let current = &mut self.current[vehicle];
            if current.as_ref().is_none_or(|(stage, _)| *stage != r.stage) {
                Self::switch_stage(current, &mut self.earlier[vehicle], r);
            }
            let (_, acc) = current.as_mut().expect("set by switch_stage");
            acc.t_end_s = r.t_s;
            acc.samples += 1;
            acc.sum_error += r.tracking_error_m;
            acc.max_error = acc.max_error.max(r.tracking_error_m);
            acc.sum_abs_accel += r.lat_accel_mps2.abs();
            acc.max_abs_accel = acc.max_abs_accel.max(r.lat_accel_mps2.abs());
            if let Some(at) = self.window.stages.iter().position(|s| *s == r.stage) {
                // In join and transfer the tracking error is the distance to the virtual point.
                self.formation.position.add(r.tracking_error_m);
                self.formation_by_stage[at].position.add(r.tracking_error_m);
                self.in_formation.push(index as u32);
            } else if matches!(r.stage, Stage::ServeA | Stage::ServeB) {
                self.loose.serve_samples += 1;
                if r.tracking_error_m <= self.loose.epsilon_m {
                    self.loose.within_epsilon += 1;
                }
            }
        }
        let members = &self.in_formation;
        let mut pairs = PairSink {
            window: self.window,
            formation: &mut self.formation,
            by_stage: &mut self.formation_by_stage,
        };
        if members.len() <= ALL_PAIRS_UP_TO {
            for (k, &i) in members.iter().enumerate() {
                for &j in &members[k + 1..] {
                    pairs.add(&rows[i as usize], &rows[j as usize]);
                }
            }
        } else {
            let same_members = self.pairs_for.len() == members.len()
                && self
                    .pairs_for
                    .iter()
                    .zip(members)
                    .all(|(&v, &i)| v == rows[i as usize].vehicle);
            if !same_members {
                let desired: Vec<[f64; 2]> = members
                    .iter()
                    .map(|&i| [rows[i as usize].vp_x_m, rows[i as usize].vp_y_m])
                    .collect();
                self.nearest_pairs = nearest_slot_pairs(&desired, NEAREST_SLOTS);
                self.pairs_for = members.iter().map(|&i| rows[i as usize].vehicle).collect();
            }
            for &(a, b) in &self.nearest_pairs {
                pairs.add(
                    &rows[members[a as usize] as usize],
                    &rows[members[b as usize] as usize],
                );
            }
        }
    }

    /// Makes `r`'s stage the vehicle's current one: the previous current stage is put aside,
    /// and the new one resumes its accumulator if the vehicle was in it before.
    #[cold]
    fn switch_stage(
        current: &mut Option<(Stage, StageAccumulator)>,
        earlier: &mut Vec<(Stage, StageAccumulator)>,
        r: &TelemetryRow,
    ) {
        let resumed = match earlier.iter().position(|(stage, _)| *stage == r.stage) {
            Some(at) => earlier.swap_remove(at),
            None => (
                r.stage,
                StageAccumulator {
                    t_start_s: r.t_s,
                    ..Default::default()
                },
            ),
        };
        if let Some(previous) = current.replace(resumed) {
            earlier.push(previous);
        }
    }

    /// Per (vehicle, stage) in ascending order.
    pub fn stages(&self) -> Vec<StageStats> {
        let mut out = Vec::new();
        for (vehicle, (current, earlier)) in self.current.iter().zip(&self.earlier).enumerate() {
            let mut seen: Vec<&(Stage, StageAccumulator)> =
                earlier.iter().chain(current.as_ref()).collect();
            seen.sort_by_key(|(stage, _)| *stage);
            out.extend(seen.into_iter().map(|(stage, a)| StageStats {
                vehicle: vehicle as u32,
                name: stage.name().to_string(),
                t_start_s: a.t_start_s,
                t_end_s: a.t_end_s,
                samples: a.samples,
                mean_tracking_error_m: a.sum_error / a.samples as f64,
                max_tracking_error_m: a.max_error,
                mean_lateral_accel_mps2: a.sum_abs_accel / a.samples as f64,
                max_lateral_accel_mps2: a.max_abs_accel,
            }));
        }
        out
    }

    pub fn formation(&self) -> FormationStats {
        FormationStats {
            window: self.window.name.to_string(),
            moving: self.formation.figures(),
            stages: self
                .window
                .stages
                .iter()
                .zip(&self.formation_by_stage)
                .map(|(stage, acc)| StageFormationFigures {
                    stage: stage.name().to_string(),
                    figures: acc.figures(),
                })
                .collect(),
        }
    }

    pub fn loose_coupling(&self) -> LooseCouplingStats {
        let mut l = self.loose;
        if l.serve_samples > 0 {
            l.within_epsilon_fraction = l.within_epsilon as f64 / l.serve_samples as f64;
        }
        l
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn row(t_s: f64, vehicle: u32, stage: Stage, error: f64, lat: f64) -> TelemetryRow {
        TelemetryRow {
            lat_accel_mps2: lat,
            tracking_error_m: error,
            ..TelemetryRow::blank(t_s, vehicle, stage)
        }
    }

    const STAGES: [Stage; 4] = [Stage::Transit, Stage::ServeA, Stage::Join, Stage::Spare];

    /// The relative distance errors of a tick by their definition, brute force, with the
    /// stages of the two vehicles: among the members of the moving structure (join or
    /// transfer), every pair up to [`ALL_PAIRS_UP_TO`] members, else each member's
    /// [`NEAREST_SLOTS`] nearest members by desired position.
    fn pair_errors_brute_force(rows: &[TelemetryRow]) -> Vec<(Stage, Stage, f64)> {
        let error = |a: &TelemetryRow, b: &TelemetryRow| {
            let actual = (vec2(a.x_m, a.y_m) - vec2(b.x_m, b.y_m)).norm();
            let desired = (vec2(a.vp_x_m, a.vp_y_m) - vec2(b.vp_x_m, b.vp_y_m)).norm();
            (actual - desired).abs()
        };
        let members: Vec<&TelemetryRow> = rows
            .iter()
            .filter(|r| matches!(r.stage, Stage::Join | Stage::Transfer))
            .collect();
        let mut pairs = Vec::new();
        if members.len() <= ALL_PAIRS_UP_TO {
            for (k, a) in members.iter().enumerate() {
                for b in &members[k + 1..] {
                    pairs.push((*a, *b));
                }
            }
        } else {
            let mut chosen = Vec::new();
            for (i, a) in members.iter().enumerate() {
                let mut by_distance: Vec<(f64, usize)> = (0..members.len())
                    .filter(|&j| j != i)
                    .map(|j| {
                        let b = members[j];
                        (
                            (a.vp_x_m - b.vp_x_m).powi(2) + (a.vp_y_m - b.vp_y_m).powi(2),
                            j,
                        )
                    })
                    .collect();
                by_distance.sort_by(|p, q| p.partial_cmp(q).unwrap());
                chosen.extend(
                    by_distance
                        .iter()
                        .take(NEAREST_SLOTS)
                        .map(|&(_, j)| (i.min(j), i.max(j))),
                );
            }
            chosen.sort_unstable();
            chosen.dedup();
            pairs.extend(chosen.into_iter().map(|(i, j)| (members[i], members[j])));
        }
        pairs
            .iter()
            .map(|(a, b)| (a.stage, b.stage, error(a, b)))
            .collect()
    }

    /// Count, mean and max of `values`, mean and max `None` when there are none.
    fn brute_figures(values: &[f64]) -> (u64, Option<f64>, Option<f64>) {
        if values.is_empty() {
            return (0, None, None);
        }
        let sum: f64 = values.iter().sum();
        let max = values.iter().copied().fold(0.0, f64::max);
        (
            values.len() as u64,
            Some(sum / values.len() as f64),
            Some(max),
        )
    }

    /// Same count, same max, and means equal to rounding (both `None` without samples).
    fn agrees(
        got: (u64, Option<f64>, Option<f64>),
        expected: (u64, Option<f64>, Option<f64>),
    ) -> bool {
        let means = match (got.1, expected.1) {
            (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * b.max(1.0),
            (a, b) => a == b,
        };
        got.0 == expected.0 && got.2 == expected.2 && means
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// A fleet joining its formation one vehicle at a time, small and large (the nearest-slot
        /// pairs), with vehicles outside it: the position and pair statistics of the moving
        /// structure and of each of its stages equal the brute force.
        #[test]
        fn formation_statistics_equal_their_definition_per_window_while_a_fleet_joins(
            vehicles in prop_oneof![2usize..40, 65usize..160],
            seed in 0u64..1000,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let slots: Vec<(f64, f64)> = (0..vehicles)
                .map(|_| (rng.gen_range(0.0..3_000.0), rng.gen_range(0.0..3_000.0)))
                .collect();
            let mut stats = StatsAccumulator::new(10.0);
            // Per window (join+transfer, join, transfer): position errors and pair errors.
            let windows: [&[Stage]; 3] = [&[Stage::Join, Stage::Transfer], &[Stage::Join], &[Stage::Transfer]];
            let mut positions: [Vec<f64>; 3] = Default::default();
            let mut pair_errors: [Vec<f64>; 3] = Default::default();
            let mut stage_of: Vec<Stage> = (0..vehicles)
                .map(|_| if rng.gen_bool(0.1) { Stage::ServeA } else { Stage::Join })
                .collect();
            for tick in 0..12 {
                for s in stage_of.iter_mut() {
                    if *s == Stage::Join && rng.gen_bool(0.3) {
                        *s = Stage::Transfer;
                    }
                }
                let rows: Vec<TelemetryRow> = (0..vehicles)
                    .map(|v| {
                        let (x, y) = (slots[v].0 + 30.0 * tick as f64, slots[v].1);
                        TelemetryRow {
                            x_m: x + rng.gen_range(-5.0..5.0),
                            y_m: y + rng.gen_range(-5.0..5.0),
                            vp_x_m: x,
                            vp_y_m: y,
                            tracking_error_m: rng.gen_range(0.0..50.0),
                            ..TelemetryRow::blank(tick as f64, v as u32, stage_of[v])
                        }
                    })
                    .collect();
                stats.add_tick(&rows);
                for (w, stages) in windows.iter().enumerate() {
                    positions[w].extend(rows.iter().filter(|r| stages.contains(&r.stage)).map(|r| r.tracking_error_m));
                }
                for (a, b, e) in pair_errors_brute_force(&rows) {
                    pair_errors[0].push(e);
                    if a == b {
                        pair_errors[if a == Stage::Join { 1 } else { 2 }].push(e);
                    }
                }
            }
            let f = stats.formation();
            prop_assert_eq!(f.window.as_str(), "join+transfer");
            let stage_names: Vec<&str> = f.stages.iter().map(|s| s.stage.as_str()).collect();
            prop_assert_eq!(stage_names, ["join", "transfer"]);
            let figures = [f.moving, f.stages[0].figures, f.stages[1].figures];
            for (w, got) in figures.iter().enumerate() {
                let position = (got.samples, got.mean_position_error_m, got.max_position_error_m);
                prop_assert!(agrees(position, brute_figures(&positions[w])), "window {w}: {got:?}");
                let pairs = (
                    got.pair_samples,
                    got.mean_relative_distance_error_m,
                    got.max_relative_distance_error_m,
                );
                prop_assert!(agrees(pairs, brute_figures(&pair_errors[w])), "window {w}: {got:?}");
            }
        }
    }

    #[test]
    fn a_window_without_samples_reports_null_not_zero() {
        let mut stats = StatsAccumulator::new(10.0);
        stats.add_tick(&[
            row(0.0, 0, Stage::Join, 400.0, 0.0),
            row(0.0, 1, Stage::Join, 300.0, 0.0),
        ]);
        let f = stats.formation();
        let transfer = f
            .stage(Stage::Transfer)
            .expect("the window has a transfer stage");
        assert_eq!(transfer.samples, 0);
        assert_eq!(transfer.mean_position_error_m, None);
        assert_eq!(transfer.max_relative_distance_error_m, None);
        assert_eq!(f.moving.samples, 2);
        assert_eq!(f.moving.mean_position_error_m, Some(350.0));
        assert_eq!(f.moving.max_position_error_m, Some(400.0));
        let json = serde_json::to_value(&f).unwrap();
        assert_eq!(
            json["stages"][1]["mean_position_error_m"],
            serde_json::Value::Null
        );
        assert_eq!(json["mean_position_error_m"], 350.0);
        let empty = serde_json::to_value(StatsAccumulator::new(10.0).formation()).unwrap();
        for key in [
            "mean_position_error_m",
            "max_position_error_m",
            "mean_relative_distance_error_m",
        ] {
            assert_eq!(empty[key], serde_json::Value::Null, "{key}");
        }
    }

    proptest! {
        /// Vehicles that go back and forth between stages: every (vehicle, stage) entry equals
        /// the brute-force figures over that vehicle's rows in that stage, in time order.
        #[test]
        fn stage_statistics_equal_brute_force_per_vehicle_and_stage(
            ticks in proptest::collection::vec(
                proptest::collection::vec((0usize..4, 0.0..50.0_f64, -5.0..5.0_f64), 3),
                1..40,
            ),
        ) {
            let mut stats = StatsAccumulator::new(10.0);
            let mut all = Vec::new();
            for (k, tick) in ticks.iter().enumerate() {
                let rows: Vec<TelemetryRow> = tick
                    .iter()
                    .enumerate()
                    .map(|(v, &(s, e, a))| row(k as f64 * 0.1, v as u32, STAGES[s], e, a))
                    .collect();
                stats.add_tick(&rows);
                all.extend(rows);
            }
            let mut expected = Vec::new();
            for vehicle in 0..3u32 {
                let mut stages: Vec<Stage> = all
                    .iter()
                    .filter(|r| r.vehicle == vehicle)
                    .map(|r| r.stage)
                    .collect();
                stages.sort();
                stages.dedup();
                for stage in stages {
                    let rows: Vec<&TelemetryRow> = all
                        .iter()
                        .filter(|r| r.vehicle == vehicle && r.stage == stage)
                        .collect();
                    let n = rows.len() as f64;
                    expected.push(StageStats {
                        vehicle,
                        name: stage.name().to_string(),
                        t_start_s: rows[0].t_s,
                        t_end_s: rows[rows.len() - 1].t_s,
                        samples: rows.len() as u64,
                        mean_tracking_error_m: rows.iter().map(|r| r.tracking_error_m).sum::<f64>() / n,
                        max_tracking_error_m: rows.iter().map(|r| r.tracking_error_m).fold(0.0, f64::max),
                        mean_lateral_accel_mps2: rows.iter().map(|r| r.lat_accel_mps2.abs()).sum::<f64>() / n,
                        max_lateral_accel_mps2: rows.iter().map(|r| r.lat_accel_mps2.abs()).fold(0.0, f64::max),
                    });
                }
            }
            prop_assert_eq!(stats.stages(), expected);
        }
    }
}
