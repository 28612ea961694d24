//! Run scoping: every iceoryx2 name of a fleet carries its run id, so that two fleets on one
//! machine (two launches, a test suite running in parallel) never see each other.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::SemanticString;
use iceoryx2::prelude::{Config, FileName};

use super::error::{IpcError, Result};

/// Longest accepted run id; keeps node names (`uavbs/{run}/{role}`) far below iceoryx2's 128.
pub const MAX_RUN_ID_LEN: usize = 32;
/// Longest accepted role name.
pub const MAX_ROLE_LEN: usize = 64;
/// Longest accepted channel name; keeps service names far below iceoryx2's 255.
pub const MAX_CHANNEL_LEN: usize = 128;

/// The run a process belongs to. Builds the service name `uavbs/{run_id}/{channel}` and the node
/// name `uavbs/{run_id}/{role}`.
///
/// `/` separates the parts, and is forbidden inside run ids and role names, so that the node-name
/// prefix `uavbs/{run_id}/` identifies the run without ambiguity (run `a` never matches run `a-b`).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunScope {
    run_id: String,
}

impl RunScope {
    /// Validates `run_id`: 1..=32 characters out of `A-Z a-z 0-9 _ - .`.
    pub fn new(run_id: impl Into<String>) -> Result<Self> {
        let run_id = run_id.into();
        check_token("run id", &run_id, MAX_RUN_ID_LEN)?;
        Ok(Self { run_id })
    }

    /// A scope with a fresh id from [`new_run_id`].
    pub fn fresh() -> Self {
        Self {
            run_id: new_run_id(),
        }
    }

    /// The run id as given.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// `uavbs/{run_id}/{channel}` after validating `channel`: 1..=128 characters out of
    /// `A-Z a-z 0-9 _ - .` and `/` between non-empty segments.
    pub fn service_name(&self, channel: &str) -> Result<String> {
        check_channel(channel)?;
        Ok(format!("uavbs/{}/{channel}", self.run_id))
    }

    /// `uavbs/{run_id}/{role}` after validating `role` like a run id (at most 64 characters).
    pub fn node_name(&self, role: &str) -> Result<String> {
        check_token("role name", role, MAX_ROLE_LEN)?;
        Ok(format!("{}{role}", self.node_prefix()))
    }

    /// The prefix that every node name of this run starts with.
    pub fn node_prefix(&self) -> String {
        format!("uavbs/{}/", self.run_id)
    }

    /// The iceoryx2 file prefix of this run, `uavbs_{run_id}_` (instead of iceoryx2's `iox2_`).
    /// Every shared-memory object, socket and file of the run carries it, so that a run is an
    /// iceoryx2 domain of its own: `Node::list` sees only this run's nodes (scans stay cheap),
    /// the dead-node cleanup that iceoryx2 runs on node creation never touches other fleets,
    /// and [`remove_leftovers`](Self::remove_leftovers) can tell the run's files apart.
    pub fn iceoryx_prefix(&self) -> String {
        format!("uavbs_{}_", self.run_id)
    }

    /// iceoryx2's global configuration (which reads `config/iceoryx2.toml` if present) with
    /// this run's prefix.
    pub(crate) fn iceoryx_config(&self) -> Result<Config> {
        let mut config = Config::global_config().clone();
        config.global.prefix =
            FileName::new(self.iceoryx_prefix().as_bytes()).map_err(|e| IpcError::InvalidName {
                what: "iceoryx2 prefix",
                value: self.iceoryx_prefix(),
                allowed: format!("iceoryx2 rejected it ({e:?}); use a shorter run id"),
            })?;
        // Opening a service would otherwise list every node of the run to clean up dead ones
        // (≈77 ms with 500 nodes), once per service: the plant of a 500-vehicle fleet opens
        // over a thousand.
        config.global.service.cleanup_dead_nodes_on_open = false;
        // The same list runs when a node is created or dropped: O(N) per process, O(N²) per
        // fleet (a 500-vehicle fleet took 15 s longer to start and 25 s to shut down).
        // Dead nodes of a run appear only when one of its processes is killed, and then the
        // launcher's waitpid, or a role that misses a peer, calls `Endpoint::scan_peers`.
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        Ok(config)
    }

    /// Removes every file this run left in `/dev/shm` and under iceoryx2's root directory
    /// (`/tmp/iceoryx2` unless configured otherwise), then the directories that this emptied;
    /// returns how many entries it removed. Processes killed with SIGKILL leave their resources
    /// behind until someone cleans them, and iceoryx2 never removes a domain's small
    /// management segment, so a launcher calls this once at the end of a run.
    ///
    /// Call it only when no process of the run is alive any more: it deletes the shared memory
    /// of live processes just as well.
    pub fn remove_leftovers(&self) -> std::io::Result<usize> {
        let prefix = self.iceoryx_prefix();
        let root = Config::global_config().global.root_path().to_string();
        let mut removed = 0;
        for dir in [
            std::path::PathBuf::from("/dev/shm"),
            std::path::PathBuf::from(root),
        ] {
            removed += remove_prefixed(&dir, &prefix, 0)?;
        }
        Ok(removed)
    }
}

/// Removes the files under `dir` whose names start with `prefix`, and the subdirectories that
/// held nothing else. Returns the number of removed entries; a missing `dir` counts as empty.
fn remove_prefixed(dir: &std::path::Path, prefix: &str, depth: usize) -> std::io::Result<usize> {
    // iceoryx2 nests at most `root/nodes/<node id>/file`; deeper trees are not ours.
    const MAX_DEPTH: usize = 3;
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry?;
        let path = entry.path();
        let file_type = entry.file_type()?;
        if file_type.is_dir() {
            if depth < MAX_DEPTH {
                let inner = remove_prefixed(&path, prefix, depth + 1)?;
                removed += inner;
                // Only directories that held files of this run and are empty now: never
                // iceoryx2's shared `services`/`nodes` directories.
                if inner > 0 && depth > 0 && std::fs::remove_dir(&path).is_ok() {
                    removed += 1;
                }
            }
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            match std::fs::remove_file(&path) {
                Ok(()) => removed += 1,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e),
            }
        }
    }
    Ok(removed)
}

/// A short, filesystem-safe run id, unique per process start and call:
/// `{unix milliseconds}-{pid}-{counter}`, each in base 36 (e.g. `mbx3k2q1-1z4-0`).
pub fn new_run_id() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let millis = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    let counter = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "{}-{}-{}",
        base36(millis),
        base36(u64::from(std::process::id())),
        base36(counter)
    )
}

fn base36(mut value: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(value % 36) as usize]);
        value /= 36;
        if value == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).expect("base-36 digits are ASCII")
}

fn is_token_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')
}

fn check_token(what: &'static str, value: &str, max_len: usize) -> Result<()> {
    let allowed = || format!("use 1 to {max_len} characters out of A-Z a-z 0-9 _ - . (no '/')");
    if value.is_empty() || value.len() > max_len || !value.chars().all(is_token_char) {
        return Err(IpcError::InvalidName {
            what,
            value: value.to_owned(),
            allowed: allowed(),
        });
    }
    Ok(())
}

fn check_channel(channel: &str) -> Result<()> {
    let valid = !channel.is_empty()
        && channel.len() <= MAX_CHANNEL_LEN
        && channel
            .split('/')
            .all(|segment| !segment.is_empty() && segment.chars().all(is_token_char));
    if !valid {
        return Err(IpcError::InvalidName {
            what: "channel name",
            value: channel.to_owned(),
            allowed: format!(
                "use 1 to {MAX_CHANNEL_LEN} characters out of A-Z a-z 0-9 _ - . with '/' only between non-empty segments (e.g. \"vp/updates\")"
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_the_run_id() {
        let scope = RunScope::new("r1").unwrap();
        assert_eq!(
            scope.service_name("vp/updates").unwrap(),
            "uavbs/r1/vp/updates"
        );
        assert_eq!(scope.node_name("vehicle-3").unwrap(), "uavbs/r1/vehicle-3");
        assert!(scope
            .node_name("vehicle-3")
            .unwrap()
            .starts_with(&scope.node_prefix()));
    }

    #[test]
    fn prefix_of_one_run_does_not_match_a_longer_run_id() {
        let short = RunScope::new("a").unwrap();
        let long = RunScope::new("a-b").unwrap();
        assert!(!long
            .node_name("x")
            .unwrap()
            .starts_with(&short.node_prefix()));
    }

    #[test]
    fn bad_names_are_rejected_with_the_rule() {
        for bad in ["", "a/b", "a b", &"x".repeat(33), "ü"] {
            let err = RunScope::new(bad).unwrap_err();
            assert!(err.to_string().contains("run id"), "{err}");
        }
        let scope = RunScope::new("r").unwrap();
        for bad in ["", "/a", "a/", "a//b", "a b", &"x".repeat(129)] {
            let err = scope.service_name(bad).unwrap_err();
            assert!(err.to_string().contains("channel name"), "{err}");
        }
        assert!(scope.node_name("a/b").is_err());
    }

    #[test]
    fn fresh_run_ids_are_valid_and_distinct() {
        let ids: Vec<String> = (0..100).map(|_| new_run_id()).collect();
        for id in &ids {
            RunScope::new(id.clone()).unwrap();
        }
        let mut unique = ids.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), ids.len());
    }

    #[test]
    fn iceoryx_cleanup_scans_are_off() {
        // Each of them lists every node of the run: O(N²) per fleet (see iceoryx_config).
        let config = RunScope::new("r").unwrap().iceoryx_config().unwrap();
        assert!(!config.global.service.cleanup_dead_nodes_on_open);
        assert!(!config.global.node.cleanup_dead_nodes_on_creation);
        assert!(!config.global.node.cleanup_dead_nodes_on_destruction);
        assert_eq!(config.global.prefix.as_bytes(), b"uavbs_r_");
    }

    #[test]
    fn base36_round_trips() {
        for value in [0u64, 1, 35, 36, 1295, 1296, u64::MAX] {
            assert_eq!(u64::from_str_radix(&base36(value), 36).unwrap(), value);
        }
    }
}
