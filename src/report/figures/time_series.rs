//! The figures over simulated time: tracking error (linear and log), accelerations, heading
//! and the relative distance error in transfer. They share one plot ([`draw_time_plot`]): the
//! fleet's stage shaded behind the lines, a red line at each fault, lines decimated to each
//! bucket's minimum and maximum, the per-vehicle legend cut after the first vehicles.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::style::{
    build_chart, chart_builder, draw_legend, draw_path, entry, limit_vehicle_entries, mesh_style,
    plot_error, stage_color, tick_decimals, vehicle_color, with_canvas, DrawResult, LegendEntry,
    Mark, FAULT_COLOR, FONT, TIME_SIZE,
};
use crate::report::analysis::{heading_series, relative_distance_error};
use crate::report::data::{fleet_stage_runs, time_key, RunData, Sample, Stage, StageRun};
use crate::report::series::{
    decimate_min_max, prepare_segments, Bounds, Point, MAX_POINTS_PER_SERIES,
};
use crate::report::ReportError;

/// Pairs drawn one by one in the relative-distance figure; beyond, only their mean.
const MAX_PAIR_LINES: usize = 15;

pub(super) struct Line {
    pub(super) label: Option<String>,
    /// Fleet-level lines stay in the legend when per-vehicle entries are cut.
    pub(super) always_listed: bool,
    pub(super) style: ShapeStyle,
    /// Non-finite points break the line.
    pub(super) points: Vec<Point>,
}

/// A line ready to draw: label, always listed, style, decimated pieces.
type PreparedLine = (Option<String>, bool, ShapeStyle, Vec<Vec<Point>>);

pub(super) struct TimePlot<'a> {
    pub(super) title: String,
    pub(super) y_desc: &'a str,
    pub(super) lines: Vec<Line>,
    /// Floor the y axis at zero (for magnitudes).
    pub(super) y_from_zero: bool,
    /// Logarithmic y axis; values below the automatic floor are drawn at the floor.
    pub(super) log_y: bool,
    /// Extra legend entries after the lines.
    pub(super) note: Option<String>,
}

pub(super) fn draw_time_plot(data: &RunData, plot_spec: TimePlot<'_>) -> DrawResult<String> {
    let shading: Vec<StageRun> = fleet_stage_runs(&data.tracks);
    // (time, legend label, marker label)
    let faults: Vec<(f64, String, String)> = data
        .summary
        .faults
        .iter()
        .filter_map(|f| {
            f.t_s
                .filter(|t| t.is_finite())
                .map(|t| (t, f.label(), f.marker_label()))
        })
        .collect();
    let log_floor = plot_spec.log_y.then(|| log_floor(&plot_spec.lines));
    let prepared: Vec<PreparedLine> = plot_spec
        .lines
        .into_iter()
        .map(|l| {
            let points: Vec<Point> = match log_floor {
                Some(floor) => l
                    .points
                    .iter()
                    .map(|&(t, y)| (t, if y.is_finite() { y.max(floor) } else { y }))
                    .collect(),
                None => l.points,
            };
            (
                l.label,
                l.always_listed,
                l.style,
                prepare_segments(&points, MAX_POINTS_PER_SERIES, decimate_min_max),
            )
        })
        .collect();
    let mut b = Bounds::empty();
    for (_, _, _, segs) in &prepared {
        for s in segs {
            b.include_all(s.iter().copied());
        }
    }
    if let (Some(first), Some(last)) = (shading.first(), shading.last()) {
        b.x_min = b.x_min.min(first.t_start_s);
        b.x_max = b.x_max.max(last.t_end_s);
    }
    let mut axes = b.padded(0.03);
    if !b.is_empty() {
        axes.x_min = b.x_min;
        axes.x_max = if b.x_max > b.x_min {
            b.x_max
        } else {
            b.x_min + 1.0
        };
        if plot_spec.y_from_zero && b.y_min >= 0.0 {
            axes.y_min = 0.0;
        }
    }
    if let Some(floor) = log_floor {
        // A little below the floor, so that its tick gets a label.
        axes.y_min = floor / 1.5;
        axes.y_max = if b.is_empty() {
            floor * 10.0
        } else {
            (b.y_max * 1.5).max(floor * 10.0)
        };
    }
    with_canvas(TIME_SIZE, &plot_spec.title, |plot, legend| {
        let layers = TimeLayers {
            axes: &axes,
            shading: &shading,
            faults: &faults,
        };
        let drawn = if log_floor.is_some() {
            let x_decimals = tick_decimals(axes.width());
            let x_format = |v: &f64| format!("{v:.x_decimals$}");
            let y_format = |v: &f64| format_log_tick(*v);
            let mut chart = chart_builder(plot)
                .build_cartesian_2d(axes.x_min..axes.x_max, (axes.y_min..axes.y_max).log_scale())?;
            mesh_style(
                chart
                    .configure_mesh()
                    .x_desc("simulated time (s)")
                    .y_desc(plot_spec.y_desc)
                    .x_label_formatter(&x_format)
                    .y_label_formatter(&y_format),
            )
            .draw()?;
            layers.draw(&mut chart, prepared)?
        } else {
            let mut chart = build_chart(plot, &axes, "simulated time (s)", plot_spec.y_desc)?;
            layers.draw(&mut chart, prepared)?
        };
        let mut entries = drawn.fleet;
        entries.extend(limit_vehicle_entries(drawn.vehicles));
        let fault_style = FAULT_COLOR.stroke_width(2);
        for (t, label, _) in faults.iter().take(6) {
            entries.push(entry(
                format!("fault: {label} @ {t:.1} s"),
                Mark::Line(fault_style),
            ));
        }
        if faults.len() > 6 {
            entries.push(entry(
                format!("… and {} more faults", faults.len() - 6),
                Mark::Text,
            ));
        }
        for stage in drawn.shaded {
            entries.push(entry(
                format!("{} (fleet)", stage.as_str()),
                Mark::Band(stage_color(stage).mix(0.35)),
            ));
        }
        if let Some(floor) = log_floor {
            entries.push(entry(
                format!("values below {} drawn at it", format_log_tick(floor)),
                Mark::Text,
            ));
        }
        if let Some(note) = &plot_spec.note {
            entries.push(entry(note.clone(), Mark::Text));
        }
        draw_legend(legend, &entries)
    })
}

/// Bottom of a logarithmic axis: the power of ten at or below the smallest positive value, but
/// no more than five decades under the largest (zeros and round-off would stretch it forever).
fn log_floor(lines: &[Line]) -> f64 {
    let values = || {
        lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1))
            .filter(|v| v.is_finite() && *v > 0.0)
    };
    let max = values().fold(f64::NEG_INFINITY, f64::max);
    let min = values().fold(f64::INFINITY, f64::min);
    if !max.is_finite() {
        return 0.01;
    }
    10f64.powf(min.max(max * 1e-5).log10().floor())
}

fn format_log_tick(v: f64) -> String {
    if v >= 1.0 {
        format!("{v:.0}")
    } else {
        let decimals = (-v.log10().floor()).clamp(0.0, 9.0) as usize;
        format!("{v:.decimals$}")
    }
}

/// What a time plot draws inside its axes, shared by the linear and the logarithmic y axis.
struct TimeLayers<'a> {
    axes: &'a Bounds,
    shading: &'a [StageRun],
    faults: &'a [(f64, String, String)],
}

struct DrawnLayers {
    fleet: Vec<LegendEntry>,
    vehicles: Vec<LegendEntry>,
    shaded: Vec<Stage>,
}

impl TimeLayers<'_> {
    fn draw<Y: Ranged<ValueType = f64>>(
        &self,
        chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, Y>>,
        prepared: Vec<PreparedLine>,
    ) -> DrawResult<DrawnLayers> {
        let axes = self.axes;
        let mut shaded: Vec<Stage> = Vec::new();
        for run in self.shading {
            let color = stage_color(run.stage).mix(0.13);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(run.t_start_s, axes.y_min), (run.t_end_s, axes.y_max)],
                color.filled(),
            )))?;
            if !shaded.contains(&run.stage) {
                shaded.push(run.stage);
            }
        }
        shaded.sort();
        let mut vehicles = Vec::new();
        let mut fleet = Vec::new();
        for (label, always, style, segments) in prepared {
            for s in segments {
                draw_path(chart, s, style)?;
            }
            match label {
                Some(label) if always => fleet.push(entry(label, Mark::Line(style))),
                Some(label) => vehicles.push(entry(label, Mark::Line(style))),
                None => {}
            }
        }
        let fault_style = FAULT_COLOR.stroke_width(2);
        let fault_font = (FONT, 13).into_font().color(&FAULT_COLOR);
        for (t, _, label) in self.faults {
            if *t < axes.x_min || *t > axes.x_max {
                continue;
            }
            draw_path(chart, vec![(*t, axes.y_min), (*t, axes.y_max)], fault_style)?;
            chart.draw_series(std::iter::once(Text::new(
                format!(" {label}"),
                (*t, axes.y_max),
                fault_font.clone(),
            )))?;
        }
        Ok(DrawnLayers {
            fleet,
            vehicles,
            shaded,
        })
    }
}

fn per_vehicle_lines(data: &RunData, value: impl Fn(&Sample) -> f64) -> Vec<Line> {
    let total = data.tracks.len();
    let width = if total <= 10 { 2 } else { 1 };
    data.tracks
        .iter()
        .enumerate()
        .map(|(rank, t)| Line {
            label: Some(format!("vehicle {}", t.vehicle)),
            always_listed: false,
            style: vehicle_color(rank, total).stroke_width(width),
            points: t.samples.iter().map(|s| (s.t_s, value(s))).collect(),
        })
        .collect()
}

fn with_note(title: &str, data: &RunData) -> String {
    match data.sampling_note() {
        Some(n) => format!("{title} — {n}"),
        None => title.to_string(),
    }
}

fn tracking_error_lines(data: &RunData) -> Vec<Line> {
    let mut lines = per_vehicle_lines(data, |s| s.tracking_error_m);
    if data.sampling_note().is_some() {
        lines.push(Line {
            label: Some("fleet mean (all vehicles)".into()),
            always_listed: true,
            style: BLACK.stroke_width(2),
            points: data.fleet_error.iter().map(|p| (p.t_s, p.mean_m)).collect(),
        });
        lines.push(Line {
            label: Some("fleet max (all vehicles)".into()),
            always_listed: true,
            style: RGBColor(120, 0, 0).stroke_width(2),
            points: data.fleet_error.iter().map(|p| (p.t_s, p.max_m)).collect(),
        });
    }
    lines
}

/// `tracking_error.svg`: tracking error per plotted vehicle, stages shaded; for sampled fleets
/// also the fleet-wide mean and maximum per step.
pub fn tracking_error_svg(data: &RunData) -> Result<String, ReportError> {
    draw_time_plot(
        data,
        TimePlot {
            title: with_note("Tracking error", data),
            y_desc: "tracking error (m)",
            lines: tracking_error_lines(data),
            y_from_zero: true,
            log_y: false,
            note: None,
        },
    )
    .map_err(plot_error("tracking_error.svg"))
}

/// `tracking_error_log.svg`: the same on a logarithmic axis, because the join transient
/// (hundreds of metres) flattens the steady stages (below a metre) on a linear one.
pub fn tracking_error_log_svg(data: &RunData) -> Result<String, ReportError> {
    draw_time_plot(
        data,
        TimePlot {
            title: with_note("Tracking error (log scale)", data),
            y_desc: "tracking error (m, log)",
            lines: tracking_error_lines(data),
            y_from_zero: false,
            log_y: true,
            note: None,
        },
    )
    .map_err(plot_error("tracking_error_log.svg"))
}

/// `lateral_accel.svg`: guidance acceleration per vehicle (paper Fig. 8).
pub fn lateral_accel_svg(data: &RunData) -> Result<String, ReportError> {
    draw_time_plot(
        data,
        TimePlot {
            title: with_note("Lateral acceleration", data),
            y_desc: "lateral acceleration (m/s²)",
            lines: per_vehicle_lines(data, |s| s.lat_accel_mps2),
            y_from_zero: false,
            log_y: false,
            note: None,
        },
    )
    .map_err(plot_error("lateral_accel.svg"))
}

/// `along_accel.svg`: error-feedback acceleration per vehicle (paper Fig. 12).
pub fn along_accel_svg(data: &RunData) -> Result<String, ReportError> {
    draw_time_plot(
        data,
        TimePlot {
            title: with_note("Along-track acceleration", data),
            y_desc: "along-track acceleration (m/s²)",
            lines: per_vehicle_lines(data, |s| s.along_accel_mps2),
            y_from_zero: false,
            log_y: false,
            note: None,
        },
    )
    .map_err(plot_error("along_accel.svg"))
}

/// `heading.svg`: heading per vehicle (paper Fig. 11).
pub fn heading_svg(data: &RunData) -> Result<String, ReportError> {
    let total = data.tracks.len();
    let width = if total <= 10 { 2 } else { 1 };
    let lines = data
        .tracks
        .iter()
        .enumerate()
        .map(|(rank, t)| Line {
            label: Some(format!("vehicle {}", t.vehicle)),
            always_listed: false,
            style: vehicle_color(rank, total).stroke_width(width),
            points: heading_series(t),
        })
        .collect();
    draw_time_plot(
        data,
        TimePlot {
            title: with_note("Heading", data),
            y_desc: "heading (deg, 0 = east, counter-clockwise)",
            lines,
            y_from_zero: false,
            log_y: false,
            note: None,
        },
    )
    .map_err(plot_error("heading.svg"))
}

/// `relative_distance_error.svg`: one line per pair for the first pairs of plotted vehicles
/// and, when there are more pairs, their mean per step (paper Fig. 10a).
pub fn relative_distance_error_svg(data: &RunData) -> Result<String, ReportError> {
    let pairs: Vec<(usize, usize)> = (0..data.tracks.len())
        .flat_map(|i| (i + 1..data.tracks.len()).map(move |j| (i, j)))
        .collect();
    let mut lines = Vec::new();
    let mut sum: std::collections::BTreeMap<i64, (f64, f64, usize)> = Default::default();
    for (k, &(i, j)) in pairs.iter().enumerate() {
        let (a, b) = (&data.tracks[i], &data.tracks[j]);
        let series = relative_distance_error(a, b);
        if pairs.len() > MAX_PAIR_LINES {
            for &(t, e) in series.iter().filter(|p| p.1.is_finite()) {
                let slot = sum.entry(time_key(t)).or_insert((t, 0.0, 0));
                slot.1 += e;
                slot.2 += 1;
            }
        }
        if k < MAX_PAIR_LINES {
            lines.push(Line {
                label: Some(format!("vehicles {}–{}", a.vehicle, b.vehicle)),
                always_listed: false,
                style: vehicle_color(k, pairs.len().min(MAX_PAIR_LINES)).stroke_width(2),
                points: series,
            });
        }
    }
    if pairs.len() > MAX_PAIR_LINES {
        lines.push(Line {
            label: Some(format!("mean over all {} pairs", pairs.len())),
            always_listed: true,
            style: BLACK.stroke_width(2),
            points: sum.values().map(|(t, s, n)| (*t, s / *n as f64)).collect(),
        });
    }
    let any = lines
        .iter()
        .any(|l| l.points.iter().any(|p| p.1.is_finite()));
    draw_time_plot(
        data,
        TimePlot {
            title: with_note("Relative distance error in transfer", data),
            y_desc: "relative distance error (m)",
            lines,
            y_from_zero: true,
            log_y: false,
            note: (!any).then(|| "no pair in transfer at the same time".to_string()),
        },
    )
    .map_err(plot_error("relative_distance_error.svg"))
}
