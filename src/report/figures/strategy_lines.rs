//! One line per formation strategy over a swept condition (`uavbs compare --link-sweep`): the
//! transfer error against loss or latency with the "holds" threshold, and the offered load
//! against the channel's capacity. Pure: the numbers come in, the SVG goes out.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::style::{
    chart_builder, draw_legend, entry, mesh_style, plot_error, tick_decimals, vehicle_color,
    with_canvas, DrawResult, LegendEntry, Mark, TIME_SIZE,
};
use crate::report::ReportError;

/// One measured point of a strategy's line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinePoint {
    pub x: f64,
    pub y: f64,
    /// False draws a hollow marker: the figure's caption says what it means (e.g. vehicles
    /// were left behind, so the error covers only those that transferred).
    pub complete: bool,
}

/// One strategy's line.
#[derive(Debug, Clone, PartialEq)]
pub struct StrategyLine {
    pub label: String,
    pub points: Vec<LinePoint>,
}

/// A horizontal reference line (the "holds" threshold, the channel's capacity).
#[derive(Debug, Clone, PartialEq)]
pub struct Threshold {
    pub y: f64,
    pub label: String,
}

/// What [`strategy_lines_svg`] draws.
#[derive(Debug, Clone, PartialEq)]
pub struct StrategyPlot {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub lines: Vec<StrategyLine>,
    pub threshold: Option<Threshold>,
    /// A logarithmic y axis (loads that span decades); otherwise linear from zero.
    pub log_y: bool,
    /// Names of the x positions 0, 1, 2, … when x is a list of conditions rather than a
    /// quantity; empty for a numeric axis.
    pub x_categories: Vec<String>,
    /// Text of the legend's hollow marker, when some point is not complete.
    pub incomplete_label: String,
}

const THRESHOLD_COLOR: RGBColor = RGBColor(200, 0, 0);

/// The figure as an SVG document. A strategy without points still gets its legend entry, so
/// that a reader sees it was flown.
pub fn strategy_lines_svg(plot: &StrategyPlot) -> Result<String, ReportError> {
    draw(plot).map_err(plot_error("strategy lines"))
}

fn draw(plot: &StrategyPlot) -> DrawResult<String> {
    let points = || plot.lines.iter().flat_map(|l| l.points.iter());
    let (mut x_min, mut x_max) = points()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.x), hi.max(p.x))
        });
    if !plot.x_categories.is_empty() {
        (x_min, x_max) = (-0.4, plot.x_categories.len() as f64 - 0.6);
    } else if !(x_min.is_finite() && x_max > x_min) {
        (x_min, x_max) = (0.0, 1.0);
    }
    let pad = 0.03 * (x_max - x_min);
    let (x_min, x_max) = if plot.x_categories.is_empty() {
        (x_min - pad, x_max + pad)
    } else {
        (x_min, x_max)
    };
    let threshold_y = plot.threshold.as_ref().map(|t| t.y);
    let ys = || points().map(|p| p.y).chain(threshold_y);
    let y_top = ys().fold(f64::NEG_INFINITY, f64::max);
    with_canvas(TIME_SIZE, &plot.title, |area, legend| {
        let categories = &plot.x_categories;
        let x_format = |v: &f64| {
            if categories.is_empty() {
                let decimals = tick_decimals(x_max - x_min);
                return format!("{v:.decimals$}");
            }
            let nearest = v.round();
            match categories.get(nearest as usize) {
                Some(name) if (v - nearest).abs() < 1e-6 && nearest >= 0.0 => name.clone(),
                _ => String::new(),
            }
        };
        let x_labels = if categories.is_empty() {
            10
        } else {
            // Ticks on every half step: the whole ones carry the names.
            2 * categories.len() + 1
        };
        if plot.log_y {
            let positive = ys().filter(|y| *y > 0.0);
            let y_low = positive.fold(f64::INFINITY, f64::min);
            let (y_low, y_high) = if y_low.is_finite() {
                (y_low / 3.0, y_top * 3.0)
            } else {
                (0.1, 10.0)
            };
            let mut chart = chart_builder(area)
                .build_cartesian_2d(x_min..x_max, (y_low..y_high).log_scale())?;
            mesh_style(
                chart
                    .configure_mesh()
                    .x_desc(plot.x_desc.as_str())
                    .y_desc(plot.y_desc.as_str())
                    .x_labels(x_labels)
                    .x_label_formatter(&x_format)
                    .y_label_formatter(&|v| format_log_tick(*v)),
            )
            .draw()?;
            let entries = draw_lines(&mut chart, plot, (x_min, x_max))?;
            draw_legend(legend, &entries)
        } else {
            let y_high = if y_top.is_finite() && y_top > 0.0 {
                y_top * 1.1
            } else {
                1.0
            };
            let mut chart = chart_builder(area).build_cartesian_2d(x_min..x_max, 0.0..y_high)?;
            let y_decimals = tick_decimals(y_high);
            mesh_style(
                chart
                    .configure_mesh()
                    .x_desc(plot.x_desc.as_str())
                    .y_desc(plot.y_desc.as_str())
                    .x_labels(x_labels)
                    .x_label_formatter(&x_format)
                    .y_label_formatter(&|v| format!("{v:.y_decimals$}")),
            )
            .draw()?;
            let entries = draw_lines(&mut chart, plot, (x_min, x_max))?;
            draw_legend(legend, &entries)
        }
    })
}

/// `0.01`, `0.1`, `1`, `10`, … without trailing zeros.
fn format_log_tick(v: f64) -> String {
    if v >= 1.0 {
        format!("{v:.0}")
    } else {
        let decimals = (-v.log10().floor()).clamp(0.0, 6.0) as usize;
        format!("{v:.decimals$}")
    }
}

/// Each strategy's line and markers, then the threshold; returns the legend entries.
fn draw_lines<Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, Y>>,
    plot: &StrategyPlot,
    (x_min, x_max): (f64, f64),
) -> DrawResult<Vec<LegendEntry>> {
    let mut entries = Vec::new();
    let mut any_incomplete = false;
    for (k, line) in plot.lines.iter().enumerate() {
        let color = vehicle_color(k, plot.lines.len());
        let mut points = line.points.clone();
        points.sort_by(|a, b| a.x.total_cmp(&b.x));
        if points.len() >= 2 {
            chart.draw_series(std::iter::once(PathElement::new(
                points.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>(),
                color.stroke_width(2),
            )))?;
        }
        chart.draw_series(points.iter().map(|p| {
            let style = if p.complete {
                color.filled()
            } else {
                color.stroke_width(2)
            };
            Circle::new((p.x, p.y), 5, style)
        }))?;
        any_incomplete |= points.iter().any(|p| !p.complete);
        entries.push(entry(line.label.clone(), Mark::Line(color.stroke_width(2))));
    }
    if let Some(t) = &plot.threshold {
        let style = THRESHOLD_COLOR.stroke_width(1);
        chart.draw_series(DashedLineSeries::new(
            [(x_min, t.y), (x_max, t.y)],
            8,
            5,
            style,
        ))?;
        entries.push(entry(t.label.clone(), Mark::Line(style)));
    }
    if any_incomplete {
        entries.push(entry(
            plot.incomplete_label.clone(),
            Mark::Dot(BLACK.stroke_width(2)),
        ));
    }
    Ok(entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plot(lines: Vec<StrategyLine>, log_y: bool, categories: &[&str]) -> StrategyPlot {
        StrategyPlot {
            title: "t".into(),
            x_desc: "loss probability".into(),
            y_desc: "transfer max error (m)".into(),
            lines,
            threshold: Some(Threshold {
                y: 100.0,
                label: "holds below 100 m".into(),
            }),
            log_y,
            x_categories: categories.iter().map(|c| c.to_string()).collect(),
            incomplete_label: "vehicles left behind".into(),
        }
    }

    fn line(label: &str, ys: &[f64]) -> StrategyLine {
        StrategyLine {
            label: label.into(),
            points: ys
                .iter()
                .enumerate()
                .map(|(i, &y)| LinePoint {
                    x: i as f64,
                    y,
                    complete: i != 1,
                })
                .collect(),
        }
    }

    /// Each strategy's line is one polyline in the plot and one in the legend, whatever the
    /// axis; the axis descriptions and category names are in the text.
    #[test]
    fn a_polyline_per_strategy_and_the_axis_labels() {
        for (log_y, categories) in [(false, vec![]), (true, vec!["N=6", "N=24", "N=100"])] {
            let svg = strategy_lines_svg(&plot(
                vec![
                    line("a", &[10.0, 50.0, 200.0]),
                    line("b", &[30.0, 30.0, 0.5]),
                ],
                log_y,
                &categories,
            ))
            .unwrap();
            let stroke = |k: usize| {
                let RGBColor(r, g, b) = vehicle_color(k, 2);
                format!("stroke=\"#{r:02X}{g:02X}{b:02X}\"")
            };
            for k in 0..2 {
                let polylines = svg
                    .lines()
                    .filter(|l| l.contains("<polyline") && l.contains(&stroke(k)))
                    .count();
                assert_eq!(polylines, 2, "strategy {k} (log {log_y}):\n{svg}");
            }
            assert!(svg.contains("loss probability") && svg.contains("transfer max error (m)"));
            assert!(svg.contains("holds below 100 m") && svg.contains("vehicles left behind"));
            // plotters writes a label's text on a line of its own.
            for c in categories {
                assert!(svg.lines().any(|l| l.trim() == c), "{c}\n{svg}");
            }
        }
    }
}
