//! `uavbs compare --link-sweep` (docs/links.md, "Figures"): link_sweep.csv has one row per
//! strategy and condition, its numbers are those of a direct `uavbs run` of the same condition,
//! and the three figures have a line per strategy and their axis labels.
mod common;

use common::binaries::{stderr, summary, uavbs};
use std::collections::BTreeSet;
use std::path::Path;
use uavbs::experiments::link_sweep::{conditions, strategies, CSV_COLUMNS, FIGURES};

type Row = std::collections::HashMap<String, String>;

fn rows(csv_path: &Path) -> Vec<Row> {
    let mut reader = csv::Reader::from_path(csv_path).unwrap();
    let headers = reader.headers().unwrap().clone();
    assert_eq!(headers.iter().collect::<Vec<_>>(), CSV_COLUMNS);
    reader
        .records()
        .map(|r| {
            let r = r.unwrap();
            headers
                .iter()
                .zip(r.iter())
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

fn number(row: &Row, column: &str) -> f64 {
    row[column]
        .parse()
        .unwrap_or_else(|e| panic!("{column} = {:?}: {e}", row[column]))
}

/// A direct `uavbs run` with `sets`; returns its summary.json.
fn run_directly(dir: &Path, sets: &[String]) -> serde_json::Value {
    let mut args = vec![
        "run".to_string(),
        "--no-report".into(),
        "--out".into(),
        dir.display().to_string(),
    ];
    for s in sets {
        args.extend(["--set".to_string(), s.clone()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = uavbs(&args);
    assert!(out.status.success(), "uavbs {args:?}: {}", stderr(&out));
    summary(dir)
}

fn transfer_of(summary: &serde_json::Value) -> (u64, f64) {
    let stage = summary["formation"]["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == "transfer")
        .expect("a transfer stage");
    (
        stage["samples"].as_u64().unwrap(),
        stage["max_position_error_m"].as_f64().unwrap(),
    )
}

fn link_total(summary: &serde_json::Value, count: &str) -> u64 {
    summary["links"]["classes"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c[count].as_u64().unwrap())
        .sum()
}

#[test]
fn the_link_sweep_tabulates_and_plots_every_strategy_under_every_condition() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("compare");
    let o = uavbs(&[
        "compare",
        "--engine",
        "inproc",
        "--link-sweep",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    // One row per (strategy, condition), in strategy order.
    let rows = rows(&out.join("link_sweep.csv"));
    let (strategies, conditions) = (strategies(), conditions());
    assert_eq!(rows.len(), strategies.len() * conditions.len());
    let keys: BTreeSet<(String, String, String, String, String, String)> = rows
        .iter()
        .map(|r| {
            let k = |c: &str| r[c].clone();
            (
                k("strategy"),
                k("axis"),
                k("loss_p"),
                k("latency_ms"),
                k("vehicles"),
                k("dt_s"),
            )
        })
        .collect();
    assert_eq!(keys.len(), rows.len(), "a (strategy, condition) twice");
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row["strategy"], strategies[i / conditions.len()].label);
        assert_eq!(row["axis"], conditions[i % conditions.len()].axis.name());
    }

    // A loss condition and a load condition agree with direct runs of the same overrides.
    let find = |strategy: &str, axis: &str, pick: &dyn Fn(&Row) -> bool| {
        let (s, c) = rows
            .iter()
            .enumerate()
            .find(|(_, r)| r["strategy"] == strategy && r["axis"] == axis && pick(r))
            .map(|(i, _)| {
                (
                    &strategies[i / conditions.len()],
                    conditions[i % conditions.len()],
                )
            })
            .unwrap_or_else(|| panic!("no row {strategy} {axis}"));
        let row = rows
            .iter()
            .find(|r| r["strategy"] == strategy && r["axis"] == axis && pick(r))
            .unwrap();
        let mut sets = s.overrides.clone();
        sets.extend(c.overrides());
        (row.clone(), sets)
    };
    let cases = [
        find("tight virtual structure", "loss", &|r| r["loss_p"] == "0.2"),
        find("leader-follower, hold", "load", &|r| {
            r["vehicles"] == "24" && r["dt_s"] == "0.1"
        }),
    ];
    for (k, (row, sets)) in cases.iter().enumerate() {
        let direct = run_directly(&tmp.path().join(format!("direct-{k}")), sets);
        let (samples, max_error) = transfer_of(&direct);
        assert_eq!(number(row, "transfer_samples") as u64, samples, "{sets:?}");
        assert_eq!(number(row, "transfer_max_error_m"), max_error, "{sets:?}");
        for (column, count) in [
            ("link_offered", "offered"),
            ("link_lost", "lost"),
            ("link_queue_dropped", "queue_dropped"),
        ] {
            assert_eq!(
                number(row, column) as u64,
                link_total(&direct, count),
                "{column} {sets:?}"
            );
        }
        assert_eq!(
            number(row, "offered_bytes_per_s"),
            direct["links"]["offered_bytes_per_s"].as_f64().unwrap()
        );
        assert!(
            number(row, "link_lost") > 0.0,
            "the radio lost nothing: {sets:?}"
        );
    }
    // The load row's share of the capacity is its offered load over the channel's rate.
    let (load, _) = &cases[1];
    let capacity = number(load, "capacity_bytes_per_s");
    assert_eq!(capacity, 57_600.0 / 8.0);
    let percent = number(load, "offered_percent_of_capacity");
    assert!((percent - 100.0 * number(load, "offered_bytes_per_s") / capacity).abs() < 1e-9);

    // Each figure: a line per strategy in the plot and in the legend, the axis labels, and
    // the comparison page shows it.
    let page = std::fs::read_to_string(out.join("comparison.html")).unwrap();
    let palette = ["#1F77B4", "#FF7F0E", "#2CA02C", "#D62728", "#9467BD"];
    for (figure, axis_label) in FIGURES.iter().zip([
        "loss probability on every link",
        "one-way latency on every link (ms)",
        "fleet size and control period",
    ]) {
        let svg = std::fs::read_to_string(out.join(figure)).unwrap();
        for color in &palette[..strategies.len()] {
            let lines = svg
                .lines()
                .filter(|l| {
                    l.contains("<polyline")
                        && l.contains(&format!("stroke=\"{color}\""))
                        && l.contains("stroke-width=\"2\"")
                })
                .count();
            assert_eq!(lines, 2, "{figure}: strategy colour {color}");
        }
        assert!(svg.contains(axis_label), "{figure}: x axis");
        let y_label = if figure.starts_with("error") {
            "transfer max position error (m)"
        } else {
            "offered load, % of the channel"
        };
        assert!(svg.contains(y_label), "{figure}: y axis");
        for s in &strategies {
            assert!(svg.contains(&s.label), "{figure}: legend {}", s.label);
        }
        assert!(
            page.contains(&format!("src=\"{figure}\"")),
            "{figure} not in the page"
        );
    }
}
