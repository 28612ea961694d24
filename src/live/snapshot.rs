//! Small periodic snapshots of what each role process has sent, for the live view:
//! `RUN_DIR/live/ROLE.json`, rewritten about every [`SNAPSHOT_EVERY`] of wall time via an
//! atomic rename (a reader never sees half a file, and the writer never waits for a reader).
use crate::core::link::LinkModel;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often a role process rewrites its snapshot.
pub const SNAPSHOT_EVERY: Duration = Duration::from_millis(500);

/// The folder of the snapshots in a run directory.
pub fn live_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("live")
}

/// What one role process has sent so far.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveSnapshot {
    /// `plant`, `coordinator` or `vehicle-ID`.
    pub role: String,
    /// Simulated time of the tick the counts go up to, s.
    pub t_s: f64,
    /// Messages sent per class (by class name).
    pub sent: BTreeMap<String, u64>,
    /// What the radio did with the messages this process offered to it, by kind of link
    /// (`downlink`, `uplink`, `peer`); empty with ideal links (no radio).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub links: BTreeMap<String, LiveLinkCounts>,
}

/// A kind of link's counts so far (docs/links.md, "What is counted").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LiveLinkCounts {
    pub offered: u64,
    pub delivered: u64,
    pub lost: u64,
    pub queue_dropped: u64,
}

impl LiveLinkCounts {
    /// Offered, but neither delivered, lost nor dropped yet: on the air or in the queue.
    pub fn in_flight(&self) -> u64 {
        self.offered
            .saturating_sub(self.delivered + self.lost + self.queue_dropped)
    }

    fn add(&mut self, other: &LiveLinkCounts) {
        self.offered += other.offered;
        self.delivered += other.delivered;
        self.lost += other.lost;
        self.queue_dropped += other.queue_dropped;
    }
}

/// The counts of every kind of link a radio model has carried.
pub fn link_counts(model: &LinkModel) -> BTreeMap<String, LiveLinkCounts> {
    model
        .summary()
        .into_iter()
        .map(|(kind, c)| {
            (
                kind,
                LiveLinkCounts {
                    offered: c.offered,
                    delivered: c.delivered,
                    lost: c.lost,
                    queue_dropped: c.queue_dropped,
                },
            )
        })
        .collect()
}

/// The fleet's link counts: every process's, summed by kind (each process counts the messages
/// it offered, so nothing is counted twice — the launcher merges summary.json's the same way).
pub fn fleet_link_counts<'a>(
    snapshots: impl IntoIterator<Item = &'a LiveSnapshot>,
) -> BTreeMap<String, LiveLinkCounts> {
    let mut total: BTreeMap<String, LiveLinkCounts> = BTreeMap::new();
    for s in snapshots {
        for (kind, c) in &s.links {
            total.entry(kind.clone()).or_default().add(c);
        }
    }
    total
}

impl LiveSnapshot {
    pub fn of(role: &str, t_s: f64, ledger: &Ledger, links: Option<&LinkModel>) -> LiveSnapshot {
        LiveSnapshot {
            links: links.map(link_counts).unwrap_or_default(),
            role: role.to_string(),
            t_s,
            sent: MessageClass::ALL
                .iter()
                .map(|&c| (c.name().to_string(), ledger.get(c).count))
                .collect(),
        }
    }

    /// The vehicle id of a `vehicle-ID` snapshot.
    pub fn vehicle(&self) -> Option<u32> {
        self.role.strip_prefix("vehicle-")?.parse().ok()
    }

    /// All messages sent.
    pub fn total(&self) -> u64 {
        self.sent.values().sum()
    }
}

/// Rewrites one role's snapshot at most every [`SNAPSHOT_EVERY`]; `tick` costs one clock
/// read when nothing is due.
pub struct LiveWriter {
    path: PathBuf,
    role: String,
    last: Option<Instant>,
    /// A failed write is reported once, then the writer goes quiet (the view is optional).
    failed: bool,
}

impl LiveWriter {
    pub fn new(run_dir: &Path, role: &str) -> LiveWriter {
        LiveWriter {
            path: live_dir(run_dir).join(format!("{role}.json")),
            role: role.to_string(),
            last: None,
            failed: false,
        }
    }

    /// Writes the snapshot if one is due, with the counts of the process's radio if it has one.
    pub fn tick(&mut self, t_s: f64, ledger: &Ledger, links: Option<&LinkModel>) {
        if self.failed || self.last.is_some_and(|t| t.elapsed() < SNAPSHOT_EVERY) {
            return;
        }
        self.last = Some(Instant::now());
        if let Err(e) = self.write(&LiveSnapshot::of(&self.role, t_s, ledger, links)) {
            tracing::warn!(error = %e, path = %self.path.display(), "cannot write the live snapshot; the live view will miss this process");
            self.failed = true;
        }
    }

    fn write(&self, snapshot: &LiveSnapshot) -> std::io::Result<()> {
        std::fs::create_dir_all(self.path.parent().expect("snapshot paths have a parent"))?;
        crate::output::atomic::write_atomically(
            &self.path,
            &serde_json::to_vec(snapshot).expect("snapshots serialise"),
        )
    }
}

/// Every snapshot in the run directory, by role (unreadable ones skipped).
pub fn read_snapshots(run_dir: &Path) -> BTreeMap<String, LiveSnapshot> {
    let Ok(entries) = std::fs::read_dir(live_dir(run_dir)) else {
        return BTreeMap::new();
    };
    entries
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| std::fs::read(e.path()).ok())
        .filter_map(|b| serde_json::from_slice::<LiveSnapshot>(&b).ok())
        .map(|s| (s.role.clone(), s))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshots_round_trip_and_are_rate_limited() {
        let dir = tempfile::tempdir().unwrap();
        let mut ledger = Ledger::default();
        ledger.count(MessageClass::SensorActuator, 10);
        let mut w = LiveWriter::new(dir.path(), "vehicle-4");
        w.tick(1.0, &ledger, None);
        ledger.count(MessageClass::SensorActuator, 10);
        // Too soon: the file still holds the first count.
        w.tick(1.1, &ledger, None);
        let all = read_snapshots(dir.path());
        let s = &all["vehicle-4"];
        assert_eq!(
            (s.t_s, s.sent["sensor_actuator"], s.vehicle()),
            (1.0, 1, Some(4))
        );
        assert_eq!(s.total(), 1);
        assert!(s.links.is_empty(), "no radio, no link counts");
        assert!(!live_dir(dir.path()).join("vehicle-4.json.tmp").exists());
    }
}
