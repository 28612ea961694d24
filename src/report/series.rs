//! Point-series helpers for plotting: decimation, breaking at gaps, clipping, bounds.
//!
//! Plotters clamps out-of-range coordinates onto the plot border instead of clipping them, so
//! every series that can leave the axes (the zoomed trajectory) is clipped here first.

/// Longest series a figure draws; longer ones are decimated so that SVG size stays bounded.
pub const MAX_POINTS_PER_SERIES: usize = 4000;

/// A 2-D point in data coordinates.
pub type Point = (f64, f64);

/// Axis-aligned bounds in data coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Smallest x.
    pub x_min: f64,
    /// Largest x.
    pub x_max: f64,
    /// Smallest y.
    pub y_min: f64,
    /// Largest y.
    pub y_max: f64,
}

impl Bounds {
    /// Bounds that contain nothing yet; [`Bounds::include`] grows them.
    pub fn empty() -> Bounds {
        Bounds {
            x_min: f64::INFINITY,
            x_max: f64::NEG_INFINITY,
            y_min: f64::INFINITY,
            y_max: f64::NEG_INFINITY,
        }
    }

    /// True until a finite point was included.
    pub fn is_empty(&self) -> bool {
        self.x_min > self.x_max || self.y_min > self.y_max
    }

    /// Grows the bounds to contain `p`; non-finite points are ignored.
    pub fn include(&mut self, p: Point) {
        if p.0.is_finite() && p.1.is_finite() {
            self.x_min = self.x_min.min(p.0);
            self.x_max = self.x_max.max(p.0);
            self.y_min = self.y_min.min(p.1);
            self.y_max = self.y_max.max(p.1);
        }
    }

    /// Grows the bounds to contain every point.
    pub fn include_all(&mut self, points: impl IntoIterator<Item = Point>) {
        for p in points {
            self.include(p);
        }
    }

    /// True when `p` lies inside or on the border.
    pub fn contains(&self, p: Point) -> bool {
        p.0 >= self.x_min && p.0 <= self.x_max && p.1 >= self.y_min && p.1 <= self.y_max
    }

    /// Width.
    pub fn width(&self) -> f64 {
        self.x_max - self.x_min
    }

    /// Height.
    pub fn height(&self) -> f64 {
        self.y_max - self.y_min
    }

    /// Usable axis ranges: empty bounds become the unit square and zero extents get ±1 (or ±1 %
    /// of the value), because plotters cannot draw an axis of zero length; then each side is
    /// padded by `fraction` of the extent.
    pub fn padded(&self, fraction: f64) -> Bounds {
        if self.is_empty() {
            return Bounds {
                x_min: 0.0,
                x_max: 1.0,
                y_min: 0.0,
                y_max: 1.0,
            };
        }
        let widen = |lo: f64, hi: f64| {
            if hi - lo > 0.0 {
                let pad = (hi - lo) * fraction;
                (lo - pad, hi + pad)
            } else {
                let half = (lo.abs() * 0.01).max(1.0);
                (lo - half, hi + half)
            }
        };
        let (x_min, x_max) = widen(self.x_min, self.x_max);
        let (y_min, y_max) = widen(self.y_min, self.y_max);
        Bounds {
            x_min,
            x_max,
            y_min,
            y_max,
        }
    }

    /// Widens one axis so that one metre is as long on x as on y in a plot area of
    /// `width_px` × `height_px` (circles must look like circles).
    pub fn equal_aspect(&self, width_px: f64, height_px: f64) -> Bounds {
        let scale = (self.width() / width_px).max(self.height() / height_px);
        let (cx, cy) = (
            (self.x_min + self.x_max) / 2.0,
            (self.y_min + self.y_max) / 2.0,
        );
        let (half_w, half_h) = (scale * width_px / 2.0, scale * height_px / 2.0);
        Bounds {
            x_min: cx - half_w,
            x_max: cx + half_w,
            y_min: cy - half_h,
            y_max: cy + half_h,
        }
    }
}

/// Splits a series at non-finite points, so that a gap in the data is a gap in the line.
pub fn finite_segments(points: &[Point]) -> Vec<Vec<Point>> {
    points
        .split(|p| !(p.0.is_finite() && p.1.is_finite()))
        .filter(|s| !s.is_empty())
        .map(<[Point]>::to_vec)
        .collect()
}

/// Keeps every k-th point plus the last so that at most `max_points` remain; for spatial tracks,
/// where no single point matters more than its neighbours.
pub fn decimate_stride(points: &[Point], max_points: usize) -> Vec<Point> {
    let max_points = max_points.max(2);
    if points.len() <= max_points {
        return points.to_vec();
    }
    let stride = (points.len() - 1).div_ceil(max_points - 1);
    let mut out: Vec<Point> = points.iter().step_by(stride).copied().collect();
    if let Some(last) = points.last() {
        if out.last() != Some(last) {
            out.push(*last);
        }
    }
    out
}

/// Keeps, per bucket of consecutive points, the smallest and the largest y (in their original
/// order), so that at most `max_points` remain and no peak is lost; for time series.
pub fn decimate_min_max(points: &[Point], max_points: usize) -> Vec<Point> {
    let max_points = max_points.max(2);
    if points.len() <= max_points {
        return points.to_vec();
    }
    let buckets = max_points / 2;
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in points.chunks(size) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}

/// Breaks a series at non-finite points and decimates each piece, sharing one budget of
/// `max_points` in proportion to the pieces' lengths.
pub fn prepare_segments(
    points: &[Point],
    max_points: usize,
    decimate: fn(&[Point], usize) -> Vec<Point>,
) -> Vec<Vec<Point>> {
    let segments = finite_segments(points);
    let total: usize = segments.iter().map(Vec::len).sum();
    segments
        .iter()
        .map(|s| {
            let budget = (max_points as f64 * s.len() as f64 / total.max(1) as f64) as usize;
            decimate(s, budget.max(2))
        })
        .collect()
}

/// Clips a polyline to `window` (Liang–Barsky per segment); returns the visible pieces.
pub fn clip_polyline(points: &[Point], window: &Bounds) -> Vec<Vec<Point>> {
    let mut pieces: Vec<Vec<Point>> = Vec::new();
    let mut current: Vec<Point> = Vec::new();
    for pair in points.windows(2) {
        match clip_segment(pair[0], pair[1], window) {
            Some((a, b)) => {
                if current.last() != Some(&a) {
                    if current.len() > 1 {
                        pieces.push(std::mem::take(&mut current));
                    }
                    current.clear();
                    current.push(a);
                }
                current.push(b);
                // The segment left the window: what follows starts a new piece.
                if b != pair[1] {
                    pieces.push(std::mem::take(&mut current));
                }
            }
            None => {
                if current.len() > 1 {
                    pieces.push(std::mem::take(&mut current));
                }
                current.clear();
            }
        }
    }
    if current.len() > 1 {
        pieces.push(current);
    }
    if points.len() == 1 && window.contains(points[0]) {
        pieces.push(points.to_vec());
    }
    pieces
}

fn clip_segment(a: Point, b: Point, w: &Bounds) -> Option<(Point, Point)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let mut t0 = 0.0f64;
    let mut t1 = 1.0f64;
    for (p, q) in [
        (-dx, a.0 - w.x_min),
        (dx, w.x_max - a.0),
        (-dy, a.1 - w.y_min),
        (dy, w.y_max - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 || !t0.is_finite() || !t1.is_finite() {
        return None;
    }
    let at = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((at(t0), at(t1)))
}

/// Median of the finite values (`None` when there are none).
pub fn median(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// Polyline approximating a circle (96 chords: below 0.06 % radius error, invisible at plot scale).
pub fn circle_points(centre: Point, radius: f64) -> Vec<Point> {
    (0..=96)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 96.0;
            (centre.0 + radius * a.cos(), centre.1 + radius * a.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn window() -> Bounds {
        Bounds {
            x_min: 0.0,
            x_max: 10.0,
            y_min: 0.0,
            y_max: 10.0,
        }
    }

    #[test]
    fn clip_cuts_a_crossing_segment_at_the_border() {
        let pieces = clip_polyline(&[(-5.0, 5.0), (5.0, 5.0), (15.0, 5.0)], &window());
        assert_eq!(pieces, vec![vec![(0.0, 5.0), (5.0, 5.0), (10.0, 5.0)]]);
    }

    #[test]
    fn clip_splits_a_line_that_leaves_and_returns() {
        let pts = [(5.0, 5.0), (5.0, 20.0), (6.0, 20.0), (6.0, 5.0)];
        let pieces = clip_polyline(&pts, &window());
        assert_eq!(
            pieces,
            vec![vec![(5.0, 5.0), (5.0, 10.0)], vec![(6.0, 10.0), (6.0, 5.0)]]
        );
    }

    #[test]
    fn clip_drops_a_segment_that_misses() {
        assert!(clip_polyline(&[(-1.0, 20.0), (20.0, 11.0)], &window()).is_empty());
    }

    #[test]
    fn equal_aspect_makes_metres_square() {
        let b = Bounds {
            x_min: 0.0,
            x_max: 100.0,
            y_min: 0.0,
            y_max: 10.0,
        }
        .equal_aspect(800.0, 400.0);
        assert!((b.width() / 800.0 - b.height() / 400.0).abs() < 1e-12);
        assert_eq!(b.width(), 100.0);
        assert_eq!((b.y_min, b.y_max), (-20.0, 30.0));
    }

    #[test]
    fn median_ignores_nan() {
        assert_eq!(median([3.0, f64::NAN, 1.0, 2.0]), Some(2.0));
        assert_eq!(median([4.0, 1.0]), Some(2.5));
        assert_eq!(median([f64::NAN]), None);
    }

    proptest! {
        #[test]
        fn min_max_keeps_extremes_order_and_budget(
            ys in proptest::collection::vec(-1e6f64..1e6, 1..20_000),
            budget in 2usize..5000,
        ) {
            let pts: Vec<Point> = ys.iter().enumerate().map(|(i, y)| (i as f64, *y)).collect();
            let out = decimate_min_max(&pts, budget);
            prop_assert!(out.len() <= budget.max(2));
            prop_assert!(out.windows(2).all(|w| w[0].0 < w[1].0));
            let max = ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let min = ys.iter().cloned().fold(f64::INFINITY, f64::min);
            prop_assert!(out.iter().any(|p| p.1 == max));
            prop_assert!(out.iter().any(|p| p.1 == min));
        }

        #[test]
        fn stride_keeps_ends_and_budget(n in 1usize..20_000, budget in 2usize..5000) {
            let pts: Vec<Point> = (0..n).map(|i| (i as f64, 0.0)).collect();
            let out = decimate_stride(&pts, budget);
            prop_assert!(out.len() <= budget);
            prop_assert_eq!(out.first(), pts.first());
            prop_assert_eq!(out.last(), pts.last());
        }

        #[test]
        fn clipped_pieces_stay_inside(
            pts in proptest::collection::vec((-20.0f64..30.0, -20.0f64..30.0), 2..50),
        ) {
            let w = window();
            for piece in clip_polyline(&pts, &w) {
                for p in piece {
                    prop_assert!(p.0 >= -1e-9 && p.0 <= 10.0 + 1e-9 && p.1 >= -1e-9 && p.1 <= 10.0 + 1e-9);
                }
            }
        }
    }
}
