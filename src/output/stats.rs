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

/// `formation` in summary.json: over the ticks where vehicles are in the `transfer` stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct FormationStats {
    pub samples: u64,
    pub mean_position_error_m: f64,
    pub max_position_error_m: f64,
    pub pair_samples: u64,
    pub mean_relative_distance_error_m: f64,
    pub max_relative_distance_error_m: f64,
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

#[derive(Debug, Clone)]
pub struct StatsAccumulator {
    /// Per vehicle id, the stage of its last row and its accumulator (None before its first
    /// row). Inline and in id order, so that a tick's rows, which come in id order, stream
    /// through it: the stage continues on almost every row.
    current: Vec<Option<(Stage, StageAccumulator)>>,
    /// Per vehicle id, the accumulators of its other stages (a handful: a short scan beats a
    /// map lookup, and it happens only when a vehicle changes stage).
    earlier: Vec<Vec<(Stage, StageAccumulator)>>,
    formation_sum_error: f64,
    formation: FormationStats,
    formation_sum_pair: f64,
    loose: LooseCouplingStats,
    /// This tick's rows (indices) in `transfer`, and in `join` or `transfer` (the formation).
    in_transfer: Vec<u32>,
    in_formation: Vec<u32>,
    /// Large fleets: the pairs (indices into `in_formation`) whose distance error is measured,
    /// chosen for the vehicles in `pairs_for` (in row order) and reused while that set stands.
    nearest_pairs: Vec<(u32, u32)>,
    pairs_for: Vec<u32>,
}

impl StatsAccumulator {
    pub fn new(epsilon_m: f64) -> Self {
        StatsAccumulator {
            current: Vec::new(),
            earlier: Vec::new(),
            formation_sum_error: 0.0,
            formation: FormationStats::default(),
            formation_sum_pair: 0.0,
            loose: LooseCouplingStats {
                epsilon_m,
                ..Default::default()
            },
            in_transfer: Vec::new(),
            in_formation: Vec::new(),
            nearest_pairs: Vec::new(),
            pairs_for: Vec::new(),
        }
    }

    /// Adds one tick: the rows of every vehicle at the same time.
    pub fn add_tick(&mut self, rows: &[TelemetryRow]) {
        self.in_transfer.clear();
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
            match r.stage {
                Stage::Transfer => {
                    self.formation.samples += 1;
                    self.formation_sum_error += r.tracking_error_m;
                    self.formation.max_position_error_m =
                        self.formation.max_position_error_m.max(r.tracking_error_m);
                    self.in_transfer.push(index as u32);
                    self.in_formation.push(index as u32);
                }
                Stage::Join => self.in_formation.push(index as u32),
                Stage::ServeA | Stage::ServeB => {
                    self.loose.serve_samples += 1;
                    if r.tracking_error_m <= self.loose.epsilon_m {
                        self.loose.within_epsilon += 1;
                    }
                }
                _ => {}
            }
        }
        let (formation, sum_pair) = (&mut self.formation, &mut self.formation_sum_pair);
        if self.in_transfer.len() <= ALL_PAIRS_UP_TO {
            // Relative distance error between every pair in transfer: |‖p_i − p_j‖ − ‖vp_i − vp_j‖|.
            for (k, &i) in self.in_transfer.iter().enumerate() {
                for &j in &self.in_transfer[k + 1..] {
                    Self::add_pair(formation, sum_pair, &rows[i as usize], &rows[j as usize]);
                }
            }
        } else {
            let members = &self.in_formation;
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
                let (a, b) = (
                    &rows[members[a as usize] as usize],
                    &rows[members[b as usize] as usize],
                );
                if a.stage == Stage::Transfer && b.stage == Stage::Transfer {
                    Self::add_pair(formation, sum_pair, a, b);
                }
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

    /// Adds the relative distance error of the pair (`a`, `b`) to `formation` and `sum_pair`.
    fn add_pair(
        formation: &mut FormationStats,
        sum_pair: &mut f64,
        a: &TelemetryRow,
        b: &TelemetryRow,
    ) {
        // The two roots side by side, which the compiler issues as one instruction where the
        // target has it: a large formation takes sixteen per vehicle and tick here, and they
        // queue for the one unit that also divides. (norm() is norm_squared().sqrt().)
        let squares = [
            (vec2(a.x_m, a.y_m) - vec2(b.x_m, b.y_m)).norm_squared(),
            (vec2(a.vp_x_m, a.vp_y_m) - vec2(b.vp_x_m, b.vp_y_m)).norm_squared(),
        ];
        let [actual, desired] = squares.map(f64::sqrt);
        let e = (actual - desired).abs();
        formation.pair_samples += 1;
        *sum_pair += e;
        formation.max_relative_distance_error_m = formation.max_relative_distance_error_m.max(e);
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
        let mut f = self.formation;
        if f.samples > 0 {
            f.mean_position_error_m = self.formation_sum_error / f.samples as f64;
        }
        if f.pair_samples > 0 {
            f.mean_relative_distance_error_m = self.formation_sum_pair / f.pair_samples as f64;
        }
        f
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

    /// The relative distance errors of a tick by their definition, brute force: every
    /// pair in transfer up to [`ALL_PAIRS_UP_TO`], else each formation member's
    /// [`NEAREST_SLOTS`] nearest members by desired position, pairs with both in transfer.
    fn pair_errors_brute_force(rows: &[TelemetryRow]) -> Vec<f64> {
        let error = |a: &TelemetryRow, b: &TelemetryRow| {
            let actual = (vec2(a.x_m, a.y_m) - vec2(b.x_m, b.y_m)).norm();
            let desired = (vec2(a.vp_x_m, a.vp_y_m) - vec2(b.vp_x_m, b.vp_y_m)).norm();
            (actual - desired).abs()
        };
        let transfer: Vec<&TelemetryRow> =
            rows.iter().filter(|r| r.stage == Stage::Transfer).collect();
        let mut pairs = Vec::new();
        if transfer.len() <= ALL_PAIRS_UP_TO {
            for (k, a) in transfer.iter().enumerate() {
                for b in &transfer[k + 1..] {
                    pairs.push((*a, *b));
                }
            }
        } else {
            let members: Vec<&TelemetryRow> = rows
                .iter()
                .filter(|r| matches!(r.stage, Stage::Join | Stage::Transfer))
                .collect();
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
            pairs.extend(
                chosen
                    .into_iter()
                    .map(|(i, j)| (members[i], members[j]))
                    .filter(|(a, b)| a.stage == Stage::Transfer && b.stage == Stage::Transfer),
            );
        }
        pairs.iter().map(|(a, b)| error(a, b)).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// A fleet joining its formation one vehicle at a time, small and large (the nearest-slot
        /// pairs), with vehicles outside it: the pair statistics equal the brute force.
        #[test]
        fn relative_distance_errors_equal_their_definition_while_a_fleet_joins(
            vehicles in prop_oneof![2usize..40, 65usize..160],
            seed in 0u64..1000,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let slots: Vec<(f64, f64)> = (0..vehicles)
                .map(|_| (rng.gen_range(0.0..3_000.0), rng.gen_range(0.0..3_000.0)))
                .collect();
            let mut stats = StatsAccumulator::new(10.0);
            let (mut samples, mut sum, mut max) = (0, 0.0, 0.0_f64);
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
                            ..TelemetryRow::blank(tick as f64, v as u32, stage_of[v])
                        }
                    })
                    .collect();
                stats.add_tick(&rows);
                for e in pair_errors_brute_force(&rows) {
                    samples += 1;
                    sum += e;
                    max = max.max(e);
                }
            }
            let f = stats.formation();
            prop_assert_eq!(f.pair_samples, samples);
            prop_assert_eq!(f.max_relative_distance_error_m, max);
            if samples > 0 {
                prop_assert_eq!(f.mean_relative_distance_error_m, sum / samples as f64);
            }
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
