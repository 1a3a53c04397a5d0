//! Adaptive Gauss–Kronrod integration of one smooth piece of a ray, composed front to back.
//!
//! On a piece `[a, b]` where the extinction σ(t) and colour c(t) are smooth, the reference
//! needs the optical depth `τ = ∫ σ dt` and the emission `E = ∫ σ c exp(−τ(a, t)) dt`. Both come
//! from one 15-point Kronrod rule per interval (Piessens et al., *QUADPACK*, 1983; nodes and
//! weights from `qk15.f`), with the embedded 7-point Gauss rule as error estimate:
//!
//! - `τ(u, v) = (h/2) Σ w_i σ_i`, `h = v − u`;
//! - `τ(u, x_i)` at every node from the same samples: the integral from `u` to `x_i` of the
//!   degree-14 polynomial through the 15 samples (a spectral integration matrix, see
//!   [`integration_matrix`]), so no nested quadrature is needed;
//! - `E(u, v) = c_u · (1 − e^(−τ(u,v))) + (h/2) Σ w_i σ_i (c_i − c_u) e^(−τ(u,x_i))`, an exact
//!   identity for any constant `c_u`, here the colour at `u`. The first term is evaluated in
//!   closed form (`−expm1`), so a constant colour is integrated exactly whatever σ is, and for
//!   stiff σ (σh ≫ 1) the quadrature term is small (`O(|c'|/σ)`) because `c − c_u` vanishes
//!   where the weight `σ e^(−τ)` concentrates.
//!
//! Intervals are bisected depth-first, front first, and accepted ones are composed exactly into
//! the ray's running sums (`C += T·E`, `τ_ray += τ`, `T = exp(−τ_ray)`), so the error test can
//! weigh each interval by the transmittance in front of it: an interval behind an opaque layer
//! needs no resolution of its emission, and the composition stays exact.

use std::sync::OnceLock;

/// Kronrod abscissae on `[−1, 1]`, left to right (QUADPACK `qk15`), with the published digits.
#[allow(clippy::excessive_precision)]
const XGK: [f64; 8] = [
    0.991_455_371_120_812_639_206_854_697_526_329,
    0.949_107_912_342_758_524_526_189_684_047_851,
    0.864_864_423_359_769_072_789_712_788_640_926,
    0.741_531_185_599_394_439_863_864_773_280_788,
    0.586_087_235_467_691_130_294_144_845_693_013,
    0.405_845_151_377_397_166_906_606_412_076_961,
    0.207_784_955_007_898_467_600_689_403_773_245,
    0.0,
];

/// Kronrod weights matching [`XGK`].
#[allow(clippy::excessive_precision)]
const WGK: [f64; 8] = [
    0.022_935_322_010_529_224_963_732_008_058_970,
    0.063_092_092_629_978_553_290_700_663_189_204,
    0.104_790_010_322_250_183_839_876_322_541_518,
    0.140_653_259_715_525_918_745_189_590_510_238,
    0.169_004_726_639_267_902_826_583_426_598_550,
    0.190_350_578_064_785_409_913_256_402_421_014,
    0.204_432_940_075_298_892_414_161_999_234_649,
    0.209_482_141_084_727_828_012_999_174_891_714,
];

/// Gauss weights for the abscissae `XGK[1], XGK[3], XGK[5], XGK[7]`.
#[allow(clippy::excessive_precision)]
const WG: [f64; 4] = [
    0.129_484_966_168_869_693_270_611_432_679_082,
    0.279_705_391_489_276_667_901_467_771_423_780,
    0.381_830_050_505_118_944_950_369_775_488_975,
    0.417_959_183_673_469_387_755_102_040_816_327,
];

/// Number of Kronrod nodes.
pub(crate) const NODES: usize = 15;

/// The 15 Kronrod nodes on `[−1, 1]`, ascending.
pub(crate) fn nodes() -> [f64; NODES] {
    let mut x = [0.0; NODES];
    for i in 0..8 {
        x[i] = -XGK[i];
        x[NODES - 1 - i] = XGK[i];
    }
    x
}

/// Kronrod weights in the order of [`nodes`].
fn kronrod_weights() -> [f64; NODES] {
    let mut w = [0.0; NODES];
    for i in 0..8 {
        w[i] = WGK[i];
        w[NODES - 1 - i] = WGK[i];
    }
    w
}

/// Gauss weights in the order of [`nodes`] (zero at the Kronrod-only nodes, the even indices).
fn gauss_weights() -> [f64; NODES] {
    let mut w = [0.0; NODES];
    for (j, &g) in WG.iter().enumerate() {
        let i = 2 * j + 1;
        w[i] = g;
        w[NODES - 1 - i] = g;
    }
    w
}

/// Precomputed rule tables.
struct Tables {
    x: [f64; NODES],
    wk: [f64; NODES],
    wg: [f64; NODES],
    /// `w[i][j]`: `∫_{−1}^{x_i} ℓ_j(x) dx`, ℓ_j the Lagrange basis on the nodes.
    w: [[f64; NODES]; NODES],
}

fn tables() -> &'static Tables {
    static TABLES: OnceLock<Tables> = OnceLock::new();
    TABLES.get_or_init(|| {
        let x = nodes();
        Tables { x, wk: kronrod_weights(), wg: gauss_weights(), w: integration_matrix(&x) }
    })
}

/// Legendre polynomials `P_0 ..= P_{NODES}` at `x` (Bonnet's recurrence).
fn legendre(x: f64) -> [f64; NODES + 1] {
    let mut p = [0.0; NODES + 1];
    p[0] = 1.0;
    p[1] = x;
    for j in 1..NODES {
        let jf = j as f64;
        p[j + 1] = ((2.0 * jf + 1.0) * x * p[j] - jf * p[j - 1]) / (jf + 1.0);
    }
    p
}

/// The spectral integration matrix `W = Q V⁻¹` on the nodes `x`: `Σ_j W_ij f(x_j)` is the
/// integral from −1 to `x_i` of the interpolating polynomial of `f`. `V_ij = P_j(x_i)` and
/// `Q_ij = ∫_{−1}^{x_i} P_j = (P_{j+1}(x_i) − P_{j−1}(x_i)) / (2j + 1)` (`x_i + 1` for `j = 0`);
/// the Legendre basis keeps `V` well conditioned. `V` is inverted by Gauss–Jordan elimination
/// with partial pivoting, once.
#[allow(clippy::needless_range_loop)]
pub(crate) fn integration_matrix(x: &[f64; NODES]) -> [[f64; NODES]; NODES] {
    let mut v = [[0.0; NODES]; NODES];
    let mut q = [[0.0; NODES]; NODES];
    for i in 0..NODES {
        let p = legendre(x[i]);
        for j in 0..NODES {
            v[i][j] = p[j];
            q[i][j] = if j == 0 { x[i] + 1.0 } else { (p[j + 1] - p[j - 1]) / (2.0 * j as f64 + 1.0) };
        }
    }
    // Gauss–Jordan: [V | I] → [I | V⁻¹].
    let mut inv = [[0.0; NODES]; NODES];
    for i in 0..NODES {
        inv[i][i] = 1.0;
    }
    for col in 0..NODES {
        let pivot = (col..NODES).fold(col, |best, r| if v[r][col].abs() > v[best][col].abs() { r } else { best });
        v.swap(col, pivot);
        inv.swap(col, pivot);
        let d = v[col][col];
        for j in 0..NODES {
            v[col][j] /= d;
            inv[col][j] /= d;
        }
        for r in 0..NODES {
            if r != col {
                let f = v[r][col];
                if f != 0.0 {
                    for j in 0..NODES {
                        v[r][j] -= f * v[col][j];
                        inv[r][j] -= f * inv[col][j];
                    }
                }
            }
        }
    }
    let mut w = [[0.0; NODES]; NODES];
    for i in 0..NODES {
        for j in 0..NODES {
            w[i][j] = (0..NODES).map(|k| q[i][k] * inv[k][j]).sum();
        }
    }
    w
}

/// Deepest bisection of one piece: 2^-50 of its length is below f64 resolution of t anyway.
const MAX_DEPTH: u32 = 50;

/// Most intervals one piece may use before the integrator accepts what it has (a guard against
/// pathological analytic fields; smooth pieces use one to a few dozen).
const MAX_INTERVALS_PER_PIECE: u64 = 1 << 17;

/// Largest optical depth of an interval on which the rule is trusted to resolve `e^(−τ)` when
/// the colour varies: beyond it every node after the first few sees `e^(−τ) ≈ 0`, and the
/// Kronrod and Gauss sums can agree on a wrong (missing) remainder term.
const MAX_RESOLVED_DEPTH: f64 = 2.0;

/// The running front-to-back sums of one ray.
#[derive(Debug, Clone)]
pub(crate) struct Accumulator {
    /// Emitted colour so far (background not included).
    pub color: [f64; 3],
    /// Optical depth so far (`+∞` once an opaque layer was met).
    pub tau: f64,
    /// Sum of the accepted intervals' error estimates, weighted by their transmittance.
    pub error: f64,
    /// Intervals integrated.
    pub intervals: u64,
    /// False once an interval was accepted without meeting the tolerance.
    pub converged: bool,
}

impl Accumulator {
    pub fn new() -> Self {
        Self { color: [0.0; 3], tau: 0.0, error: 0.0, intervals: 0, converged: true }
    }

    /// `exp(−τ)`: exactly 0 once `τ = ∞` or it underflows.
    pub fn transmittance(&self) -> f64 {
        (-self.tau).exp()
    }

    /// True when nothing behind can change the result any more (`T` is exactly 0 in f64).
    pub fn finished(&self) -> bool {
        self.transmittance() == 0.0
    }

    /// An opaque layer (σ = +∞ over a positive length) whose front has colour `c`: the limit of
    /// `∫ σ c e^(−τ)` is `c` at the front, and nothing behind is seen.
    pub fn add_opaque(&mut self, c: [f64; 3]) {
        let t = self.transmittance();
        for (acc, ci) in self.color.iter_mut().zip(c) {
            *acc += t * ci;
        }
        self.tau = f64::INFINITY;
    }
}

/// One rule application on `[u, v]`.
struct RuleResult {
    tau_k: f64,
    tau_g: f64,
    e_k: [f64; 3],
    e_g: [f64; 3],
    /// `max_i |c_i − c_u|` per channel: how much the colour varies over the interval.
    color_spread: [f64; 3],
}

/// Applies the Kronrod and Gauss rules on `[u, v]`; `None` if a node has σ = +∞ (or the sums
/// overflow), which the caller resolves by bisection.
fn apply_rule(f: &impl Fn(f64) -> (f64, [f64; 3]), u: f64, v: f64, c_ref: [f64; 3]) -> Option<RuleResult> {
    let tb = tables();
    let half = 0.5 * (v - u);
    let centre = 0.5 * (u + v);
    let mut sigma = [0.0; NODES];
    let mut color = [[0.0; 3]; NODES];
    let mut color_spread = [0.0f64; 3];
    for i in 0..NODES {
        let (s, c) = f(centre + half * tb.x[i]);
        if !s.is_finite() {
            return None;
        }
        sigma[i] = s;
        color[i] = c;
        for ch in 0..3 {
            color_spread[ch] = color_spread[ch].max((c[ch] - c_ref[ch]).abs());
        }
    }
    let dot = |w: &[f64; NODES]| -> f64 { w.iter().zip(&sigma).map(|(a, b)| a * b).sum::<f64>() * half };
    let tau_k = dot(&tb.wk);
    let tau_g = dot(&tb.wg);
    if !(tau_k.is_finite() && tau_g.is_finite()) {
        return None;
    }
    let mut e_k = [0.0; 3];
    let mut e_g = [0.0; 3];
    for ch in 0..3 {
        e_k[ch] = c_ref[ch] * -(-tau_k).exp_m1();
        e_g[ch] = c_ref[ch] * -(-tau_g).exp_m1();
    }
    for i in 0..NODES {
        if sigma[i] == 0.0 {
            continue;
        }
        let tau_i = dot(&tb.w[i]);
        let weight = sigma[i] * (-tau_i).exp() * half;
        for ch in 0..3 {
            let d = (color[i][ch] - c_ref[ch]) * weight;
            e_k[ch] += tb.wk[i] * d;
            e_g[ch] += tb.wg[i] * d;
        }
    }
    Some(RuleResult { tau_k, tau_g, e_k, e_g, color_spread })
}

/// What [`integrate_piece`] met.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PieceEnd {
    /// The piece was integrated; the ray goes on.
    Continue,
    /// The ray is hidden (T = 0 exactly): the caller may stop, nothing behind changes the result.
    Hidden,
}

/// Integrates the smooth piece `[a, b]` (local parameter, world units) of a ray into `acc`.
/// `f(t)` gives `(σ, colour)` at `t`; it must be smooth on the open piece (kinks and steps only
/// cost bisections).
///
/// An interval is accepted when, with `T` the transmittance in front of it,
///
/// - `|τ_K − τ_G| ≤ tol · max(τ_K, τ_ref)` — relative, with a floor `τ_ref` = the ray's optical
///   depth in front of the piece plus the piece's own (its first, whole-piece estimate), so
///   that integrable singularities and rounding noise near them (σ → ∞ at an `a = 1` knot) stop
///   the bisection once they no longer matter;
/// - per channel `T |E_K − E_G| ≤ tol · S`, `S` = the emission composed so far plus `T |E_K|`
///   plus the piece's first estimate: relative to what the pixel will hold, so intervals behind
///   dense matter need little work;
/// - when the colour varies on it, its optical depth is at most [`MAX_RESOLVED_DEPTH`] (or the
///   colour variation, weighted by `T`, is below the tolerance).
///
/// Bisection stops at depth 50 or after `2^17` intervals; what is accepted then is flagged in
/// `acc.converged`.
pub(crate) fn integrate_piece(
    f: &impl Fn(f64) -> (f64, [f64; 3]),
    a: f64,
    b: f64,
    tolerance: f64,
    acc: &mut Accumulator,
) -> PieceEnd {
    if b <= a {
        return if acc.finished() { PieceEnd::Hidden } else { PieceEnd::Continue };
    }
    let t_front = acc.transmittance();
    // Floors from the piece's first (whole-interval) estimate, set by the first rule.
    let mut floors: Option<(f64, [f64; 3])> = None;
    let mut intervals = 0u64;
    let mut stack: Vec<(f64, f64, u32)> = vec![(a, b, 0)];
    while let Some((u, v, depth)) = stack.pop() {
        if acc.finished() {
            return PieceEnd::Hidden;
        }
        intervals += 1;
        acc.intervals += 1;
        let m = 0.5 * (u + v);
        let can_split = depth < MAX_DEPTH && m > u && m < v && intervals < MAX_INTERVALS_PER_PIECE;
        let c_ref = f(u).1;
        let Some(r) = apply_rule(f, u, v, c_ref) else {
            if can_split {
                stack.push((m, v, depth + 1));
                stack.push((u, m, depth + 1));
                continue;
            }
            // Resolved down to the front of a σ = ∞ layer.
            acc.add_opaque(c_ref);
            return PieceEnd::Hidden;
        };
        let (tau_floor, e_floor) =
            *floors.get_or_insert_with(|| (acc.tau + r.tau_k, [0, 1, 2].map(|ch| t_front * r.e_k[ch].abs())));
        let t = acc.transmittance();
        let tau_ok = (r.tau_k - r.tau_g).abs() <= tolerance * r.tau_k.max(tau_floor);
        let stiff = r.tau_k > MAX_RESOLVED_DEPTH;
        let mut ok = tau_ok;
        let mut e_err = 0.0f64;
        for (ch, floor) in e_floor.iter().enumerate() {
            let err = t * (r.e_k[ch] - r.e_g[ch]).abs();
            let scale = acc.color[ch] + t * r.e_k[ch].abs() + floor;
            ok &= err <= tolerance * scale;
            ok &= !stiff || t * r.color_spread[ch] <= tolerance * scale;
            e_err = e_err.max(err);
        }
        if ok || !can_split {
            acc.converged &= ok;
            for ch in 0..3 {
                acc.color[ch] += t * r.e_k[ch];
            }
            acc.tau += r.tau_k;
            acc.error += e_err;
        } else {
            stack.push((m, v, depth + 1));
            stack.push((u, m, depth + 1));
        }
    }
    if acc.finished() {
        PieceEnd::Hidden
    } else {
        PieceEnd::Continue
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_integrate_polynomials() {
        let tb = tables();
        // Kronrod is exact to degree 22, Gauss-7 to degree 13.
        for k in 0..=13 {
            let exact = if k % 2 == 0 { 2.0 / (k as f64 + 1.0) } else { 0.0 };
            let gk: f64 = (0..NODES).map(|i| tb.wk[i] * tb.x[i].powi(k)).sum();
            let g: f64 = (0..NODES).map(|i| tb.wg[i] * tb.x[i].powi(k)).sum();
            assert!((gk - exact).abs() < 1e-15 && (g - exact).abs() < 1e-15, "degree {k}: {gk} {g}");
        }
    }

    #[test]
    fn integration_matrix_is_exact_to_degree_14() {
        let tb = tables();
        for k in 0..=14 {
            for i in 0..NODES {
                let x = tb.x[i];
                let exact = (x.powi(k + 1) - (-1.0f64).powi(k + 1)) / (k as f64 + 1.0);
                let got: f64 = (0..NODES).map(|j| tb.w[i][j] * tb.x[j].powi(k)).sum();
                assert!((got - exact).abs() < 2e-14, "degree {k}, node {i}: {got} vs {exact}");
            }
        }
    }

    #[test]
    fn piece_with_constant_colour_is_exact_for_any_stiffness() {
        for sigma in [1e-9, 1.0, 1e3, 1e9] {
            let mut acc = Accumulator::new();
            integrate_piece(&|_| (sigma, [0.5, 0.25, 1.0]), 0.0, 2.0, 1e-10, &mut acc);
            let alpha = -(-2.0 * sigma).exp_m1();
            for (got, c) in acc.color.iter().zip([0.5, 0.25, 1.0]) {
                assert!((got - c * alpha).abs() <= 1e-14 * c * alpha, "{sigma}: {got}");
            }
            assert_eq!(acc.intervals, 1);
        }
    }
}
