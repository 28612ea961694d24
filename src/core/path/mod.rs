//! Desired paths and the two queries guidance needs from them: the closest point, and the
//! Park–Deyst–How reference point at distance L ahead of the vehicle.
//!
//! Every path is parametrised by arc length `s` (metres) in its direction of travel.
//! Circles and straight lines are solved in closed form (they are what a fleet flies most of the
//! time, and closed forms keep one guidance step at tens of nanoseconds); everything else is a
//! polyline, sampled finely enough from smooth curves such as the paper's eq. 16.
//!
//! This file holds the [`Path`] type, the answers its queries give ([`Closest`], [`Reference`],
//! [`Aim`], [`PathHint`]) and the dispatch over the kinds of path. The kinds' own geometry sits
//! beside it: `circle_line` the closed-form reference points of circles and lines, `polyline`
//! the [`Polyline`] and its hinted searches (the group path, the engine's hot path), `sine`
//! the [`SinePiece`] curves that configurations describe group paths with.

mod circle_line;
mod polyline;
mod sine;

use crate::core::geometry::{cross, unit, Turn, Vec2};

use circle_line::{circle_aim, circle_arc_length, line_aim, line_direction};
pub use polyline::Polyline;
pub use sine::SinePiece;

#[derive(Debug, Clone, PartialEq)]
pub enum Path {
    /// Loiter circle flown in direction `turn`.
    Circle {
        centre: Vec2,
        radius_m: f64,
        turn: Turn,
    },
    /// Straight line from `from` through `to`; beyond `to` it continues as a ray so that a vehicle
    /// that overshoots keeps a defined reference.
    Line { from: Vec2, to: Vec2 },
    /// Piecewise-linear path; beyond its last vertex it continues along the last segment.
    Polyline(Polyline),
}

/// The point of a path closest to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    pub s_m: f64,
    pub point: Vec2,
    /// Unit tangent in the direction of travel.
    pub tangent: Vec2,
    pub distance_m: f64,
}

/// The guidance reference point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub point: Vec2,
    pub s_m: f64,
    /// How the reference was found.
    pub kind: ReferenceKind,
    pub closest: Closest,
}

/// What guidance steers by: the reference point of [`Path::reference`] and the distance to the
/// path, without the arc lengths that only polylines need (on a circle each costs an atan2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aim {
    pub point: Vec2,
    pub kind: ReferenceKind,
    /// Distance from the query point to the path (to its closest point).
    pub distance_m: f64,
    /// Polylines: where the closest point was, the hint for the next query. None for circles
    /// and lines, whose queries need no hint.
    pub hint: Option<PathHint>,
}

/// Where a polyline query found its closest point: the arc length (the next query searches
/// the window around it) and the segment (where that search starts: a few segments away, where
/// a binary search over thousands of vertices would cost more than the rest of the query); and
/// the segment its reference march started on (where the next march's start is walked to
/// from). The segments only speed the searches up: the answer depends on the arc length alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathHint {
    pub s_m: f64,
    pub segment: usize,
    pub ahead_segment: usize,
}

/// Where a polyline query's two searches start: the closest point's, and the reference
/// march's (None: found without a start).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct SearchStarts {
    closest: Option<usize>,
    ahead: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceKind {
    /// The path crosses the circle of radius L around the vehicle: the Park–Deyst–How point.
    OnLookahead,
    /// The vehicle is farther than L from the path: the reference is the closest path point, so the
    /// vehicle turns to fly straight at the path until it is within L (capture). This is continuous
    /// with the look-ahead point at distance exactly L.
    Capture,
    /// Circle wholly inside the look-ahead circle (L > distance + R, only possible when L > 2R):
    /// no crossing exists; the reference is a quarter turn ahead of the vehicle's bearing from the
    /// centre. Validation warns about L > 2R.
    InsideLookahead,
}

impl Path {
    pub fn circle(centre: Vec2, radius_m: f64, turn: Turn) -> Path {
        Path::Circle {
            centre,
            radius_m,
            turn,
        }
    }

    pub fn line(from: Vec2, to: Vec2) -> Path {
        Path::Line { from, to }
    }

    /// Length of the finite part of the path (one lap for a circle).
    pub fn length_m(&self) -> f64 {
        match self {
            Path::Circle { radius_m, .. } => std::f64::consts::TAU * radius_m,
            Path::Line { from, to } => (to - from).norm(),
            Path::Polyline(p) => p.length_m(),
        }
    }

    /// Point and unit tangent at arc length `s` (beyond the end, extrapolated along the last tangent).
    pub fn point_at(&self, s_m: f64) -> (Vec2, Vec2) {
        match self {
            Path::Circle {
                centre,
                radius_m,
                turn,
            } => {
                let angle = turn.sign() * s_m / radius_m;
                let radial = unit(angle);
                let tangent = turn.sign() * Vec2::new(-radial.y, radial.x);
                (centre + *radius_m * radial, tangent)
            }
            Path::Line { from, to } => {
                let dir = line_direction(from, to);
                (from + s_m * dir, dir)
            }
            Path::Polyline(p) => p.point_at(s_m),
        }
    }

    /// Closest point to `p`. `hint_s_m` is the previous answer; polylines search near it.
    pub fn closest(&self, p: &Vec2, hint_s_m: Option<f64>) -> Closest {
        match self {
            Path::Circle {
                centre,
                radius_m,
                turn,
            } => {
                let offset = p - centre;
                let d = offset.norm();
                // At the exact centre every point is closest; pick angle 0 so the answer is defined.
                let radial = if d > 0.0 {
                    offset / d
                } else {
                    Vec2::new(1.0, 0.0)
                };
                let angle = radial.y.atan2(radial.x);
                let s = (turn.sign() * angle).rem_euclid(std::f64::consts::TAU) * radius_m;
                let tangent = turn.sign() * Vec2::new(-radial.y, radial.x);
                Closest {
                    s_m: s,
                    point: centre + *radius_m * radial,
                    tangent,
                    distance_m: (d - radius_m).abs(),
                }
            }
            Path::Line { from, to } => {
                let dir = line_direction(from, to);
                let s = (p - from).dot(&dir);
                let point = from + s * dir;
                Closest {
                    s_m: s,
                    point,
                    tangent: dir,
                    distance_m: (p - point).norm(),
                }
            }
            Path::Polyline(poly) => poly.closest(p, hint_s_m),
        }
    }

    /// The Park–Deyst–How reference point: the point of the path at distance `lookahead_m` from
    /// `p`, ahead in the direction of travel. See [`ReferenceKind`] for the cases without one.
    pub fn reference(&self, p: &Vec2, lookahead_m: f64, hint_s_m: Option<f64>) -> Reference {
        self.reference_near(p, lookahead_m, hint_s_m, SearchStarts::default())
            .0
    }

    /// [`Path::reference`], starting a polyline's searches at the segments `starts` when
    /// given; also returns the segments they found (the closest point's, and the one the
    /// reference march started on; 0 for circles and lines).
    fn reference_near(
        &self,
        p: &Vec2,
        lookahead_m: f64,
        hint_s_m: Option<f64>,
        starts: SearchStarts,
    ) -> (Reference, (usize, usize)) {
        // Polylines: the segment the closest point lies on starts the search for the reference.
        let (closest, found_on) = match self {
            Path::Polyline(poly) => poly.closest_with_segment(p, hint_s_m, starts.closest),
            _ => (self.closest(p, hint_s_m), 0),
        };
        if closest.distance_m >= lookahead_m {
            let capture = Reference {
                point: closest.point,
                s_m: closest.s_m,
                kind: ReferenceKind::Capture,
                closest,
            };
            // No march: the next one starts from the closest point's segment (a start kept from
            // before a long capture leg could be far behind).
            return (capture, (found_on, found_on));
        }
        let (reference, ahead) = match self {
            Path::Circle {
                centre,
                radius_m,
                turn,
            } => {
                // The point `aim` steers by, with its arc length added.
                let aim = circle_aim(centre, *radius_m, *turn, p, lookahead_m);
                let reference = Reference {
                    point: aim.point,
                    s_m: circle_arc_length(centre, *radius_m, *turn, &aim.point),
                    kind: aim.kind,
                    closest,
                };
                (reference, 0)
            }
            Path::Line { .. } => {
                let ahead =
                    (lookahead_m * lookahead_m - closest.distance_m * closest.distance_m).sqrt();
                let s = closest.s_m + ahead;
                let reference = Reference {
                    point: self.point_at(s).0,
                    s_m: s,
                    kind: ReferenceKind::OnLookahead,
                    closest,
                };
                (reference, 0)
            }
            Path::Polyline(poly) => poly.reference(p, lookahead_m, closest, found_on, starts.ahead),
        };
        (reference, (found_on, ahead))
    }

    /// What guidance needs of [`Path::reference`]: the same reference point and distance, and
    /// the hint for the next query (polylines only). Circles are answered without a single
    /// angle (the reference direction is the bearing rotated by the triangle's angle, whose
    /// sine and cosine come from the side lengths), which makes them several times cheaper.
    pub fn aim(&self, p: &Vec2, lookahead_m: f64, hint: Option<PathHint>) -> Aim {
        match self {
            Path::Circle {
                centre,
                radius_m,
                turn,
            } => circle_aim(centre, *radius_m, *turn, p, lookahead_m),
            Path::Line { from, to } => line_aim(from, to, p, lookahead_m),
            Path::Polyline(_) => {
                let starts = SearchStarts {
                    closest: hint.map(|h| h.segment),
                    ahead: hint.map(|h| h.ahead_segment),
                };
                let (r, (segment, ahead_segment)) =
                    self.reference_near(p, lookahead_m, hint.map(|h| h.s_m), starts);
                Aim {
                    point: r.point,
                    kind: r.kind,
                    distance_m: r.closest.distance_m,
                    hint: Some(PathHint {
                        s_m: r.closest.s_m,
                        segment,
                        ahead_segment,
                    }),
                }
            }
        }
    }
}

/// Signed cross-track offset of `p` from a path point with unit tangent (positive = left of travel).
pub fn cross_track(closest: &Closest, p: &Vec2) -> f64 {
    cross(&closest.tangent, &(p - closest.point))
}
