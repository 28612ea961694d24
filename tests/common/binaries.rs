//! The project's binaries as tests run them, and what they leave in a run directory.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `uavbs` binary of this build.
pub const UAVBS: &str = env!("CARGO_BIN_EXE_uavbs");

/// A binary built beside `uavbs` (the role binaries).
pub fn bin(name: &str) -> PathBuf {
    Path::new(UAVBS).parent().unwrap().join(name)
}

/// Runs `uavbs ARGS` to the end, with the default log level.
pub fn uavbs(args: &[&str]) -> Output {
    Command::new(UAVBS)
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("the uavbs binary runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The run directory's summary.json.
pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Checks `dir` against the run-directory contract with the checker that the workplace keeps
/// beside the repository (`../shared/tools/check_run.py`, present in CI); asserts that it
/// passes and returns what it printed. None (and a note) where the checker or python3 is absent.
pub fn check_run(dir: &Path, ipc: bool) -> Option<String> {
    let checker = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/tools/check_run.py");
    if !checker.is_file() {
        println!(
            "skipped the contract check: {} is absent (CI has shared/ beside the clone)",
            checker.display()
        );
        return None;
    }
    let mut command = Command::new("python3");
    command.arg(&checker).arg(dir);
    if ipc {
        command.arg("--ipc");
    }
    let check = match command.output() {
        Ok(check) => check,
        Err(e) => {
            println!("skipped the contract check: cannot run python3: {e}");
            return None;
        }
    };
    assert!(
        check.status.success(),
        "check_run.py: {}{}",
        stdout(&check),
        stderr(&check)
    );
    Some(stdout(&check))
}
