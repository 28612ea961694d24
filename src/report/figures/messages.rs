//! The figures of the message traffic, drawn when the summary has their data (the multi-process
//! engine records it): messages per second per class over time, and the delivery latency
//! histogram on log–log axes.

use plotters::prelude::*;

use super::style::{
    chart_builder, draw_legend, entry, mesh_style, plot_error, vehicle_color, with_canvas,
    DrawResult, Mark, TIME_SIZE,
};
use super::time_series::{draw_time_plot, Line, TimePlot};
use crate::report::data::RunData;
use crate::report::series::Bounds;
use crate::report::ReportError;

/// `message_rate.svg` when the summary has `message_rate`.
pub fn message_rate_svg(data: &RunData) -> Result<Option<String>, ReportError> {
    let rates = &data.summary.message_rate;
    if rates.values().all(Vec::is_empty) {
        return Ok(None);
    }
    let lines = rates
        .iter()
        .enumerate()
        .map(|(k, (class, series))| Line {
            label: Some(class.clone()),
            always_listed: true,
            style: vehicle_color(k, rates.len()).stroke_width(2),
            points: series.iter().map(|p| (p[0], p[1])).collect(),
        })
        .collect();
    draw_time_plot(
        data,
        TimePlot {
            title: "Message rate".into(),
            y_desc: "messages per second (whole fleet)",
            lines,
            y_from_zero: true,
            log_y: false,
            note: None,
        },
    )
    .map(Some)
    .map_err(plot_error("message_rate.svg"))
}

/// `latency_histogram.svg` when the summary has `latency_histogram_ns`: one bar outline per
/// bucket and class, on log axes because latencies span decades and the tail is the point.
pub fn latency_histogram_svg(data: &RunData) -> Result<Option<String>, ReportError> {
    let hist = &data.summary.latency_histogram_ns;
    if hist.values().all(Vec::is_empty) {
        return Ok(None);
    }
    draw_latency_histogram(data)
        .map(Some)
        .map_err(plot_error("latency_histogram.svg"))
}

/// `(lower ns, upper ns, count)` of one histogram bucket.
type Bar = (f64, f64, f64);

fn draw_latency_histogram(data: &RunData) -> DrawResult<String> {
    let hist = &data.summary.latency_histogram_ns;
    // Bars span (previous bucket's upper bound, this upper bound]; the first starts at half.
    let bars: Vec<(String, Vec<Bar>)> = hist
        .iter()
        .map(|(class, buckets)| {
            let mut sorted: Vec<[f64; 2]> = buckets
                .iter()
                .copied()
                .filter(|b| b[0].is_finite() && b[0] > 0.0 && b[1].is_finite())
                .collect();
            sorted.sort_by(|a, b| a[0].total_cmp(&b[0]));
            let mut lower = sorted.first().map(|b| b[0] / 2.0).unwrap_or(1.0);
            let bars = sorted
                .iter()
                .map(|b| {
                    let bar = (lower, b[0], b[1]);
                    lower = b[0];
                    bar
                })
                .filter(|b| b.2 > 0.0)
                .collect();
            (class.clone(), bars)
        })
        .collect();
    let mut b = Bounds::empty();
    for (_, bs) in &bars {
        for &(lo, hi, n) in bs {
            b.include((lo, n));
            b.include((hi, n));
        }
    }
    let (x_min, x_max, y_max) = if b.is_empty() {
        (1.0, 10.0, 10.0)
    } else {
        (b.x_min, b.x_max * 1.5, b.y_max * 2.0)
    };
    with_canvas(TIME_SIZE, "Delivery latency histogram", |plot, legend| {
        let mut chart = chart_builder(plot)
            .build_cartesian_2d((x_min..x_max).log_scale(), (0.5f64..y_max).log_scale())?;
        mesh_style(
            chart
                .configure_mesh()
                .x_desc("latency (ns, log)")
                .y_desc("messages per bucket (log)")
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_label_formatter(&|v| format!("{v:.0}")),
        )
        .draw()?;
        let mut entries = Vec::new();
        for (k, (class, bs)) in bars.iter().enumerate() {
            let color = vehicle_color(k, bars.len());
            chart.draw_series(bs.iter().map(|&(lo, hi, n)| {
                Rectangle::new([(lo, 0.5), (hi, n)], color.mix(0.3).filled())
            }))?;
            chart.draw_series(
                bs.iter().map(|&(lo, hi, n)| {
                    Rectangle::new([(lo, 0.5), (hi, n)], color.stroke_width(1))
                }),
            )?;
            entries.push(entry(class.clone(), Mark::Band(color.mix(0.5))));
        }
        draw_legend(legend, &entries)
    })
}
