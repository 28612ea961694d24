//! The run report against a synthetic but physically plausible run directory: six vehicles
//! circle their start points (r = 100 m), fly straight to the hexagon slots found by brute-force
//! assignment, circle them (r = 400 m), transfer along a sine-shaped group path and circle the new
//! slots (r = 100 m).

mod common;

use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use itertools::Itertools;
use serde_json::{json, Value};
use uavbs::report::analysis::{serve_circles, zoom_focus};
use uavbs::report::data::{Sample, Stage, Summary};
use uavbs::report::figures::{tracking_error_svg, trajectories_svg};
use uavbs::report::{render_comparison, render_run, ReportError, RunData};

const V: f64 = 30.0;
const N: usize = 6;
const HEX_R: f64 = 1500.0;
const AREA_A: (f64, f64) = (1062.0, 1062.0);
const R_START: f64 = 100.0;
const R_SERVE_A: f64 = 400.0;
const R_SERVE_B: f64 = 100.0;
const T_ASSIGN: f64 = 120.0;
const FAULT_T: f64 = 700.0;

type P = (f64, f64);

fn dist(a: P, b: P) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// One generated telemetry row.
#[derive(Clone, Copy)]
struct Row {
    t: f64,
    stage: &'static str,
    p: P,
    heading: f64,
    lat: f64,
    along: f64,
    reference: P,
    vp: P,
    err: f64,
}

struct Synthetic {
    rows: Vec<Vec<Row>>,
    starts: Vec<P>,
    slots: Vec<P>,
    pairs: Vec<[usize; 2]>,
    positions_at_assignment: Vec<P>,
    group_path: Vec<P>,
    /// First time index of serve_a per vehicle.
    serve_a_index: Vec<usize>,
}

fn slot(j: usize) -> P {
    let a = j as f64 * PI / 3.0;
    (AREA_A.0 + HEX_R * a.cos(), AREA_A.1 + HEX_R * a.sin())
}

fn circle_point(c: P, r: f64, theta: f64) -> P {
    (c.0 + r * theta.cos(), c.1 + r * theta.sin())
}

/// Group path: the centre moves at V along y = 1062 + 400·sin(0.005·(x − 1062)) + 0.3·(x − 1062).
fn group_path() -> Vec<P> {
    let f = |x: f64| AREA_A.1 + 400.0 * (0.005 * (x - AREA_A.0)).sin() + 0.3 * (x - AREA_A.0);
    let df = |x: f64| 2.0 * (0.005 * (x - AREA_A.0)).cos() + 0.3;
    let mut x = AREA_A.0;
    let mut out = vec![(x, f(x))];
    while x < AREA_A.0 + 3000.0 {
        x += V / (1.0 + df(x) * df(x)).sqrt();
        out.push((x, f(x)));
    }
    out
}

fn synthesize() -> Synthetic {
    let starts: Vec<P> = (0..N)
        .map(|i| (-3200.0 + 450.0 * i as f64, -2600.0 + 250.0 * (i % 3) as f64))
        .collect();
    let slots: Vec<P> = (0..N).map(slot).collect();
    let theta0: Vec<f64> = (0..N).map(|i| i as f64).collect();
    let positions: Vec<P> = (0..N)
        .map(|i| circle_point(starts[i], R_START, theta0[i] + V / R_START * T_ASSIGN))
        .collect();
    // Brute force is the oracle for N ≤ 8.
    let best = (0..N)
        .permutations(N)
        .min_by(|a, b| {
            let cost =
                |p: &Vec<usize>| (0..N).map(|i| dist(positions[i], slots[p[i]])).sum::<f64>();
            cost(a).total_cmp(&cost(b))
        })
        .unwrap();
    let pairs: Vec<[usize; 2]> = (0..N).map(|i| [i, best[i]]).collect();
    let path = group_path();

    // Per-vehicle timelines; transfer starts for everyone when the last one has served 300 s.
    let mut transit_end = [0.0; N];
    let mut entry = [(0.0, 0.0); N];
    let mut entry_theta = [0.0; N];
    for i in 0..N {
        let s = slots[best[i]];
        let d = {
            let (dx, dy) = (s.0 - positions[i].0, s.1 - positions[i].1);
            let n = dx.hypot(dy);
            (dx / n, dy / n)
        };
        // Tangent entry into the counter-clockwise circle.
        entry[i] = (s.0 + R_SERVE_A * d.1, s.1 - R_SERVE_A * d.0);
        entry_theta[i] = (entry[i].1 - s.1).atan2(entry[i].0 - s.0);
        transit_end[i] = T_ASSIGN + (dist(positions[i], entry[i]) / V).ceil();
    }
    let t_transfer = transit_end.iter().cloned().fold(0.0, f64::max) + 300.0;
    let t_serve_b = t_transfer + (path.len() - 1) as f64;
    let t_end = t_serve_b + 200.0;

    let mut rows = vec![Vec::new(); N];
    let mut serve_a_index = vec![0; N];
    let mut end_of_transfer = [(0.0, 0.0); N];
    for i in 0..N {
        let s = slots[best[i]];
        let offset = (s.0 - AREA_A.0, s.1 - AREA_A.1);
        let mut k = 0usize;
        let mut t = 0.0;
        let mut transfer_start_pos: Option<P> = None;
        while t <= t_end {
            let row = if t < T_ASSIGN {
                let th = theta0[i] + V / R_START * t;
                let p = circle_point(starts[i], R_START, th);
                Row {
                    t,
                    stage: "start",
                    p,
                    heading: th + PI / 2.0,
                    lat: V * V / R_START,
                    along: 0.0,
                    reference: circle_point(starts[i], R_START, th + 0.3),
                    vp: starts[i],
                    err: 0.4 * (0.1 * t).sin().abs(),
                }
            } else if t < transit_end[i] {
                let frac = (t - T_ASSIGN) / (transit_end[i] - T_ASSIGN);
                let a = positions[i];
                let p = (
                    a.0 + frac * (entry[i].0 - a.0),
                    a.1 + frac * (entry[i].1 - a.1),
                );
                let h = (entry[i].1 - a.1).atan2(entry[i].0 - a.0);
                Row {
                    t,
                    stage: "transit",
                    p,
                    heading: h,
                    lat: 0.05 * (-(t - T_ASSIGN) / 10.0).exp(),
                    along: 0.0,
                    reference: (p.0 + 60.0 * h.cos(), p.1 + 60.0 * h.sin()),
                    vp: s,
                    err: 0.2 + 2.0 * (-(t - T_ASSIGN) / 15.0).exp(),
                }
            } else if t < t_transfer {
                if serve_a_index[i] == 0 {
                    serve_a_index[i] = k;
                }
                let th = entry_theta[i] + V / R_SERVE_A * (t - transit_end[i]);
                let settle = 15.0 * (-(t - transit_end[i]) / 20.0).exp();
                let p = circle_point(s, R_SERVE_A + settle, th);
                Row {
                    t,
                    stage: "serve_a",
                    p,
                    heading: th + PI / 2.0,
                    lat: V * V / R_SERVE_A,
                    along: 0.0,
                    reference: circle_point(s, R_SERVE_A, th + 0.15),
                    vp: s,
                    err: settle,
                }
            } else if t < t_serve_b {
                let step = (t - t_transfer) as usize;
                let g = path[step];
                let vp = (g.0 + offset.0, g.1 + offset.1);
                let start =
                    *transfer_start_pos.get_or_insert(rows[i].last().map(|r: &Row| r.p).unwrap());
                let decay = (-(t - t_transfer) / 25.0).exp();
                let wobble = 3.0 * (0.05 * t + i as f64).sin();
                let p = (
                    vp.0 + (start.0 - vp.0 - offset.0 * 0.0) * decay + wobble,
                    vp.1 + (start.1 - vp.1) * decay - wobble,
                );
                let next = path[(step + 1).min(path.len() - 1)];
                let h = (next.1 - g.1).atan2(next.0 - g.0);
                end_of_transfer[i] = p;
                Row {
                    t,
                    stage: "transfer",
                    p,
                    heading: h,
                    lat: 4.0 * (0.005 * (g.0 - AREA_A.0)).sin(),
                    along: -0.05 * wobble,
                    reference: (vp.0 + 60.0 * h.cos(), vp.1 + 60.0 * h.sin()),
                    vp,
                    err: dist(p, vp),
                }
            } else {
                let g = *path.last().unwrap();
                let c = (g.0 + offset.0, g.1 + offset.1);
                let e = end_of_transfer[i];
                let th0 = (e.1 - c.1).atan2(e.0 - c.0);
                let th = th0 + V / R_SERVE_B * (t - t_serve_b);
                let p = circle_point(c, R_SERVE_B, th);
                Row {
                    t,
                    stage: "serve_b",
                    p,
                    heading: th + PI / 2.0,
                    lat: V * V / R_SERVE_B,
                    along: 0.0,
                    reference: circle_point(c, R_SERVE_B, th + 0.5),
                    vp: c,
                    err: 0.55,
                }
            };
            rows[i].push(row);
            k += 1;
            t += 1.0;
        }
    }
    Synthetic {
        rows,
        starts,
        slots,
        pairs,
        positions_at_assignment: positions,
        group_path: path,
        serve_a_index,
    }
}

fn stage_entries(syn: &Synthetic) -> Vec<Value> {
    let mut out = Vec::new();
    for (v, rows) in syn.rows.iter().enumerate() {
        for (stage, group) in &rows.iter().chunk_by(|r| r.stage) {
            let g: Vec<&Row> = group.collect();
            let n = g.len() as f64;
            out.push(json!({
                "vehicle": v,
                "name": stage,
                "t_start_s": g[0].t,
                "t_end_s": g[g.len() - 1].t,
                "mean_tracking_error_m": g.iter().map(|r| r.err).sum::<f64>() / n,
                "max_tracking_error_m": g.iter().map(|r| r.err).fold(0.0, f64::max),
                "mean_lateral_accel_mps2": g.iter().map(|r| r.lat).sum::<f64>() / n,
            }));
        }
    }
    out
}

fn summary_json(syn: &Synthetic) -> Value {
    let distance: Vec<f64> = syn
        .rows
        .iter()
        .map(|r| r.windows(2).map(|w| dist(w[0].p, w[1].p)).sum())
        .collect();
    let total: f64 = syn
        .pairs
        .iter()
        .map(|[v, s]| dist(syn.positions_at_assignment[*v], syn.slots[*s]))
        .sum();
    json!({
        "scenario": "paper <hexagon> & \"sine\" transfer",
        "engine": "synthetic-test",
        "mode": "lockstep",
        "dt_s": 1.0,
        "ticks": 996,
        "loose_coupling": {"epsilon_m": 5.0, "serve_samples": 3600, "within_epsilon_fraction": 0.987},
        "vehicles": N,
        "sim_time_s": syn.rows[0].last().unwrap().t,
        "wall_time_s": 1.25,
        "assignments": [{
            "t_s": T_ASSIGN,
            "positions": syn.positions_at_assignment.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>(),
            "slots": syn.slots.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>(),
            "pairs": syn.pairs,
            "total_distance_m": total,
            "cost": total,
        }],
        "stages": stage_entries(syn),
        "formation": {
            "mean_position_error_m": 7.125,
            "max_position_error_m": 412.5,
            "mean_relative_distance_error_m": 3.0626,
        },
        "energy_j": distance.iter().map(|d| d / V * 101.25).collect::<Vec<_>>(),
        "distance_m": distance,
        "group_path": syn.group_path.iter().step_by(10).map(|p| [p.0, p.1]).collect::<Vec<_>>(),
        "messages": {
            "coordination": {"count": 4321, "bytes": 276544, "per_vehicle_per_s": 0.1876, "lost": 0},
            "sensor_actuator": {"count": 98765, "bytes": 9876500, "per_vehicle_per_s": 2.0, "lost": 3},
        },
        "latency_ns": {
            "coordination": {"p50": 4100, "p99": 17250, "p999": 60000, "max": 123456},
            "sensor_actuator": {"p50": 2900, "p99": 9100, "p999": 31000, "max": 77777},
        },
        "faults": [{
            "t_s": FAULT_T, "kind": "kill", "target": "vehicle", "id": 3,
            "detected_after_ms": 12.5, "recovered_after_s": 40.0,
            "detail": "lost <at> tick 700 & re-formed",
        }],
        "message_rate": {
            "coordination": (0..60).map(|k| [k as f64 * 40.0, if k == 3 { 6.0 } else { 0.6 }]).collect::<Vec<_>>(),
            "sensor_actuator": (0..60).map(|k| [k as f64 * 40.0, 12.0]).collect::<Vec<_>>(),
        },
        "latency_histogram_ns": {
            "coordination": [[1000, 5], [2000, 400], [4000, 2500], [8000, 1200], [16000, 180], [64000, 3]],
            "sensor_actuator": [[1000, 900], [2000, 40000], [4000, 50000], [8000, 7000], [32000, 20]],
        },
    })
}

fn write_run(dir: &Path, syn: &Synthetic, summary: &Value) {
    let mut csv = String::from(
        "t_s,vehicle,stage,x_m,y_m,z_m,heading_rad,speed_mps,lat_accel_mps2,along_accel_mps2,\
         ref_x_m,ref_y_m,vp_x_m,vp_y_m,tracking_error_m,status\n",
    );
    let steps = syn.rows[0].len();
    for k in 0..steps {
        for (v, rows) in syn.rows.iter().enumerate() {
            let r = rows[k];
            let heading = (r.heading + PI).rem_euclid(TAU) - PI;
            writeln!(
                csv,
                "{},{v},{},{},{},50,{},{V},{},{},{},{},{},{},{},ok",
                r.t,
                r.stage,
                r.p.0,
                r.p.1,
                heading,
                r.lat,
                r.along,
                r.reference.0,
                r.reference.1,
                r.vp.0,
                r.vp.1,
                r.err
            )
            .unwrap();
        }
    }
    std::fs::write(dir.join("telemetry.csv"), csv).unwrap();
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(summary).unwrap(),
    )
    .unwrap();
}

struct Rendered {
    _tmp: tempfile::TempDir,
    dir: PathBuf,
    syn: Synthetic,
    summary: Value,
    html: String,
}

fn rendered() -> Rendered {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run-synthetic");
    std::fs::create_dir(&dir).unwrap();
    let syn = synthesize();
    let summary = summary_json(&syn);
    write_run(&dir, &syn, &summary);
    let out = render_run(&dir).expect("render_run");
    assert_eq!(out.report_html, dir.join("report.html"));
    let html = std::fs::read_to_string(&out.report_html).unwrap();
    // For looking at the figures by eye: UAVBS_REPORT_KEEP=DIR keeps a copy of the run.
    if let Ok(keep) = std::env::var("UAVBS_REPORT_KEEP") {
        std::fs::create_dir_all(&keep).unwrap();
        for f in std::fs::read_dir(&dir).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, Path::new(&keep).join(f.file_name().unwrap())).unwrap();
        }
    }
    Rendered {
        _tmp: tmp,
        dir,
        syn,
        summary,
        html,
    }
}

/// Stack-based XML well-formedness check: tags nest and close, attributes are quoted, entities
/// are known. Enough for plotters' output; returns the element names seen.
fn check_xml(text: &str) -> Result<BTreeMap<String, usize>, String> {
    let mut stack: Vec<String> = Vec::new();
    let mut seen = BTreeMap::new();
    let mut rest = text;
    let check_entities = |s: &str| -> Result<(), String> {
        let mut it = s.split('&').skip(1);
        it.try_for_each(|part| {
            let name = part.split(';').next().unwrap_or("");
            let known = ["amp", "lt", "gt", "quot", "apos"].contains(&name)
                || (name.starts_with('#') && part.contains(';'));
            if known {
                Ok(())
            } else {
                Err(format!("bad entity &{}", &part[..part.len().min(10)]))
            }
        })
    };
    while let Some(open) = rest.find('<') {
        check_entities(&rest[..open])?;
        rest = &rest[open..];
        if let Some(r) = rest.strip_prefix("<?") {
            rest = &r[r.find("?>").ok_or("unterminated <?")? + 2..];
            continue;
        }
        if let Some(r) = rest.strip_prefix("<!--") {
            rest = &r[r.find("-->").ok_or("unterminated comment")? + 3..];
            continue;
        }
        // Find the tag end outside quotes.
        let mut quote: Option<char> = None;
        let mut end = None;
        for (i, c) in rest.char_indices().skip(1) {
            match (quote, c) {
                (Some(q), c) if c == q => quote = None,
                (Some(_), '<') => return Err("'<' inside an attribute".into()),
                (Some(_), _) => {}
                (None, '"' | '\'') => quote = Some(c),
                (None, '>') => {
                    end = Some(i);
                    break;
                }
                (None, '<') => return Err("'<' inside a tag".into()),
                _ => {}
            }
        }
        let end = end.ok_or("unterminated tag")?;
        let tag = &rest[1..end];
        rest = &rest[end + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            let name = name.trim();
            match stack.pop() {
                Some(open) if open == name => {}
                other => return Err(format!("</{name}> closes {other:?}")),
            }
            continue;
        }
        let self_closing = tag.ends_with('/');
        let body = tag.trim_end_matches('/');
        let name: String = body
            .split_whitespace()
            .next()
            .ok_or("empty tag")?
            .to_string();
        // Attributes: name="value" pairs only.
        let mut attrs = body[name.len()..].trim();
        while !attrs.is_empty() {
            let eq = attrs
                .find('=')
                .ok_or(format!("attribute without value in <{name}>"))?;
            let q = attrs[eq + 1..].chars().next().ok_or("missing quote")?;
            if q != '"' && q != '\'' {
                return Err(format!("unquoted attribute in <{name}>"));
            }
            let close = attrs[eq + 2..].find(q).ok_or("unterminated attribute")?;
            check_entities(&attrs[eq + 2..eq + 2 + close])?;
            attrs = attrs[eq + 2 + close + 1..].trim_start();
        }
        *seen.entry(name.clone()).or_insert(0) += 1;
        if !self_closing {
            stack.push(name);
        }
    }
    check_entities(rest)?;
    if !stack.is_empty() {
        return Err(format!("unclosed elements {stack:?}"));
    }
    if !seen.contains_key("svg") {
        return Err("no <svg> root".into());
    }
    Ok(seen)
}

#[test]
fn xml_checker_rejects_broken_documents() {
    assert!(check_xml("<svg><polyline points=\"1,2\"/></svg>").is_ok());
    assert!(check_xml("<svg><g></svg>").is_err());
    assert!(check_xml("<svg><text>a < b</text></svg>").is_err());
    assert!(check_xml("<svg><text>a & b</text></svg>").is_err());
    assert!(check_xml("<svg a=b></svg>").is_err());
}

/// True when some `<text>` element's content (trimmed) is `label`.
fn has_text(svg: &str, label: &str) -> bool {
    svg.split("<text").skip(1).any(|t| {
        let body = &t[t.find('>').unwrap() + 1..t.find("</text>").unwrap()];
        body.trim() == label
    })
}

/// `(stroke colour, opacity, number of points)` of every polyline.
fn polylines(svg: &str) -> Vec<(String, f64, usize)> {
    svg.split("<polyline")
        .skip(1)
        .map(|p| {
            let tag = &p[..p.find("/>").unwrap()];
            let attr = |name: &str| {
                let start = tag.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
                tag[start..start + tag[start..].find('"').unwrap()].to_string()
            };
            let opacity: f64 = attr("opacity").parse().unwrap();
            (
                attr("stroke"),
                opacity,
                attr("points").split_whitespace().count(),
            )
        })
        .collect()
}

fn polyline_points(svg: &str, stroke: &str) -> Vec<Vec<(i64, i64)>> {
    svg.split("<polyline")
        .skip(1)
        .map(|p| &p[..p.find("/>").unwrap()])
        .filter(|t| t.contains(&format!("stroke=\"{stroke}\"")) && t.contains("opacity=\"1\""))
        .map(|t| {
            let start = t.find("points=\"").unwrap() + 8;
            t[start..start + t[start..].find('"').unwrap()]
                .split_whitespace()
                .map(|xy| {
                    let (x, y) = xy.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect()
        })
        .collect()
}

/// Tableau 10, as the report colours small fleets.
const VEHICLE_STROKES: [&str; 6] = [
    "#1F77B4", "#FF7F0E", "#2CA02C", "#D62728", "#9467BD", "#8C564B",
];

const EXPECTED_SVGS: [&str; 12] = [
    "trajectories.svg",
    "trajectories_zoom.svg",
    "assignment.svg",
    "tracking_error.svg",
    "tracking_error_log.svg",
    "relative_distance_error.svg",
    "lateral_accel.svg",
    "heading.svg",
    "along_accel.svg",
    "message_rate.svg",
    "latency_histogram.svg",
    // the page itself is checked separately
    "report.html",
];

#[test]
fn every_figure_exists_is_well_formed_and_has_its_series() {
    let r = rendered();
    for name in EXPECTED_SVGS.iter().filter(|n| n.ends_with(".svg")) {
        let svg =
            std::fs::read_to_string(r.dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let elements = check_xml(&svg).unwrap_or_else(|e| panic!("{name} is not well-formed: {e}"));
        assert!(
            elements.get("text").copied().unwrap_or(0) >= 5,
            "{name} lacks axis labels/title"
        );
        assert!(svg.len() < 3_000_000, "{name} is {} bytes", svg.len());
    }
    let steps = r.syn.rows[0].len();
    for name in [
        "trajectories.svg",
        "tracking_error.svg",
        "tracking_error_log.svg",
        "lateral_accel.svg",
        "along_accel.svg",
        "heading.svg",
    ] {
        let svg = std::fs::read_to_string(r.dir.join(name)).unwrap();
        let lines = polylines(&svg);
        for (v, stroke) in VEHICLE_STROKES.iter().enumerate() {
            assert!(
                has_text(&svg, &format!("vehicle {v}")),
                "{name}: legend lacks vehicle {v}"
            );
            // The vehicle's own series: full-opacity polylines in its colour that together hold
            // every sample (no decimation below 4000 points; heading breaks at wraps).
            let points: usize = lines
                .iter()
                .filter(|(s, o, _)| s == stroke && *o == 1.0)
                .map(|(_, _, n)| *n)
                .sum::<usize>()
                // the legend swatch is a 2-point polyline
                - 2;
            assert_eq!(
                points, steps,
                "{name}: vehicle {v} series has {points} points, run has {steps} steps"
            );
        }
    }
    let traj = std::fs::read_to_string(r.dir.join("trajectories.svg")).unwrap();
    assert!(has_text(&traj, "group path"));
    assert!(has_text(&traj, "assignment slot"));
    // Virtual points: one light polyline per vehicle.
    for stroke in VEHICLE_STROKES {
        assert!(polylines(&traj)
            .iter()
            .any(|(s, o, _)| s == stroke && (*o - 0.45).abs() < 1e-6));
    }
    // Fault marker on every time plot: a vertical red line and its label.
    for name in [
        "tracking_error.svg",
        "tracking_error_log.svg",
        "lateral_accel.svg",
        "heading.svg",
        "along_accel.svg",
        "relative_distance_error.svg",
        "message_rate.svg",
    ] {
        let svg = std::fs::read_to_string(r.dir.join(name)).unwrap();
        let red: Vec<_> = polyline_points(&svg, "#DC0000");
        assert!(
            red.iter()
                .any(|p| p.len() == 2 && p[0].0 == p[1].0 && (p[0].1 - p[1].1).abs() > 200),
            "{name}: no vertical fault marker"
        );
        assert!(
            svg.contains("fault: kill vehicle 3 @ 700.0 s"),
            "{name}: no fault legend"
        );
        assert!(
            has_text(&svg, "kill v3"),
            "{name}: the marker names the vehicle"
        );
        // Stage shading is the fleet's timeline, not one vehicle's.
        assert!(!svg.contains("(vehicle 0)"), "{name}");
        if name != "message_rate.svg" && name != "relative_distance_error.svg" {
            assert!(
                svg.contains("transfer (fleet)"),
                "{name}: fleet stage legend"
            );
        }
    }
    // Relative distance error: one line per pair (15 for 6 vehicles).
    let rel = std::fs::read_to_string(r.dir.join("relative_distance_error.svg")).unwrap();
    assert_eq!(
        (0..N)
            .tuple_combinations()
            .filter(|(a, b)| has_text(&rel, &format!("vehicles {a}–{b}")))
            .count(),
        15
    );
    let assign = std::fs::read_to_string(r.dir.join("assignment.svg")).unwrap();
    for [v, s] in &r.syn.pairs {
        assert!(has_text(&assign, &format!("v{v}")) && has_text(&assign, &format!("s{s}")));
        let leg = dist(r.syn.positions_at_assignment[*v], r.syn.slots[*s]);
        assert!(assign.contains(&format!("vehicle {v} → slot {s}: {leg:.0} m")));
    }
    let hist = std::fs::read_to_string(r.dir.join("latency_histogram.svg")).unwrap();
    assert!(has_text(&hist, "coordination") && has_text(&hist, "sensor_actuator"));
    // Each bucket is a filled bar and its outline, in the class colour; plus one legend swatch.
    let rects_in = |color: &str| {
        hist.split("<rect")
            .skip(1)
            .filter(|r| r[..r.find("/>").unwrap()].contains(color))
            .count()
    };
    assert_eq!(
        rects_in(VEHICLE_STROKES[0]),
        2 * 6 + 1,
        "coordination: 6 buckets"
    );
    assert_eq!(
        rects_in(VEHICLE_STROKES[1]),
        2 * 5 + 1,
        "sensor_actuator: 5 buckets"
    );
}

#[test]
fn html_references_only_existing_relative_files_and_every_figure() {
    let r = rendered();
    let mut refs = Vec::new();
    for attr in ["src=\"", "href=\""] {
        for part in r.html.split(attr).skip(1) {
            refs.push(part[..part.find('"').unwrap()].to_string());
        }
    }
    assert!(!refs.is_empty());
    for target in &refs {
        assert!(
            !target.contains("://") && !target.starts_with('/'),
            "non-relative reference {target}"
        );
        assert!(
            r.dir.join(target).is_file(),
            "report.html references missing {target}"
        );
    }
    for name in EXPECTED_SVGS.iter().filter(|n| n.ends_with(".svg")) {
        assert!(
            refs.iter().any(|t| t == name),
            "report.html does not show {name}"
        );
    }
    assert!(!r.html.contains("<script"), "report must not need JS");
    assert!(
        !r.html.contains("<link"),
        "report must not load external CSS"
    );
}

#[test]
fn html_tables_carry_the_summary_numbers_and_escape_strings() {
    let r = rendered();
    let s = &r.summary;
    let h = &r.html;
    assert!(h.contains("paper &lt;hexagon&gt; &amp; &quot;sine&quot; transfer"));
    assert!(!h.contains("<hexagon>"));
    let a = &s["assignments"][0];
    assert!(h.contains(&format!(
        "<b>{:.1} m</b>",
        a["total_distance_m"].as_f64().unwrap()
    )));
    for [v, slot] in &r.syn.pairs {
        let p = r.syn.positions_at_assignment[*v];
        let q = r.syn.slots[*slot];
        let row = format!(
            "<tr><td class=\"l\">{v}</td><td>{:.1}</td><td>{:.1}</td><td>{slot}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td></tr>",
            p.0, p.1, q.0, q.1, dist(p, q)
        );
        assert!(h.contains(&row), "assignment row missing: {row}");
    }
    for st in s["stages"].as_array().unwrap() {
        let row = format!(
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td></tr>",
            st["vehicle"], st["name"].as_str().unwrap(),
            st["t_start_s"].as_f64().unwrap(), st["t_end_s"].as_f64().unwrap(),
            st["mean_tracking_error_m"].as_f64().unwrap(), st["max_tracking_error_m"].as_f64().unwrap(),
            st["mean_lateral_accel_mps2"].as_f64().unwrap()
        );
        assert!(h.contains(&row), "stage row missing: {row}");
    }
    // Aggregate per stage: serve_a's mean lateral acceleration is V²/R for everyone.
    assert!(h.contains(&format!("<td class=\"l\">serve_a</td><td>{N}</td>")));
    assert!(h.contains(&format!("<td>{:.3}</td></tr>", V * V / R_SERVE_A)));
    for (e, d) in s["energy_j"]
        .as_array()
        .unwrap()
        .iter()
        .zip(s["distance_m"].as_array().unwrap())
    {
        let (e, d) = (e.as_f64().unwrap(), d.as_f64().unwrap());
        assert!(h.contains(&format!(
            "<td>{e:.1}</td><td>{d:.1}</td><td>{:.3}</td>",
            e / d
        )));
    }
    for needle in [
        "<td>7.125</td>",
        "<td>412.500</td>",
        "<td>3.063</td>",
        "<td>4321</td>",
        "<td>276544</td>",
        "<td>0.188</td>",
        "<td>17250</td>",
        "<td>123456</td>",
        "<td>77777</td>",
        "<td class=\"l\">kill</td>",
        "<td class=\"l\">vehicle 3</td>",
        "<td class=\"l\">lost &lt;at&gt; tick 700 &amp; re-formed</td>",
        "<td class=\"l\">mode</td><td class=\"l\">lockstep</td>",
        "<td class=\"l\">ticks</td><td>996</td>",
        "<td class=\"l\">within_epsilon_fraction</td><td>0.987</td>",
        "<td class=\"l\">700.0</td>",
        "<td>12.5</td>",
        "<td>40.0</td>",
    ] {
        assert!(h.contains(needle), "report lacks {needle}");
    }
}

fn run_data() -> (Synthetic, RunData) {
    let syn = synthesize();
    let summary = Summary::from_json(&summary_json(&syn).to_string()).unwrap();
    let rows: Vec<(usize, Sample)> = (0..syn.rows[0].len())
        .flat_map(|k| (0..N).map(move |v| (v, k)))
        .map(|(v, k)| {
            let r = syn.rows[v][k];
            (
                v,
                Sample {
                    t_s: r.t,
                    stage: Stage::parse(r.stage),
                    x_m: r.p.0,
                    y_m: r.p.1,
                    heading_rad: r.heading,
                    speed_mps: V,
                    lat_accel_mps2: r.lat,
                    along_accel_mps2: r.along,
                    ref_x_m: r.reference.0,
                    ref_y_m: r.reference.1,
                    vp_x_m: r.vp.0,
                    vp_y_m: r.vp.1,
                    tracking_error_m: r.err,
                },
            )
        })
        .collect();
    let data = RunData::from_samples(summary, rows);
    (syn, data)
}

#[test]
fn loaded_data_equals_in_memory_data() {
    let r = rendered();
    let loaded = RunData::load(&r.dir).unwrap();
    let (_, memory) = run_data();
    assert_eq!(loaded.tracks.len(), N);
    assert_eq!(loaded.vehicle_count, N);
    for (a, b) in loaded.tracks.iter().zip(&memory.tracks) {
        assert_eq!(a.samples.len(), b.samples.len());
        for (x, y) in a.samples.iter().zip(&b.samples) {
            assert_eq!(x.stage, y.stage);
            assert!(
                (x.x_m - y.x_m).abs() < 1e-9
                    && (x.tracking_error_m - y.tracking_error_m).abs() < 1e-9
            );
        }
    }
}

#[test]
fn circles_are_recovered_from_the_telemetry() {
    let (syn, data) = run_data();
    let circles = serve_circles(&data);
    for [_, s] in &syn.pairs {
        let c = circles
            .iter()
            .find(|c| c.from_assignment && dist(c.centre, syn.slots[*s]) < 1e-9)
            .unwrap_or_else(|| panic!("no circle at slot {s}"));
        // Settling overshoot decays as 15·e^(−t/20): after the first quarter it is below 1 m.
        assert!(
            (c.radius_m - R_SERVE_A).abs() < 1.0,
            "slot {s}: r = {}",
            c.radius_m
        );
    }
    for start in &syn.starts {
        let c = circles
            .iter()
            .find(|c| dist(c.centre, *start) < 1e-9)
            .expect("start circle");
        assert!((c.radius_m - R_START).abs() < 1e-6);
    }
    let serve_b = circles
        .iter()
        .filter(|c| !c.from_assignment && (c.radius_m - R_SERVE_B).abs() < 1e-6)
        .count();
    assert_eq!(serve_b, 2 * N, "start and serve_b circles, r = 100 m");
}

#[test]
fn zoom_frames_the_first_transit_to_serve_switch_of_vehicle_0() {
    let (syn, data) = run_data();
    let z = zoom_focus(&data).unwrap();
    assert_eq!(
        (z.vehicle, z.from, z.to),
        (0, Stage::Transit, Stage::ServeA)
    );
    let k = syn.serve_a_index[0];
    assert_eq!(z.t_switch_s, syn.rows[0][k].t);
    assert!(z.window.contains(z.switch_point));
    let slot = syn.slots[syn.pairs[0][1]];
    for corner in [
        (slot.0 - R_SERVE_A, slot.1 - R_SERVE_A),
        (slot.0 + R_SERVE_A, slot.1 + R_SERVE_A),
    ] {
        assert!(z.window.contains(corner), "window misses the serve circle");
    }
    // A quarter lap before (≈ 630 m of transit), one lap (2π·400/30 ≈ 84 s) after, padded: far smaller than the 6 km scene.
    assert!(
        z.window.width() < 2000.0 && z.window.height() < 2000.0,
        "{:?}",
        z.window
    );
}

#[test]
fn long_series_are_decimated_without_losing_the_peak() {
    let (_, mut data) = run_data();
    data.summary.faults.clear();
    let track = &mut data.tracks[0];
    let base = track.samples[0];
    track.samples = (0..20_000)
        .map(|k| Sample {
            t_s: k as f64 * 0.1,
            tracking_error_m: if k == 12_345 { 100.0 } else { 1.0 },
            ..base
        })
        .collect();
    data.tracks.truncate(1);
    data.vehicle_count = 1;
    let svg = tracking_error_svg(&data).unwrap();
    let lines = polyline_points(&svg, VEHICLE_STROKES[0]);
    let series = lines.iter().max_by_key(|l| l.len()).unwrap();
    assert!(
        series.len() <= 4000 && series.len() > 1000,
        "{} points",
        series.len()
    );
    let top = series.iter().map(|p| p.1).min().unwrap();
    let bottom = series.iter().map(|p| p.1).max().unwrap();
    assert!(
        bottom - top > 300,
        "the 100 m spike is lost: span {} px",
        bottom - top
    );
    // And the trajectory of 20,000 points is thinned too.
    let traj = trajectories_svg(&data).unwrap();
    assert!(polylines(&traj).iter().all(|(_, _, n)| *n <= 4000));
}

#[test]
fn large_fleets_are_sampled_and_say_so() {
    let summary = Summary {
        vehicles: json!(120),
        ..Summary::default()
    };
    let rows = (0..120usize).flat_map(|v| {
        (0..30).map(move |k| {
            let th = k as f64 * 0.3;
            (
                v,
                Sample {
                    t_s: k as f64,
                    stage: Stage::Start,
                    x_m: v as f64 * 300.0 + 100.0 * th.cos(),
                    y_m: 100.0 * th.sin(),
                    heading_rad: th + PI / 2.0,
                    speed_mps: V,
                    lat_accel_mps2: 9.0,
                    along_accel_mps2: 0.0,
                    ref_x_m: 0.0,
                    ref_y_m: 0.0,
                    vp_x_m: v as f64 * 300.0,
                    vp_y_m: 0.0,
                    tracking_error_m: v as f64,
                },
            )
        })
    });
    let data = RunData::from_samples(summary, rows);
    let svg = trajectories_svg(&data).unwrap();
    assert!(svg.contains("40 of 120 vehicles shown"));
    assert!(svg.contains("… and 25 more vehicles"));
    // Fleet aggregates cover all 120: mean of 0..119 = 59.5, max 119.
    assert!(data
        .fleet_error
        .iter()
        .all(|p| p.vehicles == 120 && p.mean_m == 59.5 && p.max_m == 119.0));
    let err = tracking_error_svg(&data).unwrap();
    assert!(
        has_text(&err, "fleet mean (all vehicles)") && has_text(&err, "fleet max (all vehicles)")
    );
}

#[test]
fn bad_inputs_give_errors_that_name_the_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    match render_run(dir) {
        Err(ReportError::Io { path, .. }) => assert!(path.ends_with("summary.json")),
        other => panic!("expected Io error, got {other:?}"),
    }
    std::fs::write(dir.join("summary.json"), r#"{"stages": {"oops": 1}}"#).unwrap();
    match render_run(dir) {
        Err(ReportError::Summary { field, .. }) => assert_eq!(field, "stages"),
        other => panic!("expected Summary error, got {other:?}"),
    }
    std::fs::write(dir.join("summary.json"), "{}").unwrap();
    std::fs::write(
        dir.join("telemetry.csv"),
        "t_s,vehicle,stage,x_m\n0,0,start,1\n",
    )
    .unwrap();
    let err = render_run(dir).unwrap_err();
    assert!(
        matches!(&err, ReportError::MissingColumns { columns, .. } if columns.contains("tracking_error_m") && !columns.split(", ").any(|c| c == "x_m")),
        "{err}"
    );
    let header = "t_s,vehicle,stage,x_m,y_m,z_m,heading_rad,speed_mps,lat_accel_mps2,along_accel_mps2,ref_x_m,ref_y_m,vp_x_m,vp_y_m,tracking_error_m";
    std::fs::write(dir.join("telemetry.csv"), format!("{header}\n0,0,start,0,0,50,0,30,0,0,0,0,0,0,0\n1,0,start,abc,0,50,0,30,0,0,0,0,0,0,0\n")).unwrap();
    match render_run(dir) {
        Err(e @ ReportError::BadValue { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("line 3") && msg.contains("`x_m`") && msg.contains("\"abc\""),
                "{msg}"
            );
        }
        other => panic!("expected BadValue, got {other:?}"),
    }
    std::fs::write(
        dir.join("telemetry.csv"),
        format!("{header}\n0,uav7,start,0,0,50,0,30,0,0,0,0,0,0,0\n"),
    )
    .unwrap();
    assert!(
        matches!(render_run(dir), Err(ReportError::BadValue { column, .. }) if column == "vehicle")
    );
    // A minimal but valid run still renders (missing summary parts show as "—").
    std::fs::write(dir.join("telemetry.csv"), format!("{header}\n0,0,start,0,0,50,0,30,0,0,0,0,0,0,0\n1,0,start,30,0,50,0,30,0,0,0,0,0,0,NaN\n")).unwrap();
    let out = render_run(dir).unwrap();
    let html = std::fs::read_to_string(out.report_html).unwrap();
    assert!(html.contains("No assignment events"));
    for f in &out.figures {
        check_xml(&std::fs::read_to_string(f).unwrap()).unwrap();
    }
}

#[test]
fn comparison_page_escapes_and_validates() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cmp");
    let svg =
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"10\" height=\"10\"></svg>".to_string();
    let page = render_comparison(
        &out,
        "in-process <vs> ipc",
        &["engine", "mean error (m)"],
        &[
            vec!["inproc".into(), "1.250".into()],
            vec!["ipc & co".into(), "1.375".into()],
        ],
        &[("errors.svg".into(), svg.clone())],
    )
    .unwrap();
    assert_eq!(page, out.join("comparison.html"));
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(
        html.contains("in-process &lt;vs&gt; ipc")
            && html.contains("<td class=\"l\">ipc &amp; co</td><td>1.375</td>")
    );
    assert!(html.contains("src=\"errors.svg\""));
    assert_eq!(
        std::fs::read_to_string(out.join("errors.svg")).unwrap(),
        svg
    );
    let bad_row = render_comparison(&out, "t", &["a", "b"], &[vec!["x".into()]], &[]);
    assert!(matches!(
        bad_row,
        Err(ReportError::BadArgument { what: "rows", .. })
    ));
    for name in ["../evil.svg", "sub/x.svg", "x.png", ".hidden.svg"] {
        let bad = render_comparison(&out, "t", &["a"], &[], &[(name.into(), svg.clone())]);
        assert!(
            matches!(
                bad,
                Err(ReportError::BadArgument {
                    what: "figures",
                    ..
                })
            ),
            "{name} accepted"
        );
    }
}

/// Screenshots `url` with headless Chromium; `None` when Chromium is not installed.
fn screenshot(url: &str, out: &Path, size: &str) -> Option<Vec<u8>> {
    let chromium = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| Path::new(p).exists())?;
    let profile = tempfile::tempdir().unwrap();
    let status = std::process::Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", out.display()))
        .arg(format!("--window-size={size}"))
        .arg(url)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .expect("run chromium");
    assert!(status.success(), "chromium failed: {status}");
    Some(std::fs::read(out).expect("chromium wrote no screenshot"))
}

#[test]
fn chromium_renders_a_non_blank_report() {
    let r = rendered();
    let shot = r.dir.join("report.png");
    let Some(png) = screenshot(
        &format!("file://{}", r.dir.join("report.html").display()),
        &shot,
        "1280,2000",
    ) else {
        eprintln!("SKIP chromium_renders_a_non_blank_report: /usr/bin/chromium not installed");
        return;
    };
    std::fs::write(
        r.dir.join("blank.html"),
        "<!DOCTYPE html><html><body></body></html>",
    )
    .unwrap();
    let blank = screenshot(
        &format!("file://{}", r.dir.join("blank.html").display()),
        &r.dir.join("blank.png"),
        "1280,2000",
    )
    .unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert_ne!(png, blank);
    // A blank 1280×2000 page compresses to a few KB; tables and figures do not.
    assert!(
        png.len() > 20 * blank.len().max(1000) / 10 && png.len() > 50_000,
        "screenshot is {} bytes, blank {}",
        png.len(),
        blank.len()
    );
    if let Ok(keep) = std::env::var("UAVBS_REPORT_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }
}

/// Renders a real run directory: `UAVBS_REPORT_RUN_DIR=runs/X cargo test --profile release-tests --test report
/// -- --ignored render_run_dir_from_env --nocapture`. Asserts the same well-formedness as above.
#[test]
#[ignore = "needs UAVBS_REPORT_RUN_DIR"]
fn render_run_dir_from_env() {
    let Ok(dir) = std::env::var("UAVBS_REPORT_RUN_DIR") else {
        eprintln!("SKIP: set UAVBS_REPORT_RUN_DIR");
        return;
    };
    let started = std::time::Instant::now();
    let out = render_run(Path::new(&dir)).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("rendered {dir} in {:.2} s", started.elapsed().as_secs_f64());
    for f in &out.figures {
        let svg = std::fs::read_to_string(f).unwrap();
        check_xml(&svg).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        eprintln!("  {} ({} bytes)", f.display(), svg.len());
    }
    assert!(out.report_html.is_file());
}

/// The paper scenario flown by both engines (lockstep): the runtime figures' data in
/// summary.json is exact, and both engines count the same messages at the same simulated times.
#[test]
fn runtime_figures_are_exact_and_the_engines_agree_on_the_message_rate() {
    let tmp = tempfile::tempdir().unwrap();
    let (inproc, ipc) = (tmp.path().join("inproc"), tmp.path().join("ipc"));
    let runs: [(&Path, &[&str]); 2] = [
        (&inproc, &[]),
        (&ipc, &["--engine", "ipc", "--mode", "lockstep"]),
    ];
    for (dir, extra) in runs {
        let mut args = vec!["run", "--out", dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = common::process::launch(&args).wait_output(std::time::Duration::from_secs(300));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let read = |dir: &Path| -> Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
    };
    let (a, b) = (read(&inproc), read(&ipc));
    for s in [&a, &b] {
        let bin_s = s["message_rate_bin_s"].as_f64().unwrap();
        assert_eq!(bin_s, 1.0, "the paper run is short enough for 1 s bins");
        let sim_time_s = s["sim_time_s"].as_f64().unwrap();
        for class in ["coordination", "sensor_actuator", "clock"] {
            let series = s["message_rate"][class].as_array().unwrap();
            assert_eq!(series.len() as f64, (sim_time_s / bin_s).ceil(), "{class}");
            let integral: f64 = series.iter().map(|p| p[1].as_f64().unwrap() * bin_s).sum();
            let count = s["messages"][class]["count"].as_f64().unwrap();
            assert!(
                count > 0.0 && (integral - count).abs() < 1e-6,
                "{class}: {integral} vs {count}"
            );
        }
        // 6 vehicles · 1 state + 1 command per tick of dt: constant sensor traffic.
        let dt = s["dt_s"].as_f64().unwrap();
        let steady = 2.0 * 6.0 / dt;
        let sa = s["message_rate"]["sensor_actuator"].as_array().unwrap();
        assert!(sa
            .iter()
            .all(|p| (p[1].as_f64().unwrap() - steady).abs() < 1e-6));
    }
    assert_eq!(
        a["message_rate"], b["message_rate"],
        "message rate differs between engines"
    );
    assert!(
        a.get("latency_histogram_ns").is_none(),
        "no transport, no latency"
    );
    // Lockstep delivers every message it counts: the histogram holds one sample per message.
    for class in ["coordination", "sensor_actuator", "clock"] {
        let buckets = b["latency_histogram_ns"][class].as_array().unwrap();
        let in_buckets: u64 = buckets.iter().map(|p| p[1].as_u64().unwrap()).sum();
        assert_eq!(
            in_buckets,
            b["latency_ns"][class]["samples"].as_u64().unwrap(),
            "{class}"
        );
        assert_eq!(
            in_buckets,
            b["messages"][class]["count"].as_u64().unwrap(),
            "{class}"
        );
        let bounds: Vec<u64> = buckets.iter().map(|p| p[0].as_u64().unwrap()).collect();
        assert!(
            bounds.windows(2).all(|w| w[0] < w[1]),
            "{class}: {bounds:?}"
        );
    }
    // And the report draws both figures from it.
    for (dir, figure) in [
        (&inproc, "message_rate.svg"),
        (&ipc, "message_rate.svg"),
        (&ipc, "latency_histogram.svg"),
    ] {
        let svg =
            std::fs::read_to_string(dir.join(figure)).unwrap_or_else(|e| panic!("{figure}: {e}"));
        check_xml(&svg).unwrap();
        assert!(
            has_text(&svg, "sensor_actuator"),
            "{figure} has the class legend"
        );
    }
}
