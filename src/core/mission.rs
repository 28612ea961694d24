//! The mission timeline and the virtual-point laws the coordinator hands to vehicles.
//!
//! A virtual-point *law* is everything a vehicle needs to compute its virtual point at any later
//! time on its own: a fixed centre (serving), a straight transit to a slot, or a slot offset
//! riding the group path at a known speed from a known instant (transfer). Laws change only at
//! mission events, which is what lets the loose-coupling structure run on a handful of messages.
use crate::core::config::{
    Config, FollowPathMission, FormationMission, GroupPath, Mission, PathSpec,
};
use crate::core::formation::slots_around;
use crate::core::geometry::{vec2, Turn, Vec2};
use crate::core::path::{Path, Polyline};

/// What a vehicle is doing; the `stage` column of telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    /// Circling its start point before the formation exists (t0).
    Start,
    /// Straight line to its assigned slot (t1).
    Transit,
    /// Circling its slot in area A (stable networking).
    ServeA,
    /// Catching its moving virtual point at the start of the transfer.
    Join,
    /// Tracking its moving virtual point along the group path (t2).
    Transfer,
    /// Circling its slot in the new area (t3).
    ServeB,
    /// Single-vehicle path following.
    Follow,
    /// Circling without a slot (more vehicles than slots, or its slot was lost).
    Spare,
    /// The vehicle's controller is gone; the plant flies its failsafe.
    Lost,
}

impl Stage {
    pub const ALL: [Stage; 9] = [
        Stage::Start,
        Stage::Transit,
        Stage::ServeA,
        Stage::Join,
        Stage::Transfer,
        Stage::ServeB,
        Stage::Follow,
        Stage::Spare,
        Stage::Lost,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Start => "start",
            Stage::Transit => "transit",
            Stage::ServeA => "serve_a",
            Stage::Join => "join",
            Stage::Transfer => "transfer",
            Stage::ServeB => "serve_b",
            Stage::Follow => "follow",
            Stage::Spare => "spare",
            Stage::Lost => "lost",
        }
    }

    pub fn code(self) -> u32 {
        Stage::ALL
            .iter()
            .position(|s| *s == self)
            .expect("listed in ALL") as u32
    }

    pub fn from_code(code: u32) -> Option<Stage> {
        Stage::ALL.get(code as usize).copied()
    }
}

/// How a vehicle's virtual point moves, as issued by the coordinator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VpLaw {
    /// Circle a fixed centre. `stage` says which part of the mission this is.
    Loiter {
        centre: Vec2,
        radius_m: f64,
        turn: Turn,
        stage: Stage,
    },
    /// Fly the straight line `from` → `centre`, then circle `centre` (paper §IV.B.1).
    GoTo {
        from: Vec2,
        centre: Vec2,
        radius_m: f64,
        turn: Turn,
    },
    /// Ride the group path: virtual point = G(s_start + speed·(t − t_start)) + offset, and circle
    /// the end point + offset once the path is done.
    Track {
        offset: Vec2,
        t_start_s: f64,
        s_start_m: f64,
        speed_mps: f64,
        end_radius_m: f64,
        turn: Turn,
    },
    /// Single-vehicle mission: follow the configured path; no virtual point.
    Follow,
}

/// Position and velocity of a moving virtual point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovingPoint {
    pub position: Vec2,
    pub velocity: Vec2,
    /// True once the group path is finished and the point has stopped.
    pub arrived: bool,
}

impl VpLaw {
    /// The fixed centre the law is anchored to, if it has one (serving and transit).
    pub fn centre(&self) -> Option<Vec2> {
        match self {
            VpLaw::Loiter { centre, .. } | VpLaw::GoTo { centre, .. } => Some(*centre),
            VpLaw::Track { .. } | VpLaw::Follow => None,
        }
    }
}

/// The moving virtual point of a Track law at time `t_s`.
pub fn track_point(
    group: &Polyline,
    offset: Vec2,
    t_start_s: f64,
    s_start_m: f64,
    speed_mps: f64,
    t_s: f64,
) -> MovingPoint {
    track_point_near(group, offset, t_start_s, s_start_m, speed_mps, t_s, None).0
}

/// [`track_point`], with the group-path segment found by walking from segment `near` (the
/// answer for the previous control step: the point moves a few metres a step, while a search
/// over the path's thousands of vertices would cost a good part of the step). Also returns the
/// segment, the hint for the next step. The same point as [`track_point`] whatever the hint.
pub fn track_point_near(
    group: &Polyline,
    offset: Vec2,
    t_start_s: f64,
    s_start_m: f64,
    speed_mps: f64,
    t_s: f64,
    near: Option<usize>,
) -> (MovingPoint, usize) {
    let s = s_start_m + speed_mps * (t_s - t_start_s).max(0.0);
    let end = group.length_m();
    if s >= end {
        let (p, _, segment) = group.point_and_segment(end, near);
        let point = MovingPoint {
            position: p + offset,
            velocity: Vec2::zeros(),
            arrived: true,
        };
        return (point, segment);
    }
    let (p, tangent, segment) = group.point_and_segment(s, near);
    let point = MovingPoint {
        position: p + offset,
        velocity: speed_mps * tangent,
        arrived: false,
    };
    (point, segment)
}

/// The mission compiled from a configuration: geometry resolved, times in ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionPlan {
    pub dt_s: f64,
    pub ticks: u64,
    pub vehicles: usize,
    pub kind: PlanKind,
}

#[derive(Debug, Clone, PartialEq)]
pub enum PlanKind {
    Formation(FormationPlan),
    Follow(FollowPlan),
}

#[derive(Debug, Clone, PartialEq)]
pub struct FormationPlan {
    pub starts: Vec<Vec2>,
    pub start_radius_m: f64,
    pub turn: Turn,
    pub slot_offsets: Vec<Vec2>,
    pub area_a: Vec2,
    pub serve_radius_m: f64,
    pub assign_tick: u64,
    pub transfer_tick: u64,
    /// Path of the formation centre, starting at area A.
    pub group_path: Polyline,
    pub group_speed_mps: f64,
    pub join_tolerance_m: f64,
    pub serve_b_radius_m: f64,
    pub loose_coupling_epsilon_m: f64,
}

impl FormationPlan {
    /// Slot centres in area A.
    pub fn slots_a(&self) -> Vec<Vec2> {
        slots_around(self.area_a, &self.slot_offsets)
    }

    /// Slot centres at the end of the group path.
    pub fn slots_b(&self) -> Vec<Vec2> {
        slots_around(
            self.group_path.point_at(self.group_path.length_m()).0,
            &self.slot_offsets,
        )
    }

    pub fn transfer_duration_s(&self) -> f64 {
        self.group_path.length_m() / self.group_speed_mps
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct FollowPlan {
    pub path: Path,
    pub initial_position: Vec2,
    pub initial_heading_rad: f64,
    pub initial_speed_mps: f64,
}

/// Why a validated configuration could not be compiled (geometry that validation cannot see,
/// such as a group path whose vertices all coincide).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct PlanError {
    pub key: String,
    pub reason: String,
}

impl MissionPlan {
    pub fn from_config(config: &Config) -> Result<MissionPlan, PlanError> {
        let dt_s = config.control.dt_s;
        let to_tick = |t: f64| (t / dt_s).round().max(0.0) as u64;
        let (kind, natural_end_s, vehicles) = match &config.mission {
            Mission::Formation(m) => {
                let plan = formation_plan(m, &to_tick)?;
                let end = m.transfer_at_s + plan.transfer_duration_s() + m.serve_b_duration_s;
                let n = m.start_positions.len();
                (PlanKind::Formation(plan), end, n)
            }
            Mission::FollowPath(m) => (
                PlanKind::Follow(follow_plan(m, config.control.cruise_speed_mps)?),
                m.duration_s,
                1,
            ),
        };
        let duration_s = config.scenario.duration_s.unwrap_or(natural_end_s);
        let ticks = to_tick(duration_s).max(1);
        // Validation refuses such configurations; a configuration built in code meets it here.
        let max_ticks = crate::core::config::limits::MAX_TICKS;
        if ticks > max_ticks {
            return Err(PlanError {
                key: "control.dt_s".into(),
                reason: format!(
                    "{duration_s} s at a step of {dt_s} s are {ticks} ticks, more than {max_ticks}: use a longer step or a shorter run"
                ),
            });
        }
        Ok(MissionPlan {
            dt_s,
            ticks,
            vehicles,
            kind,
        })
    }
}

fn formation_plan(
    m: &FormationMission,
    to_tick: &dyn Fn(f64) -> u64,
) -> Result<FormationPlan, PlanError> {
    let slot_offsets = m.formation.offsets().map_err(|e| PlanError {
        key: "mission.formation".into(),
        reason: e.to_string(),
    })?;
    let area_a = vec2(m.area_a[0], m.area_a[1]);
    let group_path = group_polyline(area_a, &m.group_path).ok_or_else(|| PlanError {
        key: "mission.group_path".into(),
        reason: "needs at least two distinct points".into(),
    })?;
    Ok(FormationPlan {
        starts: m.start_positions.iter().map(|p| vec2(p[0], p[1])).collect(),
        start_radius_m: m.start_radius_m,
        turn: m.turn,
        slot_offsets,
        area_a,
        serve_radius_m: m.serve_radius_m,
        assign_tick: to_tick(m.assign_at_s),
        transfer_tick: to_tick(m.transfer_at_s),
        group_path,
        group_speed_mps: m.group_speed_mps,
        join_tolerance_m: m.join_tolerance_m,
        serve_b_radius_m: m.serve_b_radius_m,
        loose_coupling_epsilon_m: m.loose_coupling_epsilon_m,
    })
}

/// The group path as flown: from `start` straight to the curve's first point, then the curve.
pub fn group_polyline(start: Vec2, g: &GroupPath) -> Option<Polyline> {
    let mut points = vec![start];
    if g.pieces.is_empty() {
        points.extend(g.points.iter().map(|p| vec2(p[0], p[1])));
    } else {
        for piece in &g.pieces {
            points.extend(piece.sample(g.max_chord_m));
        }
    }
    Polyline::new(points)
}

fn follow_plan(m: &FollowPathMission, cruise_mps: f64) -> Result<FollowPlan, PlanError> {
    let to_vec = |p: &[f64; 2]| vec2(p[0], p[1]);
    let bad_path = |reason: &str| PlanError {
        key: "mission.path".into(),
        reason: reason.into(),
    };
    let path = match &m.path {
        PathSpec::Circle {
            centre,
            radius_m,
            turn,
        } => Path::circle(to_vec(centre), *radius_m, *turn),
        PathSpec::Line { from, to } => Path::line(to_vec(from), to_vec(to)),
        PathSpec::Polyline { points } => Path::Polyline(
            Polyline::new(points.iter().map(to_vec).collect())
                .ok_or_else(|| bad_path("needs at least two distinct vertices"))?,
        ),
        PathSpec::Sine {
            pieces,
            max_chord_m,
        } => {
            let points: Vec<Vec2> = pieces.iter().flat_map(|p| p.sample(*max_chord_m)).collect();
            Path::Polyline(
                Polyline::new(points).ok_or_else(|| bad_path("the pieces span no distance"))?,
            )
        }
    };
    Ok(FollowPlan {
        path,
        initial_position: to_vec(&m.initial.position),
        initial_heading_rad: m.initial.heading_deg.to_radians(),
        initial_speed_mps: m.initial.speed_mps.unwrap_or(cruise_mps),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_codes_round_trip() {
        for s in Stage::ALL {
            assert_eq!(Stage::from_code(s.code()), Some(s));
        }
        assert_eq!(Stage::from_code(99), None);
    }

    #[test]
    fn paper_plan_has_six_vehicles_and_a_group_path_from_area_a() {
        let plan = MissionPlan::from_config(&Config::paper()).unwrap();
        assert_eq!(plan.vehicles, 6);
        let PlanKind::Formation(f) = &plan.kind else {
            panic!("paper scenario is a formation mission")
        };
        assert_eq!(f.group_path.points()[0], vec2(1062.0, 1062.0));
        let end = f.group_path.point_at(f.group_path.length_m()).0;
        assert!((end.x - 4500.0).abs() < 1e-9);
        assert!((end.y - (400.0 * (0.005f64 * 4500.0).sin() - 4500.0 + 6204.0)).abs() < 1e-9);
        // The end of the run: transfer start + path length / speed + serve_b duration.
        let expected = 600.0 + f.transfer_duration_s() + 300.0;
        assert_eq!(plan.ticks, expected.round() as u64);
    }

    #[test]
    fn track_point_moves_at_speed_and_stops_at_the_end() {
        let group = Polyline::new(vec![vec2(0.0, 0.0), vec2(100.0, 0.0)]).unwrap();
        let p = track_point(&group, vec2(0.0, 10.0), 5.0, 0.0, 10.0, 7.0);
        assert_eq!(p.position, vec2(20.0, 10.0));
        assert_eq!(p.velocity, vec2(10.0, 0.0));
        let end = track_point(&group, vec2(0.0, 10.0), 5.0, 0.0, 10.0, 100.0);
        assert!(end.arrived && end.position == vec2(100.0, 10.0) && end.velocity == Vec2::zeros());
    }

    #[test]
    fn hinted_track_point_equals_the_searched_one_whatever_the_hint() {
        // The paper's group path (≈ 3500 vertices), flown at 30 m/s for 200 s in 0.1 s steps,
        // with the previous step's segment, a stale one, and none.
        let plan = MissionPlan::from_config(&crate::core::config::Config::paper()).unwrap();
        let PlanKind::Formation(f) = &plan.kind else {
            panic!("the paper scenario is a formation")
        };
        let group = &f.group_path;
        let offset = vec2(-120.0, 35.0);
        let mut hint = None;
        let mut segments_seen = std::collections::BTreeSet::new();
        for step in 0..2_000 {
            let t = 600.0 + step as f64 * 0.1;
            let searched = track_point(group, offset, 600.0, 0.0, 30.0, t);
            let (walked, segment) = track_point_near(group, offset, 600.0, 0.0, 30.0, t, hint);
            assert_eq!(walked, searched, "t {t}");
            let (stale, _) = track_point_near(group, offset, 600.0, 0.0, 30.0, t, Some(3 * step));
            assert_eq!(stale, searched, "t {t}, stale hint");
            segments_seen.insert(segment);
            hint = Some(segment);
        }
        assert!(segments_seen.len() > 1_000, "{}", segments_seen.len());
    }
}
