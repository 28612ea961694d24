//! The `uavbs` binary as a user runs it: exit codes, where messages go, the run directory
//! contract (checked by shared/tools/check_run.py) and `--set`.
use std::path::{Path, PathBuf};

use uavbs::core::config::{self, Config};

mod common;
use common::binaries::{check_run, stderr, stdout, uavbs};

fn paper_config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-hexagon.toml")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn config_check_on_a_bad_file_exits_2_with_the_problem_on_stderr() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        config::PAPER_HEXAGON_TOML.replacen("serve_radius_m = 400.0", "serve_radius_m = -400.0", 1);
    let line = text
        .lines()
        .position(|l| l.contains("serve_radius_m = -400.0"))
        .unwrap()
        + 1;
    let bad = write(dir.path(), "bad.toml", &text);
    let out = uavbs(&["config", "check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "stderr: {}", stderr(&out));
    assert!(stdout(&out).is_empty(), "stdout: {}", stdout(&out));
    let err = stderr(&out);
    assert!(
        err.contains("bad.toml")
            && err.contains(&format!(
                "bad.toml:{line}: error: `mission.serve_radius_m` = -400"
            )),
        "{err}"
    );

    // Syntax errors, unreadable files and malformed overrides are the user's too: exit 2.
    let broken = write(dir.path(), "broken.toml", "[scenario\nname = 1\n");
    let out = uavbs(&["config", "check", broken.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("broken.toml") && stderr(&out).contains("line 1"),
        "{}",
        stderr(&out)
    );
    let missing = dir.path().join("missing.toml");
    let out = uavbs(&["config", "check", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("cannot read") && stderr(&out).contains("missing.toml"),
        "{}",
        stderr(&out)
    );
    let paper = paper_config_path();
    let out = uavbs(&[
        "config",
        "check",
        paper.to_str().unwrap(),
        "--set",
        "control.lookahead_m",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--set control.lookahead_m: expected KEY=VALUE"),
        "{}",
        stderr(&out)
    );
    let out = uavbs(&[
        "config",
        "check",
        paper.to_str().unwrap(),
        "--set",
        "control.dt_s=0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("`control.dt_s` = 0 (from --set control.dt_s=0)"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn config_check_on_the_paper_config_exits_0() {
    let paper = paper_config_path();
    let out = uavbs(&["config", "check", paper.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    assert!(
        stdout(&out).contains("valid (0 warning(s))"),
        "{}",
        stdout(&out)
    );
    assert!(stderr(&out).is_empty(), "{}", stderr(&out));
    // A warning (L > 2R) is printed on stderr but does not fail the check.
    let out = uavbs(&[
        "config",
        "check",
        paper.to_str().unwrap(),
        "--set",
        "mission.serve_b_radius_m=25",
    ]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    assert!(
        stdout(&out).contains("valid (1 warning(s))"),
        "{}",
        stdout(&out)
    );
    assert!(
        stderr(&out).contains(
            "warning: `mission.serve_b_radius_m` = 25 (from --set mission.serve_b_radius_m=25)"
        ),
        "{}",
        stderr(&out)
    );
}

#[test]
fn run_writes_a_run_directory_that_passes_the_contract_check() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("paper");
    let out = uavbs(&["run", "--out", run_dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    assert!(
        stdout(&out).contains(&format!("run directory: {}", run_dir.display())),
        "{}",
        stdout(&out)
    );
    for file in ["telemetry.csv", "summary.json", "config.toml"] {
        assert!(run_dir.join(file).is_file(), "{file} missing");
    }
    // The effective configuration in the run directory is the paper's.
    let written = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert_eq!(
        config::parse("config.toml", &written).unwrap().config,
        Config::paper()
    );
    let telemetry = std::fs::read_to_string(run_dir.join("telemetry.csv")).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    let ticks = summary["ticks"].as_u64().unwrap();
    assert_eq!(summary["vehicles"], 6);
    assert_eq!(
        telemetry.lines().count() as u64,
        1 + 6 * ticks,
        "header + one row per vehicle per tick"
    );

    if let Some(printed) = check_run(&run_dir, false) {
        assert!(
            printed.starts_with(&format!("ok: {} telemetry rows", 6 * ticks)),
            "{printed}"
        );
    }
}

#[test]
fn run_with_a_bad_config_exits_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("never");
    let out = uavbs(&[
        "run",
        "--out",
        run_dir.to_str().unwrap(),
        "--set",
        "control.cruise_speed_mps=-30",
    ]);
    assert_eq!(out.status.code(), Some(2), "stderr: {}", stderr(&out));
    assert!(
        stderr(&out).contains("`control.cruise_speed_mps` = -30"),
        "{}",
        stderr(&out)
    );
    assert!(
        !run_dir.exists(),
        "a refused config must not leave a run directory"
    );
}

#[test]
fn set_changes_the_effective_config() {
    let out = uavbs(&["config", "show", "--set", "control.lookahead_m=80"]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    let shown = stdout(&out);
    assert!(shown.contains("lookahead_m = 80.0"), "{shown}");
    let config = config::parse("shown.toml", &shown).unwrap().config;
    assert_eq!(config.control.lookahead_m, 80.0);
    let mut expected = Config::paper();
    expected.control.lookahead_m = 80.0;
    assert_eq!(config, expected, "only the overridden value changes");
    // Strings without quotes, nested tables and the last of repeated overrides.
    let out = uavbs(&[
        "config",
        "show",
        "--set",
        "airframe.model=realistic",
        "--set",
        "airframe.wind.velocity_mps=[5.0, 3.0]",
        "--set",
        "control.lookahead_m=70",
        "--set",
        "control.lookahead_m=90",
    ]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    let config = config::parse("shown.toml", &stdout(&out)).unwrap().config;
    assert_eq!(config.control.lookahead_m, 90.0);
    assert_eq!(config.airframe.wind.velocity_mps, [5.0, 3.0]);
    assert_eq!(
        config.airframe.model,
        uavbs::core::airframe::FidelityModel::Realistic
    );
    // And a run flies it: the overridden look-ahead is in the run directory.
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("l80");
    let out = uavbs(&[
        "run",
        "--out",
        run_dir.to_str().unwrap(),
        "--set",
        "control.lookahead_m=80",
    ]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    let written = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert_eq!(
        config::parse("config.toml", &written)
            .unwrap()
            .config
            .control
            .lookahead_m,
        80.0
    );
}

#[test]
fn config_show_of_a_file_parses_back_to_the_same_config() {
    let paper = paper_config_path();
    let out = uavbs(&["config", "show", paper.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    let dir = tempfile::tempdir().unwrap();
    let shown = write(dir.path(), "shown.toml", &stdout(&out));
    assert_eq!(
        config::parse("shown.toml", &stdout(&out)).unwrap().config,
        Config::paper()
    );
    // The shown file is itself a valid scenario file for the binary.
    let out = uavbs(&["config", "check", shown.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(&out));
    let again = uavbs(&["config", "show", shown.to_str().unwrap()]);
    assert_eq!(
        stdout(&again),
        std::fs::read_to_string(&shown).unwrap(),
        "show is idempotent"
    );
}

#[test]
fn slots_from_a_csv_file_are_read_next_to_the_config_and_flown() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("slots.csv"),
        "x,y\n1500,0\n750,1299\n-750,1299\n-1500,0\n-750,-1299\n750,-1299\n",
    )
    .unwrap();
    let text = uavbs::core::config::PAPER_HEXAGON_TOML
        .replace(
            "shape = \"polygon\"",
            "shape = \"slots_csv\"\npath = \"slots.csv\"",
        )
        .replace("sides = 6\n", "")
        .replace(
            "radius_m = 1500.0       # R, hexagon centre to vertex\n",
            "",
        );
    let config = dir.path().join("csv.toml");
    std::fs::write(&config, text).unwrap();
    let out = dir.path().join("run");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_uavbs"))
        .args([
            "run",
            config.to_str().unwrap(),
            "--no-report",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let slots = summary["assignments"][0]["slots"].as_array().unwrap();
    assert_eq!(slots.len(), 6);
    assert_eq!(slots[1][0].as_f64().unwrap(), 1062.0 + 750.0);
    // The run directory's config carries the slots themselves, so role processes need no file.
    let effective = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(effective.contains("shape = \"slots\""), "{effective}");
    // A missing file is a configuration error (exit code 2) naming the key.
    std::fs::remove_file(dir.path().join("slots.csv")).unwrap();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_uavbs"))
        .args(["config", "check", config.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(status.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&status.stderr).contains("mission.formation.path"));
}

#[test]
fn report_and_live_on_a_missing_directory_exit_2_and_say_what_to_pass() {
    let missing = tempfile::tempdir().unwrap().path().join("no-such-run");
    for command in ["report", "live"] {
        let out = uavbs(&[command, missing.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{command}: {}", stderr(&out));
        assert!(stderr(&out).contains("no-such-run"), "{}", stderr(&out));
        assert!(stderr(&out).contains("--out"), "{}", stderr(&out));
    }
}

#[test]
fn completions_man_page_and_versions_are_printed() {
    let bash = uavbs(&["completions", "bash"]);
    assert!(bash.status.success(), "{}", stderr(&bash));
    for word in ["run", "compare", "sweep", "--engine", "--set"] {
        assert!(stdout(&bash).contains(word), "bash completion lacks {word}");
    }
    let zsh = uavbs(&["completions", "zsh"]);
    assert!(
        stdout(&zsh).starts_with("#compdef uavbs"),
        "{}",
        stdout(&zsh)
    );
    let man = uavbs(&["manpage"]);
    assert!(man.status.success());
    assert!(stdout(&man).contains(".TH uavbs 1"), "{}", stdout(&man));
    assert!(
        stdout(&man).contains("completions"),
        "the man page lists every subcommand"
    );
    let version = format!(" {}", env!("CARGO_PKG_VERSION"));
    for name in ["uavbs", "uavbs-plant", "uavbs-coordinator", "uavbs-vehicle"] {
        let out = std::process::Command::new(common::binaries::bin(name))
            .arg("--version")
            .output()
            .unwrap();
        assert!(out.status.success(), "{name}");
        assert_eq!(stdout(&out).trim(), format!("{name}{version}"));
    }
}
