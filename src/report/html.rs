//! The HTML pages: one self-contained `report.html` per run (inline CSS, figures referenced by
//! relative path, no network) and the comparison page. Every string that came from a file is
//! escaped with [`escape`].

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde_json::Value;

use super::data::{value_text, RunData, Stage, MAX_PLOTTED_VEHICLES};
use super::figures::Figure;

/// Escapes text for HTML element content and double- or single-quoted attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A number with `decimals` decimals, "—" when missing or not finite. The report's fixed
/// precisions: times and distances and energies 1, errors and accelerations 3, latency 0.
pub fn number(value: Option<f64>, decimals: usize) -> String {
    match value {
        Some(v) if v.is_finite() => format!("{v:.decimals$}"),
        _ => "—".to_string(),
    }
}

/// A number with `digits` significant digits (no decimals once the integer part has them),
/// "—" when missing: for rates that range from thousandths to thousands.
pub fn significant(value: Option<f64>, digits: i32) -> String {
    match value {
        Some(0.0) => "0".to_string(),
        Some(v) if v.is_finite() => {
            let decimals = (digits - 1 - v.abs().log10().floor() as i32).clamp(0, 9) as usize;
            format!("{v:.decimals$}")
        }
        _ => "—".to_string(),
    }
}

const STYLE: &str =
    "body{font-family:sans-serif;margin:2em auto;max-width:1250px;color:#222;line-height:1.4}\
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}\
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}\
th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}\
th{background:#eef2f7}td.l,th.l{text-align:left}\
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #ddd}\
figcaption{font-size:.9em;color:#555;margin-top:.3em}.note{color:#555;font-size:.9em}\
pre{background:#f6f6f6;padding:.6em;overflow-x:auto}";

struct Table {
    html: String,
}

impl Table {
    fn new(headers: &[&str]) -> Table {
        let mut html = String::from("<table><thead><tr>");
        for (i, h) in headers.iter().enumerate() {
            let class = if i == 0 { " class=\"l\"" } else { "" };
            let _ = write!(html, "<th{class}>{}</th>", escape(h));
        }
        html.push_str("</tr></thead><tbody>\n");
        Table { html }
    }

    /// Cells are escaped here; the first and every non-numeric one are left-aligned.
    fn row<S: AsRef<str>>(&mut self, cells: &[S]) {
        self.html.push_str("<tr>");
        for (i, c) in cells.iter().enumerate() {
            let c = c.as_ref();
            let numeric = c == "—" || c.parse::<f64>().is_ok();
            let class = if i == 0 || !numeric {
                " class=\"l\""
            } else {
                ""
            };
            let _ = write!(self.html, "<td{class}>{}</td>", escape(c));
        }
        self.html.push_str("</tr>\n");
    }

    fn finish(mut self) -> String {
        self.html.push_str("</tbody></table>\n");
        self.html
    }
}

/// The figures each section places by name ("Other figures" shows the rest).
const TRAJECTORY_FIGURES: &[&str] = &["trajectories.svg", "trajectories_zoom.svg"];
const TIME_SERIES_FIGURES: &[&str] = &[
    "tracking_error.svg",
    "tracking_error_log.svg",
    "lateral_accel.svg",
    "heading.svg",
    "along_accel.svg",
];
const FORMATION_FIGURES: &[&str] = &["relative_distance_error.svg"];
const MESSAGE_FIGURES: &[&str] = &["message_rate.svg", "latency_histogram.svg"];

fn figure_html(f: &Figure) -> String {
    let name = escape(&f.file_name);
    format!(
        "<figure id=\"{name}\"><a href=\"{name}\"><img src=\"{name}\" alt=\"{}\"></a>\
         <figcaption><b>{}</b>. {}</figcaption></figure>\n",
        escape(&f.title),
        escape(&f.title),
        escape(&f.caption)
    )
}

fn figures_matching(figures: &[Figure], names: &[&str]) -> String {
    figures
        .iter()
        .filter(|f| {
            names.iter().any(|n| {
                f.file_name == *n
                    || (n.ends_with('*') && f.file_name.starts_with(&n[..n.len() - 1]))
            })
        })
        .map(figure_html)
        .collect()
}

/// `report.html` for a run: scenario, assignment (Table 4), stage statistics (Table 5),
/// formation, energy and distance, messages, latency, faults, every figure. One function per
/// section, in page order; a section's figures follow its tables.
pub fn report_html(data: &RunData, figures: &[Figure], run_name: &str) -> String {
    let scenario = data.summary.scenario_name();
    let mut h = String::new();
    page_head(&mut h, &scenario, run_name);
    run_section(&mut h, data, &scenario);
    trajectories_section(&mut h, figures);
    assignment_section(&mut h, data, figures);
    stage_section(&mut h, data, figures);
    formation_section(&mut h, data, figures);
    energy_section(&mut h, data);
    messages_section(&mut h, data, figures);
    faults_section(&mut h, data);
    other_figures_section(&mut h, figures);
    other_fields_section(&mut h, data);
    h.push_str("</body></html>\n");
    h
}

/// The document head (title, inline style) and the page heading.
fn page_head(h: &mut String, scenario: &str, run_name: &str) {
    let _ = writeln!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>uavbs run: {}</title><style>{STYLE}</style></head><body>\n\
         <h1>uavbs run report: {}</h1>\n<p class=\"note\">Run directory <code>{}</code>.</p>",
        escape(scenario),
        escape(scenario),
        escape(run_name)
    );
}

/// "Run": scenario, engine, fleet size, simulated and wall-clock time, the summary's other
/// scalar fields, the scenario as recorded and how the figures sample the fleet.
fn run_section(h: &mut String, data: &RunData, scenario: &str) {
    let s = &data.summary;
    h.push_str("<h2>Run</h2>\n");
    let mut t = Table::new(&["quantity", "value"]);
    t.row(&["scenario", scenario]);
    t.row(&["engine".to_string(), value_text(&s.engine)]);
    t.row(&["vehicles".to_string(), data.vehicle_count.to_string()]);
    t.row(&["simulated time (s)".to_string(), number(s.sim_time_s, 1)]);
    t.row(&["wall-clock time (s)".to_string(), number(s.wall_time_s, 3)]);
    let speedup = match (s.sim_time_s, s.wall_time_s) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    };
    t.row(&[
        "simulated / wall-clock time".to_string(),
        number(speedup, 1),
    ]);
    for (key, value) in &s.extra {
        if !matches!(value, Value::Object(_) | Value::Array(_)) {
            t.row(&[key.clone(), json_text(value)]);
        }
    }
    h.push_str(&t.finish());
    if let Value::Object(_) = &s.scenario {
        let _ = writeln!(
            h,
            "<details><summary>scenario as recorded</summary><pre>{}</pre></details>",
            escape(&serde_json::to_string_pretty(&s.scenario).unwrap_or_default())
        );
    }
    if let Some(note) = data.sampling_note() {
        let _ = writeln!(h, "<p class=\"note\">Figures: {}.</p>", escape(&note));
    }
}

/// "Trajectories": the two trajectory figures.
fn trajectories_section(h: &mut String, figures: &[Figure]) {
    h.push_str("<h2>Trajectories</h2>\n");
    h.push_str(&figures_matching(figures, TRAJECTORY_FIGURES));
}

/// "Assignment (Table 4)": per event its totals and one row per vehicle–slot pair, then the
/// assignment figures.
fn assignment_section(h: &mut String, data: &RunData, figures: &[Figure]) {
    let s = &data.summary;
    h.push_str("<h2>Assignment (Table 4)</h2>\n");
    if s.assignments.is_empty() {
        h.push_str("<p class=\"note\">No assignment events in this run.</p>\n");
    }
    for (k, a) in s.assignments.iter().enumerate() {
        let _ = writeln!(
            h,
            "<h3>Assignment {} at t = {} s</h3>\n<p>Total leg length <b>{} m</b>, cost <b>{}</b>, \
             {} vehicles, {} slots.</p>",
            k + 1,
            number(a.t_s, 1),
            number(a.total_distance_m, 1),
            number(a.cost, 1),
            a.positions.len(),
            a.slots.len()
        );
        let mut t = Table::new(&[
            "vehicle",
            "x at assignment (m)",
            "y at assignment (m)",
            "slot",
            "slot x (m)",
            "slot y (m)",
            "leg length (m)",
        ]);
        let mut pairs = a.pairs.clone();
        pairs.sort_unstable();
        for &[v, slot] in pairs.iter().take(MAX_PLOTTED_VEHICLES) {
            let p = a.positions.get(v).copied();
            let q = a.slots.get(slot).copied();
            let leg = p.zip(q).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]));
            t.row(&[
                v.to_string(),
                number(p.map(|p| p[0]), 1),
                number(p.map(|p| p[1]), 1),
                slot.to_string(),
                number(q.map(|q| q[0]), 1),
                number(q.map(|q| q[1]), 1),
                number(leg, 1),
            ]);
        }
        h.push_str(&t.finish());
        if pairs.len() > MAX_PLOTTED_VEHICLES {
            let _ = writeln!(
                h,
                "<p class=\"note\">First {MAX_PLOTTED_VEHICLES} of {} pairs listed.</p>",
                pairs.len()
            );
        }
    }
    h.push_str(&figures_matching(figures, &["assignment*"]));
}

/// "Stage statistics (Table 5)": the stage tables, then the time series figures.
fn stage_section(h: &mut String, data: &RunData, figures: &[Figure]) {
    h.push_str("<h2>Stage statistics (Table 5)</h2>\n");
    stage_tables(h, data);
    h.push_str(&figures_matching(figures, TIME_SERIES_FIGURES));
}

/// "Formation": the summary's formation figures (one row for the window and one per stage of
/// it, "—" where there were no samples), then the relative distance error figure.
fn formation_section(h: &mut String, data: &RunData, figures: &[Figure]) {
    h.push_str("<h2>Formation</h2>\n");
    let formation = &data.summary.formation;
    match &formation.window {
        Some(window) => {
            let mut t = Table::new(&[
                "window",
                "samples",
                "mean position error (m)",
                "max position error (m)",
                "pair samples",
                "mean relative distance error (m)",
                "max relative distance error (m)",
            ]);
            let rows = std::iter::once((window.as_str(), &formation.figures)).chain(
                formation
                    .stages
                    .iter()
                    .map(|s| (s.stage.as_str(), &s.figures)),
            );
            for (name, f) in rows {
                t.row(&[
                    name.to_string(),
                    number(f.samples, 0),
                    number(f.mean_position_error_m, 2),
                    number(f.max_position_error_m, 2),
                    number(f.pair_samples, 0),
                    number(f.mean_relative_distance_error_m, 2),
                    number(f.max_relative_distance_error_m, 2),
                ]);
            }
            h.push_str(&t.finish());
        }
        // A summary without a named window (older runs, other tools): every field as written.
        None => h.push_str(&key_value_table(&data.summary.formation_raw)),
    }
    h.push_str(&figures_matching(figures, FORMATION_FIGURES));
}

/// "Energy and distance": the fleet's totals and the per-vehicle table.
fn energy_section(h: &mut String, data: &RunData) {
    h.push_str("<h2>Energy and distance</h2>\n");
    energy_tables(h, data);
}

/// "Messages and latency" when the summary has either: per class the traffic and the latency
/// percentiles. The message figures follow, whether or not the tables are there.
fn messages_section(h: &mut String, data: &RunData, figures: &[Figure]) {
    let s = &data.summary;
    if !s.messages.is_empty() || !s.latency_ns.is_empty() {
        h.push_str("<h2>Messages and latency</h2>\n");
        message_table(h, data);
        latency_table(h, data);
    }
    links_table(h, data);
    h.push_str(&figures_matching(figures, MESSAGE_FIGURES));
}

/// Messages, bytes, rate and losses per class (nothing when the summary has no messages).
fn message_table(h: &mut String, data: &RunData) {
    let s = &data.summary;
    let has_rate = s.messages.values().any(|m| m.bytes_per_s.is_some());
    let mut headers = vec!["class", "messages", "bytes", "per vehicle per s", "lost"];
    if has_rate {
        headers.push("bytes per s");
    }
    let mut t = Table::new(&headers);
    for (class, m) in &s.messages {
        let mut cells = vec![
            class.clone(),
            number(m.count, 0),
            number(m.bytes, 0),
            significant(m.per_vehicle_per_s, 3),
            number(m.lost, 0),
        ];
        if has_rate {
            cells.push(significant(m.bytes_per_s, 3));
        }
        t.row(&cells);
    }
    if !s.messages.is_empty() {
        h.push_str(&t.finish());
    }
}

/// What the radio did with each kind of link (nothing with ideal links).
fn links_table(h: &mut String, data: &RunData) {
    let links = &data.summary.links;
    let Some(classes) = links.get("classes").and_then(Value::as_object) else {
        return;
    };
    let f = |v: &Value, key: &str| v.get(key).and_then(Value::as_f64);
    h.push_str("<h2>Radio links</h2>\n");
    let capacity = match f(links, "capacity_bytes_per_s") {
        Some(c) => format!("{} bytes/s", significant(Some(c), 3)),
        None => "unlimited".into(),
    };
    let _ = writeln!(
        h,
        "<p>Preset {}; channel capacity {}; offered {} bytes/s; {} refused as overtaken.</p>",
        escape(links.get("preset").and_then(Value::as_str).unwrap_or("?")),
        escape(&capacity),
        significant(f(links, "offered_bytes_per_s"), 3),
        number(f(links, "out_of_order"), 0),
    );
    let mut t = Table::new(&[
        "link",
        "offered",
        "delivered",
        "lost",
        "queue dropped",
        "delay p50 (ms)",
        "delay p99 (ms)",
        "delay max (ms)",
        "offered bytes per s",
    ]);
    for (kind, c) in classes {
        t.row(&[
            kind.clone(),
            number(f(c, "offered"), 0),
            number(f(c, "delivered"), 0),
            number(f(c, "lost"), 0),
            number(f(c, "queue_dropped"), 0),
            significant(f(c, "delay_p50_ms"), 3),
            significant(f(c, "delay_p99_ms"), 3),
            significant(f(c, "delay_max_ms"), 3),
            significant(f(c, "offered_bytes_per_s"), 3),
        ]);
    }
    h.push_str(&t.finish());
}

/// Latency percentiles per class, or a note that the summary has none.
fn latency_table(h: &mut String, data: &RunData) {
    let s = &data.summary;
    let has_samples = s.latency_ns.values().any(|l| l.samples.is_some());
    let mut headers = vec!["class", "p50 (ns)", "p99 (ns)", "p99.9 (ns)", "max (ns)"];
    if has_samples {
        headers.push("samples");
    }
    let mut t = Table::new(&headers);
    for (class, l) in &s.latency_ns {
        let mut cells = vec![
            class.clone(),
            number(l.p50, 0),
            number(l.p99, 0),
            number(l.p999, 0),
            number(l.max, 0),
        ];
        if has_samples {
            cells.push(number(l.samples, 0));
        }
        t.row(&cells);
    }
    if !s.latency_ns.is_empty() {
        h.push_str(&t.finish());
    } else {
        h.push_str("<p class=\"note\">No latency in summary.json.</p>\n");
    }
}

/// "Faults" when the run had any: one row per fault, with what happened when recorded.
fn faults_section(h: &mut String, data: &RunData) {
    let s = &data.summary;
    if !s.faults.is_empty() {
        h.push_str("<h2>Faults</h2>\n");
        let has_detail = s.faults.iter().any(|f| !f.detail.is_empty());
        let mut headers = vec![
            "t (s)",
            "kind",
            "target",
            "detected after (ms)",
            "recovered after (s)",
        ];
        if has_detail {
            headers.push("what happened");
        }
        let mut t = Table::new(&headers);
        for fault in &s.faults {
            let mut cells = vec![
                number(fault.t_s, 1),
                fault.kind.clone(),
                fault.target_text(),
                number(fault.detected_after_ms, 1),
                number(fault.recovered_after_s, 1),
            ];
            if has_detail {
                cells.push(fault.detail.clone());
            }
            t.row(&cells);
        }
        h.push_str(&t.finish());
    }
}

/// "Other figures": every figure no section above placed.
fn other_figures_section(h: &mut String, figures: &[Figure]) {
    let placed: Vec<&str> = [
        TRAJECTORY_FIGURES,
        TIME_SERIES_FIGURES,
        FORMATION_FIGURES,
        MESSAGE_FIGURES,
    ]
    .concat();
    let rest: String = figures
        .iter()
        .filter(|f| {
            !placed.contains(&f.file_name.as_str()) && !f.file_name.starts_with("assignment")
        })
        .map(figure_html)
        .collect();
    if !rest.is_empty() {
        h.push_str("<h2>Other figures</h2>\n");
        h.push_str(&rest);
    }
}

/// "Other summary fields": the summary's objects and arrays the sections above do not show,
/// one table each.
fn other_fields_section(h: &mut String, data: &RunData) {
    let sections: Vec<(&String, &Value)> = data
        .summary
        .extra
        .iter()
        .filter(|(_, v)| matches!(v, Value::Object(_) | Value::Array(_)))
        .collect();
    if !sections.is_empty() {
        h.push_str("<h2>Other summary fields</h2>\n");
        for (key, value) in sections {
            let _ = writeln!(h, "<h3>{}</h3>", escape(key));
            h.push_str(&key_value_table(value));
        }
    }
}

/// A JSON value as table text: integers as written, other numbers with 3 decimals.
pub fn json_text(v: &Value) -> String {
    match v {
        Value::Number(n) if n.is_i64() || n.is_u64() => n.to_string(),
        Value::Number(n) => number(n.as_f64(), 3),
        other => value_text(other),
    }
}

/// An object as a two-column table (nested values as compact JSON); anything else as JSON text.
fn key_value_table(v: &Value) -> String {
    match v {
        Value::Object(map) if !map.is_empty() => {
            let mut t = Table::new(&["quantity", "value"]);
            for (k, v) in map {
                let text = match v {
                    Value::Object(_) | Value::Array(_) => v.to_string(),
                    scalar => json_text(scalar),
                };
                t.row(&[k.clone(), text]);
            }
            t.finish()
        }
        Value::Null => "<p class=\"note\">Not in summary.json.</p>\n".to_string(),
        other => format!(
            "<pre>{}</pre>\n",
            escape(&serde_json::to_string_pretty(other).unwrap_or_default())
        ),
    }
}

fn stage_tables(h: &mut String, data: &RunData) {
    let stages = &data.summary.stages;
    if stages.is_empty() {
        h.push_str("<p class=\"note\">No stage statistics in summary.json.</p>\n");
        return;
    }
    // Across vehicles first: with thousands of vehicles the per-vehicle table is capped.
    #[derive(Default)]
    struct Agg {
        n: usize,
        duration: Vec<f64>,
        mean_err: Vec<f64>,
        max_err: f64,
        lat: Vec<f64>,
    }
    let mut by_stage: BTreeMap<(Stage, String), Agg> = BTreeMap::new();
    for st in stages {
        let a = by_stage
            .entry((Stage::parse(&st.name), st.name.clone()))
            .or_default();
        a.n += 1;
        if let (Some(t0), Some(t1)) = (st.t_start_s, st.t_end_s) {
            a.duration.push(t1 - t0);
        }
        a.mean_err
            .extend(st.mean_tracking_error_m.filter(|v| v.is_finite()));
        a.lat
            .extend(st.mean_lateral_accel_mps2.filter(|v| v.is_finite()));
        if let Some(m) = st.max_tracking_error_m.filter(|v| v.is_finite()) {
            a.max_err = a.max_err.max(m);
        }
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let mut t = Table::new(&[
        "stage",
        "entries",
        "mean duration (s)",
        "mean tracking error (m)",
        "max tracking error (m)",
        "mean lateral accel (m/s²)",
    ]);
    for ((_, name), a) in &by_stage {
        t.row(&[
            name.clone(),
            a.n.to_string(),
            number(mean(&a.duration), 1),
            number(mean(&a.mean_err), 3),
            number(
                (!a.mean_err.is_empty() || a.max_err > 0.0).then_some(a.max_err),
                3,
            ),
            number(mean(&a.lat), 3),
        ]);
    }
    h.push_str("<h3>Per stage, over all vehicles</h3>\n");
    h.push_str(&t.finish());

    h.push_str("<h3>Per vehicle and stage</h3>\n");
    // Columns beyond the contract appear when the engine writes them.
    let has_max_lat = stages.iter().any(|s| s.max_lateral_accel_mps2.is_some());
    let has_samples = stages.iter().any(|s| s.samples.is_some());
    let mut headers = vec![
        "vehicle",
        "stage",
        "start (s)",
        "end (s)",
        "mean tracking error (m)",
        "max tracking error (m)",
        "mean lateral accel (m/s²)",
    ];
    if has_max_lat {
        headers.push("max lateral accel (m/s²)");
    }
    if has_samples {
        headers.push("samples");
    }
    let mut t = Table::new(&headers);
    let mut vehicles_listed: Vec<String> = Vec::new();
    let mut skipped = 0usize;
    for st in stages {
        let v = value_text(&st.vehicle);
        if !vehicles_listed.contains(&v) {
            if vehicles_listed.len() >= MAX_PLOTTED_VEHICLES {
                skipped += 1;
                continue;
            }
            vehicles_listed.push(v.clone());
        }
        let mut cells = vec![
            v,
            st.name.clone(),
            number(st.t_start_s, 1),
            number(st.t_end_s, 1),
            number(st.mean_tracking_error_m, 3),
            number(st.max_tracking_error_m, 3),
            number(st.mean_lateral_accel_mps2, 3),
        ];
        if has_max_lat {
            cells.push(number(st.max_lateral_accel_mps2, 3));
        }
        if has_samples {
            cells.push(number(st.samples, 0));
        }
        t.row(&cells);
    }
    h.push_str(&t.finish());
    if skipped > 0 {
        let _ = writeln!(
            h,
            "<p class=\"note\">First {MAX_PLOTTED_VEHICLES} vehicles listed; {skipped} more stage entries omitted.</p>"
        );
    }
}

fn energy_tables(h: &mut String, data: &RunData) {
    let s = &data.summary;
    let n = s.energy_j.len().max(s.distance_m.len());
    if n == 0 {
        h.push_str("<p class=\"note\">No energy or distance in summary.json.</p>\n");
        return;
    }
    let finite = |v: &[Option<f64>]| -> Vec<f64> {
        v.iter()
            .flatten()
            .copied()
            .filter(|x| x.is_finite())
            .collect()
    };
    let (energy, distance) = (finite(&s.energy_j), finite(&s.distance_m));
    let stats = |v: &[f64]| -> [Option<f64>; 4] {
        if v.is_empty() {
            return [None; 4];
        }
        let sum: f64 = v.iter().sum();
        [
            Some(sum),
            Some(sum / v.len() as f64),
            v.iter().copied().reduce(f64::min),
            v.iter().copied().reduce(f64::max),
        ]
    };
    let mut t = Table::new(&["quantity", "total", "mean", "min", "max"]);
    let [a, b, c, d] = stats(&energy);
    t.row(&[
        "energy (J)".to_string(),
        number(a, 1),
        number(b, 1),
        number(c, 1),
        number(d, 1),
    ]);
    let [a, b, c, d] = stats(&distance);
    t.row(&[
        "distance (m)".to_string(),
        number(a, 1),
        number(b, 1),
        number(c, 1),
        number(d, 1),
    ]);
    h.push_str(&t.finish());
    let mut t = Table::new(&[
        "vehicle",
        "energy (J)",
        "distance (m)",
        "energy per distance (J/m)",
    ]);
    for v in 0..n.min(MAX_PLOTTED_VEHICLES) {
        let e = s.energy_j.get(v).copied().flatten();
        let d = s.distance_m.get(v).copied().flatten();
        let per = e.zip(d).and_then(|(e, d)| (d > 0.0).then_some(e / d));
        t.row(&[v.to_string(), number(e, 1), number(d, 1), number(per, 3)]);
    }
    h.push_str(&t.finish());
    if n > MAX_PLOTTED_VEHICLES {
        let _ = writeln!(
            h,
            "<p class=\"note\">First {MAX_PLOTTED_VEHICLES} of {n} vehicles listed.</p>"
        );
    }
}

/// The comparison page: one table and the given figures (already written next to it).
pub fn comparison_html(
    title: &str,
    columns: &[&str],
    rows: &[Vec<String>],
    figures: &[(String, String)],
) -> String {
    let mut h = String::new();
    let _ = writeln!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\
         <style>{STYLE}</style></head><body>\n<h1>{}</h1>",
        escape(title),
        escape(title)
    );
    let mut t = Table::new(columns);
    for r in rows {
        t.row(r);
    }
    h.push_str(&t.finish());
    for (name, _) in figures {
        let name = escape(name);
        let _ = writeln!(
            h,
            "<figure><a href=\"{name}\"><img src=\"{name}\" alt=\"{name}\"></a>\
             <figcaption>{name}</figcaption></figure>"
        );
    }
    h.push_str("</body></html>\n");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escape_covers_markup_and_quotes() {
        assert_eq!(
            escape(r#"<a href="x">&'</a>"#),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;"
        );
    }

    #[test]
    fn numbers_have_fixed_precision_and_dash_for_missing() {
        assert_eq!(number(Some(1.23456), 3), "1.235");
        assert_eq!(number(Some(f64::NAN), 1), "—");
        assert_eq!(number(None, 1), "—");
    }

    #[test]
    fn significant_digits_follow_the_magnitude() {
        assert_eq!(significant(Some(0.0026619), 3), "0.00266");
        assert_eq!(significant(Some(0.1876), 3), "0.188");
        assert_eq!(significant(Some(1200.0), 3), "1200");
        assert_eq!(significant(Some(2.0), 3), "2.00");
        assert_eq!(significant(Some(0.0), 3), "0");
        assert_eq!(significant(None, 3), "—");
    }
}
