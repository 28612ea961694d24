//! The run's figures as SVG strings, drawn with plotters from a [`RunData`]: pure functions, no
//! file access. Each figure has a title, axes with units and a legend panel at its right (drawn
//! here rather than with plotters' in-plot legend, which would cover the tracks).

use std::error::Error;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::{
    fleet_stage_runs, stage_runs, time_key, RunData, Sample, Stage, StageRun, VehicleTrack,
};
use super::series::{
    circle_points, clip_polyline, decimate_min_max, decimate_stride, median, prepare_segments,
    Bounds, Point, MAX_POINTS_PER_SERIES,
};
use super::ReportError;

type DrawResult<T> = Result<T, Box<dyn Error + Send + Sync>>;

const FONT: &str = "sans-serif";
const LEGEND_WIDTH: u32 = 250;
const MARGIN: u32 = 15;
const X_LABEL_AREA: u32 = 50;
const Y_LABEL_AREA: u32 = 75;
const SPATIAL_SIZE: (u32, u32) = (1200, 900);
const TIME_SIZE: (u32, u32) = (1200, 560);
/// More vehicle entries than this and the legend lists the first ones and "… N more".
const MAX_VEHICLE_LEGEND: usize = 15;
/// Pairs drawn one by one in the relative-distance figure; beyond, only their mean.
const MAX_PAIR_LINES: usize = 15;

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

fn plot_error(figure: &'static str) -> impl FnOnce(Box<dyn Error + Send + Sync>) -> ReportError {
    move |e| ReportError::Plot {
        figure,
        message: e.to_string(),
    }
}

// ---------------------------------------------------------------------------------------------
// Colours and legend

const TAB10: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

/// Colour of the `rank`-th plotted vehicle: the Tableau 10 palette for small fleets, evenly
/// spread hues for larger ones.
fn vehicle_color(rank: usize, total: usize) -> RGBColor {
    if total <= TAB10.len() {
        let (r, g, b) = TAB10[rank % TAB10.len()];
        return RGBColor(r, g, b);
    }
    hsl(rank as f64 / total as f64, 0.65, 0.45)
}

fn hsl(h: f64, s: f64, l: f64) -> RGBColor {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h.rem_euclid(1.0) * 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let byte = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(byte(r), byte(g), byte(b))
}

fn stage_color(stage: Stage) -> RGBColor {
    match stage {
        Stage::Start => RGBColor(150, 150, 150),
        Stage::Transit => RGBColor(255, 160, 60),
        Stage::ServeA => RGBColor(80, 180, 80),
        Stage::Join => RGBColor(170, 110, 220),
        Stage::Transfer => RGBColor(70, 140, 230),
        Stage::ServeB => RGBColor(30, 180, 170),
        Stage::Follow => RGBColor(180, 130, 80),
        Stage::Spare => RGBColor(120, 120, 200),
        Stage::Lost => RGBColor(230, 40, 40),
        Stage::Other => RGBColor(240, 120, 200),
    }
}

const FAULT_COLOR: RGBColor = RGBColor(220, 0, 0);
const GROUP_PATH_COLOR: RGBColor = RGBColor(20, 60, 160);
const CIRCLE_COLOR: RGBColor = RGBColor(110, 110, 110);

#[derive(Clone)]
enum Mark {
    Line(ShapeStyle),
    Dot(ShapeStyle),
    Cross(ShapeStyle),
    Band(RGBAColor),
    Text,
}

#[derive(Clone)]
struct LegendEntry {
    label: String,
    mark: Mark,
}

fn entry(label: impl Into<String>, mark: Mark) -> LegendEntry {
    LegendEntry {
        label: label.into(),
        mark,
    }
}

fn draw_legend(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    entries: &[LegendEntry],
) -> DrawResult<()> {
    const ROW: i32 = 20;
    let (_, height) = area.dim_in_pixel();
    let capacity = ((height as i32 - 2 * MARGIN as i32) / ROW).max(1) as usize;
    let font = (FONT, 14).into_font().color(&BLACK);
    let mut shown: Vec<LegendEntry> = entries.to_vec();
    if shown.len() > capacity {
        let hidden = shown.len() - (capacity - 1);
        shown.truncate(capacity - 1);
        shown.push(entry(format!("… and {hidden} more"), Mark::Text));
    }
    for (i, e) in shown.iter().enumerate() {
        let y = MARGIN as i32 + 10 + i as i32 * ROW;
        match &e.mark {
            Mark::Line(style) => {
                area.draw(&PathElement::new(vec![(8, y), (38, y)], *style))?;
            }
            Mark::Dot(style) => {
                area.draw(&Circle::new((23, y), 4, *style))?;
            }
            Mark::Cross(style) => {
                area.draw(&Cross::new((23, y), 5, *style))?;
            }
            Mark::Band(color) => {
                area.draw(&Rectangle::new([(8, y - 6), (38, y + 6)], color.filled()))?;
            }
            Mark::Text => {}
        }
        area.draw(&Text::new(e.label.clone(), (46, y - 8), font.clone()))?;
    }
    Ok(())
}

/// A figure canvas: title on top, plot area left, legend area right.
fn with_canvas(
    size: (u32, u32),
    title: &str,
    draw: impl FnOnce(
        &DrawingArea<SVGBackend<'_>, Shift>,
        &DrawingArea<SVGBackend<'_>, Shift>,
    ) -> DrawResult<()>,
) -> DrawResult<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)?;
        let body = root.titled(title, (FONT, 22))?;
        let (width, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
        draw(&plot, &legend)?;
        root.present()?;
    }
    Ok(svg)
}

/// Pixel size of the data rectangle that `ChartBuilder` will leave in `area`.
fn plot_pixels(area: &DrawingArea<SVGBackend<'_>, Shift>) -> (f64, f64) {
    let (w, h) = area.dim_in_pixel();
    (
        (w as f64 - 2.0 * MARGIN as f64 - Y_LABEL_AREA as f64).max(10.0),
        (h as f64 - 2.0 * MARGIN as f64 - X_LABEL_AREA as f64).max(10.0),
    )
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn build_chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    b: &Bounds,
    x_desc: &str,
    y_desc: &str,
) -> DrawResult<Chart<'a, 'b>> {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(b.x_min..b.x_max, b.y_min..b.y_max)?;
    let (x_decimals, y_decimals) = (tick_decimals(b.width()), tick_decimals(b.height()));
    let x_format = |v: &f64| format!("{v:.x_decimals$}");
    let y_format = |v: &f64| format!("{v:.y_decimals$}");
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&x_format)
        .y_label_formatter(&y_format)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .draw()?;
    Ok(chart)
}

/// Decimals that tell ticks ~1/10 of `range` apart from each other, and no more.
fn tick_decimals(range: f64) -> usize {
    if !(range.is_finite() && range > 0.0) {
        return 1;
    }
    (-(range / 10.0).log10().floor()).clamp(0.0, 6.0) as usize
}

fn draw_path<Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, Y>>,
    points: Vec<Point>,
    style: ShapeStyle,
) -> DrawResult<()> {
    if points.len() >= 2 {
        chart.draw_series(std::iter::once(PathElement::new(points, style)))?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Spatial figures

/// A circle a vehicle flew (or was assigned to fly), for the trajectory figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeCircle {
    /// Centre, m.
    pub centre: Point,
    /// Radius, m.
    pub radius_m: f64,
    /// True when the centre is an assignment slot (radius inferred from the telemetry).
    pub from_assignment: bool,
}

/// Circles flown in the circling stages, measured from the telemetry: centre = median virtual
/// point, radius = median distance to it, both over the last three quarters of the run (the first
/// quarter is the entry transient).
pub fn observed_circles(data: &RunData) -> Vec<(Stage, ServeCircle)> {
    let mut circles = Vec::new();
    for track in &data.tracks {
        for run in stage_runs(&track.samples) {
            if !run.stage.is_circling() || run.end - run.first < 4 {
                continue;
            }
            let settled = &track.samples[run.first + (run.end - run.first) / 4..run.end];
            let (Some(cx), Some(cy), Some(r)) = (
                median(settled.iter().map(|s| s.vp_x_m)),
                median(settled.iter().map(|s| s.vp_y_m)),
                median(
                    settled
                        .iter()
                        .map(|s| (s.x_m - s.vp_x_m).hypot(s.y_m - s.vp_y_m)),
                ),
            ) else {
                continue;
            };
            circles.push((
                run.stage,
                ServeCircle {
                    centre: (cx, cy),
                    radius_m: r,
                    from_assignment: false,
                },
            ));
        }
    }
    circles
}

/// Slot circles of the plotted vehicles' assignments (radius from the circle observed at that
/// slot, else the median serve radius), plus every observed circle not at a slot.
pub fn serve_circles(data: &RunData) -> Vec<ServeCircle> {
    let observed = observed_circles(data);
    let near = |a: Point, b: Point, r: f64| (a.0 - b.0).hypot(a.1 - b.1) <= (0.02 * r).max(5.0);
    let serve_radius = median(
        observed
            .iter()
            .filter(|(s, _)| matches!(s, Stage::ServeA | Stage::ServeB))
            .map(|(_, c)| c.radius_m),
    );
    let plotted = |v: usize| data.tracks.is_empty() || data.track(v).is_some();
    let mut circles: Vec<ServeCircle> = Vec::new();
    for a in &data.summary.assignments {
        for &[vehicle, slot] in &a.pairs {
            let Some(&[sx, sy]) = a.slots.get(slot) else {
                continue;
            };
            if !(plotted(vehicle) && sx.is_finite() && sy.is_finite()) {
                continue;
            }
            let radius = observed
                .iter()
                .find(|(_, c)| near(c.centre, (sx, sy), c.radius_m))
                .map(|(_, c)| c.radius_m)
                .or(serve_radius);
            if let Some(radius_m) = radius {
                circles.push(ServeCircle {
                    centre: (sx, sy),
                    radius_m,
                    from_assignment: true,
                });
            }
        }
    }
    for (_, c) in observed {
        let duplicate = circles.iter().any(|d| {
            near(d.centre, c.centre, c.radius_m)
                && (d.radius_m - c.radius_m).abs() < 0.1 * c.radius_m
        });
        if !duplicate {
            circles.push(c);
        }
    }
    circles
}

/// The stage switch the zoomed trajectory figure shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoomFocus {
    /// Vehicle whose switch it is.
    pub vehicle: usize,
    /// Stage before.
    pub from: Stage,
    /// Stage after.
    pub to: Stage,
    /// Time of the first sample of the new stage, s.
    pub t_switch_s: f64,
    /// Position at that sample, m.
    pub switch_point: Point,
    /// Start of the time span the window was fitted to, s.
    pub t_from_s: f64,
    /// End of that span, s.
    pub t_to_s: f64,
    /// Plotted window (before aspect correction), m.
    pub window: Bounds,
}

impl ZoomFocus {
    fn describe(&self) -> String {
        format!(
            "Vehicle {}: {} → {} at t = {:.1} s",
            self.vehicle,
            self.from.as_str(),
            self.to.as_str(),
            self.t_switch_s
        )
    }
}

/// The first transit → serve_a switch of the first plotted vehicle (else its first stage
/// switch), with a window spanning a quarter lap of the new circle before the switch and one lap
/// after it (for a non-circling new stage: the flight time of a 200 m circle's lap).
pub fn zoom_focus(data: &RunData) -> Option<ZoomFocus> {
    let track = data.tracks.first()?;
    let s = &track.samples;
    let switch = (1..s.len())
        .find(|&i| s[i - 1].stage == Stage::Transit && s[i].stage == Stage::ServeA)
        .or_else(|| (1..s.len()).find(|&i| s[i - 1].stage != s[i].stage))?;
    let at = s[switch];
    let speed = median(s.iter().map(|x| x.speed_mps))
        .filter(|v| *v > 0.1)
        .unwrap_or(30.0);
    let run_after = stage_runs(&s[switch..]).into_iter().next()?;
    let after = &s[switch..switch + (run_after.end - run_after.first)];
    let settled = &after[after.len() / 4..];
    let circle_radius = if at.stage.is_circling() {
        median(
            settled
                .iter()
                .map(|x| (x.x_m - x.vp_x_m).hypot(x.y_m - x.vp_y_m)),
        )
    } else {
        None
    };
    let lap_s = (std::f64::consts::TAU * circle_radius.unwrap_or(200.0) / speed).clamp(30.0, 600.0);
    let (t_from_s, t_to_s) = (at.t_s - lap_s / 4.0, at.t_s + lap_s);
    let mut window = Bounds::empty();
    window.include_all(
        s.iter()
            .filter(|x| x.t_s >= t_from_s && x.t_s <= t_to_s)
            .map(|x| (x.x_m, x.y_m)),
    );
    if let Some(r) = circle_radius {
        let (cx, cy) = (at.vp_x_m, at.vp_y_m);
        window.include((cx - r, cy - r));
        window.include((cx + r, cy + r));
    }
    Some(ZoomFocus {
        vehicle: track.vehicle,
        from: s[switch - 1].stage,
        to: at.stage,
        t_switch_s: at.t_s,
        switch_point: (at.x_m, at.y_m),
        t_from_s,
        t_to_s,
        window: window.padded(0.08),
    })
}

fn xy(samples: &[Sample]) -> Vec<Point> {
    samples.iter().map(|s| (s.x_m, s.y_m)).collect()
}

fn vp(samples: &[Sample]) -> Vec<Point> {
    samples.iter().map(|s| (s.vp_x_m, s.vp_y_m)).collect()
}

/// Clips to the axes, then decimates what is visible.
fn visible(points: &[Point], axes: &Bounds) -> Vec<Vec<Point>> {
    let pieces: Vec<Vec<Point>> = super::series::finite_segments(points)
        .iter()
        .flat_map(|s| clip_polyline(s, axes))
        .collect();
    let total: usize = pieces.iter().map(Vec::len).sum();
    pieces
        .iter()
        .map(|p| {
            let budget = MAX_POINTS_PER_SERIES * p.len() / total.max(1);
            decimate_stride(p, budget.max(2))
        })
        .collect()
}

/// `trajectories.svg`: every plotted track, its virtual points, the circles, slots and the
/// group path, on equal axes.
pub fn trajectories_svg(data: &RunData) -> Result<String, ReportError> {
    draw_trajectories(data, None).map_err(plot_error("trajectories.svg"))
}

/// `trajectories_zoom.svg`: the same layers around [`zoom_focus`], plus the focused vehicle's
/// guidance reference points.
pub fn trajectories_zoom_svg(data: &RunData) -> Result<String, ReportError> {
    let focus = zoom_focus(data);
    let window = focus.map(|f| f.window).or_else(|| {
        let track = data.tracks.first()?;
        let mut b = Bounds::empty();
        b.include_all(xy(&track.samples[..track.samples.len().div_ceil(4)]));
        Some(b.padded(0.08))
    });
    draw_trajectories(data, window.map(|w| (w, focus))).map_err(plot_error("trajectories_zoom.svg"))
}

fn draw_trajectories(
    data: &RunData,
    zoom: Option<(Bounds, Option<ZoomFocus>)>,
) -> DrawResult<String> {
    let note = data
        .sampling_note()
        .map(|n| format!(" — {n}"))
        .unwrap_or_default();
    let title = match &zoom {
        None => format!("Trajectories{note}"),
        Some((_, Some(f))) => format!("Trajectory zoom: {}", f.describe()),
        Some((_, None)) => "Trajectory zoom: start of the first track".to_string(),
    };
    let circles = serve_circles(data);
    let group_path: Vec<Point> = data
        .summary
        .group_path
        .iter()
        .map(|p| (p[0], p[1]))
        .collect();
    let slots: Vec<Point> = data
        .summary
        .assignments
        .iter()
        .flat_map(|a| {
            a.pairs
                .iter()
                .filter(|[v, _]| data.tracks.is_empty() || data.track(*v).is_some())
                .filter_map(|[_, s]| a.slots.get(*s).map(|p| (p[0], p[1])))
        })
        .collect();
    with_canvas(SPATIAL_SIZE, &title, |plot, legend| {
        let (pw, ph) = plot_pixels(plot);
        let axes = match &zoom {
            Some((w, _)) => w.equal_aspect(pw, ph),
            None => {
                let mut b = Bounds::empty();
                for t in &data.tracks {
                    b.include_all(xy(&t.samples));
                    b.include_all(vp(&t.samples));
                }
                b.include_all(group_path.iter().copied());
                b.include_all(slots.iter().copied());
                for c in &circles {
                    b.include((c.centre.0 - c.radius_m, c.centre.1 - c.radius_m));
                    b.include((c.centre.0 + c.radius_m, c.centre.1 + c.radius_m));
                }
                b.padded(0.04).equal_aspect(pw, ph)
            }
        };
        let mut chart = build_chart(plot, &axes, "x east (m)", "y north (m)")?;
        let mut legend_entries = Vec::new();
        let total = data.tracks.len();

        // The legend lists only what is visible (the zoom hides most of the scene).
        let circle_style = CIRCLE_COLOR.mix(0.8).stroke_width(1);
        let mut shown_circles = Vec::new();
        for c in &circles {
            let pieces = visible(&circle_points(c.centre, c.radius_m), &axes);
            if !pieces.is_empty() {
                shown_circles.push(*c);
            }
            for piece in pieces {
                draw_path(&mut chart, piece, circle_style)?;
            }
        }
        if !shown_circles.is_empty() {
            let radii: Vec<String> = {
                let mut r: Vec<i64> = shown_circles
                    .iter()
                    .map(|c| c.radius_m.round() as i64)
                    .collect();
                r.sort_unstable();
                r.dedup();
                r.iter().take(4).map(|r| r.to_string()).collect()
            };
            legend_entries.push(entry(
                format!("circles flown (r ≈ {} m)", radii.join(", ")),
                Mark::Line(circle_style),
            ));
        }
        let group_pieces = visible(&group_path, &axes);
        if !group_pieces.is_empty() {
            let style = GROUP_PATH_COLOR.mix(0.55).stroke_width(4);
            for piece in group_pieces {
                draw_path(&mut chart, piece, style)?;
            }
            legend_entries.push(entry("group path", Mark::Line(style)));
        }
        let mut any_vp = false;
        for (rank, t) in data.tracks.iter().enumerate() {
            let color = vehicle_color(rank, total);
            for piece in visible(&vp(&t.samples), &axes) {
                any_vp = true;
                draw_path(&mut chart, piece, color.mix(0.45).stroke_width(1))?;
            }
        }
        if any_vp {
            legend_entries.push(entry(
                "virtual points (light)",
                Mark::Line(BLACK.mix(0.35).stroke_width(1)),
            ));
        }
        let track_width = if total <= 10 { 2 } else { 1 };
        let mut vehicle_entries = Vec::new();
        let mut any_start = false;
        for (rank, t) in data.tracks.iter().enumerate() {
            let color = vehicle_color(rank, total);
            let pieces = visible(&xy(&t.samples), &axes);
            if !pieces.is_empty() {
                vehicle_entries.push(entry(
                    format!("vehicle {}", t.vehicle),
                    Mark::Line(color.stroke_width(2)),
                ));
            }
            for piece in pieces {
                draw_path(&mut chart, piece, color.stroke_width(track_width))?;
            }
            if let Some(first) = t.samples.first() {
                if axes.contains((first.x_m, first.y_m)) {
                    any_start = true;
                    chart.draw_series(std::iter::once(Circle::new(
                        (first.x_m, first.y_m),
                        4,
                        color.filled(),
                    )))?;
                }
            }
        }
        let slot_style = BLACK.stroke_width(2);
        let visible_slots: Vec<Point> = slots
            .iter()
            .copied()
            .filter(|p| axes.contains(*p))
            .collect();
        if !visible_slots.is_empty() {
            chart.draw_series(visible_slots.iter().map(|p| Cross::new(*p, 5, slot_style)))?;
            legend_entries.push(entry("assignment slot", Mark::Cross(slot_style)));
        }
        if any_start {
            legend_entries.push(entry("start of track", Mark::Dot(BLACK.filled())));
        }
        if let Some((_, Some(focus))) = &zoom {
            if let Some(track) = data.track(focus.vehicle) {
                let refs: Vec<Point> = track
                    .samples
                    .iter()
                    .filter(|s| s.t_s >= focus.t_from_s && s.t_s <= focus.t_to_s)
                    .map(|s| (s.ref_x_m, s.ref_y_m))
                    .filter(|p| p.0.is_finite() && p.1.is_finite() && axes.contains(*p))
                    .collect();
                let refs = decimate_stride(&refs, 1500);
                let style = RGBColor(90, 90, 90).mix(0.8).filled();
                chart.draw_series(refs.iter().map(|p| Circle::new(*p, 2, style)))?;
                legend_entries.push(entry(
                    format!("reference point (vehicle {})", focus.vehicle),
                    Mark::Dot(style),
                ));
            }
            chart.draw_series(std::iter::once(Circle::new(
                focus.switch_point,
                9,
                BLACK.stroke_width(2),
            )))?;
            legend_entries.push(entry(
                format!("switch {} → {}", focus.from.as_str(), focus.to.as_str()),
                Mark::Dot(BLACK.stroke_width(2)),
            ));
        }
        let fault_style = FAULT_COLOR.stroke_width(3);
        let mut fault_drawn = false;
        for f in &data.summary.faults {
            let (Some(t), Some(vehicle)) = (f.t_s, f.vehicle()) else {
                continue;
            };
            let Some(track) = data.track(vehicle) else {
                continue;
            };
            if let Some(s) = track
                .samples
                .iter()
                .min_by(|a, b| (a.t_s - t).abs().total_cmp(&(b.t_s - t).abs()))
            {
                if axes.contains((s.x_m, s.y_m)) {
                    chart.draw_series(std::iter::once(Cross::new(
                        (s.x_m, s.y_m),
                        9,
                        fault_style,
                    )))?;
                    fault_drawn = true;
                }
            }
        }
        if fault_drawn {
            legend_entries.push(entry("fault (vehicle position)", Mark::Cross(fault_style)));
        }
        legend_entries.extend(limit_vehicle_entries(vehicle_entries));
        draw_legend(legend, &legend_entries)
    })
}

fn limit_vehicle_entries(mut entries: Vec<LegendEntry>) -> Vec<LegendEntry> {
    if entries.len() > MAX_VEHICLE_LEGEND {
        let hidden = entries.len() - MAX_VEHICLE_LEGEND;
        entries.truncate(MAX_VEHICLE_LEGEND);
        entries.push(entry(format!("… and {hidden} more vehicles"), Mark::Text));
    }
    entries
}

/// `assignment.svg` (event 0) and its successors: positions at assignment time, slots, the
/// chosen legs, labelled `v<i>` and `s<j>` (the picture of paper Table 4).
pub fn assignment_svg(data: &RunData, event: usize) -> Result<String, ReportError> {
    draw_assignment(data, event).map_err(plot_error("assignment.svg"))
}

fn draw_assignment(data: &RunData, event: usize) -> DrawResult<String> {
    let a = data
        .summary
        .assignments
        .get(event)
        .ok_or_else(|| format!("no assignment event {event}"))?;
    let many = a.pairs.len() > super::data::MAX_PLOTTED_VEHICLES;
    let stride = super::data::plot_stride(a.pairs.len());
    let shown: Vec<[usize; 2]> = a
        .pairs
        .iter()
        .copied()
        .filter(|[v, _]| !many || v.is_multiple_of(stride))
        .collect();
    let title = format!(
        "Assignment {} at t = {} s: total leg length {} m{}",
        event + 1,
        a.t_s
            .map(|t| format!("{t:.1}"))
            .unwrap_or_else(|| "—".into()),
        a.total_distance_m
            .map(|d| format!("{d:.1}"))
            .unwrap_or_else(|| "—".into()),
        if many {
            format!(" — {} of {} legs shown", shown.len(), a.pairs.len())
        } else {
            String::new()
        }
    );
    with_canvas(SPATIAL_SIZE, &title, |plot, legend| {
        let (pw, ph) = plot_pixels(plot);
        let mut b = Bounds::empty();
        b.include_all(a.positions.iter().map(|p| (p[0], p[1])));
        b.include_all(a.slots.iter().map(|p| (p[0], p[1])));
        let axes = b.padded(0.08).equal_aspect(pw, ph);
        let mut chart = build_chart(plot, &axes, "x east (m)", "y north (m)")?;
        let label_font = (FONT, 14).into_font().color(&BLACK);
        // Same colour per vehicle as in the trajectory and time figures.
        let color_of = |v: usize| match data.tracks.iter().position(|t| t.vehicle == v) {
            Some(rank) => vehicle_color(rank, data.tracks.len()),
            None => vehicle_color(v, a.positions.len()),
        };
        for &[v, s] in &shown {
            let (Some(p), Some(q)) = (a.positions.get(v), a.slots.get(s)) else {
                continue;
            };
            let color = color_of(v);
            draw_path(
                &mut chart,
                vec![(p[0], p[1]), (q[0], q[1])],
                color.stroke_width(2),
            )?;
            if !many {
                // Labels sit beside the markers, offset in pixels.
                chart.draw_series(std::iter::once(
                    EmptyElement::at((p[0], p[1]))
                        + Text::new(format!("v{v}"), (8, 2), label_font.clone()),
                ))?;
                chart.draw_series(std::iter::once(
                    EmptyElement::at((q[0], q[1]))
                        + Text::new(format!("s{s}"), (9, -18), label_font.clone()),
                ))?;
            }
        }
        let start_style = RGBColor(31, 119, 180).filled();
        let slot_style = BLACK.stroke_width(2);
        chart.draw_series(
            a.positions
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| Circle::new((p[0], p[1]), 5, start_style)),
        )?;
        // Vehicles left out of this assignment (lost ones, when the fleet re-forms).
        let grey_font = (FONT, 14).into_font().color(&RGBColor(120, 120, 120));
        let unassigned: Vec<usize> = (0..a.positions.len())
            .filter(|v| !a.pairs.iter().any(|[pv, _]| pv == v))
            .collect();
        if !many {
            for &v in &unassigned {
                let p = a.positions[v];
                if p[0].is_finite() && p[1].is_finite() {
                    chart.draw_series(std::iter::once(
                        EmptyElement::at((p[0], p[1]))
                            + Text::new(format!("v{v} (unassigned)"), (8, 2), grey_font.clone()),
                    ))?;
                }
            }
        }
        chart.draw_series(
            a.slots
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| Cross::new((p[0], p[1]), 6, slot_style)),
        )?;
        let mut entries = vec![
            entry("position at assignment (v<i>)", Mark::Dot(start_style)),
            entry("slot (s<j>)", Mark::Cross(slot_style)),
        ];
        entries.extend(limit_vehicle_entries(
            shown
                .iter()
                .map(|[v, s]| {
                    let len = match (a.positions.get(*v), a.slots.get(*s)) {
                        (Some(p), Some(q)) => format!("{:.0} m", (p[0] - q[0]).hypot(p[1] - q[1])),
                        _ => "—".into(),
                    };
                    entry(
                        format!("vehicle {v} → slot {s}: {len}"),
                        Mark::Line(color_of(*v).stroke_width(2)),
                    )
                })
                .collect(),
        ));
        if !unassigned.is_empty() {
            entries.push(entry(
                format!("{} vehicle(s) unassigned", unassigned.len()),
                Mark::Text,
            ));
        }
        draw_legend(legend, &entries)
    })
}

// ---------------------------------------------------------------------------------------------
// Time figures

struct Line {
    label: Option<String>,
    /// Fleet-level lines stay in the legend when per-vehicle entries are cut.
    always_listed: bool,
    style: ShapeStyle,
    /// Non-finite points break the line.
    points: Vec<Point>,
}

/// A line ready to draw: label, always listed, style, decimated pieces.
type PreparedLine = (Option<String>, bool, ShapeStyle, Vec<Vec<Point>>);

struct TimePlot<'a> {
    title: String,
    y_desc: &'a str,
    lines: Vec<Line>,
    /// Floor the y axis at zero (for magnitudes).
    y_from_zero: bool,
    /// Logarithmic y axis; values below the automatic floor are drawn at the floor.
    log_y: bool,
    /// Extra legend entries after the lines.
    note: Option<String>,
}

fn draw_time_plot(data: &RunData, plot_spec: TimePlot<'_>) -> DrawResult<String> {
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
            let mut chart = ChartBuilder::on(plot)
                .margin(MARGIN)
                .x_label_area_size(X_LABEL_AREA)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(axes.x_min..axes.x_max, (axes.y_min..axes.y_max).log_scale())?;
            chart
                .configure_mesh()
                .x_desc("simulated time (s)")
                .y_desc(plot_spec.y_desc)
                .x_label_formatter(&x_format)
                .y_label_formatter(&y_format)
                .label_style((FONT, 14))
                .axis_desc_style((FONT, 16))
                .bold_line_style(RGBColor(215, 215, 215))
                .light_line_style(RGBColor(242, 242, 242))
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

/// Heading in degrees wrapped to (−180, 180], with a NaN inserted at each wrap so the line
/// breaks instead of drawing a vertical stroke across the plot.
pub fn heading_series(track: &VehicleTrack) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(track.samples.len());
    let mut previous: Option<f64> = None;
    for s in &track.samples {
        let deg = crate::core::geometry::wrap_pi(s.heading_rad).to_degrees();
        if let Some(p) = previous {
            if (deg - p).abs() > 180.0 {
                out.push((s.t_s, f64::NAN));
            }
        }
        out.push((s.t_s, deg));
        previous = deg.is_finite().then_some(deg);
    }
    out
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

/// Relative distance error |‖p_i−p_j‖ − ‖vp_i−vp_j‖| of one vehicle pair at the control steps
/// where both are in `transfer`; NaN marks the steps between transfer stretches.
pub fn relative_distance_error(a: &VehicleTrack, b: &VehicleTrack) -> Vec<Point> {
    let in_b: std::collections::HashMap<i64, &Sample> = b
        .samples
        .iter()
        .filter(|s| s.stage == Stage::Transfer)
        .map(|s| (time_key(s.t_s), s))
        .collect();
    let mut out = Vec::new();
    let mut gap = false;
    for sa in &a.samples {
        let joined = (sa.stage == Stage::Transfer)
            .then(|| in_b.get(&time_key(sa.t_s)))
            .flatten();
        match joined {
            Some(sb) => {
                let actual = (sa.x_m - sb.x_m).hypot(sa.y_m - sb.y_m);
                let desired = (sa.vp_x_m - sb.vp_x_m).hypot(sa.vp_y_m - sb.vp_y_m);
                out.push((sa.t_s, (actual - desired).abs()));
                gap = false;
            }
            None if !gap && !out.is_empty() => {
                out.push((sa.t_s, f64::NAN));
                gap = true;
            }
            None => {}
        }
    }
    if gap {
        out.pop();
    }
    out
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
        let mut chart = ChartBuilder::on(plot)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d((x_min..x_max).log_scale(), (0.5f64..y_max).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("latency (ns, log)")
            .y_desc("messages per bucket (log)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .bold_line_style(RGBColor(215, 215, 215))
            .light_line_style(RGBColor(242, 242, 242))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_s: f64, stage: Stage, x: f64, y: f64, vp: Point) -> Sample {
        Sample {
            t_s,
            stage,
            x_m: x,
            y_m: y,
            heading_rad: 0.0,
            speed_mps: 30.0,
            lat_accel_mps2: 0.0,
            along_accel_mps2: 0.0,
            ref_x_m: x,
            ref_y_m: y,
            vp_x_m: vp.0,
            vp_y_m: vp.1,
            tracking_error_m: 0.0,
        }
    }

    #[test]
    fn relative_distance_error_is_the_distance_mismatch() {
        // Two vehicles 3-4-5 apart whose virtual points are 10 apart: error 5 at every step.
        let a = VehicleTrack {
            vehicle: 0,
            samples: (0..5)
                .map(|k| sample(k as f64, Stage::Transfer, 0.0, 0.0, (0.0, 0.0)))
                .collect(),
        };
        let b = VehicleTrack {
            vehicle: 1,
            samples: (0..5)
                .map(|k| {
                    let stage = if k == 2 { Stage::Join } else { Stage::Transfer };
                    sample(k as f64 + 1e-9, stage, 3.0, 4.0, (6.0, 8.0))
                })
                .collect(),
        };
        let e = relative_distance_error(&a, &b);
        assert_eq!(e.len(), 5);
        assert_eq!(e[0], (0.0, 5.0));
        assert!(e[2].1.is_nan(), "step 2 is not a joint transfer step");
        assert_eq!(e[4], (4.0, 5.0));
    }

    #[test]
    fn heading_breaks_at_the_wrap() {
        let mut samples = Vec::new();
        for (k, h) in [3.0f64, 3.1, 3.2, 3.3].iter().enumerate() {
            let mut s = sample(k as f64, Stage::Start, 0.0, 0.0, (0.0, 0.0));
            s.heading_rad = *h;
            samples.push(s);
        }
        let series = heading_series(&VehicleTrack {
            vehicle: 0,
            samples,
        });
        // 3.2 rad wraps to −176.7°: one break between 3.1 and 3.2.
        assert_eq!(series.len(), 5);
        assert!(series[2].1.is_nan());
        assert!((series[3].1 - (3.2 - std::f64::consts::TAU).to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn hsl_primaries() {
        assert_eq!(hsl(0.0, 1.0, 0.5), RGBColor(255, 0, 0));
        assert_eq!(hsl(1.0 / 3.0, 1.0, 0.5), RGBColor(0, 255, 0));
        assert_eq!(hsl(2.0 / 3.0, 1.0, 0.5), RGBColor(0, 0, 255));
    }
}
