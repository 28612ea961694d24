//! [`Polyline`], the piecewise-linear path: the group path sampled from its curves, and every
//! formation slot's copy of it. Its queries are the engine's hot path (every vehicle on the group
//! path asks one per control step), so they are hinted: a closest-point walk from the previous
//! answer within a search window, bounding boxes for the unhinted search, and a reference march
//! that starts where the look-ahead circle can first be left. The tests hold each fast search
//! equal, bit for bit, to the plain search it replaces.

use crate::core::geometry::Vec2;

use super::{Closest, Reference, ReferenceKind};

/// Arc-length window searched around the previous closest point on a polyline. A vehicle moves
/// `V·ΔT` (30 m at the paper's settings) between queries, so a few hundred metres is generous,
/// while a global search would let the closest point jump to another lobe of a winding curve.
const POLYLINE_SEARCH_WINDOW_M: f64 = 600.0;

/// A segment's point nearest to a query, with its squared distance: the searches compare
/// squares and take one square root, for the answer (several segments are compared per query).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    s_m: f64,
    point: Vec2,
    tangent: Vec2,
    distance_sq: f64,
}

impl Candidate {
    fn closest(self) -> Closest {
        Closest {
            s_m: self.s_m,
            point: self.point,
            tangent: self.tangent,
            distance_m: self.distance_sq.sqrt(),
        }
    }
}

/// A piecewise-linear path with cumulative arc lengths.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    points: Vec<Vec2>,
    /// The arc length at each vertex. The segments hold the same numbers; this dense copy is
    /// what the binary searches run over (an eighth of the memory per step of the search).
    cumulative_m: Vec<f64>,
    /// What the queries read of each segment, side by side (see [`SegmentGeometry`]).
    segments: Vec<SegmentGeometry>,
    /// The bounding box (lower and upper corner) of each run of [`SEGMENTS_PER_BOX`] segments'
    /// vertices: the unhinted closest-point search skips the boxes too far to hold it.
    boxes: Vec<(Vec2, Vec2)>,
}

/// Segments per bounding box of a [`Polyline`].
const SEGMENTS_PER_BOX: usize = 32;

/// One segment of a [`Polyline`] as its queries read it. Kept together, a segment costs a
/// query one bounds check and one or two cache lines instead of a check and a line in each
/// of four arrays (a vehicle on the group path reads half a dozen segments per control step).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SegmentGeometry {
    start: Vec2,
    /// (b − a)/length: a division per segment was a good part of a query.
    direction: Vec2,
    /// The arc lengths at its ends (the polyline's cumulative lengths, the same numbers).
    s_start_m: f64,
    s_end_m: f64,
    /// s_end − s_start.
    length_m: f64,
    /// 1/length: the reference march guesses how many segments lie ahead with it, and a
    /// division there held up every query on the group path.
    inverse_length: f64,
}

impl Polyline {
    /// Builds a polyline, dropping consecutive duplicate vertices. Needs at least two distinct points.
    pub fn new(points: Vec<Vec2>) -> Option<Polyline> {
        let mut kept: Vec<Vec2> = Vec::with_capacity(points.len());
        for p in points {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return None;
            }
            if kept.last().is_none_or(|last| (p - last).norm() > 1e-9) {
                kept.push(p);
            }
        }
        if kept.len() < 2 {
            return None;
        }
        let mut cumulative_m = Vec::with_capacity(kept.len());
        let mut total = 0.0;
        cumulative_m.push(0.0);
        for w in kept.windows(2) {
            total += (w[1] - w[0]).norm();
            cumulative_m.push(total);
        }
        Some(Polyline::with_lengths(kept, cumulative_m))
    }

    fn with_lengths(points: Vec<Vec2>, cumulative_m: Vec<f64>) -> Polyline {
        let segments = cumulative_m
            .windows(2)
            .zip(points.windows(2))
            .map(|(s, ends)| {
                let length_m = s[1] - s[0];
                SegmentGeometry {
                    start: ends[0],
                    direction: (ends[1] - ends[0]) / length_m,
                    s_start_m: s[0],
                    s_end_m: s[1],
                    length_m,
                    inverse_length: 1.0 / length_m,
                }
            })
            .collect();
        let boxes = points
            .windows(2)
            .collect::<Vec<_>>()
            .chunks(SEGMENTS_PER_BOX)
            .map(|run| {
                run.iter()
                    .flat_map(|ends| ends.iter())
                    .fold((run[0][0], run[0][0]), |(low, high), v| {
                        (low.inf(v), high.sup(v))
                    })
            })
            .collect();
        Polyline {
            points,
            cumulative_m,
            segments,
            boxes,
        }
    }

    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    pub fn length_m(&self) -> f64 {
        *self
            .cumulative_m
            .last()
            .expect("a polyline has at least two vertices")
    }

    /// Returns a copy moved by `offset` (a formation slot follows the group path this way).
    pub fn translated(&self, offset: Vec2) -> Polyline {
        Polyline::with_lengths(
            self.points.iter().map(|p| p + offset).collect(),
            self.cumulative_m.clone(),
        )
    }

    fn segment_count(&self) -> usize {
        self.segments.len()
    }

    /// Index of the segment that contains arc length `s` (clamped to the first/last segment).
    fn segment_at(&self, s_m: f64) -> usize {
        let i = self.cumulative_m.partition_point(|&c| c <= s_m);
        i.saturating_sub(1).min(self.segment_count() - 1)
    }

    fn segment(&self, i: usize) -> (Vec2, Vec2, f64, f64) {
        let g = &self.segments[i];
        (g.start, g.direction, g.s_start_m, g.length_m)
    }

    pub fn point_at(&self, s_m: f64) -> (Vec2, Vec2) {
        let (point, tangent, _) = self.point_and_segment(s_m, None);
        (point, tangent)
    }

    /// [`Polyline::point_at`] and the index of the segment it lies on (see
    /// [`Polyline::segment_from`]).
    pub fn point_and_segment(&self, s_m: f64, near: Option<usize>) -> (Vec2, Vec2, usize) {
        let i = self.segment_from(s_m, near);
        let (a, dir, s0, _) = self.segment(i);
        (a + (s_m - s0) * dir, dir, i)
    }

    /// Closest point on segment `i` (the first and last segments extend as rays so that the path
    /// has no "ends" to snap to).
    #[inline(always)]
    fn closest_on_segment(&self, i: usize, p: &Vec2) -> Candidate {
        let (a, dir, s0, len) = self.segment(i);
        let lo = if i == 0 { f64::NEG_INFINITY } else { 0.0 };
        let hi = if i == self.segment_count() - 1 {
            f64::INFINITY
        } else {
            len
        };
        // f64::clamp without its check that lo ≤ hi (true here), a compare and a branch per
        // segment visited.
        let along = (p - a).dot(&dir);
        let t = if along < lo {
            lo
        } else if along > hi {
            hi
        } else {
            along
        };
        let point = a + t * dir;
        Candidate {
            s_m: s0 + t,
            point,
            tangent: dir,
            distance_sq: (p - point).norm_squared(),
        }
    }

    /// [`Polyline::scan_closest`] over every segment, without visiting the segments of boxes
    /// that are farther from `p` than some segment is: a vehicle's first query on a new path
    /// has no hint, and a scan of a long path's every segment cost as much as thousands of
    /// control steps. The same answer, lowest index among equals included.
    fn closest_of_all(&self, p: &Vec2) -> (Closest, usize) {
        let segments = self.segment_count();
        // The first and last segments extend as rays, which their boxes do not bound, so the
        // first and last boxes are always scanned; a point that is not finite has no distance
        // to compare boxes by.
        if self.boxes.len() <= 2 || !(p.x.is_finite() && p.y.is_finite()) {
            return self.scan_closest(p, 0, segments - 1);
        }
        let box_distance_sq = |&(low, high): &(Vec2, Vec2)| {
            let dx = (low.x - p.x).max(p.x - high.x).max(0.0);
            let dy = (low.y - p.y).max(p.y - high.y).max(0.0);
            dx * dx + dy * dy
        };
        let box_segments = |k: usize| {
            let first = k * SEGMENTS_PER_BOX;
            first..(first + SEGMENTS_PER_BOX).min(segments)
        };
        // Any segment's distance bounds the nearest one's; the nearest box's and the rays'
        // (which no box bounds) are close to it.
        let nearest_box = (0..self.boxes.len())
            .min_by(|&a, &b| {
                box_distance_sq(&self.boxes[a]).total_cmp(&box_distance_sq(&self.boxes[b]))
            })
            .expect("more than two boxes");
        let bound_sq = box_segments(nearest_box)
            .chain([0, segments - 1])
            .map(|i| self.closest_on_segment(i, p).distance_sq)
            .fold(f64::INFINITY, f64::min);
        // A segment's computed nearest point can lie a rounding error outside its box: the
        // margin keeps such a segment's box from being skipped.
        let skip_beyond = bound_sq * (1.0 + 1e-9) + 1e-6;
        let last_box = self.boxes.len() - 1;
        // Kept unless certainly farther (a NaN comparison keeps the box, as the scan would).
        let farther = |k: usize| {
            box_distance_sq(&self.boxes[k]).partial_cmp(&skip_beyond)
                == Some(std::cmp::Ordering::Greater)
        };
        let kept = (0..self.boxes.len()).filter(|&k| k == 0 || k == last_box || !farther(k));
        let (best, i) = self.first_nearest(p, kept.flat_map(box_segments));
        (best.closest(), i)
    }

    /// The first (lowest-index) nearest segment among `first..=last`, and its index.
    fn scan_closest(&self, p: &Vec2, first: usize, last: usize) -> (Closest, usize) {
        let (best, i) = self.first_nearest(p, first..=last);
        (best.closest(), i)
    }

    /// The first nearest of the segments `indices` (in the order given, at least one), and
    /// its index: a later segment replaces the best only when strictly nearer.
    fn first_nearest(
        &self,
        p: &Vec2,
        mut indices: impl Iterator<Item = usize>,
    ) -> (Candidate, usize) {
        let first = indices.next().expect("at least one segment");
        let mut best = (self.closest_on_segment(first, p), first);
        for i in indices {
            let c = self.closest_on_segment(i, p);
            if c.distance_sq < best.0.distance_sq {
                best = (c, i);
            }
        }
        best
    }

    /// [`Polyline::segment_at`] found by walking from segment `near` (a few segments away: the
    /// hinted queries' case, where a binary search over thousands of vertices would cost more
    /// than the rest of the query).
    fn segment_near(&self, s_m: f64, near: usize) -> usize {
        if s_m.is_nan() {
            return self.segment_at(s_m);
        }
        let last = self.segment_count() - 1;
        let mut i = near.min(last);
        while i > 0 && self.segments[i].s_start_m > s_m {
            i -= 1;
        }
        while i < last && self.segments[i].s_end_m <= s_m {
            i += 1;
        }
        i
    }

    /// [`Polyline::segment_at`], walked to from segment `near` when given
    /// ([`Polyline::segment_near`]), else by binary search.
    fn segment_from(&self, s_m: f64, near: Option<usize>) -> usize {
        match near {
            Some(near) => self.segment_near(s_m, near),
            None => self.segment_at(s_m),
        }
    }

    pub(super) fn closest(&self, p: &Vec2, hint_s_m: Option<f64>) -> Closest {
        self.closest_with_segment(p, hint_s_m, None).0
    }

    /// The closest point and the index of the segment it was found on; a hinted search starts
    /// from the hint's segment found by walking from `near` when given (binary search if not).
    pub(super) fn closest_with_segment(
        &self,
        p: &Vec2,
        hint_s_m: Option<f64>,
        near: Option<usize>,
    ) -> (Closest, usize) {
        let segments = self.segment_count();
        let Some(h) = hint_s_m else {
            return self.closest_of_all(p);
        };
        // The window is [segment_at(h − W), segment_at(h + W)]. Its bounds are tested one step
        // at a time (cumulative lengths are strictly increasing, so `i < last` is
        // `c[i+1] ≤ h + W` and `i > first` is `c[i] > h − W`), and found by binary search only
        // when the window has to be scanned.
        let (low, high) = (h - POLYLINE_SEARCH_WINDOW_M, h + POLYLINE_SEARCH_WINDOW_M);
        let below_last = |i: usize| i + 1 < segments && self.segments[i].s_end_m <= high;
        let above_first = |i: usize| i > 0 && self.segments[i].s_start_m > low;
        // A vehicle moves a few metres between queries, so the nearest segment is the hint's or
        // one of its neighbours: walking downhill from the hint visits a handful of segments
        // where scanning the window visits hundreds (2 m segments). Forward moves need a strict
        // decrease and backward moves allow ties, so that the walk ends on the lowest-index
        // minimum, as the scan does. A walk that reaches the window's edge scans the window.
        let mut i = self.segment_from(h, near);
        let mut best = self.closest_on_segment(i, p);
        // The squared distance of the segment the last forward move left behind.
        let mut behind = None;
        while below_last(i) {
            let next = self.closest_on_segment(i + 1, p);
            if next.distance_sq >= best.distance_sq {
                break;
            }
            behind = Some(best.distance_sq);
            (i, best) = (i + 1, next);
        }
        // The backward walk's first test would compare that segment again and stop when it is
        // farther, which it is after a forward move unless a distance is NaN (a non-finite
        // query point): then the walk runs, as the plain one does.
        let left_for_farther = behind.is_some_and(|behind| behind > best.distance_sq);
        while !left_for_farther && above_first(i) {
            let previous = self.closest_on_segment(i - 1, p);
            if previous.distance_sq > best.distance_sq {
                break;
            }
            (i, best) = (i - 1, previous);
        }
        // The walk never passes the window's bounds, so ending where it cannot go on means
        // ending on a bound: i is the window's first segment when !above_first(i) and its last
        // when !below_last(i). The bounds' binary searches are left to the (rare) scan: at the
        // path's ends, where every query stops on a bound, they were a fifth of a query.
        let (at_first, at_last) = (!above_first(i), !below_last(i));
        let on_inner_first = at_first && i > 0;
        let on_inner_last = at_last && i + 1 < segments;
        // A window of one segment (a straight leg longer than the window) is segment i alone,
        // which the walk has measured: a scan of it would add only the bounds' searches.
        let window_is_segment_i = at_first && at_last;
        if (on_inner_first || on_inner_last) && !window_is_segment_i {
            return self.scan_closest(p, self.segment_at(low), self.segment_at(high));
        }
        (best.closest(), i)
    }

    /// First crossing of the look-ahead circle ahead of the closest point. Within L of the path the
    /// distance from the vehicle grows along the path ahead of the closest point, so marching
    /// forward segment by segment finds it.
    ///
    /// The march starts where the circle can first be left: a point of the path within arc
    /// length `L − d` of the closest point (d its distance from the vehicle) is within `L` of
    /// the vehicle, so no segment that ends before `s + L − d` holds the crossing (the
    /// margin keeps that true in rounded arithmetic). On 2 m segments and L = 60 m the march
    /// then visits one or two segments instead of thirty.
    /// `found_on` is the segment the closest point was found on (a start for local searches),
    /// `ahead_near` the segment the previous query's march started on: the reference moves a
    /// few metres a step, so its segment is walked to from there. Also returns the segment the
    /// march started on.
    pub(super) fn reference(
        &self,
        p: &Vec2,
        lookahead_m: f64,
        closest: Closest,
        found_on: usize,
        ahead_near: Option<usize>,
    ) -> (Reference, usize) {
        let last = self.segment_count() - 1;
        let closest_segment = self.segment_near(closest.s_m, found_on);
        let margin = 1e-6 * lookahead_m;
        let unreachable_before = closest.s_m + (lookahead_m - closest.distance_m) - margin;
        let start = ahead_near.unwrap_or_else(|| {
            // Segments of a sampled curve have about the same length nearby, so the segment
            // that far ahead is guessed from the closest one's length.
            let segments_ahead =
                (unreachable_before - closest.s_m) * self.segments[closest_segment].inverse_length;
            closest_segment.saturating_add(segments_ahead.max(0.0) as usize)
        });
        let march_start = self.segment_near(unreachable_before, start);
        let mut i = march_start.max(closest_segment);
        loop {
            let (a, dir, s0, len) = self.segment(i);
            let t_from = if i == closest_segment {
                closest.s_m - s0
            } else {
                0.0
            };
            let t_to = if i == last { f64::INFINITY } else { len };
            if let Some(t) = ray_circle_exit(&a, &dir, p, lookahead_m, t_from, t_to) {
                let s = s0 + t;
                let reference = Reference {
                    point: a + t * dir,
                    s_m: s,
                    kind: ReferenceKind::OnLookahead,
                    closest,
                };
                return (reference, march_start);
            }
            if i == last {
                // Unreachable in exact arithmetic (a ray always leaves a disc); fall back to capture.
                let capture = Reference {
                    point: closest.point,
                    s_m: closest.s_m,
                    kind: ReferenceKind::Capture,
                    closest,
                };
                return (capture, march_start);
            }
            i += 1;
        }
    }
}

/// Parameter t in [t_from, t_to] where a + t·dir leaves the disc of radius r around p, if it does.
fn ray_circle_exit(a: &Vec2, dir: &Vec2, p: &Vec2, r: f64, t_from: f64, t_to: f64) -> Option<f64> {
    let w = a - p;
    let b = w.dot(dir);
    let c = w.norm_squared() - r * r;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let t_exit = -b + disc.sqrt();
    (t_exit >= t_from && t_exit <= t_to).then_some(t_exit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{unit, vec2};
    use crate::core::path::{Path, PathHint, SinePiece};
    use proptest::prelude::*;

    #[test]
    fn polyline_reference_agrees_with_line_on_a_straight_polyline() {
        let pts: Vec<Vec2> = (0..=100).map(|i| vec2(i as f64 * 10.0, 0.0)).collect();
        let poly = Path::Polyline(Polyline::new(pts).unwrap());
        let line = Path::line(vec2(0.0, 0.0), vec2(1000.0, 0.0));
        for &(x, y) in &[
            (5.0, 3.0),
            (500.0, -40.0),
            (999.0, 10.0),
            (1200.0, 5.0),
            (-50.0, 20.0),
        ] {
            let p = vec2(x, y);
            let a = poly.reference(&p, 60.0, None);
            let b = line.reference(&p, 60.0, None);
            assert!(
                (a.point - b.point).norm() < 1e-9,
                "at {p:?}: {:?} vs {:?}",
                a.point,
                b.point
            );
        }
    }

    #[test]
    fn hinted_walk_equals_the_window_scan_along_a_sampled_sine() {
        // The paper's kind of group path: a sine sampled every ≤ 2 m, flown by a point that
        // moves 30 m a query with a cross-track offset of up to ±150 m.
        let piece = SinePiece {
            x_from: 0.0,
            x_to: 20_000.0,
            a: 800.0,
            k: 0.0008,
            m: 0.1,
            b: 0.0,
        };
        let poly = Polyline::new(piece.sample(2.0)).unwrap();
        let mut hint = None;
        let mut walked = 0;
        for step in 0..700 {
            let x = -300.0 + step as f64 * 30.0;
            let offset = 150.0 * (step as f64 * 0.37).sin();
            let p = vec2(x, piece.y(x) + offset);
            let got = poly.closest(&p, hint);
            if let Some(h) = hint {
                let first = poly.segment_at(h - POLYLINE_SEARCH_WINDOW_M);
                let last = poly.segment_at(h + POLYLINE_SEARCH_WINDOW_M);
                assert_eq!(got, poly.scan_closest(&p, first, last).0, "step {step}");
                walked += 1;
            }
            hint = Some(got.s_m);
        }
        assert_eq!(walked, 699);
    }

    /// The hinted walk with its window found by binary search.
    fn plain_closest(poly: &Polyline, p: &Vec2, hint: Option<f64>) -> Closest {
        let Some(h) = hint else {
            return poly.scan_closest(p, 0, poly.segment_count() - 1).0;
        };
        let first = poly.segment_at(h - POLYLINE_SEARCH_WINDOW_M);
        let last = poly.segment_at(h + POLYLINE_SEARCH_WINDOW_M);
        let mut i = poly.segment_at(h).clamp(first, last);
        let mut best = poly.closest_on_segment(i, p);
        while i < last {
            let next = poly.closest_on_segment(i + 1, p);
            if next.distance_sq >= best.distance_sq {
                break;
            }
            (i, best) = (i + 1, next);
        }
        while i > first {
            let previous = poly.closest_on_segment(i - 1, p);
            if previous.distance_sq > best.distance_sq {
                break;
            }
            (i, best) = (i - 1, previous);
        }
        if (i == first && first > 0) || (i == last && last < poly.segment_count() - 1) {
            return poly.scan_closest(p, first, last).0;
        }
        best.closest()
    }

    /// The straightforward polyline queries the fast ones must equal bit for bit: the walk's
    /// window found by binary search, the reference marched from the closest point's segment.
    fn plain_reference(
        poly: &Polyline,
        p: &Vec2,
        lookahead_m: f64,
        hint: Option<f64>,
    ) -> Reference {
        let closest = plain_closest(poly, p, hint);
        if closest.distance_m >= lookahead_m {
            return Reference {
                point: closest.point,
                s_m: closest.s_m,
                kind: ReferenceKind::Capture,
                closest,
            };
        }
        let last = poly.segment_count() - 1;
        let start = poly.segment_at(closest.s_m);
        for i in start..=last {
            let (a, dir, s0, len) = poly.segment(i);
            let t_from = if i == start { closest.s_m - s0 } else { 0.0 };
            let t_to = if i == last { f64::INFINITY } else { len };
            if let Some(t) = ray_circle_exit(&a, &dir, p, lookahead_m, t_from, t_to) {
                return Reference {
                    point: a + t * dir,
                    s_m: s0 + t,
                    kind: ReferenceKind::OnLookahead,
                    closest,
                };
            }
        }
        Reference {
            point: closest.point,
            s_m: closest.s_m,
            kind: ReferenceKind::Capture,
            closest,
        }
    }

    /// A winding sampled sine (2 m chords; lobes far narrower than the largest look-ahead).
    fn winding_polyline() -> (SinePiece, Polyline) {
        let piece = SinePiece {
            x_from: 0.0,
            x_to: 3_000.0,
            a: 120.0,
            k: 0.02,
            m: 0.3,
            b: 0.0,
        };
        let poly = Polyline::new(piece.sample(2.0)).unwrap();
        (piece, poly)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        #[test]
        fn polyline_queries_equal_the_plain_search_bit_for_bit(
            x in -200.0f64..3_200.0,
            offset in -300.0f64..300.0,
            lookahead in prop_oneof![Just(60.0f64), 1.0f64..400.0],
            hint_shift in prop_oneof![
                Just(None),
                (-700.0f64..700.0).prop_map(Some),
                Just(Some(f64::NAN)),
                Just(Some(f64::INFINITY)),
                Just(Some(f64::NEG_INFINITY)),
            ],
            // Where the hinted searches start: anywhere, even past the last segment.
            (closest_start, ahead_start) in (0usize..2_500, 0usize..2_500),
        ) {
            let (piece, poly) = winding_polyline();
            let p = vec2(x, piece.y(x.clamp(0.0, 3_000.0)) + offset);
            // Hints near the point's own arc length (the flown case) and anywhere in the window.
            let own = poly.scan_closest(&p, 0, poly.segment_count() - 1).0.s_m;
            let hint = hint_shift.map(|d| own + d);
            let path = Path::Polyline(poly.clone());
            let got = path.reference(&p, lookahead, hint);
            prop_assert_eq!(got, plain_reference(&poly, &p, lookahead, hint));
            prop_assert_eq!(path.closest(&p, hint), got.closest);
            // The starts only speed the searches up: the same answer from any of them.
            let started = path.aim(&p, lookahead, hint.map(|s_m| PathHint {
                s_m,
                segment: closest_start,
                ahead_segment: ahead_start,
            }));
            prop_assert_eq!(
                (started.point, started.kind, started.distance_m),
                (got.point, got.kind, got.closest.distance_m)
            );
        }

        #[test]
        fn the_boxed_search_of_every_segment_equals_the_scan_bit_for_bit(
            x in -2_000.0f64..5_000.0,
            y in -2_000.0f64..2_000.0,
            far in prop_oneof![Just(1.0f64), Just(1e5), Just(1e-3)],
        ) {
            let (_, winding) = winding_polyline();
            // A regular 400-gon: from its centre every segment is at the same distance (ties),
            // and the path passes each point twice from different sides.
            let ring = Polyline::new(
                (0..=400)
                    .map(|k| 700.0 * unit(std::f64::consts::TAU * k as f64 / 400.0))
                    .collect(),
            )
            .unwrap();
            // Just over two boxes, and a last box of one segment.
            let short = |segments: usize| {
                let vertex = |k: usize| vec2(40.0 * k as f64, 300.0 * (k as f64 * 0.3).sin());
                Polyline::new((0..=segments).map(vertex).collect()).unwrap()
            };
            let (two_boxes, one_over) = (short(40), short(65));
            let p = vec2(x, y) * far;
            for poly in [&winding, &ring, &two_boxes, &one_over] {
                prop_assert_eq!(
                    poly.closest_of_all(&p),
                    poly.scan_closest(&p, 0, poly.segment_count() - 1)
                );
            }
            let centre = vec2(0.0, 0.0);
            prop_assert_eq!(
                ring.closest_of_all(&centre),
                ring.scan_closest(&centre, 0, ring.segment_count() - 1)
            );
        }

        #[test]
        fn walking_to_a_segment_equals_the_binary_search(
            s in prop_oneof![-100.0f64..4_000.0, Just(0.0), Just(f64::NAN), Just(f64::INFINITY)],
            near in 0usize..5_000,
        ) {
            let (_, poly) = winding_polyline();
            prop_assert_eq!(poly.segment_near(s, near), poly.segment_at(s));
        }
    }

    #[test]
    fn a_leg_longer_than_the_search_window_is_answered_as_the_plain_search_does() {
        // The paper's group path starts with a 1 km straight leg from area A: there the window
        // around a hint is that one segment, which the walk answers without a scan.
        let mut points = vec![vec2(-3.0 * POLYLINE_SEARCH_WINDOW_M, 0.0)];
        points.extend((0..=200).map(|k| vec2(2.0 * k as f64, 50.0 * (0.02 * k as f64).sin())));
        let poly = Polyline::new(points).unwrap();
        let path = Path::Polyline(poly.clone());
        let mut compared = 0;
        for k in 0..400 {
            let x = -3.0 * POLYLINE_SEARCH_WINDOW_M + 5.0 * k as f64;
            let p = vec2(x, 30.0 * (0.01 * k as f64).cos());
            for shift in [-700.0, -50.0, 0.0, 3.0, 650.0] {
                let hint = Some(x + 3.0 * POLYLINE_SEARCH_WINDOW_M + shift);
                assert_eq!(
                    path.reference(&p, 60.0, hint),
                    plain_reference(&poly, &p, 60.0, hint),
                    "p {p:?} hint {hint:?}"
                );
                compared += 1;
            }
        }
        assert_eq!(compared, 2_000);
    }

    #[test]
    fn polyline_queries_of_non_finite_points_equal_the_plain_search() {
        // NaN distances defeat the walk's ordering (both comparisons are false), so the fast
        // walk must fall back to what the plain one does. Compared through Debug, where NaN
        // prints equal to NaN.
        let (_, winding) = winding_polyline();
        let corner = Polyline::new(vec![vec2(0.0, 0.0), vec2(1.0, 0.0), vec2(1.0, 1.0)]).unwrap();
        let inf = f64::INFINITY;
        let points = [
            vec2(inf, 0.0),
            vec2(-inf, 5.0),
            vec2(0.0, inf),
            vec2(f64::NAN, f64::NAN),
            vec2(f64::NAN, 3.0),
            vec2(1e308, -1e308),
        ];
        let hints = [None, Some(0.5), Some(1_000.0), Some(f64::NAN), Some(inf)];
        let mut compared = 0;
        for poly in [&corner, &winding] {
            let path = Path::Polyline(poly.clone());
            for p in &points {
                for hint in hints {
                    let got = path.reference(p, 60.0, hint);
                    let want = plain_reference(poly, p, 60.0, hint);
                    assert_eq!(
                        format!("{got:?}"),
                        format!("{want:?}"),
                        "p {p:?} hint {hint:?}"
                    );
                    compared += 1;
                }
            }
        }
        assert_eq!(compared, 60);
    }

    #[test]
    fn polyline_queries_equal_the_plain_search_along_a_flight() {
        // Flown like a vehicle: hints from the last answer, at the vertices' own arc lengths
        // (where `segment_at` changes) and exactly at look-ahead distance from the path.
        let (piece, poly) = winding_polyline();
        let path = Path::Polyline(poly.clone());
        let mut hint = None;
        let mut aim_hint = None;
        let mut on_lookahead = 0;
        for step in 0..3_000 {
            let x = step as f64;
            let offset = if step % 7 == 0 {
                60.0
            } else {
                40.0 * (x * 0.05).sin()
            };
            let p = vec2(x, piece.y(x) + offset);
            let got = path.reference(&p, 60.0, hint);
            assert_eq!(got, plain_reference(&poly, &p, 60.0, hint), "step {step}");
            // Guidance's query, hinted with the segment too: the same point.
            let aim = path.aim(&p, 60.0, aim_hint);
            assert_eq!(
                (aim.point, aim.distance_m, aim.kind),
                (got.point, got.closest.distance_m, got.kind),
                "step {step}"
            );
            aim_hint = aim.hint;
            on_lookahead += usize::from(got.kind == ReferenceKind::OnLookahead);
            hint = Some(got.closest.s_m);
        }
        assert!(on_lookahead > 2_000, "{on_lookahead}");
    }
}
