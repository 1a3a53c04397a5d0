//! Euler opacity `α = σΔ` beside the exponential `α = 1 − e^(−σΔ)`, on the CPU.
//!
//! The renderer never uses Euler opacity (`shaders/optics.glsl` computes the exponential); it is
//! shown here as the unstable scheme of `NUMERICS.md`: O(Δ) even on a homogeneous slab, and for
//! `σΔ > 1` an opacity above 1 and a negative transmittance.

use serde::Serialize;

/// Steps across the slab of the table: odd, so that a negative per-step transmittance gives a
/// negative slab transmittance.
pub const EULER_STEPS: u32 = 7;

/// One optical depth per step, both schemes, over a homogeneous slab of `EULER_STEPS` steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SchemeRow {
    /// `x = σΔ`, the optical depth of one step.
    pub optical_depth: f64,
    /// Euler's opacity of one step, `x`.
    pub euler_alpha: f64,
    /// The exponential opacity of one step, `−expm1(−x)`.
    pub exponential_alpha: f64,
    /// Slab transmittance by Euler, `(1 − x)^N`.
    pub euler_transmittance: f64,
    /// Slab transmittance by the exponential scheme, `Π (1 − α)` computed as `exp(−N x)`.
    pub exponential_transmittance: f64,
    /// The exact slab transmittance `e^(−N x)`.
    pub exact_transmittance: f64,
    /// Slab colour (c = 1, black background) by Euler: `Σ T_i x`, which can leave `[0, 1]`.
    pub euler_color: f64,
    /// Slab colour by the exponential scheme: `Σ T_i α`.
    pub exponential_color: f64,
    /// Exact slab colour `1 − e^(−N x)`.
    pub exact_color: f64,
}

impl SchemeRow {
    /// The row for per-step optical depth `x`.
    pub fn new(x: f64) -> Self {
        let n = EULER_STEPS;
        let alpha = -(-x).exp_m1();
        let (mut te, mut ce) = (1.0f64, 0.0f64);
        let (mut tx, mut cx) = (1.0f64, 0.0f64);
        for i in 0..n {
            ce += te * x;
            te *= 1.0 - x;
            cx += tx * alpha;
            // Positions from the index (T_i = e^(−i x)), as the GPU's compensated update does.
            tx = (-(x * (i + 1) as f64)).exp();
        }
        let exact = (-(x * n as f64)).exp();
        Self {
            optical_depth: x,
            euler_alpha: x,
            exponential_alpha: alpha,
            euler_transmittance: te,
            exponential_transmittance: tx,
            exact_transmittance: exact,
            euler_color: ce,
            exponential_color: cx,
            exact_color: -(-(x * n as f64)).exp_m1(),
        }
    }

    /// Euler leaves the physical range here: `α > 1`, `T < 0` or colour outside `[0, 1]`.
    pub fn euler_unstable(&self) -> bool {
        self.euler_alpha > 1.0
            || self.euler_transmittance < 0.0
            || !(0.0..=1.0).contains(&self.euler_color)
            || !self.euler_transmittance.is_finite()
    }

    /// Largest error of the exponential scheme (transmittance and colour).
    pub fn exponential_error(&self) -> f64 {
        (self.exponential_transmittance - self.exact_transmittance)
            .abs()
            .max((self.exponential_color - self.exact_color).abs())
    }

    /// Largest error of Euler (transmittance and colour).
    pub fn euler_error(&self) -> f64 {
        (self.euler_transmittance - self.exact_transmittance).abs().max((self.euler_color - self.exact_color).abs())
    }
}

/// The table for σΔ from 1e-6 to 100.
pub fn euler_table() -> Vec<SchemeRow> {
    [1e-6, 1e-3, 0.1, 0.5, 1.0, 1.5, 2.0, 3.0, 10.0, 100.0].into_iter().map(SchemeRow::new).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_breaks_above_one_and_the_exponential_never_does() {
        for row in euler_table() {
            assert!(row.exponential_error() < 1e-14, "{row:?}");
            assert!((0.0..=1.0).contains(&row.exponential_alpha));
            assert_eq!(row.euler_unstable(), row.optical_depth > 1.0, "{row:?}");
        }
        let stiff = SchemeRow::new(3.0);
        assert!(stiff.euler_transmittance < 0.0 && stiff.euler_alpha > 1.0);
    }
}
