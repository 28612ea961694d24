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
    let WatchedFleet {
        run,
        launcher: fleet,
        file,
        _tmp: _run_parent,
        _cleanup: _kill_leftover_roles,
    } = watched_fleet("10", 400);
    let r = run.to_str().unwrap();
    let run_id = file.run_id;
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

/// A realtime fleet flying into a fresh run directory, and what its fleet.json says.
struct WatchedFleet {
    _tmp: tempfile::TempDir,
    run: PathBuf,
    launcher: common::process::Guard,
    _cleanup: FleetGuard,
    file: uavbs::fleet::processes::files::FleetFile,
}

/// `uavbs run --engine ipc --mode realtime --speed SPEED` for `duration_s` simulated seconds,
/// once it flies.
fn watched_fleet(speed: &str, duration_s: u32) -> WatchedFleet {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("rt");
    let duration = format!("scenario.duration_s={duration_s}");
    let launcher = launch_realtime(speed, &["--set", &duration, "--out", run.to_str().unwrap()]);
    let cleanup = FleetGuard(run.clone());
    wait_until_flying(&run);
    let file = uavbs::fleet::processes::files::FleetFile::read(&run).unwrap();
    WatchedFleet {
        _tmp: tmp,
        run,
        launcher,
        _cleanup: cleanup,
        file,
    }
}

fn faults(run: &Path) -> Vec<serde_json::Value> {
    summary(run)["faults"].as_array().unwrap().clone()
}

#[test]
fn a_node_that_merely_carries_a_vehicles_name_does_not_hide_its_death() {
    use uavbs::engine::ipc::{Endpoint, RunScope};
    let WatchedFleet {
        run,
        launcher: fleet,
        file: fleet_file,
        _tmp: _run_parent,
        _cleanup: _kill_leftover_roles,
    } = watched_fleet("25", 300);
    let scope = RunScope::new(&fleet_file.run_id).unwrap();
    // A process of the same user takes vehicle 3's node name, then vehicle 3 is SIGKILLed.
    let impostor = Endpoint::new(&scope, "vehicle-3").unwrap();
    common::process::sigkill(fleet_file.processes["vehicle-3"]);
    let out = fleet.wait_output(GENEROUS);
    drop(impostor);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let death = faults(&run)
        .into_iter()
        .find(|f| f["target"] == "vehicle" && f["id"] == 3)
        .expect("vehicle 3's death is in faults");
    // The normal bound of the other process tests: a command overdue, then a node scan.
    let detected = death["detected_after_ms"].as_f64().unwrap();
    assert!(detected > 0.0 && detected < 30_000.0, "{death}");
}

#[test]
fn forged_rejoin_announcements_write_no_fault_record() {
    use uavbs::engine::ipc::{Endpoint, RunScope};
    use uavbs::fleet::processes::{Channels, REJOIN};
    use uavbs::roles::messages::{Header, RejoinMsg, COORDINATOR_ID};
    let WatchedFleet {
        run,
        launcher: fleet,
        file: fleet_file,
        _tmp: _run_parent,
        _cleanup: _kill_leftover_roles,
    } = watched_fleet("25", 300);
    let scope = RunScope::new(&fleet_file.run_id).unwrap();
    let forger = Endpoint::new(&scope, "forger").unwrap();
    let mut rejoin = forger
        .publisher::<RejoinMsg>(
            REJOIN,
            Channels {
                vehicles: fleet_file.vehicles,
            }
            .many_to_one(),
        )
        .unwrap();
    // Well-formed announcements (sender = id), with the forger's pid and with a vehicle's real
    // one: none comes from a process the launcher restarted.
    let real = fleet_file.processes["vehicle-2"];
    for k in 0..20 {
        for (id, pid) in [(2, std::process::id()), (2, real), (COORDINATOR_ID, 4242)] {
            rejoin
                .send(&RejoinMsg {
                    header: Header::new(id, k, 0),
                    id,
                    pid,
                })
                .unwrap();
        }
        std::thread::sleep(Duration::from_millis(25));
    }
    std::thread::sleep(Duration::from_millis(500));
    drop((rejoin, forger));
    let out = fleet.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(summary(&run)["completed"], true);
    assert!(faults(&run).is_empty(), "{:?}", faults(&run));
    let plant: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("processes/plant.json")).unwrap())
            .unwrap();
    assert!(
        plant["rejected_by_reason"]["rejoin"].as_u64().unwrap_or(0) >= 60,
        "{}",
        plant["rejected_by_reason"]
    );
}

#[test]
fn role_processes_end_with_a_sigkilled_launcher_and_leave_their_reports() {
    let WatchedFleet {
        run,
        launcher,
        file,
        _tmp: _run_parent,
        _cleanup: _kill_leftover_roles,
    } = watched_fleet("10", 400);
    let pids = file.processes;
    assert_eq!(pids.len(), 8, "{pids:?}");
    common::process::sigkill(launcher.pid());
    drop(launcher);
    // A generous bound as a timeout: each role gets SIGTERM from the kernel at once.
    let deadline = Instant::now() + Duration::from_secs(30);
    let running = || -> Vec<&String> {
        pids.iter()
            .filter(|(_, pid)| {
                std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .is_ok_and(|stat| !stat.contains(") Z "))
            })
            .map(|(name, _)| name)
            .collect()
    };
    while !running().is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(running().is_empty(), "still running: {:?}", running());
    // The plant ended its run cleanly: its report has the ticks telemetry.csv holds.
    let plant: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("processes/plant.json")).unwrap())
            .unwrap();
    let rows = std::fs::read_to_string(run.join("telemetry.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(plant["summary"]["completed"], false);
    assert_eq!(
        plant["summary"]["ticks"].as_u64().unwrap() as usize * 6,
        rows
    );
}
