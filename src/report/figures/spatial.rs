//! The figures drawn in the plane, on equal axes in metres: the trajectories (whole run and
//! zoomed on a stage switch) and one picture per assignment event. What they show is measured
//! in [`crate::report::analysis`]; this file only draws it.

use plotters::prelude::*;

use super::style::{
    build_chart, draw_legend, draw_path, entry, limit_vehicle_entries, plot_error, plot_pixels,
    vehicle_color, with_canvas, DrawResult, Mark, CIRCLE_COLOR, FAULT_COLOR, FONT,
    GROUP_PATH_COLOR, SPATIAL_SIZE,
};
use crate::report::analysis::{serve_circles, zoom_focus, ZoomFocus};
use crate::report::data::{RunData, Sample};
use crate::report::series::{
    circle_points, clip_polyline, decimate_stride, Bounds, Point, MAX_POINTS_PER_SERIES,
};
use crate::report::ReportError;

fn xy(samples: &[Sample]) -> Vec<Point> {
    samples.iter().map(|s| (s.x_m, s.y_m)).collect()
}

fn vp(samples: &[Sample]) -> Vec<Point> {
    samples.iter().map(|s| (s.vp_x_m, s.vp_y_m)).collect()
}

/// Clips to the axes, then decimates what is visible.
fn visible(points: &[Point], axes: &Bounds) -> Vec<Vec<Point>> {
    let pieces: Vec<Vec<Point>> = crate::report::series::finite_segments(points)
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
    let many = a.pairs.len() > crate::report::data::MAX_PLOTTED_VEHICLES;
    let stride = crate::report::data::plot_stride(a.pairs.len());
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
