//! Real processes in tests: a child killed on drop, so that a failed assertion leaves no
//! process behind (the launcher kills its own children when it goes).
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// `uavbs ARGS` with its output piped and the default log level, to spawn under a [`Guard`].
pub fn uavbs_command(args: &[&str]) -> Command {
    let mut command = Command::new(super::binaries::UAVBS);
    command
        .args(args)
        .env_remove("RUST_LOG")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command
}

/// Runs `uavbs ARGS` under a [`Guard`] to the end, killed after `timeout` (or with the test).
pub fn guarded_uavbs(args: &[&str], timeout: Duration) -> Output {
    Guard::spawn(&mut uavbs_command(args)).wait_output(timeout)
}

pub struct Guard {
    child: Option<Child>,
    /// The child's stderr, read from the start: a child that logs more than a pipe holds
    /// (64 KiB) while the test is busy elsewhere would otherwise block on its next line.
    stderr: Option<Drain>,
}

/// A pipe read to its end on a thread of its own.
type Drain = std::thread::JoinHandle<Vec<u8>>;

fn drain(mut pipe: impl std::io::Read + Send + 'static) -> Drain {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        let _ = pipe.read_to_end(&mut bytes);
        bytes
    })
}

impl Guard {
    /// Spawns `command` (its output as the command sets it), killed when the guard drops.
    pub fn spawn(command: &mut Command) -> Guard {
        Guard::new(command.spawn().expect("the child process starts"))
    }

    fn new(mut child: Child) -> Guard {
        let stderr = child.stderr.take().map(drain);
        Guard {
            child: Some(child),
            stderr,
        }
    }

    /// Waits for the child's exit and output; kills it and fails the test after `timeout`.
    pub fn wait_output(mut self, timeout: Duration) -> Output {
        let mut child = self.child.take().unwrap();
        let stdout = child.stdout.take().map(drain);
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break Some(status);
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let read = |pipe: Option<Drain>| pipe.map(|d| d.join().unwrap()).unwrap_or_default();
        let stderr = read(self.stderr.take());
        let stdout = read(stdout);
        match status {
            Some(status) => Output {
                status,
                stdout,
                stderr,
            },
            None => panic!(
                "timed out after {timeout:?}: stderr {}",
                String::from_utf8_lossy(&stderr)
            ),
        }
    }

    /// The child's stdout, to read while it runs (then `wait_output` returns none of it).
    pub fn take_stdout(&mut self) -> std::process::ChildStdout {
        self.child.as_mut().unwrap().stdout.take().unwrap()
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Starts `uavbs ARGS` with piped output.
/// `uavbs run --engine ipc --mode realtime --speed SPEED EXTRA...`: a fleet that flies long
/// enough (in wall time) to be watched, counted or killed.
pub fn launch_realtime(speed: &str, extra: &[&str]) -> Guard {
    let mut args = vec![
        "run", "--engine", "ipc", "--mode", "realtime", "--speed", speed,
    ];
    args.extend_from_slice(extra);
    launch(&args)
}

pub fn launch(args: &[&str]) -> Guard {
    launch_with_env(args, &[])
}

/// [`launch`] with extra environment variables (the role processes inherit them).
pub fn launch_with_env(args: &[&str], env: &[(&str, &str)]) -> Guard {
    let child = Command::new(env!("CARGO_BIN_EXE_uavbs"))
        .args(args)
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("uavbs starts");
    Guard::new(child)
}

/// Kills every process listed in a run's fleet.json on drop (for tests that SIGKILL the
/// launcher, whose children would otherwise outlive it).
pub struct FleetGuard(pub PathBuf);

impl Drop for FleetGuard {
    fn drop(&mut self) {
        if let Ok(fleet) = uavbs::fleet::processes::files::FleetFile::read(&self.0) {
            for pid in fleet.processes.values() {
                sigkill(*pid);
            }
        }
    }
}

pub fn sigkill(pid: u32) {
    signal(pid, libc::SIGKILL);
}

/// Sends `signal` to `pid`, a process this test started (directly or through its launcher).
pub fn signal(pid: u32, signal: libc::c_int) {
    // SAFETY: kill(2) with a pid this test started.
    unsafe { libc::kill(pid as libc::pid_t, signal) };
}

/// Waits until the fleet in `run_dir` is flying (its plant has written telemetry).
pub fn wait_until_flying(run_dir: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        let rows = std::fs::read_to_string(run_dir.join("telemetry.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows > 20 && run_dir.join("fleet.json").exists() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("the fleet in {} did not start", run_dir.display());
}

/// Processes other than this one whose command line mentions `dir` (the hosts of a run there).
pub fn processes_of(dir: &Path) -> Vec<u32> {
    let needle = dir.to_string_lossy().into_owned();
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        if pid != std::process::id() && String::from_utf8_lossy(&cmdline).contains(&needle) {
            pids.push(pid);
        }
    }
    pids
}

/// Kills, on drop, whatever process still mentions the run directory, so that a failed
/// launcher leaves no host behind (test hosts in namespaces then go with the next sweep).
pub struct HostsGuard(pub PathBuf);

impl Drop for HostsGuard {
    fn drop(&mut self) {
        for pid in processes_of(&self.0) {
            sigkill(pid);
        }
    }
}
