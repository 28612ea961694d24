//! Statistics over telemetry, accumulated tick by tick (so that nothing needs the whole run in
//! memory): per-stage tracking error and lateral acceleration (the paper's Table 5), formation
//! error over the transfer (Fig. 10), and the loose-coupling condition of eq. 2 while serving.
use crate::core::geometry::vec2;
use crate::core::mission::Stage;
use crate::output::telemetry::TelemetryRow;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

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
    stages: BTreeMap<(u32, Stage), StageAccumulator>,
    formation_sum_error: f64,
    formation: FormationStats,
    formation_sum_pair: f64,
    loose: LooseCouplingStats,
    transfer_rows: Vec<TelemetryRow>,
}

impl StatsAccumulator {
    pub fn new(epsilon_m: f64) -> Self {
        StatsAccumulator {
            stages: BTreeMap::new(),
            formation_sum_error: 0.0,
            formation: FormationStats::default(),
            formation_sum_pair: 0.0,
            loose: LooseCouplingStats {
                epsilon_m,
                ..Default::default()
            },
            transfer_rows: Vec::new(),
        }
    }

    /// Adds one tick: the rows of every vehicle at the same time.
    pub fn add_tick(&mut self, rows: &[TelemetryRow]) {
        self.transfer_rows.clear();
        for r in rows {
            let acc = self
                .stages
                .entry((r.vehicle, r.stage))
                .or_insert_with(|| StageAccumulator {
                    t_start_s: r.t_s,
                    ..Default::default()
                });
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
                    self.transfer_rows.push(*r);
                }
                Stage::ServeA | Stage::ServeB => {
                    self.loose.serve_samples += 1;
                    if r.tracking_error_m <= self.loose.epsilon_m {
                        self.loose.within_epsilon += 1;
                    }
                }
                _ => {}
            }
        }
        // Relative distance error between every pair in transfer: |‖p_i − p_j‖ − ‖vp_i − vp_j‖|.
        let t = &self.transfer_rows;
        for i in 0..t.len() {
            for j in i + 1..t.len() {
                let actual = (vec2(t[i].x_m, t[i].y_m) - vec2(t[j].x_m, t[j].y_m)).norm();
                let desired =
                    (vec2(t[i].vp_x_m, t[i].vp_y_m) - vec2(t[j].vp_x_m, t[j].vp_y_m)).norm();
                let e = (actual - desired).abs();
                self.formation.pair_samples += 1;
                self.formation_sum_pair += e;
                self.formation.max_relative_distance_error_m =
                    self.formation.max_relative_distance_error_m.max(e);
            }
        }
    }

    pub fn stages(&self) -> Vec<StageStats> {
        self.stages
            .iter()
            .map(|(&(vehicle, stage), a)| StageStats {
                vehicle,
                name: stage.name().to_string(),
                t_start_s: a.t_start_s,
                t_end_s: a.t_end_s,
                samples: a.samples,
                mean_tracking_error_m: a.sum_error / a.samples as f64,
                max_tracking_error_m: a.max_error,
                mean_lateral_accel_mps2: a.sum_abs_accel / a.samples as f64,
                max_lateral_accel_mps2: a.max_abs_accel,
            })
            .collect()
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
