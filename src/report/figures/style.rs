//! What every figure shares: the canvas (title on top, plot left, legend panel right), the
//! chart with its axes, grid and tick labels, the colours of vehicles, stages and faults, and
//! the legend. The legend is drawn here rather than with plotters' in-plot legend, which would
//! cover the tracks. Sizes are in pixels.

use std::error::Error;

use plotters::chart::MeshStyle;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::report::data::Stage;
use crate::report::series::{Bounds, Point};
use crate::report::ReportError;

pub(super) type DrawResult<T> = Result<T, Box<dyn Error + Send + Sync>>;

pub(super) const FONT: &str = "sans-serif";
const LEGEND_WIDTH: u32 = 250;
const MARGIN: u32 = 15;
const X_LABEL_AREA: u32 = 50;
const Y_LABEL_AREA: u32 = 75;
pub(super) const SPATIAL_SIZE: (u32, u32) = (1200, 900);
pub(super) const TIME_SIZE: (u32, u32) = (1200, 560);
/// More vehicle entries than this and the legend lists the first ones and "… N more".
const MAX_VEHICLE_LEGEND: usize = 15;

pub(super) fn plot_error(
    figure: &'static str,
) -> impl FnOnce(Box<dyn Error + Send + Sync>) -> ReportError {
    move |e| ReportError::Plot {
        figure,
        message: e.to_string(),
    }
}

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
pub(super) fn vehicle_color(rank: usize, total: usize) -> RGBColor {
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

pub(super) fn stage_color(stage: Stage) -> RGBColor {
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

pub(super) const FAULT_COLOR: RGBColor = RGBColor(220, 0, 0);
pub(super) const GROUP_PATH_COLOR: RGBColor = RGBColor(20, 60, 160);
pub(super) const CIRCLE_COLOR: RGBColor = RGBColor(110, 110, 110);

#[derive(Clone)]
pub(super) enum Mark {
    Line(ShapeStyle),
    Dot(ShapeStyle),
    Cross(ShapeStyle),
    Band(RGBAColor),
    Text,
}

#[derive(Clone)]
pub(super) struct LegendEntry {
    label: String,
    mark: Mark,
}

pub(super) fn entry(label: impl Into<String>, mark: Mark) -> LegendEntry {
    LegendEntry {
        label: label.into(),
        mark,
    }
}

pub(super) fn draw_legend(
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
pub(super) fn with_canvas(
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
pub(super) fn plot_pixels(area: &DrawingArea<SVGBackend<'_>, Shift>) -> (f64, f64) {
    let (w, h) = area.dim_in_pixel();
    (
        (w as f64 - 2.0 * MARGIN as f64 - Y_LABEL_AREA as f64).max(10.0),
        (h as f64 - 2.0 * MARGIN as f64 - X_LABEL_AREA as f64).max(10.0),
    )
}

pub(super) type Chart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

pub(super) fn build_chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    b: &Bounds,
    x_desc: &str,
    y_desc: &str,
) -> DrawResult<Chart<'a, 'b>> {
    let mut chart = chart_builder(area).build_cartesian_2d(b.x_min..b.x_max, b.y_min..b.y_max)?;
    let (x_decimals, y_decimals) = (tick_decimals(b.width()), tick_decimals(b.height()));
    let x_format = |v: &f64| format!("{v:.x_decimals$}");
    let y_format = |v: &f64| format!("{v:.y_decimals$}");
    mesh_style(
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .x_label_formatter(&x_format)
            .y_label_formatter(&y_format),
    )
    .draw()?;
    Ok(chart)
}

/// A chart builder with the figures' margin and label areas, for any pair of axes (the
/// logarithmic ones build on it directly).
pub(super) fn chart_builder<'a, 'b, 't>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
) -> ChartBuilder<'a, 't, SVGBackend<'b>> {
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    builder
}

/// The figures' tick-label and axis-description fonts and grid colours, set on `mesh`.
pub(super) fn mesh_style<'m, 'a, 'b, X: Ranged, Y: Ranged, DB: DrawingBackend>(
    mesh: &'m mut MeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut MeshStyle<'a, 'b, X, Y, DB> {
    mesh.label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
}

/// Decimals that tell ticks ~1/10 of `range` apart from each other, and no more.
pub(super) fn tick_decimals(range: f64) -> usize {
    if !(range.is_finite() && range > 0.0) {
        return 1;
    }
    (-(range / 10.0).log10().floor()).clamp(0.0, 6.0) as usize
}

pub(super) fn draw_path<Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, Y>>,
    points: Vec<Point>,
    style: ShapeStyle,
) -> DrawResult<()> {
    if points.len() >= 2 {
        chart.draw_series(std::iter::once(PathElement::new(points, style)))?;
    }
    Ok(())
}

pub(super) fn limit_vehicle_entries(mut entries: Vec<LegendEntry>) -> Vec<LegendEntry> {
    if entries.len() > MAX_VEHICLE_LEGEND {
        let hidden = entries.len() - MAX_VEHICLE_LEGEND;
        entries.truncate(MAX_VEHICLE_LEGEND);
        entries.push(entry(format!("… and {hidden} more vehicles"), Mark::Text));
    }
    entries
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsl_primaries() {
        assert_eq!(hsl(0.0, 1.0, 0.5), RGBColor(255, 0, 0));
        assert_eq!(hsl(1.0 / 3.0, 1.0, 0.5), RGBColor(0, 255, 0));
        assert_eq!(hsl(2.0 / 3.0, 1.0, 0.5), RGBColor(0, 0, 255));
    }
}
