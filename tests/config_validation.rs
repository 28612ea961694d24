//! Configuration validation: every refusal names the key, the line and the bad value; nothing a
//! user can type makes `config::parse` panic; `config show` output parses back to the same
//! configuration.
mod common;

use common::Follow;
use proptest::prelude::*;
use uavbs::core::config::{
    self, apply_overrides, parse, parse_with_overrides, to_toml, Config, ConfigError, Problem,
    PAPER_HEXAGON_TOML,
};
use uavbs::core::mission::MissionPlan;
use uavbs::roles::setup::Fleet;

/// The paper text with the first occurrence of `from` replaced by `to` (which must exist).
fn paper_edited(from: &str, to: &str) -> String {
    assert!(
        PAPER_HEXAGON_TOML.contains(from),
        "the paper config has no `{from}`"
    );
    PAPER_HEXAGON_TOML.replacen(from, to, 1)
}

/// 1-based line of the first line of `text` that contains `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("no line contains `{needle}`"))
        + 1
}

/// The problems of a text that must be refused for its values.
fn problems(text: &str) -> (Vec<Problem>, String) {
    match parse("scenario.toml", text) {
        Err(e @ ConfigError::Invalid { .. }) => {
            let message = e.to_string();
            let ConfigError::Invalid { problems, .. } = e else {
                unreachable!()
            };
            (problems, message)
        }
        Err(e) => panic!("expected invalid values, got: {e}"),
        Ok(v) => panic!(
            "expected a refusal, got a valid config with warnings {:?}",
            v.warnings
        ),
    }
}

/// The one error of `text` for `key` (asserted to be the only one), and the whole message.
#[track_caller]
fn the_error(text: &str, key: &str) -> (Problem, String) {
    let (problems, message) = problems(text);
    let errors: Vec<&Problem> = problems
        .iter()
        .filter(|p| !p.warning && p.key == key)
        .collect();
    assert_eq!(errors.len(), 1, "errors for `{key}` in {problems:#?}");
    (errors[0].clone(), message)
}

/// Asserts that exactly one error names `key`, with `value`, at line `line`, and that the whole
/// message the user sees shows all three.
#[track_caller]
fn assert_names(text: &str, key: &str, value: &str, line: usize) -> Problem {
    let (problem, message) = the_error(text, key);
    assert_eq!(problem.value, value, "{problem:?}");
    assert_eq!(problem.line, Some(line), "{problem:?}");
    let shown = format!("\nscenario.toml:{line}: error: `{key}` = {value}: ");
    assert!(message.starts_with("scenario.toml: "), "{message}");
    assert!(
        message.contains(&shown),
        "message lacks `{shown}`:\n{message}"
    );
    assert!(!problem.allowed.is_empty());
    problem
}

#[test]
fn negative_radius_names_key_line_and_value() {
    let text = paper_edited("serve_radius_m = 400.0", "serve_radius_m = -400.0");
    let p = assert_names(
        &text,
        "mission.serve_radius_m",
        "-400",
        line_of(&text, "serve_radius_m = -400.0"),
    );
    assert!(p.allowed.contains("greater than 0"), "{p:?}");
    let text = paper_edited("radius_m = 1500.0", "radius_m = -1500.0");
    assert_names(
        &text,
        "mission.formation.radius_m",
        "-1500",
        line_of(&text, "radius_m = -1500.0"),
    );
}

#[test]
fn zero_speed_names_key_line_and_value() {
    let text = paper_edited("cruise_speed_mps = 30.0", "cruise_speed_mps = 0.0");
    assert_names(
        &text,
        "control.cruise_speed_mps",
        "0",
        line_of(&text, "cruise_speed_mps = 0.0"),
    );
    let text = paper_edited("group_speed_mps = 30.0", "group_speed_mps = 0.0");
    assert_names(
        &text,
        "mission.group_speed_mps",
        "0",
        line_of(&text, "group_speed_mps = 0.0"),
    );
}

#[test]
fn non_positive_control_step_names_key_line_and_value() {
    for (written, shown) in [("0.0", "0"), ("-1.0", "-1"), ("-0.0", "-0")] {
        let text = paper_edited("dt_s = 1.0", &format!("dt_s = {written}"));
        assert_names(&text, "control.dt_s", shown, line_of(&text, "dt_s = "));
    }
}

#[test]
fn more_vehicles_than_slots_needs_surplus_spare() {
    let seven = paper_edited(
        "  [1000.0, -4000.0],\n]",
        "  [1000.0, -4000.0],\n  [0.0, 0.0],\n]",
    );
    let p = assert_names(
        &seven,
        "mission.start_positions",
        "7 vehicles",
        line_of(&seven, "start_positions = ["),
    );
    assert!(
        p.allowed.contains("6 slots") && p.allowed.contains("surplus = \"spare\""),
        "{p:?}"
    );
    let spare = seven.replacen("turn = \"ccw\"", "turn = \"ccw\"\nsurplus = \"spare\"", 1);
    let validated = parse("scenario.toml", &spare).unwrap();
    assert!(validated.warnings.is_empty());
    // And it flies: the seventh vehicle is a spare.
    let plan = MissionPlan::from_config(&validated.config).unwrap();
    assert_eq!(plan.vehicles, 7);
}

#[test]
fn overlapping_slot_circles_are_refused() {
    // Hexagon neighbours are 1500 m apart: circles of 800 m overlap, 740 m do not.
    let text = paper_edited("serve_radius_m = 400.0", "serve_radius_m = 800.0");
    let p = assert_names(
        &text,
        "mission.serve_radius_m",
        "800",
        line_of(&text, "serve_radius_m = 800.0"),
    );
    assert!(
        p.allowed.contains("slots 0 and 1 are 1500.0 m apart"),
        "{p:?}"
    );
    assert!(
        p.allowed.contains("below 750.0 m") && p.allowed.contains("(6 overlapping pair(s))"),
        "{p:?}"
    );
    parse(
        "ok.toml",
        &paper_edited("serve_radius_m = 400.0", "serve_radius_m = 740.0"),
    )
    .unwrap();
    let text = paper_edited("serve_b_radius_m = 100.0", "serve_b_radius_m = 750.0");
    assert_names(
        &text,
        "mission.serve_b_radius_m",
        "750",
        line_of(&text, "serve_b_radius_m = 750.0"),
    );
}

#[test]
fn nan_and_infinity_are_refused_by_key() {
    let text = paper_edited("lookahead_m = 60.0", "lookahead_m = nan");
    assert_names(
        &text,
        "control.lookahead_m",
        "NaN",
        line_of(&text, "lookahead_m = nan"),
    );
    let text = paper_edited("gamma = 1.0", "gamma = -nan");
    assert_names(
        &text,
        "error_feedback.gamma",
        "NaN",
        line_of(&text, "gamma = -nan"),
    );
    let text = paper_edited("transfer_at_s = 600.0", "transfer_at_s = inf");
    assert_names(
        &text,
        "mission.transfer_at_s",
        "inf",
        line_of(&text, "transfer_at_s = inf"),
    );
    let text = paper_edited("[-3500.0, 1500.0]", "[-3500.0, nan]");
    assert_names(
        &text,
        "mission.start_positions[4]",
        "[-3500, NaN]",
        line_of(&text, "[-3500.0, nan]"),
    );
    let text = paper_edited("m = -1.0, b = 6204.0", "m = -1.0, b = nan");
    assert_names(
        &text,
        "mission.group_path.pieces[1].b",
        "NaN",
        line_of(&text, "b = nan"),
    );
    let text = paper_edited(
        "[airframe]\n",
        "[airframe]\nwind = { velocity_mps = [nan, 0.0] }\n",
    );
    assert_names(
        &text,
        "airframe.wind.velocity_mps[0]",
        "NaN",
        line_of(&text, "wind = "),
    );
    let text = paper_edited("[scenario]\n", "[energy]\nc1 = nan\n\n[scenario]\n");
    assert_names(&text, "energy.c1", "NaN", line_of(&text, "c1 = nan"));
}

#[test]
fn unknown_keys_are_named_by_toml_with_their_line() {
    let text = paper_edited("lookahead_m = 60.0", "lookahed_m = 60.0");
    let err = parse("scenario.toml", &text).unwrap_err();
    assert!(matches!(err, ConfigError::Syntax { .. }), "{err:?}");
    let message = err.to_string();
    let line = line_of(&text, "lookahed_m");
    assert!(
        message.starts_with(&format!("scenario.toml:{line}: ")),
        "{message}"
    );
    assert!(message.contains(&format!("line {line}")), "{message}");
    assert!(message.contains("unknown field `lookahed_m`"), "{message}");
    assert!(
        message.contains("lookahead_m"),
        "the message lists the expected keys: {message}"
    );
    // The offending line is quoted, value included.
    assert!(message.contains("lookahed_m = 60.0"), "{message}");
    // In an inline table too.
    let text = paper_edited(
        "[airframe]\n",
        "[airframe]\nwind = { velocity = [1.0, 0.0] }\n",
    );
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains("unknown field `velocity`")
            && message.contains(&format!("line {}", line_of(&text, "wind = "))),
        "{message}"
    );
    // Inside [mission], whose tagged enums hide positions from toml: the key's own line.
    let text = paper_edited("assign_at_s = 60.0", "asign_at_s = 60.0");
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {}", line_of(&text, "asign_at_s"))),
        "{message}"
    );
    assert!(
        message.contains("unknown field `asign_at_s`") && message.contains("asign_at_s = 60.0"),
        "{message}"
    );
    let text = paper_edited("sides = 6", "sidez = 6");
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {}", line_of(&text, "sidez")))
            && message.contains("unknown field `sidez`"),
        "{message}"
    );
    assert!(
        message.contains("sidez = 6") && message.contains("[mission.formation]"),
        "{message}"
    );
    let text = paper_edited(
        "[mission.group_path]\n",
        "[mission.group_path]\nmax_cord_m = 3.0\n",
    );
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {}", line_of(&text, "max_cord_m"))),
        "{message}"
    );
    // With mistakes in [control] and in [mission], the first one in the file is reported.
    let text = paper_edited("lookahead_m = 60.0", "lookahed_m = 60.0").replacen(
        "assign_at_s",
        "asign_at_s",
        1,
    );
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains("`lookahed_m`") && !message.contains("asign_at_s ="),
        "{message}"
    );
}

#[test]
fn values_of_the_wrong_type_are_named_with_their_line() {
    let text = paper_edited("dt_s = 1.0", "dt_s = \"1\"");
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {}", line_of(&text, "dt_s = ")))
            && message.contains("dt_s = \"1\""),
        "{message}"
    );
    assert!(
        message.contains("invalid type: string \"1\", expected f64"),
        "{message}"
    );
    // A field of the mission: its own line, quoted.
    let text = paper_edited("assign_at_s = 60.0", "assign_at_s = \"sixty\"");
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {}", line_of(&text, "assign_at_s = "))),
        "{message}"
    );
    assert!(
        message.contains("assign_at_s = \"sixty\"") && message.contains("expected f64"),
        "{message}"
    );
    // Inside a tagged table nested in the mission (the formation shape) toml can only name the
    // table: its header line, and the value.
    let text = paper_edited("sides = 6", "sides = \"six\"");
    let message = parse("scenario.toml", &text).unwrap_err().to_string();
    assert!(
        message.contains(&format!("line {}", line_of(&text, "[mission.formation]")))
            && message.contains("\"six\""),
        "{message}"
    );
}

#[test]
fn transfer_not_after_assignment_is_refused() {
    for written in ["60.0", "30.0"] {
        let text = paper_edited(
            "transfer_at_s = 600.0",
            &format!("transfer_at_s = {written}"),
        );
        let shown = written.trim_end_matches(".0");
        let p = assert_names(
            &text,
            "mission.transfer_at_s",
            shown,
            line_of(&text, "transfer_at_s = "),
        );
        assert!(p.allowed.contains("mission.assign_at_s = 60"), "{p:?}");
    }
}

#[test]
fn empty_start_list_is_refused() {
    let start = PAPER_HEXAGON_TOML.find("start_positions = [").unwrap();
    let end = start + PAPER_HEXAGON_TOML[start..].find("\n]\n").unwrap() + 3;
    let text = format!(
        "{}start_positions = []\n{}",
        &PAPER_HEXAGON_TOML[..start],
        &PAPER_HEXAGON_TOML[end..]
    );
    let p = assert_names(
        &text,
        "mission.start_positions",
        "[]",
        line_of(&text, "start_positions = []"),
    );
    assert!(p.allowed.contains("one [x, y] start per vehicle"), "{p:?}");
}

#[test]
fn bad_override_syntax_names_the_assignment() {
    for (assignment, expected) in [
        ("control.lookahead_m", "expected KEY=VALUE"),
        ("=80", "is not a dotted key path"),
        ("control..lookahead_m=80", "is not a dotted key path"),
        (
            "mission.start_positions[0]=[1.0, 2.0]",
            "is not a dotted key path",
        ),
        ("control.dt_s.x=1", "`dt_s` holds a value, not a table"),
    ] {
        let err = apply_overrides(PAPER_HEXAGON_TOML, &[assignment.to_string()]).unwrap_err();
        let message = err.to_string();
        assert!(
            message.starts_with(&format!("--set {assignment}: ")),
            "{message}"
        );
        assert!(message.contains(expected), "{assignment}: {message}");
    }
    // A well-formed override with a bad value is validated like the file, and the message says
    // where the value came from (the line of the generated text would point into the file).
    let err = parse_with_overrides(
        "paper.toml",
        PAPER_HEXAGON_TOML,
        &["control.dt_s=-2".into()],
    )
    .unwrap_err();
    let message = err.to_string();
    assert!(
        message.contains("`control.dt_s` = -2") && message.contains("--set control.dt_s=-2"),
        "{message}"
    );
    let err = parse_with_overrides(
        "paper.toml",
        PAPER_HEXAGON_TOML,
        &["mission.loose_coupling_epsilon_m=-1".into()],
    )
    .unwrap_err();
    let message = err.to_string();
    assert!(
        message.contains("`mission.loose_coupling_epsilon_m` = -1") && message.contains("--set"),
        "{message}"
    );
    // An override of the wrong type: toml's message, which quotes the value.
    let err = parse_with_overrides(
        "paper.toml",
        PAPER_HEXAGON_TOML,
        &["control.dt_s=fast".into()],
    )
    .unwrap_err();
    assert!(err.to_string().contains("\"fast\""), "{err}");
}

#[test]
fn lookahead_beyond_a_loiter_diameter_is_a_warning_not_an_error() {
    let text = paper_edited("serve_b_radius_m = 100.0", "serve_b_radius_m = 25.0");
    let validated = parse("scenario.toml", &text).unwrap();
    assert_eq!(validated.warnings.len(), 1, "{:?}", validated.warnings);
    let w = &validated.warnings[0];
    assert!(w.warning && w.key == "mission.serve_b_radius_m" && w.value == "25");
    assert_eq!(w.line, Some(line_of(&text, "serve_b_radius_m = 25.0")));
    assert!(
        w.to_string().starts_with(&format!(
            "warning: line {}: ",
            line_of(&text, "serve_b_radius_m")
        )),
        "{w}"
    );
}

#[test]
fn path_sampling_that_would_exhaust_memory_is_refused() {
    // 2 µm chords over ≈ 7 km of eq. 16 would be ≈ 4·10⁹ vertices.
    let text = paper_edited(
        "[mission.group_path]\n",
        "[mission.group_path]\nmax_chord_m = 0.000002\n",
    );
    let p = assert_names(
        &text,
        "mission.group_path.max_chord_m",
        "0.000002",
        line_of(&text, "max_chord_m = "),
    );
    assert!(p.allowed.contains("vertices"), "{p:?}");
    // A slope that overflows the sampling bound.
    let text = paper_edited(
        "a = 400.0, k = 0.005, m = 1.0",
        "a = 1e300, k = 1e10, m = 1.0",
    );
    let (found, _) = problems(&text);
    assert!(
        found
            .iter()
            .any(|p| p.key == "mission.group_path.max_chord_m"),
        "{found:#?}"
    );
    // The paper's own sampling is accepted and compiles.
    Fleet::build(&Config::paper()).unwrap();
}

#[test]
fn formations_too_large_to_build_are_refused_before_they_are_built() {
    let text = paper_edited("sides = 6", "sides = 1000000000000");
    let p = assert_names(
        &text,
        "mission.formation.sides",
        "1000000000000 slots",
        line_of(&text, "sides = "),
    );
    assert!(p.allowed.contains("at most 1000000 slots"), "{p:?}");
    // At the ceiling, a million slots 9.4 mm apart overlap pairwise (≈ 10¹¹ pairs with 400 m
    // circles, which listing would exhaust memory): reported at once, the count bounded.
    let text = paper_edited("sides = 6", "sides = 1000000");
    let (found, _) = problems(&text);
    let overlap = found
        .iter()
        .find(|p| p.key == "mission.serve_radius_m")
        .expect("overlap reported");
    assert!(
        overlap.allowed.contains("slots 0 and 1 are 0.0 m apart"),
        "{overlap:?}"
    );
    assert!(overlap.allowed.contains("(at least "), "{overlap:?}");
    // A sparse formation is counted exactly: 200 slots on a 1500 m circle, 47 m apart, with
    // 20 m circles do not overlap; with 30 m circles each touches its neighbour: 200 pairs.
    let ring_of_200 = |r: &str| {
        paper_edited("sides = 6", "sides = 200")
            .replacen(
                "serve_radius_m = 400.0",
                &format!("serve_radius_m = {r}"),
                1,
            )
            .replacen(
                "serve_b_radius_m = 100.0",
                &format!("serve_b_radius_m = {r}"),
                1,
            )
            .replacen("lookahead_m = 60.0", "lookahead_m = 30.0", 1)
            .replacen("start_radius_m = 100.0", "start_radius_m = 20.0", 1)
    };
    parse("sparse.toml", &ring_of_200("20.0")).unwrap();
    let (found, _) = problems(&ring_of_200("30.0"));
    let overlap = found
        .iter()
        .find(|p| p.key == "mission.serve_radius_m")
        .expect("overlap reported");
    assert!(
        overlap.allowed.contains("slots 0 and 1 are 47.1 m apart"),
        "{overlap:?}"
    );
    assert!(
        overlap.allowed.contains("(200 overlapping pair(s))"),
        "{overlap:?}"
    );
    let text = paper_edited(
        "shape = \"polygon\"\nsides = 6\nradius_m = 1500.0",
        "shape = \"rings\"\nring_radii_m = [1500.0, 3000.0, 4500.0]\ncounts = [9223372036854775807, 9223372036854775807, 9223372036854775807]",
    );
    let (found, _) = problems(&text);
    assert!(
        found.iter().any(|p| p.key == "mission.formation.counts"),
        "{found:#?}"
    );
}

#[test]
fn config_show_output_parses_back_to_the_same_config() {
    let line = |kind: &str| {
        Follow {
            dt_s: 0.1,
            lookahead_m: 60.0,
            speed_mps: 30.0,
            position: [0.0, 30.0],
            heading_deg: 10.0,
            path: kind,
            duration_s: 30.0,
        }
        .toml()
    };
    let texts = [
        PAPER_HEXAGON_TOML.to_string(),
        apply_overrides(
            PAPER_HEXAGON_TOML,
            &[
                "airframe.model=realistic".into(),
                "airframe.wind.velocity_mps=[5.0, 3.0]".into(),
                "airframe.wind.turbulence={ kind = \"dryden\", sigma_mps = 1.5, length_scale_m = 533.0 }".into(),
                "updates.policy=periodic".into(),
                "updates.rate_hz=0.2".into(),
                "scenario.duration_s=123.4".into(),
                "mission.assignment={ kind = \"energy\", speed_mps = 30.0 }".into(),
                "control.dt_s=0.1".into(),
                "error_feedback.gamma=0.123456789012345".into(),
            ],
        )
        .unwrap(),
        paper_edited("shape = \"polygon\"\nsides = 6\nradius_m = 1500.0", "shape = \"lattice\"\nspacing_m = 1500.0\ncount = 7"),
        line("{ kind = \"line\", from = [0.0, 0.0], to = [1000.0, 0.0] }"),
        line("{ kind = \"circle\", centre = [1.5, -2.5], radius_m = 400.0, turn = \"cw\" }"),
        line("{ kind = \"polyline\", points = [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]] }"),
        line("{ kind = \"sine\", pieces = [{ x_from = 0.0, x_to = 500.0, a = 40.0, k = 0.01, m = 0.5, b = 1.0 }] }"),
    ];
    for text in texts {
        let config = parse("original.toml", &text)
            .unwrap_or_else(|e| panic!("{e}\n{text}"))
            .config;
        let shown = to_toml(&config);
        let again = parse("shown.toml", &shown)
            .unwrap_or_else(|e| panic!("{e}\n{shown}"))
            .config;
        assert_eq!(again, config, "round trip changed the config:\n{shown}");
        assert_eq!(to_toml(&again), shown, "showing is not idempotent");
    }
}

/// A TOML value a user might type, good or bad.
fn any_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        (-1e4..1e4f64).prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        prop::sample::select(vec![
            "0",
            "-1",
            "1",
            "6",
            "7",
            "100000",
            "1000000000",
            "18446744073709551615",
            "0.0",
            "-0.0",
            "1e-300",
            "1e300",
            "nan",
            "-nan",
            "inf",
            "-inf",
            "\"\"",
            "\"x\"",
            "\"realistic\"",
            "\"ccw\"",
            "\"polygon\"",
            "\"spare\"",
            "true",
            "[]",
            "[1.0]",
            "[1.0, 2.0]",
            "[[1.0, 2.0]]",
            "[[nan, 0.0], [1.0, 1.0]]",
            "{}",
            "{ kind = \"none\" }",
            "{ kind = \"dryden\", sigma_mps = 1e9, length_scale_m = 0.0 }",
            "{ shape = \"lattice\", spacing_m = 1.0, count = 99999 }",
            "{ shape = \"rings\", ring_radii_m = [0.0], counts = [0] }",
            "{ shape = \"slots_csv\", path = \"x.csv\" }",
            "{ kind = \"bottleneck\" }",
            "1979-05-27",
            "'''\nx'''",
        ])
        .prop_map(str::to_string),
        "[ -~]{0,12}",
    ]
}

/// One edit of the paper text: a value replaced, a line dropped or repeated, a key added, or
/// the text cut short.
#[derive(Debug, Clone)]
enum Edit {
    Value(prop::sample::Index, String),
    Drop(prop::sample::Index),
    Repeat(prop::sample::Index),
    AddKey(prop::sample::Index, String, String),
    Truncate(prop::sample::Index),
}

fn any_edit() -> impl Strategy<Value = Edit> {
    let key = prop::sample::select(vec![
        "dt_s",
        "sides",
        "count",
        "radius_m",
        "surplus",
        "policy",
        "rate_hz",
        "kind",
        "model",
        "substeps",
        "max_chord_m",
        "seed",
        "duration_s",
        "bank_limit_deg",
        "wind",
        "turbulence",
        "x",
        "strategy",
        "faults",
    ])
    .prop_map(str::to_string);
    prop_oneof![
        4 => (any::<prop::sample::Index>(), any_value()).prop_map(|(i, v)| Edit::Value(i, v)),
        1 => any::<prop::sample::Index>().prop_map(Edit::Drop),
        1 => any::<prop::sample::Index>().prop_map(Edit::Repeat),
        1 => (any::<prop::sample::Index>(), key, any_value()).prop_map(|(i, k, v)| Edit::AddKey(i, k, v)),
        1 => any::<prop::sample::Index>().prop_map(Edit::Truncate),
    ]
}

fn apply(text: &str, edit: &Edit) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return String::new();
    }
    match edit {
        Edit::Value(i, value) => {
            let at = i.index(lines.len());
            let line = &mut lines[at];
            if let Some(eq) = line.find('=') {
                *line = format!("{}= {value}", &line[..eq]);
            } else {
                line.push_str(value);
            }
        }
        Edit::Drop(i) => {
            lines.remove(i.index(lines.len()));
        }
        Edit::Repeat(i) => {
            let at = i.index(lines.len());
            lines.insert(at, lines[at].clone());
        }
        Edit::AddKey(i, key, value) => {
            lines.insert(i.index(lines.len() + 1), format!("{key} = {value}"))
        }
        Edit::Truncate(i) => {
            let joined = lines.join("\n");
            let mut cut = i.index(joined.len() + 1);
            while !joined.is_char_boundary(cut) {
                cut -= 1;
            }
            return joined[..cut].to_string();
        }
    }
    lines.join("\n")
}

/// Whatever the text, parsing answers; a text it accepts compiles into a fleet and shows as
/// TOML that parses back to the same configuration.
fn parse_never_panics(text: &str) -> Result<(), TestCaseError> {
    if let Ok(validated) = parse("fuzz.toml", text) {
        let config = validated.config;
        // Building samples the paths and the formation: it must neither panic nor refuse what
        // validation accepted (except slots_csv shapes, whose file the pure core cannot read).
        match Fleet::build(&config) {
            Ok(fleet) => prop_assert!(fleet.plan.vehicles >= 1),
            Err(e) => prop_assert!(
                e.to_string().contains("slots_csv"),
                "validated but does not build: {e}\n{text}"
            ),
        }
        let shown = to_toml(&config);
        let again = parse("shown.toml", &shown);
        prop_assert!(
            again.as_ref().map(|v| &v.config) == Ok(&config),
            "round trip: {again:?}\n{shown}"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn parse_never_panics_on_edited_paper_configs(edits in prop::collection::vec(any_edit(), 1..4)) {
        let text = edits.iter().fold(PAPER_HEXAGON_TOML.to_string(), |t, e| apply(&t, e));
        parse_never_panics(&text)?;
    }

    #[test]
    fn parse_never_panics_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        parse_never_panics(&String::from_utf8_lossy(&bytes))?;
    }

    #[test]
    fn parse_never_panics_on_overrides(assignment in "[a-z_.\\[\\]0-9]{1,30}=?[ -~]{0,16}") {
        match config::parse_with_overrides("fuzz.toml", PAPER_HEXAGON_TOML, &[assignment]) {
            Ok(v) => parse_never_panics(&to_toml(&v.config))?,
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

/// The one error of `text` for `key` (which must exist), as the user sees it.
#[track_caller]
fn error_text(text: &str, key: &str) -> String {
    the_error(text, key).0.to_string()
}

#[test]
fn a_cruise_speed_outside_the_speed_hold_band_is_refused_naming_both_keys_and_the_fix() {
    // Below the band: the speed hold would fly 22 m/s for the 20 asked for.
    let text = paper_edited("cruise_speed_mps = 30.0", "cruise_speed_mps = 20.0");
    let message = error_text(&text, "control.cruise_speed_mps");
    for needed in [
        "line 11",
        "control.cruise_speed_mps",
        "error_feedback.min_speed_mps",
        "22 m/s",
        "lower error_feedback.min_speed_mps to ≤ 20",
    ] {
        assert!(message.contains(needed), "`{needed}` not in: {message}");
    }
    // Above it, and above the airframe's limit too: one error per limit, each naming its key.
    let text = paper_edited("cruise_speed_mps = 30.0", "cruise_speed_mps = 45.0");
    let (problems, _) = problems(&text);
    let messages: Vec<String> = problems
        .iter()
        .filter(|p| p.key == "control.cruise_speed_mps")
        .map(|p| p.to_string())
        .collect();
    assert_eq!(messages.len(), 2, "{messages:#?}");
    assert!(messages[0].contains("raise error_feedback.max_speed_mps to ≥ 45"));
    assert!(messages[1].contains("raise airframe.max_airspeed_mps to ≥ 45"));
    // Widening the band as the message says makes the same cruise speed valid.
    let widened = format!("{text}\n").replacen(
        "damping_ratio = 0.7",
        "damping_ratio = 0.7\nmax_speed_mps = 45.0",
        1,
    );
    let widened = widened.replacen(
        "model = \"ideal\"",
        "model = \"ideal\"\nmax_airspeed_mps = 46.0",
        1,
    );
    let validated = parse("scenario.toml", &widened).expect("the band now holds 45 m/s");
    assert!(validated.warnings.is_empty(), "{:?}", validated.warnings);
}

#[test]
fn a_group_speed_the_vehicles_cannot_hold_and_a_clamped_initial_speed_are_refused() {
    let text = paper_edited("group_speed_mps = 30.0", "group_speed_mps = 41.0");
    let message = error_text(&text, "mission.group_speed_mps");
    assert!(
        message.contains("error_feedback.max_speed_mps") && message.contains("≥ 41"),
        "{message}"
    );
    let follow = Follow {
        dt_s: 1.0,
        lookahead_m: 60.0,
        speed_mps: 30.0,
        position: [0.0, 0.0],
        heading_deg: 0.0,
        path: "{ kind = \"line\", from = [0.0, 0.0], to = [1000.0, 0.0] }",
        duration_s: 10.0,
    }
    .toml()
    .replacen(
        "heading_deg = 0.0",
        "heading_deg = 0.0, speed_mps = 15.0",
        1,
    );
    let message = error_text(&follow, "mission.initial.speed_mps");
    assert!(
        message.contains("airframe.min_airspeed_mps") && message.contains("18 m/s"),
        "{message}"
    );
}

#[test]
fn a_controller_envelope_beyond_the_airframe_limits_is_a_warning_naming_both_keys() {
    let text = paper_edited(
        "damping_ratio = 0.7",
        "damping_ratio = 0.7\nmin_speed_mps = 15.0\nmax_accel_mps2 = 4.0",
    );
    let validated = parse("scenario.toml", &text).expect("warnings only");
    let warnings: Vec<String> = validated.warnings.iter().map(|w| w.to_string()).collect();
    assert_eq!(warnings.len(), 2, "{warnings:#?}");
    assert!(
        warnings[0].contains("error_feedback.min_speed_mps")
            && warnings[0].contains("airframe.min_airspeed_mps = 18"),
        "{}",
        warnings[0]
    );
    assert!(
        warnings[1].contains("error_feedback.max_accel_mps2")
            && warnings[1].contains("airframe.max_along_accel_mps2 = 3"),
        "{}",
        warnings[1]
    );
}
