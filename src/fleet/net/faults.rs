//! Faults of whole hosts in a realtime fleet across hosts: a host partitioned for a while, all
//! processes of a host killed, the ground host killed and started again. [`HostFaultDriver`]
//! applies a schedule on the wall clock (simulated time / speed from the fleet's start)
//! through a [`HostControl`] — whatever owns the hosts' processes and network: the launcher's
//! testbed, or a test's — and [`fault_records`] turns what it did and what the hosts saw
//! (their `node.json`) into summary.json's `faults`, with detection and recovery times.
use super::realtime::RealtimeReport;
use crate::engine::faults::{FaultRecord, RecoveryCriteria, HOLD_S};
use crate::engine::ipc::monotonic_ns;
use crate::roles::telemetry::TelemetryRow;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

pub use crate::core::host_faults::{HostFault, HostFaultKind};

/// What the driver does to hosts: the seam to whatever owns their processes and links.
pub trait HostControl {
    type Error: std::fmt::Display;
    /// Drop every packet of `host`, both ways.
    fn partition(&mut self, host: &str) -> Result<(), Self::Error>;
    /// Undo [`partition`](Self::partition).
    fn restore(&mut self, host: &str) -> Result<(), Self::Error>;
    /// SIGKILL every process of `host`.
    fn kill(&mut self, host: &str) -> Result<(), Self::Error>;
    /// Start `host` again after a kill.
    fn restart(&mut self, host: &str) -> Result<(), Self::Error>;
}

/// One action the driver took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HostActionKind {
    Partition,
    Restore,
    Kill,
    Restart,
}

impl HostActionKind {
    pub fn name(self) -> &'static str {
        match self {
            HostActionKind::Partition => "partition",
            HostActionKind::Restore => "restore",
            HostActionKind::Kill => "kill",
            HostActionKind::Restart => "restart",
        }
    }
}

/// An action taken: its scheduled simulated time and when it was done (CLOCK_MONOTONIC).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostAction {
    pub t_s: f64,
    pub host: String,
    pub action: HostActionKind,
    pub at_ns: u64,
    /// Why it failed, if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

/// Applies a host-fault schedule on the wall clock.
#[derive(Debug)]
pub struct HostFaultDriver {
    /// Actions still to take, latest first (so the next one pops off the end).
    pending: Vec<(f64, String, HostActionKind)>,
    speed: f64,
    start: Instant,
    /// What it did, in order.
    pub actions: Vec<HostAction>,
}

impl HostFaultDriver {
    /// The driver of `schedule` for a fleet that started at `start` and flies at `speed`
    /// simulated seconds per wall second. A partition is two actions: partition and restore.
    pub fn new(schedule: &[HostFault], speed: f64, start: Instant) -> Self {
        let mut pending = Vec::new();
        for fault in schedule {
            match fault.kind {
                HostFaultKind::Partition { duration_s } => {
                    pending.push((fault.t_s, fault.host.clone(), HostActionKind::Partition));
                    pending.push((
                        fault.t_s + duration_s,
                        fault.host.clone(),
                        HostActionKind::Restore,
                    ));
                }
                HostFaultKind::Kill => {
                    pending.push((fault.t_s, fault.host.clone(), HostActionKind::Kill))
                }
                HostFaultKind::Restart => {
                    pending.push((fault.t_s, fault.host.clone(), HostActionKind::Restart))
                }
            }
        }
        pending.sort_by(|a, b| b.0.total_cmp(&a.0));
        Self {
            pending,
            speed,
            start,
            actions: Vec::new(),
        }
    }

    /// When the next action is due (None: none left).
    pub fn next_due(&self) -> Option<Instant> {
        self.pending
            .last()
            .map(|(t_s, _, _)| self.start + Duration::from_secs_f64(t_s.max(0.0) / self.speed))
    }

    /// Takes every action due by now; returns how many it took.
    pub fn apply_due(&mut self, control: &mut impl HostControl) -> usize {
        let mut taken = 0;
        while self.next_due().is_some_and(|due| due <= Instant::now()) {
            let (t_s, host, action) = self.pending.pop().expect("a due action");
            let at_ns = monotonic_ns();
            let result = match action {
                HostActionKind::Partition => control.partition(&host),
                HostActionKind::Restore => control.restore(&host),
                HostActionKind::Kill => control.kill(&host),
                HostActionKind::Restart => control.restart(&host),
            };
            let failed = result.err().map(|e| e.to_string());
            if let Some(why) = &failed {
                tracing::error!(host, action = action.name(), why, "host fault not applied");
            }
            self.actions.push(HostAction {
                t_s,
                host,
                action,
                at_ns,
                failed,
            });
            taken += 1;
        }
        taken
    }

    /// Applies the whole schedule, sleeping between actions, until it is done or `until`.
    pub fn run(&mut self, control: &mut impl HostControl, until: Instant) {
        while let Some(due) = self.next_due() {
            if due > until {
                return;
            }
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            self.apply_due(control);
        }
    }
}

/// What the hosts saw, for [`fault_records`].
pub struct HostsSeen<'a> {
    /// The ground host's name (the host of the coordinator).
    pub ground_host: &'a str,
    /// The ground host's realtime report (its view of the air hosts); for a ground host killed
    /// and restarted, the restarted one's.
    pub ground: Option<&'a RealtimeReport>,
    /// Each air host's name and realtime report (its view of the ground host).
    pub air: Vec<(&'a str, &'a RealtimeReport)>,
}

/// summary.json's `faults` entries of the host faults `actions` (restores complete their
/// partition's entry): `detected_after_ms` is the wall time from the action to the first host
/// that saw it — the ground host losing an air host's token (partition, kill), an air host
/// losing the ground host's (ground killed), an air host seeing the ground host's token again
/// (restart); `recovered_after_s` the simulated time from the action to the start of the first
/// stretch of [`HOLD_S`] in which the formation is in order (`ticks`: the merged rows of every
/// tick, in tick order; see [`crate::engine::faults`]).
pub fn fault_records<'r>(
    actions: &[HostAction],
    seen: &HostsSeen,
    criteria: &RecoveryCriteria,
    ticks: impl IntoIterator<Item = &'r [TelemetryRow]> + Clone,
) -> Vec<FaultRecord> {
    let mut records = Vec::new();
    for action in actions {
        if action.action == HostActionKind::Restore {
            continue;
        }
        let ground_host = action.host == seen.ground_host;
        let (observed, what) = match (action.action, ground_host) {
            (HostActionKind::Restart, _) => (
                first_seen(
                    seen.air.iter().map(|a| a.1),
                    &action.host,
                    "joined",
                    action.at_ns,
                ),
                "taken back",
            ),
            (_, true) => (
                first_seen(
                    seen.air.iter().map(|a| a.1),
                    &action.host,
                    "lost",
                    action.at_ns,
                ),
                "lost by the air hosts",
            ),
            (_, false) => (
                first_seen(seen.ground.into_iter(), &action.host, "lost", action.at_ns),
                "lost by the coordinator",
            ),
        };
        let mut detail = format!("host {} {}", action.host, past_tense(action.action));
        if let Some(why) = &action.failed {
            detail.push_str(&format!("; not done: {why}"));
        }
        if let Some(p) = observed {
            detail.push_str(&format!("; {what} at tick {}", p.tick));
            if !p.vehicles.is_empty() {
                detail.push_str(&format!(" (vehicles {:?})", p.vehicles));
            }
        }
        if action.action == HostActionKind::Partition {
            let restore = actions.iter().find(|r| {
                r.action == HostActionKind::Restore && r.host == action.host && r.t_s >= action.t_s
            });
            if let Some(restore) = restore {
                let back = first_seen(
                    seen.ground.into_iter(),
                    &action.host,
                    "joined",
                    restore.at_ns,
                );
                detail.push_str(&format!("; restored at {:.0} s", restore.t_s));
                if let Some(back) = back {
                    detail.push_str(&format!(
                        ", taken back at tick {} after {:.0} ms",
                        back.tick,
                        back.at_ns.saturating_sub(restore.at_ns) as f64 / 1e6
                    ));
                }
            }
        }
        records.push(FaultRecord {
            t_s: action.t_s,
            kind: match action.action {
                HostActionKind::Kill => "kill_host".into(),
                other => other.name().into(),
            },
            target: "host".into(),
            id: None,
            detected_after_ms: observed.map(|p| p.at_ns.saturating_sub(action.at_ns) as f64 / 1e6),
            recovered_after_s: recovered_after(criteria, action.t_s, ticks.clone()),
            detail,
        });
    }
    records
}

fn past_tense(action: HostActionKind) -> &'static str {
    match action {
        HostActionKind::Partition => "partitioned",
        HostActionKind::Restore => "restored",
        HostActionKind::Kill => "killed",
        HostActionKind::Restart => "restarted",
    }
}

/// The earliest record of `host`'s `change` at or after `since_ns` among `reports`.
fn first_seen<'a>(
    reports: impl Iterator<Item = &'a RealtimeReport>,
    host: &str,
    change: &str,
    since_ns: u64,
) -> Option<&'a crate::engine::net::PeerRecord> {
    reports
        .flat_map(|r| r.peers.iter())
        .filter(|p| p.host == host && p.change == change && p.at_ns >= since_ns)
        .min_by_key(|p| p.at_ns)
}

/// Simulated time from `t_s` to the start of the first stretch of [`HOLD_S`] in order that
/// begins at or after it.
fn recovered_after<'r>(
    criteria: &RecoveryCriteria,
    t_s: f64,
    ticks: impl IntoIterator<Item = &'r [TelemetryRow]>,
) -> Option<f64> {
    let mut stretch: Option<f64> = None;
    for rows in ticks {
        let Some(now) = rows.first().map(|r| r.t_s) else {
            continue;
        };
        if now < t_s {
            continue;
        }
        if criteria.in_order(rows) {
            let begun = *stretch.get_or_insert(now);
            if now - begun >= HOLD_S {
                return Some(begun - t_s);
            }
        } else {
            stretch = None;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Recorder(Vec<String>);

    impl HostControl for Recorder {
        type Error = String;
        fn partition(&mut self, host: &str) -> Result<(), String> {
            self.0.push(format!("partition {host}"));
            Ok(())
        }
        fn restore(&mut self, host: &str) -> Result<(), String> {
            self.0.push(format!("restore {host}"));
            Ok(())
        }
        fn kill(&mut self, host: &str) -> Result<(), String> {
            self.0.push(format!("kill {host}"));
            Err("no such process".into())
        }
        fn restart(&mut self, host: &str) -> Result<(), String> {
            self.0.push(format!("restart {host}"));
            Ok(())
        }
    }

    #[test]
    fn the_driver_takes_actions_in_time_order_with_partitions_restored() {
        let schedule = [
            HostFault {
                t_s: 30.0,
                host: "ground".into(),
                kind: HostFaultKind::Kill,
            },
            HostFault {
                t_s: 10.0,
                host: "air-1".into(),
                kind: HostFaultKind::Partition { duration_s: 30.0 },
            },
            HostFault {
                t_s: 35.0,
                host: "ground".into(),
                kind: HostFaultKind::Restart,
            },
        ];
        // 1000× real time: the whole schedule within 40 ms.
        let mut driver = HostFaultDriver::new(&schedule, 1000.0, Instant::now());
        let mut control = Recorder::default();
        driver.run(&mut control, Instant::now() + Duration::from_secs(10));
        assert_eq!(
            control.0,
            [
                "partition air-1",
                "kill ground",
                "restart ground",
                "restore air-1"
            ]
        );
        let times: Vec<f64> = driver.actions.iter().map(|a| a.t_s).collect();
        assert_eq!(times, [10.0, 30.0, 35.0, 40.0]);
        assert_eq!(driver.actions[1].failed.as_deref(), Some("no such process"));
        assert!(driver.actions.windows(2).all(|w| w[0].at_ns <= w[1].at_ns));
        assert_eq!(driver.next_due(), None);
    }

    fn peer(host: &str, change: &str, tick: u64, at_ns: u64) -> crate::engine::net::PeerRecord {
        crate::engine::net::PeerRecord {
            host: host.into(),
            change: change.into(),
            tick,
            t_s: tick as f64,
            at_ns,
            vehicles: vec![0, 1],
        }
    }

    #[test]
    fn records_time_detection_from_the_action_to_the_first_observer() {
        let actions = [
            HostAction {
                t_s: 100.0,
                host: "air-1".into(),
                action: HostActionKind::Partition,
                at_ns: 1_000_000_000,
                failed: None,
            },
            HostAction {
                t_s: 130.0,
                host: "air-1".into(),
                action: HostActionKind::Restore,
                at_ns: 4_000_000_000,
                failed: None,
            },
        ];
        let ground = RealtimeReport {
            peers: vec![
                // Before the partition: not its detection.
                peer("air-1", "lost", 5, 10),
                peer("air-1", "lost", 150, 3_500_000_000),
                peer("air-1", "joined", 190, 4_250_000_000),
            ],
            ..RealtimeReport::default()
        };
        let air = RealtimeReport::default();
        let seen = HostsSeen {
            ground_host: "ground",
            ground: Some(&ground),
            air: vec![("air-1", &air)],
        };
        let criteria = RecoveryCriteria {
            epsilon_m: 10.0,
            transfer_error_m: 10.0,
            serve_radius_m: 400.0,
            serve_b_radius_m: 100.0,
            assign_at_s: 0.0,
        };
        let records = fault_records(
            &actions,
            &seen,
            &criteria,
            std::iter::empty::<&[TelemetryRow]>(),
        );
        assert_eq!(records.len(), 1);
        let r = &records[0];
        assert_eq!((r.kind.as_str(), r.target.as_str()), ("partition", "host"));
        assert_eq!(r.detected_after_ms, Some(2500.0));
        assert_eq!(r.recovered_after_s, None);
        assert!(
            r.detail.contains("lost by the coordinator at tick 150"),
            "{}",
            r.detail
        );
        assert!(
            r.detail.contains("taken back at tick 190 after 250 ms"),
            "{}",
            r.detail
        );
    }
}
