//! Power series evaluated on every airframe step (moments of the arc, the turn angle, the
//! energy integral's log mean): in their small-argument ranges a short polynomial is exact to
//! rounding and several times cheaper than the libm call or closed form it replaces.

/// Σ cₖ·xᵏ by Estrin's scheme: ((c₀ + c₁x) + x²(c₂ + c₃x)) + x⁴((c₄ + c₅x) + x²c₆). Three
/// dependent multiply-and-add steps instead of Horner's six: every airframe step waits on this.
pub fn polynomial(coefficients: &[f64; 7], x: f64) -> f64 {
    head(coefficients, x) + tail(coefficients, x)
}

/// The first four terms of [`polynomial`], evaluated as it evaluates them.
#[inline(always)]
fn head(coefficients: &[f64; 7], x: f64) -> f64 {
    let [c0, c1, c2, c3, ..] = *coefficients;
    (c0 + c1 * x) + (x * x) * (c2 + c3 * x)
}

/// The last three terms of [`polynomial`], evaluated as it evaluates them.
#[inline(always)]
fn tail(coefficients: &[f64; 7], x: f64) -> f64 {
    let [.., c4, c5, c6] = *coefficients;
    let x2 = x * x;
    (x2 * x2) * ((c4 + c5 * x) + x2 * c6)
}

/// A polynomial of seven coefficients that skips its last three terms where they cannot
/// change the rounded sum (they were a quarter of the series' work). At 10 Hz and 30 m/s that
/// is every step for the arc moments (|θ| < 0.039), the turn's atan on circles of radius above
/// ≈ 290 m (|t| < 0.0105), and the energy's log mean when the speed changes by under 3 mm/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Series {
    coefficients: [f64; 7],
    /// Below this |x| the tail is under a quarter of an ulp of the head (see
    /// [`head_alone_below`]).
    head_alone_below: f64,
}

impl Series {
    pub const fn new(coefficients: [f64; 7]) -> Self {
        Series {
            coefficients,
            head_alone_below: head_alone_below(&coefficients),
        }
    }

    /// Whether [`Series::at`] skips the tail at `x`.
    #[inline(always)]
    pub fn skips_tail_at(&self, x: f64) -> bool {
        x.abs() < self.head_alone_below
    }

    /// [`polynomial`] of the coefficients, every term summed: the reference for [`Series::at`].
    #[cfg(test)]
    pub(crate) fn full_at(&self, x: f64) -> f64 {
        polynomial(&self.coefficients, x)
    }

    /// [`polynomial`] of the coefficients at `x`, bit for bit.
    #[inline(always)]
    pub fn at(&self, x: f64) -> f64 {
        let head = head(&self.coefficients, x);
        if self.skips_tail_at(x) {
            head
        } else {
            head + tail(&self.coefficients, x)
        }
    }
}

/// The largest |x| (within 2⁻⁶⁰, by bisection) for which the tail's magnitude is provably
/// below a quarter of an ulp of the head's, 0 if none. The head's sum h is then the rounded
/// h + tail exactly: for 2ᵉ ≤ |h| < 2ᵉ⁺¹ its neighbours lie at least 2ᵉ⁻⁵³ away, the midpoints
/// 2ᵉ⁻⁵⁴. The bounds: |h| ≥ |c₀| − Σ_{k=1..3} |cₖ|·Xᵏ and |tail| ≤ X⁴·(|c₄| + |c₅|X + |c₆|X²),
/// with 1 % on the terms and 10⁻⁹ on |c₀| for the rounding of the computed ones (a few ulps).
const fn head_alone_below(c: &[f64; 7]) -> f64 {
    let (mut below, mut above) = (0.0, 1.0);
    let mut step = 0;
    while step < 60 {
        let mid = 0.5 * (below + above);
        if tail_under_quarter_ulp_of_head(c, mid) {
            below = mid;
        } else {
            above = mid;
        }
        step += 1;
    }
    below
}

/// Whether every |x| ≤ `x` keeps the tail under a quarter of an ulp of the head (bounds as in
/// [`head_alone_below`]); both bounds grow with `x`, so the answer changes once.
const fn tail_under_quarter_ulp_of_head(c: &[f64; 7], x: f64) -> bool {
    let x2 = x * x;
    let terms = c[1].abs() * x + c[2].abs() * x2 + c[3].abs() * x2 * x;
    let head_low = (c[0].abs() - 1.01 * terms) * (1.0 - 1e-9);
    // The margins are relative: far from the subnormals, where rounding errors are absolute,
    // and finite (an infinite head has no binade).
    if head_low.is_nan() || head_low < 1e-290 || head_low == f64::INFINITY {
        return false;
    }
    // 2ᵉ ≤ head_low < 2ᵉ⁺¹.
    let mut power = 1.0;
    while power > head_low {
        power *= 0.5;
    }
    while 2.0 * power <= head_low {
        power *= 2.0;
    }
    let quarter_ulp = power * (1.0 / 18_014_398_509_481_984.0); // 2ᵉ⁻⁵⁴
    let tail_high = 1.01 * x2 * x2 * (c[4].abs() + c[5].abs() * x + c[6].abs() * x2);
    tail_high < quarter_ulp
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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

    /// sin √x/√x = Σ (−1)ᵏxᵏ/(2k+1)!: the tail fits under a quarter ulp up to x ≈ 1.78e-3.
    const SINE: [f64; 7] = {
        let mut c = [1.0; 7];
        let mut k = 1;
        while k < 7 {
            c[k] = -c[k - 1] / ((2 * k) * (2 * k + 1)) as f64;
            k += 1;
        }
        c
    };

    #[test]
    fn the_bound_matches_a_hand_computation() {
        // |h| ≥ 1 − 0.1667·X − …, so 2ᵉ = 0.5 and the quarter ulp is 2⁻⁵⁵ ≈ 2.8e-17; the tail
        // 1.01·2.756e-6·X⁴ reaches it at X ≈ 1.78e-3.
        let below = Series::new(SINE).head_alone_below;
        assert!((1.77e-3..1.79e-3).contains(&below), "{below}");
        // A series whose head can vanish, is not finite or is near the subnormals never drops
        // its tail.
        let never = |c: [f64; 7]| Series::new(c).head_alone_below == 0.0;
        assert!(never([0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]));
        assert!(never([f64::NAN; 7]));
        assert!(never([f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert!(never([1e-300, 0.0, 0.0, 0.0, 1e-300, 0.0, 0.0]));
    }

    #[test]
    fn near_the_threshold_the_short_sum_is_the_full_one_bit_for_bit() {
        let series = Series::new(SINE);
        let below = series.head_alone_below;
        // Within twice the threshold the short sum does differ: the bound is close to tight.
        let differs = (1..=1000).any(|k| {
            let x = below * (1.0 + f64::from(k) / 1000.0);
            head(&SINE, x) != polynomial(&SINE, x)
        });
        assert!(differs);
        for k in 0..=100_000 {
            let x = below * (1.0 - f64::from(k) / 100_000.0);
            for x in [x, -x, f64::from_bits(x.to_bits().saturating_sub(1))] {
                assert_eq!(
                    series.at(x).to_bits(),
                    polynomial(&SINE, x).to_bits(),
                    "x = {x:e}"
                );
            }
        }
    }

    #[test]
    fn non_finite_arguments_take_the_full_sum() {
        let series = Series::new(SINE);
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(series.at(x).to_bits(), polynomial(&SINE, x).to_bits());
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// Any coefficients of either sign and magnitude, arguments below the threshold and
        /// anywhere up to 1: the same bits as the full sum.
        #[test]
        fn the_short_sum_is_the_full_one_bit_for_bit(
            c in prop::array::uniform7(-1e3f64..1e3),
            scale in -12i32..0,
            unit in -1.0f64..1.0,
        ) {
            let series = Series::new(c);
            for x in [unit * series.head_alone_below, unit * 10f64.powi(scale)] {
                prop_assert_eq!(series.at(x).to_bits(), polynomial(&c, x).to_bits());
            }
        }
    }
}
