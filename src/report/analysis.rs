//! What the report computes from a run rather than reads from it: the circles the vehicles
//! flew (measured from the telemetry, matched to the assignment slots), the stage switch the
//! zoomed trajectory shows and its window, heading as a plottable series, and the relative
//! distance error of vehicle pairs. Pure functions of a [`RunData`]; the figures draw their
//! results, and the tests check them without an SVG in between.

use crate::report::data::{stage_runs, time_key, RunData, Sample, Stage, VehicleTrack};
use crate::report::series::{median, Bounds, Point};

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
    pub(super) fn describe(&self) -> String {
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
}
