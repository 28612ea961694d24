//! The live view's model, as pure functions of what the run directory holds: the latest row of
//! every vehicle from a telemetry tail, the fleet's stage, and message rates from successive
//! snapshots. No I/O here ([`Dashboard::refresh`] in `mod.rs` does it).
use super::snapshot::{fleet_link_counts, LiveLinkCounts, LiveSnapshot};
use crate::output::tail::LiveRow;
use std::collections::{BTreeMap, VecDeque};

/// Positions kept per vehicle for its trail on the map.
pub const TRAIL_POINTS: usize = 400;

/// The row of the latest tick of each vehicle (on equal times the later row wins).
pub fn latest_per_vehicle(rows: &[LiveRow]) -> BTreeMap<u32, LiveRow> {
    let mut latest: BTreeMap<u32, LiveRow> = BTreeMap::new();
    for r in rows {
        match latest.get(&r.vehicle) {
            Some(old) if old.t_s > r.t_s => {}
            _ => {
                latest.insert(r.vehicle, r.clone());
            }
        }
    }
    latest
}

/// The stage most vehicles that are still flying their own laws are in (ties: the first in
/// name order); "-" with no vehicle.
pub fn fleet_stage(latest: &BTreeMap<u32, LiveRow>) -> String {
    let mut votes: BTreeMap<&str, usize> = BTreeMap::new();
    for r in latest.values().filter(|r| r.status == "ok") {
        *votes.entry(r.stage.as_str()).or_default() += 1;
    }
    if votes.is_empty() {
        for r in latest.values() {
            *votes.entry(r.stage.as_str()).or_default() += 1;
        }
    }
    let best = votes.values().copied().max().unwrap_or(0);
    votes
        .into_iter()
        .find(|&(_, n)| n == best && n > 0)
        .map_or_else(|| "-".to_string(), |(s, _)| s.to_string())
}

/// Messages per simulated second between two snapshots of one process (None: no simulated
/// time passed, e.g. the same snapshot read twice).
pub fn rate(before: &LiveSnapshot, after: &LiveSnapshot, class: Option<&str>) -> Option<f64> {
    let dt = after.t_s - before.t_s;
    if dt <= 0.0 {
        return None;
    }
    let count = |s: &LiveSnapshot| match class {
        Some(c) => s.sent.get(c).copied().unwrap_or(0),
        None => s.total(),
    };
    Some(count(after).saturating_sub(count(before)) as f64 / dt)
}

/// Everything the dashboard shows, updated from successive reads of the run directory.
#[derive(Debug, Clone, Default)]
pub struct Dashboard {
    pub scenario: String,
    /// Planned mission length, s (0: unknown).
    pub total_s: f64,
    /// Realtime speed-up the run was started with, if known.
    pub speed: Option<f64>,
    /// The formation centre's path (from the plant's first summary.json).
    pub group_path: Vec<[f64; 2]>,
    /// Simulated time of the newest row.
    pub t_s: f64,
    pub stage: String,
    pub vehicles: BTreeMap<u32, LiveRow>,
    pub trails: BTreeMap<u32, VecDeque<(f64, f64)>>,
    /// The snapshot each rate was last measured from, by role.
    baseline: BTreeMap<String, LiveSnapshot>,
    /// Messages sent per simulated second, by role (`vehicle-3`, `coordinator`, `plant`).
    pub role_rates: BTreeMap<String, f64>,
    /// The latest rate of each role by class.
    role_class_rates: BTreeMap<String, BTreeMap<String, f64>>,
    /// Messages per simulated second, by class, whole fleet (the sum over the roles).
    pub class_rates: BTreeMap<String, f64>,
    /// What the radio did so far, by kind of link, the whole fleet (empty with ideal links).
    pub link_counts: BTreeMap<String, LiveLinkCounts>,
    /// The run is over (the launcher marked fleet.json finished).
    pub finished: bool,
    /// Where the last refresh stopped reading telemetry.csv.
    pub(crate) tail: crate::output::tail::TailReader,
}

impl Dashboard {
    /// Takes in a new telemetry tail and the current snapshots.
    pub fn update(&mut self, rows: &[LiveRow], snapshots: &BTreeMap<String, LiveSnapshot>) {
        for r in rows {
            if self
                .vehicles
                .get(&r.vehicle)
                .is_some_and(|old| old.t_s >= r.t_s)
            {
                continue;
            }
            let trail = self.trails.entry(r.vehicle).or_default();
            trail.push_back((r.x_m, r.y_m));
            while trail.len() > TRAIL_POINTS {
                trail.pop_front();
            }
            self.vehicles.insert(r.vehicle, r.clone());
        }
        self.t_s = self
            .vehicles
            .values()
            .map(|r| r.t_s)
            .fold(self.t_s, f64::max);
        self.stage = fleet_stage(&self.vehicles);
        for (role, now) in snapshots {
            match self.baseline.get(role) {
                None => {
                    self.baseline.insert(role.clone(), now.clone());
                }
                Some(before) => {
                    // A snapshot that did not move on keeps the rates last measured from it
                    // (the processes rewrite theirs at their own moments).
                    if let Some(r) = rate(before, now, None) {
                        self.role_rates.insert(role.clone(), r);
                        let by_class = now
                            .sent
                            .keys()
                            .map(|c| (c.clone(), rate(before, now, Some(c)).unwrap_or(0.0)))
                            .collect();
                        self.role_class_rates.insert(role.clone(), by_class);
                        self.baseline.insert(role.clone(), now.clone());
                    }
                }
            }
        }
        // A vehicle the plant flies on its failsafe has no controller process: it sends nothing,
        // whatever the dead process's last snapshot says. A restarted one measures afresh.
        for (id, row) in &self.vehicles {
            if row.status != "ok" {
                let role = format!("vehicle-{id}");
                self.role_rates.remove(&role);
                self.role_class_rates.remove(&role);
                self.baseline.remove(&role);
            }
        }
        let mut class_rates: BTreeMap<String, f64> = BTreeMap::new();
        for by_class in self.role_class_rates.values() {
            for (class, r) in by_class {
                *class_rates.entry(class.clone()).or_default() += r;
            }
        }
        self.class_rates = class_rates;
        // Counts, not rates: a dead process's last snapshot still says what it offered.
        self.link_counts = fleet_link_counts(snapshots.values());
    }

    /// Messages per simulated second sent by vehicle `id`.
    pub fn vehicle_rate(&self, id: u32) -> Option<f64> {
        self.role_rates.get(&format!("vehicle-{id}")).copied()
    }

    /// Fraction of the planned mission flown, in [0, 1].
    pub fn fraction(&self) -> f64 {
        if self.total_s > 0.0 {
            (self.t_s / self.total_s).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_s: f64, vehicle: u32, stage: &str, status: &str) -> LiveRow {
        LiveRow {
            t_s,
            vehicle,
            stage: stage.into(),
            x_m: t_s * 10.0,
            y_m: vehicle as f64,
            vp_x_m: 0.0,
            vp_y_m: 0.0,
            tracking_error_m: t_s,
            status: status.into(),
        }
    }

    fn snap(role: &str, t_s: f64, coordination: u64, sensor: u64) -> LiveSnapshot {
        LiveSnapshot {
            role: role.into(),
            t_s,
            sent: [
                ("coordination".to_string(), coordination),
                ("sensor_actuator".to_string(), sensor),
            ]
            .into_iter()
            .collect(),
            links: BTreeMap::new(),
        }
    }

    #[test]
    fn link_counts_are_every_process_summed_by_kind() {
        let counts = |offered, delivered, lost, queue_dropped| LiveLinkCounts {
            offered,
            delivered,
            lost,
            queue_dropped,
        };
        let mut coordinator = snap("coordinator", 4.0, 6, 0);
        coordinator.links = [
            ("downlink".to_string(), counts(10, 7, 2, 0)),
            ("uplink".to_string(), counts(20, 15, 4, 0)),
        ]
        .into_iter()
        .collect();
        let mut vehicle = snap("vehicle-1", 4.0, 0, 8);
        vehicle.links = [("peer".to_string(), counts(8, 5, 1, 2))]
            .into_iter()
            .collect();
        let mut other = snap("vehicle-2", 4.0, 0, 8);
        other.links = [("peer".to_string(), counts(4, 2, 1, 0))]
            .into_iter()
            .collect();
        let snaps: BTreeMap<String, LiveSnapshot> = [coordinator, vehicle, other]
            .into_iter()
            .map(|s| (s.role.clone(), s))
            .collect();
        let mut d = Dashboard::default();
        d.update(&[], &snaps);
        assert_eq!(d.link_counts["downlink"], counts(10, 7, 2, 0));
        assert_eq!(d.link_counts["uplink"], counts(20, 15, 4, 0));
        assert_eq!(d.link_counts["peer"], counts(12, 7, 2, 2));
        assert_eq!(d.link_counts["peer"].in_flight(), 1);
        // A process killed afterwards keeps what it counted: its snapshot stays.
        d.update(&[row(5.0, 1, "lost", "failsafe")], &snaps);
        assert_eq!(d.link_counts["peer"].offered, 12);
        d.update(&[], &BTreeMap::new());
        assert!(d.link_counts.is_empty(), "no snapshots, no counts");
    }

    #[test]
    fn the_latest_row_of_each_vehicle_wins() {
        let rows = vec![
            row(1.0, 0, "start", "ok"),
            row(2.0, 0, "transit", "ok"),
            row(1.5, 1, "start", "ok"),
            row(1.0, 0, "start", "ok"),
        ];
        let latest = latest_per_vehicle(&rows);
        assert_eq!(latest.len(), 2);
        assert_eq!(
            (latest[&0].t_s, latest[&0].stage.as_str()),
            (2.0, "transit")
        );
        assert_eq!(latest[&1].t_s, 1.5);
    }

    #[test]
    fn the_fleet_stage_is_the_majority_of_the_flying_vehicles() {
        let latest = latest_per_vehicle(&[
            row(1.0, 0, "transit", "ok"),
            row(1.0, 1, "serve_a", "ok"),
            row(1.0, 2, "serve_a", "ok"),
            row(1.0, 3, "start", "failsafe"),
            row(1.0, 4, "start", "failsafe"),
            row(1.0, 5, "start", "lost"),
        ]);
        assert_eq!(fleet_stage(&latest), "serve_a");
        let down = latest_per_vehicle(&[row(1.0, 3, "start", "failsafe")]);
        assert_eq!(fleet_stage(&down), "start");
        assert_eq!(fleet_stage(&BTreeMap::new()), "-");
    }

    #[test]
    fn rates_are_counts_over_simulated_time_between_snapshots() {
        let a = snap("vehicle-2", 10.0, 3, 100);
        let b = snap("vehicle-2", 12.0, 5, 120);
        assert_eq!(rate(&a, &b, None), Some(11.0));
        assert_eq!(rate(&a, &b, Some("coordination")), Some(1.0));
        assert_eq!(rate(&a, &b, Some("clock")), Some(0.0));
        assert_eq!(rate(&b, &b, None), None);
    }

    #[test]
    fn the_dashboard_follows_rows_and_snapshots() {
        let mut d = Dashboard::default();
        let mut snaps = BTreeMap::new();
        snaps.insert("vehicle-0".to_string(), snap("vehicle-0", 1.0, 0, 10));
        snaps.insert("coordinator".to_string(), snap("coordinator", 1.0, 6, 0));
        d.update(
            &[row(1.0, 0, "start", "ok"), row(1.0, 1, "start", "ok")],
            &snaps,
        );
        assert_eq!(
            (d.t_s, d.stage.as_str(), d.vehicles.len()),
            (1.0, "start", 2)
        );
        assert!(d.role_rates.is_empty(), "one snapshot is no rate yet");
        snaps.insert("vehicle-0".to_string(), snap("vehicle-0", 3.0, 0, 30));
        snaps.insert("coordinator".to_string(), snap("coordinator", 3.0, 12, 0));
        // A stale row (older than the one shown) does not move the vehicle back.
        d.update(
            &[row(0.5, 0, "start", "ok"), row(3.0, 0, "transit", "ok")],
            &snaps,
        );
        assert_eq!(d.vehicle_rate(0), Some(10.0));
        assert_eq!(d.class_rates["coordination"], 3.0);
        assert_eq!(d.class_rates["sensor_actuator"], 10.0);
        assert_eq!(d.trails[&0].len(), 2);
        assert_eq!(d.vehicles[&0].t_s, 3.0);
        // Nothing new: the rates stay.
        d.update(&[], &snaps);
        assert_eq!(d.class_rates["sensor_actuator"], 10.0);
        // Only the coordinator moved on: the vehicle's last rate still counts in the sum.
        snaps.insert("coordinator".to_string(), snap("coordinator", 5.0, 20, 0));
        d.update(&[], &snaps);
        assert_eq!(d.class_rates["coordination"], 4.0);
        assert_eq!(d.class_rates["sensor_actuator"], 10.0);
        d.total_s = 6.0;
        assert_eq!(d.fraction(), 0.5);
        // Vehicle 0 is killed: its last rate no longer counts, although its snapshot stays.
        d.update(&[row(4.0, 0, "lost", "failsafe")], &snaps);
        assert_eq!(d.vehicle_rate(0), None);
        assert_eq!(d.class_rates.get("sensor_actuator"), Some(&0.0));
        assert_eq!(d.class_rates["coordination"], 4.0);
        // Restarted: two snapshots of the new process make a rate again.
        snaps.insert("vehicle-0".to_string(), snap("vehicle-0", 5.0, 0, 0));
        d.update(&[row(5.0, 0, "serve_a", "ok")], &snaps);
        assert_eq!(d.vehicle_rate(0), None, "one snapshot is no rate yet");
        snaps.insert("vehicle-0".to_string(), snap("vehicle-0", 6.0, 0, 10));
        d.update(&[row(6.0, 0, "serve_a", "ok")], &snaps);
        assert_eq!(d.vehicle_rate(0), Some(10.0));
    }
}
