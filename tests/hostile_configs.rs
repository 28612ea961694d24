//! Issue 18: configurations and command lines that used to pass and then could not end well —
//! runs without end, positions at infinity reported as a completed run, run directories outside
//! `runs/`, a panicking plant, an old run merged into a new one, a full disk without a word.
//! Each is now refused with the key (or argument), the value, the limit and the fix, or stops
//! with a message; the process cases run the real binaries.
mod common;

use common::binaries::{stderr, stdout, uavbs};
use std::path::{Path, PathBuf};
use std::process::Command;
use uavbs::core::config::{self, limits, Config, PAPER_HEXAGON_TOML};
use uavbs::core::mission::MissionPlan;

/// The error text of the paper scenario with `sets`; panics if it is accepted.
fn refused(sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match config::parse_with_overrides("paper.toml", PAPER_HEXAGON_TOML, &sets) {
        Ok(_) => panic!("{sets:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

fn accepted(sets: &[&str]) -> Config {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::parse_with_overrides("paper.toml", PAPER_HEXAGON_TOML, &sets)
        .unwrap_or_else(|e| panic!("{sets:?}: {e}"))
        .config
}

fn assert_says(text: &str, parts: &[&str]) {
    for part in parts {
        assert!(text.contains(part), "missing {part:?} in:\n{text}");
    }
}

#[test]
fn the_issues_hostile_values_are_refused_naming_key_value_limit_and_fix() {
    let cases: [(&str, &[&str]); 7] = [
        (
            "control.dt_s=1e-300",
            &["`control.dt_s` = 1e-300", "0.001 s", "use a step"],
        ),
        (
            "mission.serve_b_duration_s=1e300",
            &[
                "`mission.serve_b_duration_s` = 1e300",
                "at most 1000000 s",
                "within ±1000000",
            ],
        ),
        (
            "airframe.wind.velocity_mps=[1e308,1e308]",
            &[
                "`airframe.wind.velocity_mps[0]` = 1e308",
                "340 m/s",
                "speed of sound",
            ],
        ),
        (
            "control.cruise_speed_mps=1000",
            &["`control.cruise_speed_mps` = 1000", "340"],
        ),
        (
            // Outside the speed-hold band: refused before the run length is even looked at.
            "mission.group_speed_mps=1e-9",
            &[
                "`mission.group_speed_mps`",
                "error_feedback.min_speed_mps",
                "within the band",
            ],
        ),
        (
            "mission.area_a=[1e300, 0]",
            &["`mission.area_a`", "±1e7 m", "closer to the origin"],
        ),
        (
            "faults.failsafe_radius_m=1e9",
            &["`faults.failsafe_radius_m` = 1e9", "at most 1e7 m"],
        ),
    ];
    for (set, says) in cases {
        assert_says(&refused(&[set]), says);
    }
    // With the band opened to it, the same speed makes a transfer longer than a run may be.
    assert_says(
        &refused(&[
            "error_feedback.min_speed_mps=1e-9",
            "mission.group_speed_mps=1e-9",
        ]),
        &[
            "`mission.group_speed_mps`",
            "transfer takes",
            "use a speed ≥",
        ],
    );
}

#[test]
fn the_tick_count_is_capped_and_the_message_gives_the_step_that_fits() {
    // 1e6 s at 0.01 s: 1e8 ticks, ten times the cap.
    let e = refused(&["scenario.duration_s=1e6", "control.dt_s=0.01"]);
    assert_says(
        &e,
        &[
            "`control.dt_s` = 0.01",
            "1.000e8 ticks",
            "10000000",
            "control.dt_s ≥ 1.000e-1 s",
        ],
    );
    // The step it suggests is accepted, and plans exactly the cap.
    let c = accepted(&["scenario.duration_s=1e6", "control.dt_s=0.1"]);
    assert_eq!(
        MissionPlan::from_config(&c).unwrap().ticks,
        limits::MAX_TICKS
    );
    // A timeline whose terms are each within bounds but whose sum is not.
    let e = refused(&[
        "mission.assign_at_s=900000",
        "mission.transfer_at_s=999000",
        "mission.serve_b_duration_s=999000",
    ]);
    assert_says(
        &e,
        &[
            "`mission.serve_b_duration_s`",
            "would simulate",
            "scenario.duration_s ≤ 1000000",
        ],
    );
}

#[test]
fn a_plan_built_in_code_past_the_cap_is_an_error_not_a_run_without_end() {
    let mut c = Config::paper();
    c.control.dt_s = 1e-300;
    let e = MissionPlan::from_config(&c).unwrap_err();
    assert_eq!(e.key, "control.dt_s");
    assert!(e.reason.contains("10000000"), "{e}");
}

/// `n` start positions on a grid 300 m apart, 400 to a row (100,000 span 120 × 75 km).
fn grid_starts(n: usize) -> Vec<String> {
    (0..n)
        .map(|i| format!("[{}, {}]", (i % 400) * 300, -3000 - (i / 400) as i64 * 300))
        .collect()
}

/// `--set`s that fly `n` vehicles on a grid 300 m apart, the surplus circling as spares.
fn fleet_of(n: usize) -> Vec<String> {
    let starts = grid_starts(n);
    vec![
        format!("mission.start_positions=[{}]", starts.join(", ")),
        "mission.surplus=\"spare\"".to_string(),
    ]
}

fn parse_fleet(n: usize, sets: &[&str]) -> Result<config::Validated, config::ConfigError> {
    let mut all = fleet_of(n);
    all.extend(sets.iter().map(|s| s.to_string()));
    config::parse_with_overrides("big.toml", PAPER_HEXAGON_TOML, &all)
}

/// The paper scenario's text with `n` vehicles on a grid (as a file would hold a large fleet).
fn fleet_text(n: usize) -> String {
    let starts = grid_starts(n);
    let text = PAPER_HEXAGON_TOML.replace("[mission]\n", "[mission]\nsurplus = \"spare\"\n");
    let start = text.find("start_positions = [").unwrap();
    let end = start + text[start..].find("\n]").unwrap() + 2;
    format!(
        "{}start_positions = [{}]{}",
        &text[..start],
        starts.join(", "),
        &text[end..]
    )
}

#[test]
fn the_fleet_size_is_capped() {
    assert!(config::parse("fleet.toml", &fleet_text(1000)).is_ok());
    let e = config::parse("fleet.toml", &fleet_text(limits::MAX_VEHICLES + 1))
        .unwrap_err()
        .to_string();
    assert_says(
        &e,
        &[
            "`mission.start_positions` = 100001 vehicles",
            "at most 100000",
            "fly fewer",
        ],
    );
}

#[test]
fn telemetry_rows_are_capped_and_thinning_is_the_fix() {
    // 1000 vehicles × 200,000 ticks = 2e8 rows, twice the cap.
    let e = parse_fleet(1000, &["scenario.duration_s=200000"])
        .unwrap_err()
        .to_string();
    assert_says(
        &e,
        &[
            "`output.telemetry_every_ticks` = 1",
            "2.000e8 rows",
            "output.telemetry_every_ticks ≥ 2",
        ],
    );
    assert!(parse_fleet(
        1000,
        &[
            "scenario.duration_s=200000",
            "output.telemetry_every_ticks=2"
        ]
    )
    .is_ok());
    assert!(parse_fleet(
        1000,
        &[
            "scenario.duration_s=200000",
            "output.telemetry_every_ticks=0"
        ]
    )
    .is_ok());
}

#[test]
fn names_that_are_not_one_path_component_are_refused() {
    for name in ["../../x", "/tmp/x", "a/b", ".", "..", "", "x\u{0}y"] {
        let e = refused(&[&format!("scenario.name={}", toml_string(name))]);
        assert_says(&e, &["`scenario.name`"]);
    }
    let long = "n".repeat(limits::MAX_NAME_BYTES + 1);
    assert_says(
        &refused(&[&format!("scenario.name=\"{long}\"")]),
        &["201 bytes", "shorten"],
    );
    accepted(&["scenario.name=\"paper hexagon-2 (b)\""]);
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

#[test]
fn a_diverging_simulation_stops_naming_vehicle_tick_and_quantity() {
    // Built in code, past validation: the recorder is the last line.
    let mut c = Config::paper();
    c.airframe.wind.velocity_mps = [1e308, 1e308];
    let dir = tempfile::tempdir().unwrap();
    let e = uavbs::fleet::run::run_inprocess(&c, dir.path())
        .unwrap_err()
        .to_string();
    // Tick 0 already has ground speed ‖(1e308 + 30, 1e308)‖ = ∞.
    assert_says(&e, &["vehicle 0 at tick 0", "speed_mps is inf", "diverged"]);
    let csv = std::fs::read_to_string(dir.path().join("telemetry.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1, "only the header: {csv}");
}

// ---- the real binaries ----

fn temp(label: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("uavbs-hostile-{label}-"))
        .tempdir()
        .unwrap()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_speed_factor_out_of_range_exits_2_without_a_panic() {
    for speed in ["1e-20", "0.001", "1e9"] {
        let dir = temp("speed");
        let out = dir.path().join("run");
        let o = uavbs(&[
            "run",
            "--engine",
            "ipc",
            "--mode",
            "realtime",
            "--speed",
            speed,
            "--no-report",
            "--out",
            path(&out),
        ]);
        assert_eq!(o.status.code(), Some(2), "{speed}: {}", stderr(&o));
        assert_says(&stderr(&o), &[speed, "from 0.01 to 10000"]);
        assert!(!stderr(&o).contains("panicked"));
        assert!(!out.exists(), "nothing was flown");
    }
}

#[test]
fn a_name_that_leaves_runs_is_refused_by_the_binary() {
    let cwd = temp("name");
    let o = Command::new(common::binaries::bin("uavbs"))
        .args([
            "run",
            "--no-report",
            "--set",
            "scenario.name=\"../escaped\"",
        ])
        .current_dir(cwd.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_says(
        &stderr(&o),
        &[
            "`scenario.name` = \"../escaped\"",
            "single file-name component",
        ],
    );
    assert_eq!(
        std::fs::read_dir(cwd.path()).unwrap().count(),
        0,
        "nothing written"
    );
}

/// A run directory that holds an earlier run's leftovers, as a second fleet would find it.
fn leftover_run(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir.join("processes")).unwrap();
    std::fs::write(dir.join("config.toml"), "old").unwrap();
    let stale = dir.join("processes/vehicle-9.json");
    std::fs::write(&stale, "{}").unwrap();
    stale
}

#[test]
fn an_existing_out_is_refused_and_force_clears_it_for_both_engines() {
    for engine in ["inproc", "ipc"] {
        let base = temp("out");
        let run = base.path().join("run");
        let stale = leftover_run(&run);
        let args = |force: bool| {
            let mut a = vec![
                "run",
                "--engine",
                engine,
                "--no-report",
                "--set",
                "scenario.duration_s=40",
                "--out",
                path(&run),
            ];
            if force {
                a.push("--force");
            }
            a.into_iter().map(String::from).collect::<Vec<_>>()
        };
        let refused = uavbs(&args(false).iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(
            refused.status.code(),
            Some(2),
            "{engine}: {}",
            stderr(&refused)
        );
        assert_says(&stderr(&refused), &[path(&run), "is not empty", "--force"]);
        assert!(stale.exists(), "refusing touches nothing");
        let forced = uavbs(&args(true).iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(
            forced.status.code(),
            Some(0),
            "{engine}: {}",
            stderr(&forced)
        );
        assert!(
            !stale.exists(),
            "{engine}: the old run's report was cleared"
        );
        let summary = common::binaries::summary(&run);
        assert_eq!(summary["vehicles"], 6, "{engine}");
        assert_eq!(summary["ticks"], 40, "{engine}");
        assert!(stdout(&forced).contains("run directory"));
    }
}

#[test]
fn force_never_clears_a_directory_without_uavbs_output() {
    let base = temp("force");
    std::fs::write(base.path().join("thesis.tex"), "mine").unwrap();
    let o = uavbs(&["run", "--no-report", "--force", "--out", path(base.path())]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_says(&stderr(&o), &["holds no uavbs output"]);
    assert!(base.path().join("thesis.tex").exists());
}

#[test]
fn sweep_refuses_an_earlier_sweep_unless_forced() {
    let base = temp("sweep");
    let out = base.path().join("sweep");
    let stale = leftover_run(&out.join("run-0007"));
    let args = [
        "sweep",
        "--set",
        "scenario.duration_s=20",
        "--out",
        path(&out),
    ];
    let o = uavbs(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_says(&stderr(&o), &["is not empty", "--force"]);
    let o = uavbs(&[&args[..], &["--force"]].concat());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stale.exists());
    assert!(out.join("run-0000/summary.json").exists());
}

/// A 64 KiB tmpfs mounted for the test, unmounted when dropped (also when an assertion fails).
struct TinyDisk {
    dir: tempfile::TempDir,
}

impl TinyDisk {
    fn mount(label: &str) -> Option<TinyDisk> {
        let dir = temp(label);
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs", path(dir.path())])
            .output()
            .is_ok_and(|o| o.status.success());
        if mounted {
            Some(TinyDisk { dir })
        } else {
            println!("skipped: cannot mount a tmpfs here (needs root and mount(8))");
            None
        }
    }
}

impl Drop for TinyDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

#[test]
fn a_full_disk_is_named_with_the_path_by_either_engine() {
    for engine in ["inproc", "ipc"] {
        let Some(disk) = TinyDisk::mount("enospc") else {
            return;
        };
        let run = disk.dir.path().join("run");
        let o = uavbs(&[
            "run",
            "--engine",
            engine,
            "--no-report",
            "--out",
            path(&run),
        ]);
        assert_eq!(o.status.code(), Some(1), "{engine}: {}", stderr(&o));
        assert_says(&stderr(&o), &["no space left on device", path(&run)]);
        assert!(!stderr(&o).contains("panicked"), "{engine}: {}", stderr(&o));
    }
}
