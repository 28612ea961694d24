//! What each role process leaves in `RUN_DIR/processes/` for the launcher to merge.
use crate::engine::accounting::latency::LatencyBuckets;
use crate::engine::accounting::messages::Ledger;
use crate::output::summary::Summary;
use crate::roles::coordinator::AssignmentEvent;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessReport {
    pub role: String,
    /// Messages this process sent (each message is counted once, by its sender).
    pub sent: Ledger,
    /// One-way latency of the messages this process received.
    pub latency: LatencyBuckets,
    pub rejected_updates: u64,
    /// Every message this process refused, by reason (version, sender, sequence, ...).
    #[serde(default)]
    pub rejected_by_reason: crate::roles::inbox::Rejections,
    pub deadline_misses: u64,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub assignments: Vec<AssignmentEvent>,
    /// What the radio did with the coordination messages this process offered or received
    /// over it, per kind of link (non-ideal links only).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub links: std::collections::BTreeMap<String, crate::core::link::ClassLinkRecord>,
    /// Messages its radio refused as overtaken.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub links_out_of_order: u64,
    /// A vehicle's answers to neighbours gone silent (baseline strategies).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub peer_losses: Vec<crate::roles::vehicle::PeerLoss>,
    /// The plant's figures (everything it can know: telemetry statistics, energy, distance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<Summary>,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

pub fn report_path(run_dir: &Path, role: &str) -> PathBuf {
    run_dir.join("processes").join(format!("{role}.json"))
}

/// `processes/ROLE.messages.csv`: the coordination messages one process received (and those
/// its radio did not hand on), which the launcher merges into messages.csv.
pub fn messages_path(run_dir: &Path, role: &str) -> PathBuf {
    run_dir
        .join("processes")
        .join(format!("{role}.messages.csv"))
}

/// Writes a process's message log (when it kept one) for the launcher to merge.
pub fn write_process_messages(
    run_dir: &Path,
    role: &str,
    log: Option<&mut crate::engine::accounting::message_log::MessageLog>,
    dt_s: f64,
) -> std::io::Result<()> {
    match log {
        Some(log) => {
            crate::output::messages::write_messages(&messages_path(run_dir, role), log, dt_s)
        }
        None => Ok(()),
    }
}

impl ProcessReport {
    pub fn write(&self, run_dir: &Path) -> std::io::Result<()> {
        let path = report_path(run_dir, &self.role);
        std::fs::create_dir_all(path.parent().expect("report paths have a parent"))?;
        crate::output::atomic::write_atomically(
            &path,
            serde_json::to_string_pretty(self)
                .expect("reports are serialisable")
                .as_bytes(),
        )
    }

    pub fn read(run_dir: &Path, role: &str) -> std::io::Result<ProcessReport> {
        let text = std::fs::read_to_string(report_path(run_dir, role))?;
        serde_json::from_str(&text)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
    }
}
