//! Issue 5: the configuration parser and validator are fuzzed. Whatever the text, parsing
//! returns a configuration or an error that names a key, never a panic; whatever a valid
//! configuration says (fault schedules included), flying it never panics. Issue 18: every
//! configuration validation accepts plans a run within the limits of
//! `uavbs::core::config::limits` (ticks, vehicle steps, telemetry rows) and flies with finite
//! numbers only; a cheap one is flown to its end.
//!
//! The normal suite runs a few hundred cases; the long run is
//! `cargo test --profile release-tests --test fuzz_config -- --ignored` (FUZZ_CASES, default 20000).
mod common;

use proptest::prelude::*;
use uavbs::core::config::{self, limits, Config, PAPER_HEXAGON_TOML};
use uavbs::engine::inproc_faults::{FaultyInProcessLink, WithFaultLog};
use uavbs::output::run_dir::Recorder;
use uavbs::roles::lockstep::run_lockstep;
use uavbs::roles::setup::{epsilon_of, Fleet};

/// Vehicle steps up to which an accepted configuration is flown to the end of its mission
/// (the paper scenario is 6 × 1127); beyond, only its first `prefix` ticks are flown.
const WHOLE_FLIGHT_STEPS: u64 = 12_000;

/// Asserts that `config` plans a bounded run, then flies it with its fault schedule, telemetry
/// off (statistics only, which refuse any non-finite row): all of it when it is cheap, else
/// its first `prefix` ticks. Returns whether the whole mission was flown.
fn fly_bounded(config: Config, prefix: u64) -> bool {
    let Ok(fleet) = Fleet::build(&config) else {
        return false;
    };
    let (ticks, vehicles) = (fleet.plan.ticks, fleet.plan.vehicles as u64);
    assert!(ticks <= limits::MAX_TICKS, "{ticks} ticks planned");
    assert!(
        vehicles <= limits::MAX_VEHICLES as u64,
        "{vehicles} vehicles"
    );
    assert!(
        ticks * vehicles <= limits::MAX_VEHICLE_STEPS,
        "{ticks} ticks × {vehicles} vehicles"
    );
    let every = config.output.telemetry_every_ticks;
    if every > 0 {
        let rows = ticks.div_ceil(every) * vehicles;
        assert!(rows <= limits::MAX_TELEMETRY_ROWS, "{rows} telemetry rows");
    }
    let whole = ticks * vehicles <= WHOLE_FLIGHT_STEPS;
    let flown = if whole { ticks } else { ticks.min(prefix) };
    let (mut link, mut plant) = FaultyInProcessLink::new(&config, fleet);
    let mut sink = WithFaultLog {
        sink: Recorder::stats_only(epsilon_of(&config)),
        driver: link.driver.clone(),
    };
    let killed = link.plant_killed.clone();
    if let Err(e) = run_lockstep(&mut plant, &mut link, &mut sink, flown, |_| !killed.get()) {
        panic!(
            "an accepted configuration failed in flight: {e}\n{}",
            config::to_toml(&config)
        );
    }
    assert!(
        killed.get() || sink.sink.ticks_recorded == flown,
        "{} of {flown} ticks",
        sink.sink.ticks_recorded
    );
    whole
}

/// Parses `text`; an error must name something the user can fix.
fn check_text(text: &str) -> Option<Config> {
    match config::parse("fuzz.toml", text) {
        Ok(v) => Some(v.config),
        Err(e) => {
            let message = e.to_string();
            assert!(
                message.starts_with("fuzz.toml") && message.len() > 12,
                "unhelpful error: {message}"
            );
            None
        }
    }
}

/// Random edits of the paper scenario's text: deletions, insertions of TOML-ish fragments,
/// duplicated lines.
fn mutated_text() -> impl Strategy<Value = String> {
    let fragments = prop::sample::select(vec![
        "[",
        "]",
        "=",
        "\"",
        "{",
        "}",
        ",",
        ".",
        "\n",
        "-",
        "0",
        "1e308",
        "-1",
        "nan",
        "inf",
        "true",
        "[[faults.events]]\n",
        "kind = \"kill\"\n",
        "target = \"vehicle\"\n",
        "id = 99\n",
        "t_s = -5\n",
        "x",
        " ",
        "#",
        "0.0",
        "1e-300",
    ]);
    let edit = (
        0usize..4,
        any::<prop::sample::Index>(),
        any::<prop::sample::Index>(),
        fragments,
    );
    prop::collection::vec(edit, 1..6).prop_map(|edits| {
        let mut text = PAPER_HEXAGON_TOML.to_string();
        for (kind, at, len, fragment) in edits {
            let at = at.index(text.len().max(1)).min(text.len());
            let at = (0..=at)
                .rev()
                .find(|&i| text.is_char_boundary(i))
                .unwrap_or(0);
            match kind {
                0 => {
                    let end = (at + len.index(12)).min(text.len());
                    let end = (end..=text.len())
                        .find(|&i| text.is_char_boundary(i))
                        .unwrap_or(text.len());
                    text.replace_range(at..end, "");
                }
                1 | 2 => text.insert_str(at, fragment),
                _ => {
                    let line = text[at..].lines().next().unwrap_or("").to_string();
                    text.insert_str(at, &format!("{line}\n"));
                }
            }
        }
        text
    })
}

/// `--set` overrides of real keys with hostile values.
fn overrides() -> impl Strategy<Value = Vec<String>> {
    let keys = prop::sample::select(vec![
        "control.dt_s",
        "control.lookahead_m",
        "control.cruise_speed_mps",
        "control.altitude_m",
        "mission.serve_radius_m",
        "mission.start_radius_m",
        "mission.assign_at_s",
        "mission.transfer_at_s",
        "mission.group_speed_mps",
        "mission.formation.sides",
        "mission.formation.radius_m",
        "mission.loose_coupling_epsilon_m",
        "mission.on_vehicle_loss",
        "mission.surplus",
        "faults.failsafe",
        "faults.failsafe_radius_m",
        "faults.recovery_error_m",
        "scenario.duration_s",
        "scenario.seed",
        "updates.policy",
        "updates.rate_hz",
        "error_feedback.gamma",
        "airframe.model",
        "mission.assignment.kind",
        "strategy.kind",
        "mission.serve_b_duration_s",
        "airframe.wind.velocity_mps",
        "airframe.max_airspeed_mps",
        "error_feedback.max_accel_mps2",
        "mission.group_path.max_chord_m",
        "output.telemetry_every_ticks",
        "scenario.name",
    ]);
    let values = prop::sample::select(vec![
        "0",
        "-1",
        "1e308",
        "-1e308",
        "1e-300",
        "nan",
        "inf",
        "-inf",
        "\"reform\"",
        "\"keep_shape\"",
        "\"remove\"",
        "\"spare\"",
        "\"periodic\"",
        "\"hold_last\"",
        "\"circle\"",
        "\"x\"",
        "[1, 2]",
        "{ a = 1 }",
        "true",
        "3",
        "7",
        "0.5",
        "100000",
        "18446744073709551615",
        "1e6",
        "2e6",
        "0.001",
        "0.05",
        "[1e308, 1e308]",
        "[300, -300]",
        "\"../x\"",
        "\"/abs\"",
        "\"ok-name\"",
    ]);
    prop::collection::vec((keys, values).prop_map(|(k, v)| format!("{k}={v}")), 0..5)
}

/// Random `[[faults.events]]` tables, valid or not.
fn fault_schedule() -> impl Strategy<Value = String> {
    // Mostly plausible values, so that a good share of schedules validates and flies.
    let kind = prop::sample::select(vec![
        "kill",
        "kill",
        "restart",
        "restart",
        "drop_updates",
        "delay_updates",
        "explode",
    ]);
    let target = prop::sample::select(vec![
        "vehicle",
        "vehicle",
        "vehicle",
        "coordinator",
        "plant",
        "launcher",
    ]);
    let event = (
        kind,
        target,
        prop::option::weighted(0.8, 0u32..7),
        -10.0f64..1300.0,
        prop::option::of(-5.0f64..400.0),
        prop::option::of(-0.2f64..1.2),
        prop::option::of(-5.0f64..60.0),
    );
    prop::collection::vec(event, 0..4).prop_map(|events| {
        let mut text = String::new();
        for (kind, target, id, t, duration, fraction, delay) in events {
            text += &format!(
                "[[faults.events]]\nt_s = {t:?}\nkind = \"{kind}\"\ntarget = \"{target}\"\n"
            );
            if let Some(id) = id {
                text += &format!("id = {id}\n");
            }
            if let Some(d) = duration {
                text += &format!("duration_s = {d:?}\n");
            }
            if let Some(f) = fraction {
                text += &format!("fraction = {f:?}\n");
            }
            if let Some(d) = delay {
                text += &format!("delay_s = {d:?}\n");
            }
            text += "\n";
        }
        text
    })
}

/// Each case returns whether its input was valid (so that the suite can check that it does
/// not only exercise the error paths).
fn text_case(text: &str) -> bool {
    match check_text(text) {
        Some(config) => {
            // Whatever validation let through flies without a panic.
            fly_bounded(config, 30);
            true
        }
        None => false,
    }
}

fn overrides_case(sets: &[String]) -> bool {
    match config::parse_with_overrides("fuzz.toml", PAPER_HEXAGON_TOML, sets) {
        Ok(v) => {
            let c = &v.config;
            // Validation never lets a non-finite or non-positive step or speed through.
            assert!(
                c.control.dt_s.is_finite() && c.control.dt_s > 0.0,
                "{sets:?}"
            );
            assert!(
                c.control.cruise_speed_mps.is_finite() && c.control.cruise_speed_mps > 0.0,
                "{sets:?}"
            );
            assert!(
                c.faults.failsafe_radius_m.is_finite() && c.faults.failsafe_radius_m > 0.0,
                "{sets:?}"
            );
            fly_bounded(v.config, 30);
            true
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            false
        }
    }
}

fn schedule_case(schedule: &str) -> bool {
    let text = format!("{PAPER_HEXAGON_TOML}\n{schedule}");
    let valid = check_text(&text);
    if let Some(config) = valid.clone() {
        // A schedule that validates names real vehicles, alternates kills and restarts and
        // stays within (0, 1] for fractions: flying all of it never panics.
        for e in &config.faults.events {
            assert!(e.t_s.is_finite() && e.t_s >= 0.0);
            if let Some(id) = e.id {
                assert!(id < 6);
            }
            if let Some(f) = e.fraction {
                assert!(f > 0.0 && f <= 1.0);
            }
        }
        fly_bounded(config, 1300);
    }
    valid.is_some()
}

/// Runs `cases` cases of `strategy` through `case`; returns how many inputs were valid.
fn run<S: Strategy>(strategy: S, cases: u32, case: impl Fn(S::Value) -> bool) -> u32 {
    let valid = std::cell::Cell::new(0);
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases,
        ..ProptestConfig::default()
    });
    runner
        .run(&strategy, |input| {
            if case(input) {
                valid.set(valid.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    valid.get()
}

#[test]
fn mutated_texts_parse_or_fail_with_a_message() {
    let valid = run(mutated_text(), 300, |t| text_case(&t));
    // Both paths are exercised: some edits leave a valid file (a comment, a blank), most not.
    assert!(valid > 0 && valid < 300, "{valid} of 300 valid");
}

#[test]
fn hostile_overrides_never_panic() {
    let valid = run(overrides(), 300, |s| overrides_case(&s));
    assert!(valid > 15 && valid < 300, "{valid} of 300 valid");
}

#[test]
fn random_fault_schedules_validate_and_fly() {
    let valid = run(fault_schedule(), 80, |s| schedule_case(&s));
    // Both paths are exercised. The inputs are drawn anew each run, so a floor much above
    // zero fails now and then (8 of 80 valid has been seen).
    assert!(valid > 0 && valid < 80, "{valid} of 80 valid");
}

fn long_cases() -> u32 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000)
}

#[test]
#[ignore]
fn long_fuzz_of_texts_overrides_and_schedules() {
    let n = long_cases();
    let texts = run(mutated_text(), n, |t| text_case(&t));
    let sets = run(overrides(), n, |s| overrides_case(&s));
    let schedules = run(fault_schedule(), n / 20, |s| schedule_case(&s));
    println!(
        "valid inputs: texts {texts}/{n}, overrides {sets}/{n}, schedules {schedules}/{}",
        n / 20
    );
}

#[test]
fn invalid_schedules_are_refused_with_the_key_and_the_fix() {
    let cases = [
        ("[[faults.events]]\nt_s = 10.0\nkind = \"kill\"\ntarget = \"vehicle\"\n", "faults.events[0].id"),
        ("[[faults.events]]\nt_s = 10.0\nkind = \"kill\"\ntarget = \"vehicle\"\nid = 6\n", "vehicles 0..6"),
        ("[[faults.events]]\nt_s = 10.0\nkind = \"restart\"\ntarget = \"coordinator\"\n", "kill it at an earlier time"),
        ("[[faults.events]]\nt_s = 10.0\nkind = \"drop_updates\"\ntarget = \"coordinator\"\nduration_s = 5.0\nfraction = 2.0\n", "(0, 1]"),
        ("[[faults.events]]\nt_s = 10.0\nkind = \"explode\"\ntarget = \"vehicle\"\n", "kind"),
        ("[faults]\nfailsafe = \"parachute\"\n", "failsafe"),
    ];
    for (schedule, says) in cases {
        let err = config::parse("paper.toml", &format!("{PAPER_HEXAGON_TOML}\n{schedule}"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(says), "{schedule}\n→ {err}");
    }
}
