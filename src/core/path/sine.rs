//! [`SinePiece`], the curves `y = a·sin(k·x) + m·x + b` a configuration describes a group path
//! with (the form of the paper's eq. 16), and their sampling into polyline vertices.

use crate::core::geometry::Vec2;

/// paper's eq. 16).
#[derive(
    Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct SinePiece {
    /// Where the piece starts along x, m.
    pub x_from: f64,
    /// Where it ends along x, m.
    pub x_to: f64,
    /// Amplitude a, m.
    pub a: f64,
    /// Wavenumber k, rad/m.
    pub k: f64,
    /// Slope m (dimensionless).
    pub m: f64,
    /// Offset b, m.
    pub b: f64,
}

impl SinePiece {
    pub fn y(&self, x: f64) -> f64 {
        self.a * (self.k * x).sin() + self.m * x + self.b
    }

    /// Samples the piece so that no chord is longer than `max_chord_m`, from x_from to x_to.
    pub fn sample(&self, max_chord_m: f64) -> Vec<Vec2> {
        // |dy/dx| ≤ |a·k| + |m| bounds the arc length per unit x.
        let slope_bound = (self.a * self.k).abs() + self.m.abs();
        let dx_max = max_chord_m / (1.0 + slope_bound * slope_bound).sqrt();
        let span = self.x_to - self.x_from;
        let n = (span.abs() / dx_max).ceil().max(1.0) as usize;
        (0..=n)
            .map(|i| {
                let x = self.x_from + span * i as f64 / n as f64;
                Vec2::new(x, self.y(x))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_piece_sampling_respects_chord_bound_and_endpoints() {
        let piece = SinePiece {
            x_from: 1462.0,
            x_to: 3000.0,
            a: 400.0,
            k: 0.005,
            m: 1.0,
            b: 204.0,
        };
        let pts = piece.sample(2.0);
        assert_eq!(pts.first().unwrap().x, 1462.0);
        assert_eq!(pts.last().unwrap().x, 3000.0);
        assert!(pts.windows(2).all(|w| (w[1] - w[0]).norm() <= 2.0 + 1e-9));
    }
}
