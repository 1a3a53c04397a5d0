//! The error function in f64, for the closed forms the reference is checked against.
//!
//! Two classical expansions, each used where it converges fast and without cancellation:
//!
//! - `|x| < 2`: the series of positive terms
//!   `erf(x) = (2/√π) e^(−x²) Σ_{n≥0} 2^n x^(2n+1) / (1·3·5···(2n+1))`
//!   (Abramowitz & Stegun, *Handbook of Mathematical Functions*, 7.1.6);
//! - `|x| ≥ 2`: the continued fraction
//!   `erfc(x) = (e^(−x²)/√π) · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + 2/(x + …)))))`
//!   (A&S 7.1.14), evaluated with the modified Lentz algorithm (Press et al., *Numerical
//!   Recipes*, 3rd ed., §5.2).
//!
//! Both are accurate to a few units in the last place; the unit tests compare them with
//! tabulated values.

use std::f64::consts::PI;

/// `exp(−x²)` without the rounding of `x²` (amplified by `x²` in the exponent): with
/// `x² = p + e` exactly (`e` from a fused multiply-add), `exp(−x²) = exp(−p) · (1 − e)` to
/// second order in the tiny `e`.
fn exp_minus_square(x: f64) -> f64 {
    let p = x * x;
    let e = x.mul_add(x, -p);
    (-p).exp() * (1.0 - e)
}

/// Where the series hands over to the continued fraction.
const SWITCH: f64 = 2.0;

/// The error function `erf(x) = (2/√π) ∫0^x e^(−t²) dt`, odd, in `(−1, 1)`.
pub fn erf(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    let a = x.abs();
    let magnitude = if a < SWITCH { erf_series(a) } else { 1.0 - erfc_continued_fraction(a) };
    magnitude.copysign(x)
}

/// The complementary error function `erfc(x) = 1 − erf(x)`, computed without cancellation for
/// large positive `x` (it keeps its relative accuracy down to the underflow near `x ≈ 26.5`).
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x >= SWITCH {
        erfc_continued_fraction(x)
    } else if x > -SWITCH {
        1.0 - erf(x)
    } else {
        2.0 - erfc_continued_fraction(-x)
    }
}

/// A&S 7.1.6 for `0 ≤ x < 2`: every term is positive, so summing them loses nothing.
fn erf_series(x: f64) -> f64 {
    let x2 = x * x;
    let mut term = x;
    let mut sum = x;
    let mut n = 0.0;
    while n < 500.0 {
        n += 1.0;
        term *= 2.0 * x2 / (2.0 * n + 1.0);
        sum += term;
        if term <= sum * 1e-17 {
            break;
        }
    }
    2.0 / PI.sqrt() * exp_minus_square(x) * sum
}

/// A&S 7.1.14 for `x ≥ 2` by modified Lentz: `erfc(x) = e^(−x²) / (√π · K)` with
/// `K = x + a1/(x + a2/(x + …))`, `a_n = n/2`.
fn erfc_continued_fraction(x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut f = x;
    let mut c = f;
    let mut d = 0.0;
    for n in 1..5000 {
        let a = n as f64 * 0.5;
        d = x + a * d;
        if d.abs() < TINY {
            d = TINY;
        }
        d = 1.0 / d;
        c = x + a / c;
        if c.abs() < TINY {
            c = TINY;
        }
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    exp_minus_square(x) / (PI.sqrt() * f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs()
    }

    #[test]
    fn erf_matches_tabulated_values() {
        // Reference values: C99 libm erf/erfc (correctly rounded to the digits shown), which
        // agree with A&S table 7.1.
        let table = [
            (0.1, 0.1124629160182849),
            (0.5, 0.5204998778130465),
            (1.0, 0.8427007929497149),
            (-1.5, -0.9661051464753108),
            (1.999, 0.9953015566513705),
            (2.0, 0.9953222650189527),
            (3.0, 0.9999779095030014),
        ];
        for (x, expected) in table {
            assert!(close(erf(x), expected, 4e-16), "erf({x}) = {} != {expected}", erf(x));
        }
        assert_eq!(erf(0.0), 0.0);
        assert_eq!(erf(40.0), 1.0);
        assert_eq!(erf(-40.0), -1.0);
        assert!(erf(f64::NAN).is_nan());
    }

    #[test]
    fn erfc_keeps_relative_accuracy_in_the_tail() {
        let table = [
            (0.5, 0.4795001221869535),
            (3.0, 2.2090496998585438e-05),
            (5.0, 1.5374597944280351e-12),
            (10.0, 2.088487583762545e-45),
        ];
        for (x, expected) in table {
            assert!(close(erfc(x), expected, 4e-15), "erfc({x}) = {} != {expected}", erfc(x));
        }
        assert!(close(erfc(-3.0), 2.0 - 2.2090496998585438e-05, 1e-16));
    }

    #[test]
    fn series_and_fraction_agree_at_the_switch() {
        for x in [1.9, 1.99, 1.999_999, 2.0, 2.1] {
            let series = erf_series(x);
            let fraction = 1.0 - erfc_continued_fraction(x);
            assert!(close(series, fraction, 1e-15), "{x}: {series} vs {fraction}");
        }
    }
}
