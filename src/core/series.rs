//! Power series evaluated on every airframe step (moments of the arc, the turn angle, the
//! energy integral's log mean): in their small-argument ranges a short polynomial is exact to
//! rounding and several times cheaper than the libm call or closed form it replaces.

/// Σ cₖ·xᵏ by Estrin's scheme: (c₀ + c₁x) + x²(c₂ + c₃x) + x⁴((c₄ + c₅x) + x²c₆). Three
/// dependent multiply-and-add steps instead of Horner's six: every airframe step waits on this.
pub fn polynomial(coefficients: &[f64; 7], x: f64) -> f64 {
    let [c0, c1, c2, c3, c4, c5, c6] = *coefficients;
    let x2 = x * x;
    let x4 = x2 * x2;
    (c0 + c1 * x) + x2 * (c2 + c3 * x) + x4 * ((c4 + c5 * x) + x2 * c6)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estrin_equals_horner_within_rounding() {
        let c = [1.0, -0.5, 0.25, -0.125, 0.0625, -0.03125, 0.015625];
        for k in -100..=100 {
            let x = f64::from(k) / 50.0;
            let horner = c.iter().rev().fold(0.0, |acc, &ck| acc * x + ck);
            let scale: f64 = (0..7).map(|k| (c[k] * x.powi(k as i32)).abs()).sum();
            assert!(
                (polynomial(&c, x) - horner).abs() <= 8.0 * f64::EPSILON * scale,
                "x = {x}"
            );
        }
        // Exact where every term is a small integer.
        assert_eq!(polynomial(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], 2.0), 769.0);
    }
}
