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
    // The launcher never merged the reports: `uavbs report` finishes summary.json from them.
    assert_eq!(summary(&run)["ticks"], 0);
    let out = uavbs(&["report", run.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("summary.json finished"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let s = summary(&run);
    assert_eq!(s["completed"], false);
    assert_eq!(s["ticks"].as_u64().unwrap() as usize * 6, rows);
    assert!(
        s["note"].as_str().unwrap().contains("after the launcher"),
        "{}",
        s["note"]
    );
    // Messages come from every role's report: the vehicles' commands are counted.
    assert!(s["messages"]["sensor_actuator"]["count"].as_u64().unwrap() >= rows as u64);
    // A second report leaves it as it is.
    let again = uavbs(&["report", run.to_str().unwrap()]);
    assert!(!String::from_utf8_lossy(&again.stdout).contains("summary.json finished"));
}

/// The fault log the plant keeps as it grows (`processes/plant-faults.json`), or nothing yet.
fn plant_faults(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("processes/plant-faults.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.as_array().cloned())
        .unwrap_or_default()
}

/// Waits (generously) until the plant's fault log holds a `kind` record for vehicle `id`.
fn wait_for_fault(run: &Path, kind: &str, id: u32) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if let Some(f) = plant_faults(run)
            .into_iter()
            .find(|f| f["kind"] == kind && f["id"] == id)
        {
            return f;
        }
        assert!(
            Instant::now() < deadline,
            "no `{kind}` record for vehicle {id}: {:?}",
            plant_faults(run)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Telemetry rows as (t_s, vehicle, status, x_m, y_m).
fn rows(run: &Path) -> Vec<(f64, u32, String, f64, f64)> {
    let text = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (t, v, status, x, y) = (
        col("t_s"),
        col("vehicle"),
        col("status"),
        col("x_m"),
        col("y_m"),
    );
    text.lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f.len() == header.len())
        .map(|f| {
            (
                f[t].parse().unwrap(),
                f[v].parse().unwrap(),
                f[status].to_string(),
                f[x].parse().unwrap(),
                f[y].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn a_foreign_process_cannot_publish_commands_for_vehicle_1_and_its_track_is_unaffected() {
    use uavbs::core::mission::Stage;
    use uavbs::engine::ipc::{Endpoint, RunScope};
    use uavbs::fleet::processes::{Channels, CMD_WAKE};
    use uavbs::roles::messages::{CommandMsg, Header};
    let WatchedFleet {
        run,
        launcher: fleet,
        file: fleet_file,
        _tmp: tmp,
        _cleanup: _kill_leftover_roles,
    } = watched_fleet("50", 300);
    let scope = RunScope::new(&fleet_file.run_id).unwrap();
    let forger = Endpoint::new(&scope, "forger").unwrap();
    let channels = Channels {
        vehicles: fleet_file.vehicles,
    };
    // Vehicle 1's lane admits one publisher, vehicle 1's own process: a second one is refused,
    // through the lane API or as a plain channel.
    let lane = forger.lane_publisher::<CommandMsg>(
        &Channels::cmd(1),
        channels.sole_publisher(),
        CMD_WAKE,
        channels.cmd_wake(),
    );
    assert!(
        lane.is_err(),
        "a foreign publisher on cmd/1 must be refused"
    );
    assert!(forger
        .publisher::<CommandMsg>(&Channels::cmd(1), channels.sole_publisher())
        .is_err());
    // The old shared channel name is open to anyone, and nobody listens there: hard-left turns
    // for vehicle 1 sent on it change nothing.
    let mut old = forger
        .publisher::<CommandMsg>("cmd", channels.many_to_one())
        .unwrap();
    for k in 0..100u64 {
        old.send(&CommandMsg {
            header: Header::new(1, 1_000_000 + k, k),
            vehicle: 1,
            stage: Stage::ServeA.code(),
            lat_accel_mps2: 30.0,
            along_accel_mps2: 0.0,
            ref_x_m: 0.0,
            ref_y_m: 0.0,
            vp_x_m: 0.0,
            vp_y_m: 0.0,
            tracking_error_m: 0.0,
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    drop((old, forger));
    let out = fleet.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&run);
    assert_eq!(s["completed"], true);
    assert!(faults(&run).is_empty(), "{:?}", faults(&run));
    // Vehicle 1 flies the in-process run's track (realtime may hold a late command for a
    // tick, so within metres rather than bit for bit).
    let reference = tmp.path().join("inproc");
    let out = uavbs(&[
        "run",
        "--set",
        "scenario.duration_s=300",
        "--out",
        reference.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let expected: Vec<_> = rows(&reference).into_iter().filter(|r| r.1 == 1).collect();
    let flown: Vec<_> = rows(&run).into_iter().filter(|r| r.1 == 1).collect();
    assert_eq!(flown.len(), expected.len());
    let worst = flown
        .iter()
        .zip(&expected)
        .map(|(a, b)| {
            assert_eq!(a.0, b.0);
            assert_eq!(a.2, "ok");
            (a.3 - b.3).hypot(a.4 - b.4)
        })
        .fold(0.0, f64::max);
    eprintln!(
        "vehicle 1: {} rows, at most {worst:.2} m from the in-process track",
        flown.len()
    );
    assert!(worst < 50.0, "vehicle 1 was {worst:.1} m off its track");
}

/// Stops vehicle 2 of the fleet in `run` (SIGSTOP) until the plant finds it hung, resumes it
/// (SIGCONT) and waits until the plant has taken it back; returns the two records.
fn stop_until_hung_then_resume(run: &Path, vehicle: u32) -> (serde_json::Value, serde_json::Value) {
    let file = uavbs::fleet::processes::files::FleetFile::read(run).unwrap();
    let pid = file.processes[&format!("vehicle-{vehicle}")];
    common::process::signal(pid, libc::SIGSTOP);
    let hung = wait_for_fault(run, "hung", vehicle);
    common::process::signal(pid, libc::SIGCONT);
    let resumed = wait_for_fault(run, "resumed", vehicle);
    (hung, resumed)
}

/// What a hung-then-resumed vehicle left in telemetry: failsafe rows between the two records,
/// its own controller again after.
fn assert_flown_on_failsafe_then_taken_back(
    run: &Path,
    vehicle: u32,
    hung: &serde_json::Value,
    resumed: &serde_json::Value,
) {
    let silent_ms = hung["detected_after_ms"].as_f64().unwrap();
    // HUNG_AFTER = 5 s of silence, checked at the plant's node scans (at most every 100 ms).
    assert!((5000.0..60_000.0).contains(&silent_ms), "{hung}");
    let (from, to) = (
        hung["t_s"].as_f64().unwrap(),
        resumed["t_s"].as_f64().unwrap(),
    );
    assert!(to > from, "{hung} {resumed}");
    let mine: Vec<_> = rows(run).into_iter().filter(|r| r.1 == vehicle).collect();
    let during: Vec<_> = mine.iter().filter(|r| r.0 > from && r.0 <= to).collect();
    assert!(!during.is_empty());
    assert!(during.iter().all(|r| r.2 == "failsafe"), "{during:?}");
    let after: Vec<_> = mine.iter().filter(|r| r.0 > to + 1.0).collect();
    assert!(!after.is_empty(), "no tick flown after the resume");
    assert!(
        after.iter().all(|r| r.2 == "ok"),
        "{:?}",
        &after[..3.min(after.len())]
    );
}

#[test]
fn a_stopped_vehicle_is_hung_flown_on_its_failsafe_and_taken_back_realtime() {
    let WatchedFleet {
        run,
        launcher: fleet,
        _tmp: _run_parent,
        _cleanup: _kill_leftover_roles,
        ..
    } = watched_fleet("50", 1127);
    let (hung, resumed) = stop_until_hung_then_resume(&run, 2);
    let out = fleet.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&run);
    assert_eq!(s["completed"], true);
    assert_eq!(s["ticks"].as_u64().unwrap() as usize * 6, rows(&run).len());
    assert_flown_on_failsafe_then_taken_back(&run, 2, &hung, &resumed);
    let kinds: Vec<_> = faults(&run).iter().map(|f| f["kind"].clone()).collect();
    assert_eq!(kinds, ["hung", "resumed"], "{:?}", faults(&run));
}

#[test]
fn a_stopped_vehicle_is_hung_flown_on_its_failsafe_and_taken_back_lockstep() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("ls");
    // Long enough in ticks to outlast the 5 s of silence on any machine; interrupted below.
    let fleet = common::process::launch(&[
        "run",
        "--engine",
        "ipc",
        "--set",
        "scenario.duration_s=200000",
        "--out",
        run.to_str().unwrap(),
    ]);
    let _cleanup = FleetGuard(run.clone());
    wait_until_flying(&run);
    let (hung, resumed) = stop_until_hung_then_resume(&run, 2);
    // The run goes on past the resume (a lockstep run used to abort after 60 s of silence).
    let resumed_t = resumed["t_s"].as_f64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while rows(&run).last().is_none_or(|r| r.0 < resumed_t + 20.0) {
        assert!(Instant::now() < deadline, "the run did not go on");
        std::thread::sleep(Duration::from_millis(50));
    }
    common::process::signal(fleet.pid(), libc::SIGINT);
    let out = fleet.wait_output(GENEROUS);
    assert!(!out.status.success(), "interrupted runs exit 1");
    let s = summary(&run);
    assert_eq!(s["completed"], false);
    // summary.json counts the ticks telemetry.csv holds (it said 0 after an aborted run).
    assert_eq!(s["ticks"].as_u64().unwrap() as usize * 6, rows(&run).len());
    assert!(
        s["note"].as_str().unwrap().contains("interrupted"),
        "{}",
        s["note"]
    );
    assert_flown_on_failsafe_then_taken_back(&run, 2, &hung, &resumed);
    let kinds: Vec<_> = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["kind"].clone())
        .collect();
    assert_eq!(kinds, ["hung", "resumed"], "{}", s["faults"]);
}

#[test]
fn a_vehicle_killed_during_start_up_is_flown_lost_and_the_run_completes() {
    use uavbs::fleet::processes::vehicle::START_DELAY_ENV;
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("start");
    // Vehicle 3 waits 30 s before it opens its node: it is SIGKILLed while the plant waits for
    // it to be ready (the plant used to wait 60 s, then fail the run without telemetry).
    let fleet = common::process::launch_with_env(
        &["run", "--engine", "ipc", "--out", run.to_str().unwrap()],
        &[(START_DELAY_ENV, "3:30000")],
    );
    let _cleanup = FleetGuard(run.clone());
    let deadline = Instant::now() + Duration::from_secs(60);
    let pid = loop {
        if let Ok(file) = uavbs::fleet::processes::files::FleetFile::read(&run) {
            if let Some(pid) = file.processes.get("vehicle-3") {
                break *pid;
            }
        }
        assert!(Instant::now() < deadline, "no fleet.json");
        std::thread::sleep(Duration::from_millis(5));
    };
    common::process::sigkill(pid);
    let out = fleet.wait_output(GENEROUS);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&run);
    assert_eq!(s["completed"], true);
    assert_eq!(s["ticks"], 1127);
    let all = faults(&run);
    assert_eq!(all.len(), 1, "{all:?}");
    assert_eq!(all[0]["kind"], "died");
    assert_eq!(all[0]["id"], 3);
    assert_eq!(all[0]["t_s"], 0.0);
    assert!(
        all[0]["detail"]
            .as_str()
            .unwrap()
            .contains("ended before the run started"),
        "{all:?}"
    );
    // Its airframe flies the failsafe from the first tick; the others fly themselves.
    let flown = rows(&run);
    assert_eq!(flown.len(), 1127 * 6);
    assert!(
        flown.iter().all(|r| (r.1 == 3) == (r.2 == "failsafe")),
        "a row has the wrong status"
    );
}
