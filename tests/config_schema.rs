//! `uavbs config schema` and `uavbs config check --format json`: what editors and scripts read.
//! The schema is checked by an independent validator (Python's `jsonschema`, which `.ci/run`
//! installs) against every scenario the project ships and against broken ones.
mod common;

use common::binaries::{stderr, stdout, uavbs};
use serde_json::Value;
use std::process::Command;

fn schema() -> Value {
    let out = uavbs(&["config", "schema"]);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_str(&stdout(&out)).expect("the schema is JSON")
}

/// Every property that is neither a reference to a documented definition nor a variant's tag
/// carries a description: the editor shows each key's meaning.
#[test]
fn every_key_of_the_schema_is_explained() {
    fn walk(node: &Value, path: &str, undocumented: &mut Vec<String>) {
        let Some(object) = node.as_object() else {
            return;
        };
        if let Some(properties) = object.get("properties").and_then(Value::as_object) {
            for (key, property) in properties {
                let is_tag = property.get("const").is_some();
                let is_reference =
                    property.get("$ref").is_some() || property.get("allOf").is_some();
                if !(is_tag || is_reference || property.get("description").is_some()) {
                    undocumented.push(format!("{path}.{key}"));
                }
                walk(property, &format!("{path}.{key}"), undocumented);
            }
        }
        for alternative in ["oneOf", "anyOf", "allOf"] {
            for (i, variant) in object
                .get(alternative)
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .enumerate()
            {
                walk(variant, &format!("{path}[{i}]"), undocumented);
            }
        }
    }
    let schema = schema();
    let mut undocumented = Vec::new();
    walk(&schema, "config", &mut undocumented);
    let definitions = schema["$defs"].as_object().expect("definitions");
    for (name, definition) in definitions {
        assert!(
            definition.get("description").is_some(),
            "definition {name} has no description"
        );
        walk(definition, name, &mut undocumented);
    }
    assert!(
        undocumented.is_empty(),
        "undocumented keys: {undocumented:?}"
    );
    // The defaults are the ones a run uses.
    assert_eq!(definitions["Control"]["properties"]["dt_s"]["default"], 1.0);
    assert_eq!(
        definitions["Control"]["properties"]["lookahead_m"]["default"],
        60.0
    );
    assert!(definitions.len() >= 20, "{} definitions", definitions.len());
}

/// The schema accepts every configuration the project ships and every default `config show`
/// writes, and refuses an unknown key, a wrong type and an unknown variant, as `config check`
/// does.
#[test]
fn an_independent_validator_agrees_with_config_check() {
    let probe = Command::new("python3")
        .args(["-c", "import jsonschema, tomllib"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have python3 with jsonschema (.ci/run pip-installs it)"
        );
        println!("skipped: python3 with jsonschema and tomllib is absent");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let schema_path = tmp.path().join("schema.json");
    std::fs::write(&schema_path, schema().to_string()).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let shown = uavbs(&["config", "show", "--set", "airframe.model=realistic"]);
    assert!(shown.status.success());
    std::fs::write(tmp.path().join("shown.toml"), stdout(&shown)).unwrap();
    let paper = std::fs::read_to_string(root.join("config/paper-hexagon.toml")).unwrap();
    let cases: Vec<(&str, String, bool)> = vec![
        ("paper", paper.clone(), true),
        (
            "paper-law",
            std::fs::read_to_string(root.join("config/paper-law.toml")).unwrap(),
            true,
        ),
        ("shown", stdout(&shown), true),
        (
            "unknown key",
            paper.replacen("[control]", "[control]\nlookahed_m = 60.0", 1),
            false,
        ),
        (
            "wrong type",
            stdout(&shown).replacen("dt_s = 1.0", "dt_s = \"fast\"", 1),
            false,
        ),
        (
            "unknown strategy",
            format!("{paper}\n[strategy]\nkind = \"swarm\"\n"),
            false,
        ),
    ];
    for (name, text, valid) in cases {
        let path = tmp.path().join(format!("{}.toml", name.replace(' ', "-")));
        std::fs::write(&path, &text).unwrap();
        // `config check` agrees with the schema on what is valid.
        let checked = uavbs(&["config", "check", path.to_str().unwrap()]);
        assert_eq!(
            checked.status.success(),
            valid,
            "{name}: {}",
            stderr(&checked)
        );
        let validated = Command::new("python3")
            .arg("-c")
            .arg(
                "import json, sys, tomllib, jsonschema\n\
                 schema = json.load(open(sys.argv[1]))\n\
                 config = tomllib.load(open(sys.argv[2], 'rb'))\n\
                 errors = list(jsonschema.Draft202012Validator(schema).iter_errors(config))\n\
                 print(len(errors)); [print(e.message) for e in errors]",
            )
            .arg(&schema_path)
            .arg(&path)
            .output()
            .unwrap();
        let report = stdout(&validated);
        assert!(validated.status.success(), "{name}: {}", stderr(&validated));
        let errors: usize = report.lines().next().unwrap().parse().unwrap();
        assert_eq!(errors == 0, valid, "{name}: {report}");
    }
}

#[test]
fn check_as_json_lists_each_problem_with_key_line_and_message() {
    let tmp = tempfile::tempdir().unwrap();
    let paper = uavbs(&["config", "show"]);
    let text = stdout(&paper)
        .replacen("dt_s = 1.0", "dt_s = -1.0", 1)
        .replacen("lookahead_m = 60.0", "lookahead_m = 0.0", 1);
    let path = tmp.path().join("bad.toml");
    std::fs::write(&path, &text).unwrap();
    let line_of = |needle: &str| text.lines().position(|l| l.starts_with(needle)).unwrap() + 1;
    let out = uavbs(&[
        "config",
        "check",
        path.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let report: Value = serde_json::from_str(&stdout(&out)).expect("stdout is one JSON object");
    assert_eq!(report["valid"], false);
    let problems = report["problems"].as_array().unwrap();
    let dt = problems
        .iter()
        .find(|p| p["key"] == "control.dt_s")
        .expect("dt_s is named");
    assert_eq!(dt["severity"], "error");
    assert_eq!(dt["line"], line_of("dt_s = "));
    assert_eq!(dt["value"], "-1");
    assert!(dt["message"].as_str().unwrap().contains("between"));
    let lookahead = problems
        .iter()
        .find(|p| p["key"] == "control.lookahead_m")
        .expect("lookahead_m is named");
    assert_eq!(lookahead["line"], line_of("lookahead_m = "));

    // A syntax error is one problem with the line toml names.
    std::fs::write(&path, "[scenario]\nname = \"x\"\nseed = = 3\n").unwrap();
    let out = uavbs(&[
        "config",
        "check",
        path.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let report: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(report["problems"][0]["line"], 3);

    // A valid file: valid, exit 0, its warnings listed.
    let paper_path = tmp.path().join("paper.toml");
    std::fs::write(&paper_path, stdout(&paper)).unwrap();
    let out = uavbs(&[
        "config",
        "check",
        paper_path.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(report["valid"], true);
    assert!(report["problems"]
        .as_array()
        .unwrap()
        .iter()
        .all(|p| p["severity"] == "warning"));
}
