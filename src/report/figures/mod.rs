//! The run's figures as SVG strings, drawn with plotters from a [`RunData`]: pure functions, no
//! file access. Each figure has a title, axes with units and a legend panel at its right.
//!
//! This file is the catalogue: which figures a run gets, in report order, with their file names
//! and captions ([`render_figures`]). The drawing is in `style` (canvas, axes, colours, legend:
//! what every figure shares), `spatial` (trajectories, assignments), `time_series` (the plots
//! over simulated time) and `messages` (message rate, latency); the numbers they draw that are
//! not in the telemetry (circles flown, the zoom's focus, heading and pair series) are computed
//! in [`crate::report::analysis`].

mod messages;
mod spatial;
mod strategy_lines;
mod style;
mod time_series;

pub use messages::{latency_histogram_svg, message_rate_svg};
pub use spatial::{assignment_svg, trajectories_svg, trajectories_zoom_svg};
pub use strategy_lines::{strategy_lines_svg, LinePoint, StrategyLine, StrategyPlot, Threshold};
pub use time_series::{
    along_accel_svg, heading_svg, lateral_accel_svg, relative_distance_error_svg,
    tracking_error_log_svg, tracking_error_svg,
};

use crate::report::analysis::zoom_focus;
use crate::report::data::RunData;
use crate::report::series::MAX_POINTS_PER_SERIES;
use crate::report::ReportError;

/// One rendered figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File name inside the run directory, e.g. `trajectories.svg`.
    pub file_name: String,
    /// Title (also drawn in the SVG).
    pub title: String,
    /// What the figure shows, for the HTML caption.
    pub caption: String,
    /// The SVG document.
    pub svg: String,
}

/// Every figure of a run, in report order. Optional ones (assignment, message rate, latency
/// histogram) appear only when the summary has their data.
pub fn render_figures(data: &RunData) -> Result<Vec<Figure>, ReportError> {
    let note = data
        .sampling_note()
        .map(|n| format!(" {n}."))
        .unwrap_or_default();
    let decimation = format!(
        " Series longer than {MAX_POINTS_PER_SERIES} points are decimated (time series keep \
         each bucket's minimum and maximum)."
    );
    let mut figures = vec![
        Figure {
            file_name: "trajectories.svg".into(),
            title: "Trajectories (paper Fig. 6, 9)".into(),
            caption: format!(
                "Vehicle tracks (solid), their virtual points (light), circles flown and \
                 assignment slots, the group path.{note}{decimation}"
            ),
            svg: trajectories_svg(data)?,
        },
        Figure {
            file_name: "trajectories_zoom.svg".into(),
            title: "Trajectory at a stage switch (paper Fig. 6b)".into(),
            caption: format!(
                "{}; grey dots are the guidance reference points of the focused vehicle.{note}",
                zoom_focus(data).map(|z| z.describe()).unwrap_or_else(|| {
                    "No stage switch: the first quarter of the first track".into()
                })
            ),
            svg: trajectories_zoom_svg(data)?,
        },
    ];
    for k in 0..data.summary.assignments.len() {
        figures.push(Figure {
            file_name: assignment_file_name(k),
            title: format!("Assignment {} (paper Table 4)", k + 1),
            caption: format!(
                "Positions at assignment time, slots and the chosen straight legs.{note}"
            ),
            svg: assignment_svg(data, k)?,
        });
    }
    let time_note = format!(
        " Shading: the fleet's stage (the one most vehicles are in); red lines: faults.{note}{decimation}"
    );
    figures.extend([
        Figure {
            file_name: "tracking_error.svg".into(),
            title: "Tracking error (paper Fig. 7, 10b)".into(),
            caption: format!("Tracking error per vehicle.{time_note}"),
            svg: tracking_error_svg(data)?,
        },
        Figure {
            file_name: "tracking_error_log.svg".into(),
            title: "Tracking error, log scale".into(),
            caption: format!(
                "The same tracking error on a logarithmic axis, so that steady stages and \
                 transients show together.{time_note}"
            ),
            svg: tracking_error_log_svg(data)?,
        },
        Figure {
            file_name: "relative_distance_error.svg".into(),
            title: "Relative distance error in transfer (paper Fig. 10a)".into(),
            caption: format!(
                "|‖p_i − p_j‖ − ‖vp_i − vp_j‖| for vehicle pairs while both are in transfer.{time_note}"
            ),
            svg: relative_distance_error_svg(data)?,
        },
        Figure {
            file_name: "lateral_accel.svg".into(),
            title: "Lateral acceleration (paper Fig. 8)".into(),
            caption: format!("Guidance (lateral) acceleration per vehicle.{time_note}"),
            svg: lateral_accel_svg(data)?,
        },
        Figure {
            file_name: "heading.svg".into(),
            title: "Heading (paper Fig. 11)".into(),
            caption: format!("Heading wrapped to ±180°; lines break at the wrap.{time_note}"),
            svg: heading_svg(data)?,
        },
        Figure {
            file_name: "along_accel.svg".into(),
            title: "Along-track acceleration (paper Fig. 12)".into(),
            caption: format!("Error-feedback (along-track) acceleration per vehicle.{time_note}"),
            svg: along_accel_svg(data)?,
        },
    ]);
    if let Some(svg) = message_rate_svg(data)? {
        figures.push(Figure {
            file_name: "message_rate.svg".into(),
            title: "Message rate".into(),
            caption: format!("Messages per second per class over simulated time.{time_note}"),
            svg,
        });
    }
    if let Some(svg) = latency_histogram_svg(data)? {
        figures.push(Figure {
            file_name: "latency_histogram.svg".into(),
            title: "Latency histogram".into(),
            caption: "Delivery latency per message class (log–log).".into(),
            svg,
        });
    }
    Ok(figures)
}

/// `assignment.svg` for the first event, `assignment_2.svg`, … for later ones.
pub fn assignment_file_name(event: usize) -> String {
    if event == 0 {
        "assignment.svg".into()
    } else {
        format!("assignment_{}.svg", event + 1)
    }
}
