//! Two files of the run directory besides telemetry and summary:
//! - `messages.csv`: every coordination message, written when the run ends (each process of a
//!   fleet writes its own under `processes/`, and the launcher merges them);
//! - `events.jsonl`: each assignment and each fault as it happens, one JSON object a line,
//!   appended and flushed at once, so that a viewer following the run (`uavbs run
//!   --foxglove`) shows it then; summary.json holds their final form.
use crate::engine::accounting::message_log::{parse_csv_line, write_csv, MessageLog};
use crate::engine::faults::FaultRecord;
use crate::roles::coordinator::AssignmentEvent;
use serde::Serialize;
use std::io::{self, BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes `log` (sorted first) as the messages.csv at `path`, ticks as seconds of `dt_s`;
/// replaced whole, like the run's other rewritten files.
pub fn write_messages(path: &Path, log: &mut MessageLog, dt_s: f64) -> io::Result<()> {
    log.sort();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let file = tempfile::Builder::new()
        .prefix(".")
        .suffix(".tmp")
        .tempfile_in(dir)?;
    let mut out = BufWriter::new(file);
    write_csv(&mut out, log.records(), dt_s)?;
    let file = out.into_inner().map_err(|e| e.into_error())?;
    file.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Reads a messages.csv into a log of at most `max_rows` records (its `left_out` counts the
/// rest); a line that does not parse is an error naming the file, the line and the column.
pub fn read_messages(path: &Path, dt_s: f64, max_rows: u64) -> io::Result<MessageLog> {
    let file = std::fs::File::open(path)?;
    let mut log = MessageLog::new(max_rows);
    for (n, line) in io::BufReader::new(file).lines().enumerate() {
        let line = line?;
        if n == 0 || line.is_empty() {
            continue;
        }
        let record = parse_csv_line(&line, dt_s).map_err(|e| {
            io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{} line {}: {e}", path.display(), n + 1),
            )
        })?;
        log.push(record);
    }
    Ok(log)
}

/// One line of events.jsonl: `{"event": "assignment", …}` with summary.json's fields of an
/// assignment, or `{"event": "fault", …}` with those of a fault as it was first recorded.
#[derive(Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum RunEvent<'a> {
    Assignment(&'a AssignmentEvent),
    Fault(&'a FaultRecord),
}

/// Appends each new assignment and fault to events.jsonl as it happens. Several processes
/// may append to one file: each line goes out in one `write` on a file opened for appending,
/// so lines never interleave. A failed write is reported once, then the journal goes quiet
/// (summary.json still gets everything).
#[derive(Debug)]
pub struct EventJournal {
    path: PathBuf,
    file: Option<std::fs::File>,
    assignments: usize,
    faults: usize,
    failed: bool,
}

impl EventJournal {
    pub fn new(path: PathBuf) -> EventJournal {
        EventJournal {
            path,
            file: None,
            assignments: 0,
            faults: 0,
            failed: false,
        }
    }

    /// Counts the first `n` assignments as written (by a process this one replaces).
    pub fn skip_assignments(&mut self, n: usize) {
        self.assignments = self.assignments.max(n);
    }

    /// Appends the assignments past the ones already written (the list only grows).
    pub fn catch_up_assignments(&mut self, assignments: &[AssignmentEvent]) {
        while self.assignments < assignments.len() {
            let event = RunEvent::Assignment(&assignments[self.assignments]);
            self.append(&event);
            self.assignments += 1;
        }
    }

    /// Appends the faults past the ones already written (the log only grows; a record
    /// completed later keeps the form it was first written in).
    pub fn catch_up_faults(&mut self, faults: &[FaultRecord]) {
        while self.faults < faults.len() {
            let event = RunEvent::Fault(&faults[self.faults]);
            self.append(&event);
            self.faults += 1;
        }
    }

    fn append(&mut self, event: &RunEvent) {
        if self.failed {
            return;
        }
        let mut line = serde_json::to_vec(event).expect("events are serialisable");
        line.push(b'\n');
        let written = (|| {
            if self.file.is_none() {
                self.file = Some(
                    std::fs::OpenOptions::new()
                        .create(true)
                        .append(true)
                        .open(&self.path)?,
                );
            }
            self.file.as_mut().expect("opened above").write_all(&line)
        })();
        if let Err(e) = written {
            tracing::warn!(error = %e, path = %self.path.display(), "cannot append to the event journal; live viewers will see this run's events only at its end");
            self.failed = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_journal_appends_each_event_once_as_one_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        let mut journal = EventJournal::new(path.clone());
        let assignment = AssignmentEvent {
            t_s: 100.0,
            positions: vec![[0.0, 0.0]],
            slots: vec![[1.0, 2.0]],
            pairs: vec![[0, 0]],
            total_distance_m: 2.236,
            cost: 2.236,
        };
        let fault = FaultRecord {
            t_s: 200.0,
            kind: "kill".into(),
            target: "vehicle".into(),
            id: Some(2),
            detected_after_ms: None,
            recovered_after_s: None,
            detail: String::new(),
        };
        journal.catch_up_assignments(std::slice::from_ref(&assignment));
        journal.catch_up_assignments(std::slice::from_ref(&assignment));
        journal.catch_up_faults(&[]);
        journal.catch_up_faults(std::slice::from_ref(&fault));
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert_eq!(lines[0]["event"], "assignment");
        assert_eq!(lines[0]["t_s"], 100.0);
        assert_eq!(lines[0]["pairs"], serde_json::json!([[0, 0]]));
        assert_eq!(lines[1]["event"], "fault");
        assert_eq!(lines[1]["id"], 2);
    }
}
