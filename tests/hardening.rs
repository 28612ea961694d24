//! Issue 18: what another user, a forged message, a hung process or a dead launcher can do to
//! a process fleet. Real processes and real signals; a real second Unix user where it matters
//! (those tests need root and print a skip note otherwise). Every child, and every process of
//! the created user, is killed even when an assertion fails; timeouts are generous bounds, not
//! assertions of speed.
mod common;

use common::binaries::{summary, uavbs};
use common::process::{launch_realtime, wait_until_flying, FleetGuard};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const GENEROUS: Duration = Duration::from_secs(240);

/// The second user of these tests.
const INTRUDER: &str = "uavbs-intruder";

fn is_root() -> bool {
    // SAFETY: geteuid cannot fail.
    unsafe { libc::geteuid() == 0 }
}

/// A Unix user other than the fleet's; kills every process of it on drop.
struct Intruder {
    uid: u32,
    gid: u32,
}

impl Intruder {
    /// `useradd -M -r uavbs-intruder` unless it exists.
    fn create() -> Intruder {
        let id = |flag: &str| {
            Command::new("id")
                .args([flag, INTRUDER])
                .output()
                .ok()
                .filter(|o| o.status.success())
                .map(|o| {
                    String::from_utf8_lossy(&o.stdout)
                        .trim()
                        .parse::<u32>()
                        .unwrap()
                })
        };
        if id("-u").is_none() {
            let out = Command::new("useradd")
                .args(["-M", "-r", "-s", "/usr/sbin/nologin", INTRUDER])
                .output()
                .expect("useradd runs");
            assert!(
                out.status.success(),
                "useradd: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        Intruder {
            uid: id("-u").unwrap(),
            gid: id("-g").unwrap(),
        }
    }

    /// `sh -c SCRIPT sh ARGS...` as the intruder, without supplementary groups; its output
    /// (stdout and stderr together), after at most `timeout`.
    fn run(&self, script: &str, args: &[PathBuf], timeout: Duration) -> String {
        // A file, not a pipe: nobody reads a pipe while this waits, and it fills.
        let mut log = tempfile::tempfile().unwrap();
        let mut child = Command::new("setpriv")
            .arg(format!("--reuid={}", self.uid))
            .arg(format!("--regid={}", self.gid))
            .arg("--clear-groups")
            .args(["sh", "-c", &format!("exec 2>&1; {script}"), "sh"])
            .args(args)
            .env("LC_ALL", "C")
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(Stdio::null())
            .spawn()
            .expect("setpriv runs");
        let deadline = Instant::now() + timeout;
        while child.try_wait().unwrap().is_none() {
            assert!(Instant::now() < deadline, "the intruder's script hangs");
            std::thread::sleep(Duration::from_millis(20));
        }
        use std::io::{Read, Seek};
        let mut out = String::new();
        log.rewind().unwrap();
        log.read_to_string(&mut out).unwrap();
        out
    }
}

impl Drop for Intruder {
    fn drop(&mut self) {
        // Only processes whose real uid is the intruder's: everything the tests started as it.
        for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
            let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
                continue;
            };
            let status = std::fs::read_to_string(entry.path().join("status")).unwrap_or_default();
            let uid = status
                .lines()
                .find_map(|l| l.strip_prefix("Uid:"))
                .and_then(|l| l.split_whitespace().next()?.parse::<u32>().ok());
            if uid == Some(self.uid) {
                // SAFETY: kill(2) of a process of the test's own throwaway user.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
    }
}

/// Every file under `dir` (recursively) whose name starts with `prefix` ("" = all).
fn files_under(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        let kind = entry.file_type().unwrap();
        if kind.is_dir() {
            files_under(&path, prefix, out);
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            out.push(path);
        }
    }
}

#[test]
fn another_user_can_neither_write_nor_truncate_any_file_of_a_running_fleet() {
    if !is_root() {
        println!("skipped: creating a second user needs root");
        return;
    }
    let intruder = Intruder::create();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("rt");
    let r = run.to_str().unwrap();
    let fleet = launch_realtime("10", &["--set", "scenario.duration_s=400", "--out", r]);
    let _cleanup = FleetGuard(run.clone());
    wait_until_flying(&run);
    let run_id = uavbs::fleet::processes::files::FleetFile::read(&run)
        .unwrap()
        .run_id;
    let prefix = format!("uavbs_{run_id}_");
    let mut files = Vec::new();
    files_under(Path::new("/dev/shm"), &prefix, &mut files);
    let shm = files.len();
    files_under(&uavbs::engine::ipc::private_root(), &prefix, &mut files);
    let ipc = files.len() - shm;
    files_under(&run, "", &mut files);
    assert!(
        files
            .iter()
            .any(|f| f.to_string_lossy().ends_with(".global_mgmt")),
        "the management segment is among the files tried"
    );
    assert!(
        shm > 10 && ipc > 10 && files.len() > shm + ipc + 5,
        "{files:?}"
    );
    // Each file: truncate(2) by path, then open(2) for writing with O_TRUNC (the shell's `>`).
    let out = intruder.run(
        r#"for f; do truncate -s 0 -- "$f"; true > "$f"; done"#,
        &files,
        Duration::from_secs(120),
    );
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines.iter().all(|l| l.ends_with("Permission denied")),
        "{out}"
    );
    // "truncate: cannot open 'PATH' for writing: …" and "sh: 1: cannot create PATH: …".
    let refused: Vec<&str> = lines
        .iter()
        .filter_map(|l| {
            l.strip_prefix("truncate: cannot open '")
                .and_then(|rest| rest.split_once("' for writing"))
                .or_else(|| {
                    l.split_once("cannot create ")
                        .and_then(|(_, rest)| rest.rsplit_once(": Permission denied"))
                })
                .map(|(path, _)| path)
        })
        .collect();
    let writable: Vec<&PathBuf> = files
        .iter()
        .filter(|f| {
            let name = f.to_string_lossy();
            refused.iter().filter(|r| **r == name).count() != 2
        })
        .collect();
    assert!(
        writable.is_empty(),
        "not refused with EACCES: {writable:?}; the intruder saw: {out}"
    );
    // The fleet still works: a fault request creates a node of the run and is carried out.
    let killed = uavbs(&["fault", "kill", "vehicle", "1", "--run-dir", r]);
    assert!(
        killed.status.success(),
        "{}",
        String::from_utf8_lossy(&killed.stderr)
    );
    let out = fleet.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&run);
    assert_eq!(s["completed"], true);
    let faults = s["faults"].as_array().unwrap();
    assert!(
        faults
            .iter()
            .any(|f| f["kind"] == "kill" && f["id"] == 1 && !f["detected_after_ms"].is_null()),
        "{faults:?}"
    );
}
