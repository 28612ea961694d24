//! Range and consistency checks over a parsed configuration. Every problem names its dotted key;
//! `locate` adds the line.
use super::limits::{self, DISTANCE, SPEED, TIME};
use super::problem::number;
use super::schema::*;
use super::{Problem, Problems};
use crate::core::geometry::{vec2, Vec2};
use crate::core::path::SinePiece;
use std::collections::HashMap;

/// Most vertices a sampled curve may have (a 2 m chord over 2000 km): beyond that, building the
/// path would exhaust memory rather than fail.
const MAX_PATH_VERTICES: f64 = 1e6;

/// Overlapping slot pairs counted before the report says "at least": densely packed slots can
/// overlap pairwise (N²/2 pairs), and the count only illustrates the problem.
const MAX_OVERLAPS_COUNTED: usize = 10_000;

pub(super) fn check(config: &Config) -> Problems {
    let mut p = Problems::default();
    check_name(&config.scenario.name, &mut p);
    if let Some(d) = config.scenario.duration_s {
        p.positive("scenario.duration_s", d);
        p.at_most("scenario.duration_s", d, TIME);
    }
    if let Some(origin) = &config.scenario.origin {
        origin.check("scenario.origin", &mut p);
    }
    let c = &config.control;
    if !(c.dt_s.is_finite() && (limits::MIN_DT_S..=limits::MAX_DT_S).contains(&c.dt_s)) {
        p.push(Problem::error(
            "control.dt_s",
            number(c.dt_s),
            format!(
                "must be between {} s (1 kHz control) and {} s: use a step in that range (the paper's is 1 s)",
                limits::MIN_DT_S,
                limits::MAX_DT_S
            ),
        ));
    }
    p.positive("control.lookahead_m", c.lookahead_m);
    p.at_most("control.lookahead_m", c.lookahead_m, DISTANCE);
    p.positive("control.cruise_speed_mps", c.cruise_speed_mps);
    p.at_most("control.cruise_speed_mps", c.cruise_speed_mps, SPEED);
    p.finite("control.altitude_m", c.altitude_m);
    p.at_most("control.altitude_m", c.altitude_m, DISTANCE);
    config.error_feedback.check("error_feedback", &mut p);
    config.airframe.check("airframe", &mut p);
    check_speed_envelope(config, &mut p);
    config.energy.check("energy", &mut p);
    if let UpdatePolicy::Periodic { rate_hz } = config.updates {
        p.positive("updates.rate_hz", rate_hz);
    }
    match config.strategy {
        Strategy::TightVirtualStructure { feedback_per_m } => {
            p.non_negative("strategy.feedback_per_m", feedback_per_m)
        }
        Strategy::Consensus {
            weight,
            peer_timeout_s,
            ..
        } => {
            p.within("strategy.weight", weight, 0.0, 1.0);
            p.positive("strategy.peer_timeout_s", peer_timeout_s);
        }
        Strategy::LeaderFollower {
            leader,
            peer_timeout_s,
            ..
        } => {
            p.positive("strategy.peer_timeout_s", peer_timeout_s);
            let n = match &config.mission {
                Mission::Formation(m) => m.start_positions.len(),
                Mission::FollowPath(_) => 1,
            };
            if leader as usize >= n {
                p.push(Problem::error(
                    "strategy.leader",
                    leader,
                    format!("must be a vehicle id below the fleet size {n}"),
                ));
            }
        }
        Strategy::LooseCoupling => {}
    }
    match &config.mission {
        Mission::Formation(m) => check_formation(m, c, &mut p),
        Mission::FollowPath(m) => check_follow(m, c, &mut p),
    }
    let vehicles = match &config.mission {
        Mission::Formation(m) => m.start_positions.len(),
        Mission::FollowPath(_) => 1,
    };
    if vehicles > limits::MAX_VEHICLES {
        p.push(Problem::error(
            "mission.start_positions",
            format!("{vehicles} vehicles"),
            format!(
                "a fleet has at most {} vehicles (the plant, the assignment and the statistics hold every one): fly fewer",
                limits::MAX_VEHICLES
            ),
        ));
    }
    config.faults.check("faults", vehicles, c.dt_s, &mut p);
    crate::core::host_faults::check_host_faults(
        "faults.hosts",
        &config.faults.hosts,
        config.deployment.as_ref(),
        &mut p,
    );
    config.links.check("links", &mut p);
    if let Some(deployment) = &config.deployment {
        deployment.check("deployment", vehicles, &mut p);
    }
    if !p.has_errors() {
        check_run_length(config, vehicles, &mut p);
    }
    p
}

/// A speed band: its two dotted keys and their values.
struct SpeedBand<'a> {
    min_key: &'a str,
    min_mps: f64,
    max_key: &'a str,
    max_mps: f64,
}

impl SpeedBand<'_> {
    fn is_valid(&self) -> bool {
        self.min_mps.is_finite() && self.max_mps.is_finite() && self.min_mps <= self.max_mps
    }

    /// An error when the speed asked for at `key` lies outside the band: the limits would fly
    /// another speed than the one asked for, silently. `consequence` says what would happen.
    fn refuse_outside(&self, key: &str, speed_mps: f64, consequence: &str, p: &mut Problems) {
        if !(self.is_valid() && speed_mps.is_finite() && speed_mps > 0.0) {
            return;
        }
        let (bound_key, bound, fix) = if speed_mps < self.min_mps {
            (
                self.min_key,
                self.min_mps,
                format!("lower {} to ≤ {speed_mps}", self.min_key),
            )
        } else if speed_mps > self.max_mps {
            (
                self.max_key,
                self.max_mps,
                format!("raise {} to ≥ {speed_mps}", self.max_key),
            )
        } else {
            return;
        };
        p.push(Problem::error(
            key,
            speed_mps,
            format!(
                "lies outside [{}, {}] = [{}, {}] m/s, so {consequence} {bound} m/s ({bound_key}) instead: \
                 {fix}, or set {key} within the band",
                self.min_key, self.max_key, self.min_mps, self.max_mps
            ),
        ));
    }
}

/// The scenario name becomes the run directory's name under `runs/`: one plain path component,
/// so that no name writes outside it.
fn check_name(name: &str, p: &mut Problems) {
    use std::path::{Component, Path};
    let single_component = matches!(
        Path::new(name).components().collect::<Vec<_>>().as_slice(),
        [Component::Normal(part)] if *part == std::ffi::OsStr::new(name)
    );
    let problem = if name.trim().is_empty() {
        Some("must name the scenario (it names the run directory)".to_string())
    } else if name.contains('\0') || !single_component {
        Some(
            "must be a single file-name component (it names the run directory under runs/): \
             no `/`, no NUL, not `.` or `..`; e.g. \"paper-hexagon\""
                .to_string(),
        )
    } else if name.len() > limits::MAX_NAME_BYTES {
        Some(format!(
            "is {} bytes long; at most {} (it names the run directory): shorten it",
            name.len(),
            limits::MAX_NAME_BYTES
        ))
    } else {
        None
    };
    if let Some(allowed) = problem {
        p.push(Problem::error(
            "scenario.name",
            format!("{name:?}"),
            allowed,
        ));
    }
}

/// Every speed limit that would change a speed the scenario asks for: the cruise speed, the
/// formation's group speed and a follow mission's initial speed against the error controller's
/// speed band (`error_feedback.min/max_speed_mps`) and the airframe's airspeed limits; and the
/// controller's band and acceleration limit against the airframe's, which cut them (warnings:
/// the run flies, but not the controller's figures). docs/fidelity.md lists them.
fn check_speed_envelope(config: &Config, p: &mut Problems) {
    let feedback = &config.error_feedback;
    let airframe = &config.airframe;
    let band = SpeedBand {
        min_key: "error_feedback.min_speed_mps",
        min_mps: feedback.min_speed_mps,
        max_key: "error_feedback.max_speed_mps",
        max_mps: feedback.max_speed_mps,
    };
    let airspeed = SpeedBand {
        min_key: "airframe.min_airspeed_mps",
        min_mps: airframe.min_airspeed_mps,
        max_key: "airframe.max_airspeed_mps",
        max_mps: airframe.max_airspeed_mps,
    };
    let cruise = config.control.cruise_speed_mps;
    band.refuse_outside(
        "control.cruise_speed_mps",
        cruise,
        "the speed hold would fly",
        p,
    );
    airspeed.refuse_outside(
        "control.cruise_speed_mps",
        cruise,
        "the airframe would fly",
        p,
    );
    match &config.mission {
        Mission::Formation(m) => band.refuse_outside(
            "mission.group_speed_mps",
            m.group_speed_mps,
            "the vehicles could not keep up with their virtual points and would fly",
            p,
        ),
        Mission::FollowPath(m) => {
            if let Some(initial) = m.initial.speed_mps {
                airspeed.refuse_outside(
                    "mission.initial.speed_mps",
                    initial,
                    "the airframe would start at",
                    p,
                );
            }
        }
    }
    if band.is_valid() && airspeed.is_valid() {
        for (key, value, outside, limit_key, limit) in [
            (
                band.min_key,
                band.min_mps,
                band.min_mps < airspeed.min_mps,
                airspeed.min_key,
                airspeed.min_mps,
            ),
            (
                band.max_key,
                band.max_mps,
                band.max_mps > airspeed.max_mps,
                airspeed.max_key,
                airspeed.max_mps,
            ),
        ] {
            if outside {
                p.push(Problem::warning(
                    key,
                    value,
                    format!(
                        "lies outside the airframe's airspeed limits: the airframe stops at {limit_key} = {limit} m/s \
                         before the error controller does; set {key} within [{}, {}]",
                        airspeed.min_mps, airspeed.max_mps
                    ),
                ));
            }
        }
    }
    let (accel, airframe_accel) = (feedback.max_accel_mps2, airframe.max_along_accel_mps2);
    if accel.is_finite() && airframe_accel.is_finite() && accel > airframe_accel {
        p.push(Problem::warning(
            "error_feedback.max_accel_mps2",
            accel,
            format!(
                "exceeds airframe.max_along_accel_mps2 = {airframe_accel}: the airframe cuts the commanded \
                 along-track acceleration to that; set error_feedback.max_accel_mps2 ≤ {airframe_accel} \
                 or raise airframe.max_along_accel_mps2"
            ),
        ));
    }
}

/// How long the run simulates, and which key decides it.
struct PlannedSpan {
    duration_s: f64,
    key: &'static str,
}

/// The simulated span of a valid configuration (each of its terms bounded on its own), or None
/// when a term already exceeds [`TIME`] (reported here, naming the key that makes it so).
fn planned_span(config: &Config, p: &mut Problems) -> Option<PlannedSpan> {
    if let Some(duration_s) = config.scenario.duration_s {
        return Some(PlannedSpan {
            duration_s,
            key: "scenario.duration_s",
        });
    }
    match &config.mission {
        Mission::FollowPath(m) => Some(PlannedSpan {
            duration_s: m.duration_s,
            key: "mission.duration_s",
        }),
        Mission::Formation(m) => {
            let area_a = vec2(m.area_a[0], m.area_a[1]);
            // A degenerate path is the plan's error to report; it adds no transfer time here.
            let length_m = crate::core::mission::group_polyline(area_a, &m.group_path)
                .map_or(0.0, |path| path.length_m());
            let transfer_s = length_m / m.group_speed_mps;
            if transfer_s > TIME.max {
                p.push(Problem::error(
                    "mission.group_speed_mps",
                    number(m.group_speed_mps),
                    format!(
                        "the group path is {length_m:.0} m long, so at this speed the transfer takes {transfer_s:.3e} s, \
                         more than the {} s a run may simulate ({}): use a speed ≥ {:.3e} m/s or a shorter mission.group_path",
                        TIME.max,
                        TIME.reason,
                        length_m / TIME.max
                    ),
                ));
                return None;
            }
            Some(PlannedSpan {
                duration_s: m.transfer_at_s + transfer_s + m.serve_b_duration_s,
                key: "mission.serve_b_duration_s",
            })
        }
    }
}

/// Bounds what the whole run costs: its simulated time, ticks, vehicle steps and telemetry rows.
fn check_run_length(config: &Config, vehicles: usize, p: &mut Problems) {
    let Some(span) = planned_span(config, p) else {
        return;
    };
    if span.duration_s > TIME.max {
        p.push(Problem::error(
            span.key,
            config_value(config, span.key),
            format!(
                "the run would simulate {:.3e} s (mission.transfer_at_s + the transfer along the group path + mission.serve_b_duration_s), \
                 more than {} s ({}): shorten the timeline or set scenario.duration_s ≤ {}",
                span.duration_s, TIME.max, TIME.reason, TIME.max
            ),
        ));
        return;
    }
    let dt_s = config.control.dt_s;
    let ticks = (span.duration_s / dt_s).round().max(1.0);
    if ticks > limits::MAX_TICKS as f64 {
        p.push(Problem::error(
            "control.dt_s",
            number(dt_s),
            format!(
                "the run's {:.0} s ({}) take {ticks:.3e} ticks at this step, more than {}: \
                 use control.dt_s ≥ {:.3e} s or a shorter run",
                span.duration_s,
                span.key,
                limits::MAX_TICKS,
                span.duration_s / limits::MAX_TICKS as f64
            ),
        ));
        return;
    }
    let ticks = ticks as u64;
    let steps = ticks.saturating_mul(vehicles as u64);
    if steps > limits::MAX_VEHICLE_STEPS {
        p.push(Problem::error(
            "mission.start_positions",
            format!("{vehicles} vehicles"),
            format!(
                "{vehicles} vehicles × {ticks} ticks are {steps:.3e} control steps, more than {:.0e}: \
                 fly fewer vehicles, a longer control.dt_s or a shorter run",
                limits::MAX_VEHICLE_STEPS as f64
            ),
        ));
        return;
    }
    let every = config.output.telemetry_every_ticks;
    if every > 0 {
        let rows = ticks.div_ceil(every) * vehicles as u64;
        if rows > limits::MAX_TELEMETRY_ROWS {
            let needed = (ticks * vehicles as u64).div_ceil(limits::MAX_TELEMETRY_ROWS);
            p.push(Problem::error(
                "output.telemetry_every_ticks",
                every,
                format!(
                    "telemetry.csv would receive {rows:.3e} rows ({vehicles} vehicles × {} written ticks), more than {:.0e}: \
                     write every n-th tick with output.telemetry_every_ticks ≥ {needed}, or 0 for none (summary.json still sees every tick)",
                    ticks.div_ceil(every),
                    limits::MAX_TELEMETRY_ROWS as f64
                ),
            ));
        }
    }
}

/// The value of the key [`planned_span`] names, for the message.
fn config_value(config: &Config, key: &str) -> String {
    match (&config.mission, config.scenario.duration_s) {
        (_, Some(d)) if key == "scenario.duration_s" => number(d),
        (Mission::FollowPath(m), _) => number(m.duration_s),
        (Mission::Formation(m), _) => number(m.serve_b_duration_s),
    }
}

/// Guidance needs L ≤ 2R for the reference point to lie on a circle the vehicle flies.
fn warn_lookahead_vs_radius(key: &str, radius_m: f64, control: &Control, p: &mut Problems) {
    if radius_m.is_finite() && radius_m > 0.0 && control.lookahead_m > 2.0 * radius_m {
        p.push(Problem::warning(
            key,
            radius_m,
            format!(
                "control.lookahead_m = {} exceeds 2 × this radius: no reference point lies on the circle near it, \
                 so guidance aims a quarter turn ahead instead and, at coarse control steps \
                 or within a bank limit, the vehicle circles wider than asked; use a radius ≥ {} or a shorter look-ahead",
                control.lookahead_m,
                control.lookahead_m / 2.0
            ),
        ));
    }
}

fn check_point(key: &str, point: &[f64; 2], p: &mut Problems) {
    if !(point[0].is_finite() && point[1].is_finite()) {
        p.push(Problem::error(
            key,
            format!("[{}, {}]", point[0], point[1]),
            "must be two finite coordinates [x, y] in metres",
        ));
    }
    p.point_within(key, point, DISTANCE);
}

fn check_formation(m: &FormationMission, control: &Control, p: &mut Problems) {
    const KEY: &str = "mission";
    if m.start_positions.is_empty() {
        p.push(Problem::error(
            "mission.start_positions",
            "[]",
            "must list one [x, y] start per vehicle",
        ));
    }
    for (i, s) in m.start_positions.iter().enumerate() {
        check_point(&format!("{KEY}.start_positions[{i}]"), s, p);
    }
    check_point("mission.area_a", &m.area_a, p);
    for (key, r) in [
        ("mission.start_radius_m", m.start_radius_m),
        ("mission.serve_radius_m", m.serve_radius_m),
        ("mission.serve_b_radius_m", m.serve_b_radius_m),
    ] {
        p.positive(key, r);
        p.at_most(key, r, DISTANCE);
        warn_lookahead_vs_radius(key, r, control, p);
    }
    p.non_negative("mission.assign_at_s", m.assign_at_s);
    p.at_most("mission.assign_at_s", m.assign_at_s, TIME);
    p.at_most("mission.transfer_at_s", m.transfer_at_s, TIME);
    p.positive("mission.group_speed_mps", m.group_speed_mps);
    p.at_most("mission.group_speed_mps", m.group_speed_mps, SPEED);
    p.positive("mission.join_tolerance_m", m.join_tolerance_m);
    p.at_most("mission.join_tolerance_m", m.join_tolerance_m, DISTANCE);
    p.non_negative("mission.serve_b_duration_s", m.serve_b_duration_s);
    p.at_most("mission.serve_b_duration_s", m.serve_b_duration_s, TIME);
    p.non_negative(
        "mission.loose_coupling_epsilon_m",
        m.loose_coupling_epsilon_m,
    );
    p.at_most(
        "mission.loose_coupling_epsilon_m",
        m.loose_coupling_epsilon_m,
        DISTANCE,
    );
    if m.transfer_at_s.is_finite() && m.assign_at_s.is_finite() && m.transfer_at_s <= m.assign_at_s
    {
        p.push(Problem::error(
            "mission.transfer_at_s",
            m.transfer_at_s,
            format!("must be later than mission.assign_at_s = {} (the formation has to exist before it moves)", m.assign_at_s),
        ));
    } else {
        p.finite("mission.transfer_at_s", m.transfer_at_s);
    }
    m.formation.check("mission.formation", p);
    m.assignment.check("mission.assignment", p);
    check_group_path("mission.group_path", &m.group_path, p);
    let Ok(offsets) = m.formation.offsets() else {
        return;
    };
    if let Some((slot, far)) = offsets
        .iter()
        .enumerate()
        .find(|(_, o)| !(o.x.abs() <= DISTANCE.max && o.y.abs() <= DISTANCE.max))
    {
        p.push(Problem::error(
            "mission.formation",
            format!("slot {slot} at [{}, {}]", far.x, far.y),
            format!(
                "every slot offset must be within ±{} {} ({}): shrink the formation",
                DISTANCE.max, DISTANCE.unit, DISTANCE.reason
            ),
        ));
    }
    if m.start_positions.len() > offsets.len() && m.surplus == SurplusPolicy::Reject {
        p.push(Problem::error(
            "mission.start_positions",
            format!("{} vehicles", m.start_positions.len()),
            format!(
                "the formation has {} slots: remove vehicles, add slots, or set mission.surplus = \"spare\" to keep the extra ones circling",
                offsets.len()
            ),
        ));
    }
    // Eq. 2: circles of neighbouring slots must not overlap, in both serving areas.
    for (key, radius) in [
        ("mission.serve_radius_m", m.serve_radius_m),
        ("mission.serve_b_radius_m", m.serve_b_radius_m),
    ] {
        if !(radius.is_finite() && radius > 0.0) {
            continue;
        }
        if let Some((i, j, distance, count)) = first_overlap(&offsets, radius) {
            let count = if count >= MAX_OVERLAPS_COUNTED {
                format!("at least {count}")
            } else {
                count.to_string()
            };
            p.push(Problem::error(
                key,
                radius,
                format!(
                    "slots {i} and {j} are {distance:.1} m apart, so their circles overlap (eq. 2 needs more than {:.1} m): \
                     use a radius below {:.1} m or spread the formation ({} overlapping pair(s))",
                    2.0 * radius,
                    distance / 2.0,
                    count
                ),
            ));
        }
    }
}

fn check_group_path(key: &str, g: &GroupPath, p: &mut Problems) {
    match (g.pieces.is_empty(), g.points.is_empty()) {
        (true, true) => p.push(Problem::error(
            key,
            "{}",
            "needs `pieces` (y = a·sin(k·x) + m·x + b) or `points` ([x, y] vertices)",
        )),
        (false, false) => p.push(Problem::error(
            key,
            "pieces and points",
            "give either `pieces` or `points`, not both",
        )),
        _ => {}
    }
    for (i, piece) in g.pieces.iter().enumerate() {
        let piece_key = format!("{key}.pieces[{i}]");
        for (name, v) in [
            ("x_from", piece.x_from),
            ("x_to", piece.x_to),
            ("a", piece.a),
            ("k", piece.k),
            ("m", piece.m),
            ("b", piece.b),
        ] {
            p.finite(&format!("{piece_key}.{name}"), v);
        }
        p.at_most(&format!("{piece_key}.x_from"), piece.x_from, DISTANCE);
        p.at_most(&format!("{piece_key}.x_to"), piece.x_to, DISTANCE);
        // |y| ≤ |a| + |m|·max|x| + |b| over the piece: the curve stays in the local frame.
        let y_bound = piece.a.abs()
            + piece.m.abs() * piece.x_from.abs().max(piece.x_to.abs())
            + piece.b.abs();
        if y_bound.is_finite() && y_bound > DISTANCE.max {
            p.push(Problem::error(
                format!("{piece_key}.b"),
                piece.b,
                format!(
                    "with a = {}, m = {} the curve reaches |y| up to {y_bound:.3e} m, beyond ±{} m ({}): use smaller a, m or b",
                    piece.a, piece.m, DISTANCE.max, DISTANCE.reason
                ),
            ));
        }
        if piece.x_to <= piece.x_from {
            p.push(Problem::error(
                format!("{piece_key}.x_to"),
                piece.x_to,
                format!("must be greater than x_from = {}", piece.x_from),
            ));
        }
    }
    check_vertex_count(&format!("{key}.points"), g.points.len(), p);
    for (i, point) in g.points.iter().enumerate() {
        check_point(&format!("{key}.points[{i}]"), point, p);
    }
    p.positive(&format!("{key}.max_chord_m"), g.max_chord_m);
    p.at_most(&format!("{key}.max_chord_m"), g.max_chord_m, DISTANCE);
    check_sampling(key, &g.pieces, g.max_chord_m, p);
}

fn check_vertex_count(key: &str, count: usize, p: &mut Problems) {
    if count as f64 > MAX_PATH_VERTICES {
        p.push(Problem::error(
            key,
            format!("{count} vertices"),
            format!("a path has at most {MAX_PATH_VERTICES:.0e} vertices: simplify it"),
        ));
    }
}

/// Refuses a chord so short (or a curve so steep) that sampling the pieces would need more than
/// [`MAX_PATH_VERTICES`] vertices. Mirrors the count of [`SinePiece::sample`].
fn check_sampling(key: &str, pieces: &[SinePiece], max_chord_m: f64, p: &mut Problems) {
    if !(max_chord_m.is_finite() && max_chord_m > 0.0) {
        return;
    }
    let vertices: f64 = pieces
        .iter()
        .filter(|piece| piece.x_to > piece.x_from)
        .map(|piece| {
            let slope_bound = (piece.a * piece.k).abs() + piece.m.abs();
            let dx_max = max_chord_m / (1.0 + slope_bound * slope_bound).sqrt();
            ((piece.x_to - piece.x_from) / dx_max).ceil() + 1.0
        })
        .sum();
    // NaN (a non-finite piece, reported above) is skipped; infinity is not.
    if vertices > MAX_PATH_VERTICES {
        p.push(Problem::error(
            format!("{key}.max_chord_m"),
            max_chord_m,
            format!(
                "samples the curve into {vertices:.3e} vertices, more than {MAX_PATH_VERTICES:.0e}: use a longer chord \
                 (the default 2 m is finer than any control step flies) or a gentler curve"
            ),
        ));
    }
}

/// The first pair (i, j), i < j, of circles of `radius` around `centres` that touch or overlap,
/// their distance, and how many pairs do (counting stops at [`MAX_OVERLAPS_COUNTED`]). A grid
/// of cell 2·radius keeps the search linear: circles meet only within neighbouring cells, and
/// a cell holds few centres that do not overlap one another.
fn first_overlap(centres: &[Vec2], radius: f64) -> Option<(usize, usize, f64, usize)> {
    let cell = 2.0 * radius;
    let key = |c: &Vec2| ((c.x / cell).floor() as i64, (c.y / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, c) in centres.iter().enumerate() {
        grid.entry(key(c)).or_default().push(i);
    }
    let mut first: Option<(usize, usize, f64)> = None;
    let mut count = 0;
    for (i, c) in centres.iter().enumerate() {
        let (kx, ky) = key(c);
        for dx in -1..=1 {
            for dy in -1..=1 {
                let Some(members) = grid.get(&(kx.saturating_add(dx), ky.saturating_add(dy)))
                else {
                    continue;
                };
                for &j in members.iter().filter(|&&j| j > i) {
                    let distance = (c - centres[j]).norm();
                    if distance <= 2.0 * radius {
                        count += 1;
                        // The lowest i with an overlap comes first; among its partners, the lowest j.
                        if first.is_none_or(|(fi, fj, _)| fi == i && j < fj) {
                            first = Some((i, j, distance));
                        }
                    }
                }
            }
        }
        if count >= MAX_OVERLAPS_COUNTED && first.is_some_and(|(fi, _, _)| fi < i) {
            break;
        }
    }
    first.map(|(i, j, distance)| (i, j, distance, count))
}

fn check_follow(m: &FollowPathMission, control: &Control, p: &mut Problems) {
    check_point("mission.initial.position", &m.initial.position, p);
    p.finite("mission.initial.heading_deg", m.initial.heading_deg);
    if let Some(v) = m.initial.speed_mps {
        p.positive("mission.initial.speed_mps", v);
        p.at_most("mission.initial.speed_mps", v, SPEED);
    }
    p.positive("mission.duration_s", m.duration_s);
    p.at_most("mission.duration_s", m.duration_s, TIME);
    match &m.path {
        PathSpec::Circle {
            centre, radius_m, ..
        } => {
            check_point("mission.path.centre", centre, p);
            p.positive("mission.path.radius_m", *radius_m);
            p.at_most("mission.path.radius_m", *radius_m, DISTANCE);
            warn_lookahead_vs_radius("mission.path.radius_m", *radius_m, control, p);
        }
        PathSpec::Line { from, to } => {
            check_point("mission.path.from", from, p);
            check_point("mission.path.to", to, p);
            if vec2(from[0], from[1]) == vec2(to[0], to[1]) {
                p.push(Problem::error(
                    "mission.path.to",
                    format!("{to:?}"),
                    "must differ from mission.path.from",
                ));
            }
        }
        PathSpec::Polyline { points } => {
            if points.len() < 2 {
                p.push(Problem::error(
                    "mission.path.points",
                    points.len(),
                    "needs at least two distinct vertices",
                ));
            }
            check_vertex_count("mission.path.points", points.len(), p);
            for (i, point) in points.iter().enumerate() {
                check_point(&format!("mission.path.points[{i}]"), point, p);
            }
        }
        PathSpec::Sine {
            pieces,
            max_chord_m,
        } => {
            check_group_path(
                "mission.path",
                &GroupPath {
                    pieces: pieces.clone(),
                    points: vec![],
                    max_chord_m: *max_chord_m,
                },
                p,
            );
        }
    }
}
