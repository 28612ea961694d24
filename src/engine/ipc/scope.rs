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
    /// this run's prefix and the fleet user's private root directory ([`private_root`]).
    pub(crate) fn iceoryx_config(&self) -> Result<Config> {
        let mut config = Config::global_config().clone();
        let root = private_root();
        config.global.set_root_path(
            &iceoryx2::prelude::Path::new(format!("{}/", root.display()).as_bytes()).map_err(
                |e| IpcError::Private {
                    path: root.display().to_string(),
                    detail: format!("iceoryx2 rejected the path ({e:?})"),
                    hint: "use a shorter TMPDIR".into(),
                },
            )?,
        );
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

    /// Makes the run's IPC files the fleet user's only, before its first node: the private root
    /// directory ([`ensure_private_root`]), and iceoryx2's per-domain management segment in
    /// `/dev/shm` (the node-id counter), which iceoryx2 itself creates read-write for everyone
    /// (`enable_global_access(true)` in its `GlobalManagementSegment`): another user who
    /// truncated it froze every later node creation of the run, because iceoryx2 waits without
    /// a timeout for a segment of size zero to grow. So it is created here first, owner-only,
    /// with the name and layout iceoryx2 0.10 uses ([`ManagementSegment`]), and iceoryx2 then
    /// opens it instead of creating it. Idempotent; every endpoint calls it, so that roles
    /// started by hand are covered too.
    pub(crate) fn make_private(&self, config: &Config) -> Result<()> {
        ensure_private_root()?;
        ManagementSegment::of(self, config).create_owner_only()
    }

    /// Removes every file this run left in `/dev/shm` and under iceoryx2's root directory
    /// (the fleet user's [`private_root`]), then the directories that this emptied;
    /// returns how many entries it removed. Processes killed with SIGKILL leave their resources
    /// behind until someone cleans them, and iceoryx2 never removes a domain's small
    /// management segment, so a launcher calls this once at the end of a run.
    ///
    /// Call it only when no process of the run is alive any more: it deletes the shared memory
    /// of live processes just as well.
    pub fn remove_leftovers(&self) -> std::io::Result<usize> {
        let prefix = self.iceoryx_prefix();
        let mut removed = 0;
        for dir in [std::path::PathBuf::from("/dev/shm"), private_root()] {
            removed += remove_prefixed(&dir, &prefix, 0)?;
        }
        Ok(removed)
    }
}

/// iceoryx2 0.10's management segment of one domain, as its `GlobalManagementSegment` lays it
/// out: POSIX shared memory named `{prefix}{type hash}_node.{version}{suffix}` holding the
/// storage header (the package version as a u64, written last: openers wait for it) and the
/// node counter (u32), 16 bytes in all. `Cargo.toml` pins iceoryx2 to this version, and
/// `tests::the_management_segment_is_owner_only` fails if iceoryx2 creates a segment of its own
/// next to this one.
struct ManagementSegment {
    path: std::path::PathBuf,
}

impl ManagementSegment {
    /// Base64url SHA-1 of the Rust type name of iceoryx2's segment state
    /// (`iceoryx2::node::global_management_segment::State`), which its storage puts in the name.
    const TYPE_HASH: &'static str = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
    /// `PackageVersion::to_u64` of 0.10.0: major << 32 | minor << 16 | patch.
    const VERSION: u64 = 10 << 16;
    const VERSION_TAG: &'static str = "0_10_0";
    const SIZE: usize = 16;

    fn of(scope: &RunScope, config: &Config) -> ManagementSegment {
        let suffix =
            String::from_utf8_lossy(config.global.node.global_mgmt_suffix.as_bytes()).into_owned();
        ManagementSegment {
            path: std::path::PathBuf::from(format!(
                "/dev/shm/{}{}_node.{}{suffix}",
                scope.iceoryx_prefix(),
                Self::TYPE_HASH,
                Self::VERSION_TAG
            )),
        }
    }

    /// Creates it (mode 0200 while it is written, as iceoryx2 does, then 0600), or leaves the
    /// existing one alone if it is this user's and owner-only; refuses one that anybody else
    /// can open.
    fn create_owner_only(&self) -> Result<()> {
        use std::os::unix::fs::{FileExt, MetadataExt, OpenOptionsExt, PermissionsExt};
        let private = |detail: String| {
            IpcError::Private {
            path: self.path.display().to_string(),
            detail,
            hint: "the run's management segment was not made by this fleet: start the run again (a new run id)".into(),
        }
        };
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o200)
            .open(&self.path)
        {
            Ok(file) => {
                let mut bytes = [0u8; Self::SIZE];
                bytes[..8].copy_from_slice(&Self::VERSION.to_ne_bytes());
                file.write_all_at(&bytes, 0)
                    .and_then(|()| file.set_permissions(PermissionsExt::from_mode(0o600)))
                    .map_err(|e| private(format!("cannot write it ({e})")))
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let meta = std::fs::symlink_metadata(&self.path)
                    .map_err(|e| private(format!("cannot inspect it ({e})")))?;
                // SAFETY: geteuid cannot fail.
                let uid = unsafe { libc::geteuid() };
                let mode = meta.mode() & 0o777;
                if !meta.is_file() || meta.uid() != uid || mode & 0o077 != 0 {
                    return Err(private(format!(
                        "it exists with mode {mode:o}, owner uid {}",
                        meta.uid()
                    )));
                }
                Ok(())
            }
            Err(e) => Err(private(format!("cannot create it ({e})"))),
        }
    }
}

/// The root of every run's iceoryx2 files: `$TMPDIR/uavbs-{uid}` (`/tmp/uavbs-{uid}`), a
/// directory of the fleet's user only (mode 0700), instead of iceoryx2's `/tmp/iceoryx2`,
/// which the first user to create it owns and others cannot use, and which another user could
/// create first (and then rename or delete the files in it).
pub fn private_root() -> std::path::PathBuf {
    // SAFETY: geteuid cannot fail.
    let uid = unsafe { libc::geteuid() };
    std::env::temp_dir().join(format!("uavbs-{uid}"))
}

/// Creates [`private_root`] with mode 0700, or checks that the existing one is a real
/// directory (not a symbolic link) of this user with no access for anyone else.
pub fn ensure_private_root() -> Result<std::path::PathBuf> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let root = private_root();
    match std::fs::DirBuilder::new().mode(0o700).create(&root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(IpcError::Private {
                path: root.display().to_string(),
                detail: format!("cannot create it ({e})"),
                hint: "set TMPDIR to a writable directory".into(),
            })
        }
    }
    let meta = std::fs::symlink_metadata(&root).map_err(|e| IpcError::Private {
        path: root.display().to_string(),
        detail: format!("cannot inspect it ({e})"),
        hint: "set TMPDIR to a writable directory".into(),
    })?;
    // SAFETY: geteuid cannot fail.
    let uid = unsafe { libc::geteuid() };
    let mode = meta.permissions().mode() & 0o777;
    if !meta.is_dir() || meta.uid() != uid || mode & 0o077 != 0 {
        return Err(IpcError::Private {
            path: root.display().to_string(),
            detail: format!(
                "it is {} of uid {} with mode {mode:o}, not a directory of uid {uid} with mode 700",
                if meta.is_dir() {
                    "a directory"
                } else {
                    "not a directory"
                },
                meta.uid()
            ),
            hint: format!(
                "someone else may have made it: remove it (`rm -r {}`) and run again",
                root.display()
            ),
        });
    }
    Ok(root)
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
    fn the_management_segment_is_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let scope = RunScope::fresh();
        let endpoint = crate::engine::ipc::Endpoint::new(&scope, "probe").unwrap();
        let _channel = endpoint
            .subscriber::<u64>("c", crate::engine::ipc::Capacity::all_to_all(2, 4))
            .unwrap();
        let files: Vec<(String, u32)> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with(&scope.iceoryx_prefix())
            })
            .map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                (name, e.metadata().unwrap().permissions().mode() & 0o777)
            })
            .collect();
        // The segment iceoryx2 opened is the one made here (a version mismatch would leave a
        // second, world-writable one).
        let segments: Vec<_> = files
            .iter()
            .filter(|(name, _)| name.ends_with(".global_mgmt"))
            .collect();
        assert_eq!(segments.len(), 1, "{files:?}");
        assert_eq!(
            std::path::Path::new("/dev/shm").join(&segments[0].0),
            ManagementSegment::of(&scope, &Config::global_config().clone()).path
        );
        assert!(files.len() > 2, "{files:?}");
        for (name, mode) in &files {
            assert_eq!(mode & 0o077, 0, "{name} has mode {mode:o}");
        }
        let root = std::fs::metadata(private_root()).unwrap();
        assert_eq!(root.permissions().mode() & 0o777, 0o700);
        drop((_channel, endpoint));
        scope.remove_leftovers().unwrap();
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
