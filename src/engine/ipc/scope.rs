//! Run scoping: every iceoryx2 name of a fleet carries its run id, so that two fleets on one
//! machine (two launches, a test suite running in parallel) never see each other.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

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
        Self { run_id: new_run_id() }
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
        return Err(IpcError::InvalidName { what, value: value.to_owned(), allowed: allowed() });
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
        assert_eq!(scope.service_name("vp/updates").unwrap(), "uavbs/r1/vp/updates");
        assert_eq!(scope.node_name("vehicle-3").unwrap(), "uavbs/r1/vehicle-3");
        assert!(scope.node_name("vehicle-3").unwrap().starts_with(&scope.node_prefix()));
    }

    #[test]
    fn prefix_of_one_run_does_not_match_a_longer_run_id() {
        let short = RunScope::new("a").unwrap();
        let long = RunScope::new("a-b").unwrap();
        assert!(!long.node_name("x").unwrap().starts_with(&short.node_prefix()));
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
    fn base36_round_trips() {
        for value in [0u64, 1, 35, 36, 1295, 1296, u64::MAX] {
            assert_eq!(u64::from_str_radix(&base36(value), 36).unwrap(), value);
        }
    }
}
