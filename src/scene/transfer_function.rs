//! Piecewise-linear transfer functions: scalar value → (colour, extinction).
//!
//! The optical model is emission–absorption with associated colour (Max 1995): a sample of
//! scalar `v` has extinction `σ(v)` per world unit and colour `c(v)`, and emits `σ(v)·c(v)`.
//! Control points are written in the data's own units (Hounsfield for CT). Outside the first and
//! last point the function is clamped.
//!
//! Between points, colour is always linear. Opacity is linear in one of two quantities:
//!
//! - [`Interpolation::Extinction`]: σ itself is linear (the form the reference integrates
//!   exactly and the closed forms of `NUMERICS.md` assume);
//! - [`Interpolation::Opacity`]: the opacity `a` per `unit_distance` is linear, as in VTK and in
//!   the `tf/*.json` files of the shared data, and `σ = −ln(1 − a) / unit_distance`.
//!
//! `a = 1` is an opaque surface: σ = +∞ exactly at that point. Evaluation never produces NaN;
//! lookup tables store σ clamped to [`SIGMA_MAX`], which is opaque after any step longer than
//! 1e-28 world units.

use crate::error::{Error, Result};

/// The largest extinction written to a lookup table, standing in for +∞ (shaders must not rely
/// on infinities; SPIR-V does not promise IEEE behaviour for them).
pub const SIGMA_MAX: f32 = 1.0e30;

/// One control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlPoint {
    /// Scalar value, in data units.
    pub value: f64,
    /// Colour (linear RGB, non-negative; values above 1 mean brighter emission).
    pub color: [f64; 3],
    /// Extinction per world unit, `0 ..= +∞`.
    pub extinction: f64,
}

/// What is linear between control points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Interpolation {
    /// σ is linear between points.
    Extinction,
    /// The opacity per `unit_distance` is linear between points.
    Opacity {
        /// The distance the opacities refer to, in world units.
        unit_distance: f64,
    },
}

/// A transfer function.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    points: Vec<ControlPoint>,
    interpolation: Interpolation,
}

/// Converts an opacity `a` over `unit_distance` to extinction per world unit:
/// `σ = −ln(1 − a) / unit_distance`; `a = 1` gives `+∞`.
pub fn opacity_to_extinction(opacity: f64, unit_distance: f64) -> Result<f64> {
    if !(0.0..=1.0).contains(&opacity) {
        return Err(Error::InvalidTransferFunction(format!("opacity {opacity} is outside [0, 1]")));
    }
    check_unit_distance(unit_distance)?;
    if opacity == 1.0 {
        return Ok(f64::INFINITY);
    }
    Ok(-(-opacity).ln_1p() / unit_distance)
}

/// The inverse of [`opacity_to_extinction`]: `a = 1 − exp(−σ·unit_distance)`.
pub fn extinction_to_opacity(extinction: f64, unit_distance: f64) -> f64 {
    if extinction == f64::INFINITY {
        1.0
    } else {
        -(-extinction * unit_distance).exp_m1()
    }
}

fn check_unit_distance(unit_distance: f64) -> Result<()> {
    if !(unit_distance.is_finite() && unit_distance > 0.0) {
        return Err(Error::InvalidTransferFunction(format!(
            "unit distance {unit_distance} must be finite and positive"
        )));
    }
    Ok(())
}

impl TransferFunction {
    /// A transfer function whose extinction is linear between points.
    pub fn from_extinction(points: Vec<ControlPoint>) -> Result<Self> {
        Self::new(points, Interpolation::Extinction)
    }

    /// A transfer function from `(value, [r, g, b], opacity per unit_distance)` points, opacity
    /// linear between them (the VTK convention).
    pub fn from_opacity(points: &[(f64, [f64; 3], f64)], unit_distance: f64) -> Result<Self> {
        check_unit_distance(unit_distance)?;
        let points = points
            .iter()
            .map(|&(value, color, opacity)| {
                Ok(ControlPoint { value, color, extinction: opacity_to_extinction(opacity, unit_distance)? })
            })
            .collect::<Result<Vec<_>>>()?;
        Self::new(points, Interpolation::Opacity { unit_distance })
    }

    /// Separate colour and opacity functions, VTK's convention: `color` maps value → rgb,
    /// `opacity` maps value → opacity per `unit_distance`, each linear between its points and
    /// clamped outside them. They are merged into control points at the union of both lists'
    /// values (opacity linear between them), which reproduces both functions exactly; a step in
    /// either (two points at one value) becomes a step of the merged function.
    ///
    /// Errors name the list and the point ("opacity point 3: value 0.7 is below the previous 0.9").
    pub fn from_color_and_opacity(
        color: &[(f64, [f64; 3])],
        opacity: &[(f64, f64)],
        unit_distance: f64,
    ) -> Result<Self> {
        merge_color_and_opacity(color, opacity, unit_distance, "color", "opacity")
    }

    /// A transfer function from points and an interpolation rule. Points must be in
    /// non-decreasing order of value; two points at the same value make a step.
    pub fn new(points: Vec<ControlPoint>, interpolation: Interpolation) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::InvalidTransferFunction("no control points".into()));
        }
        if let Interpolation::Opacity { unit_distance } = interpolation {
            check_unit_distance(unit_distance)?;
        }
        for (i, p) in points.iter().enumerate() {
            if !p.value.is_finite() {
                return Err(Error::InvalidTransferFunction(format!("point {i} has value {}", p.value)));
            }
            // The lookup table holds colours in f32.
            if p.color.iter().any(|&c| !(crate::scene::fits_f32(c) && c >= 0.0)) {
                return Err(Error::InvalidTransferFunction(format!(
                    "point {i} has colour {:?}; components must be finite in f32 (at most 3.4e38) and non-negative",
                    p.color
                )));
            }
            if p.extinction.is_nan() || p.extinction < 0.0 {
                return Err(Error::InvalidTransferFunction(format!(
                    "point {i} has extinction {}; it must be in [0, +inf]",
                    p.extinction
                )));
            }
            if i > 0 && p.value < points[i - 1].value {
                return Err(Error::InvalidTransferFunction(format!(
                    "point {i} (value {}) comes before point {} (value {}): values must not decrease",
                    p.value,
                    i - 1,
                    points[i - 1].value
                )));
            }
        }
        Ok(Self { points, interpolation })
    }

    /// A single colour and extinction everywhere.
    pub fn constant(color: [f64; 3], extinction: f64) -> Result<Self> {
        Self::from_extinction(vec![ControlPoint { value: 0.0, color, extinction }])
    }

    /// The control points.
    pub fn points(&self) -> &[ControlPoint] {
        &self.points
    }

    /// The interpolation rule.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// The values of the control points: where σ(v) and c(v) have kinks or steps.
    pub fn knots(&self) -> impl Iterator<Item = f64> + '_ {
        self.points.iter().map(|p| p.value)
    }

    /// `(first, last)` control-point value: the range over which the function varies.
    pub fn domain(&self) -> (f64, f64) {
        (self.points[0].value, self.points[self.points.len() - 1].value)
    }

    /// The segment holding `value` and the weight of its right end, for clamped evaluation.
    /// At a step (two points at one value), the right-hand side wins.
    fn locate(&self, value: f64) -> (usize, usize, f64) {
        let n = self.points.len();
        if value.is_nan() || value <= self.points[0].value {
            // A NaN scalar cannot come from a validated volume; treat it as the first point
            // rather than propagate NaN into pixels.
            let first_after = self.points.iter().rposition(|p| p.value == self.points[0].value).unwrap_or(0);
            return (first_after, first_after, 0.0);
        }
        if value >= self.points[n - 1].value {
            return (n - 1, n - 1, 0.0);
        }
        // First point strictly above value; the one before is at or below.
        let hi = self.points.partition_point(|p| p.value <= value);
        let lo = hi - 1;
        let (a, b) = (self.points[lo].value, self.points[hi].value);
        (lo, hi, (value - a) / (b - a))
    }

    /// Colour at `value`.
    pub fn color_at(&self, value: f64) -> [f64; 3] {
        let (lo, hi, w) = self.locate(value);
        let (a, b) = (self.points[lo].color, self.points[hi].color);
        [a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w, a[2] + (b[2] - a[2]) * w]
    }

    /// Extinction per world unit at `value`, possibly `+∞`, never NaN.
    pub fn extinction_at(&self, value: f64) -> f64 {
        let (lo, hi, w) = self.locate(value);
        let (a, b) = (self.points[lo].extinction, self.points[hi].extinction);
        if w == 0.0 {
            return a;
        }
        if w == 1.0 {
            return b;
        }
        match self.interpolation {
            Interpolation::Extinction => {
                // ∞ at either end makes the whole open segment ∞ (no ∞·0 products).
                if a == f64::INFINITY || b == f64::INFINITY {
                    f64::INFINITY
                } else {
                    a + (b - a) * w
                }
            }
            Interpolation::Opacity { unit_distance } => {
                let oa = extinction_to_opacity(a, unit_distance);
                let ob = extinction_to_opacity(b, unit_distance);
                let opacity = oa + (ob - oa) * w;
                if opacity >= 1.0 {
                    f64::INFINITY
                } else {
                    -(-opacity).ln_1p() / unit_distance
                }
            }
        }
    }

    /// `(colour, extinction)` at `value`.
    pub fn evaluate(&self, value: f64) -> ([f64; 3], f64) {
        (self.color_at(value), self.extinction_at(value))
    }

    /// The value a lookup-table entry `i` of `resolution` entries stands for: entry 0 is the
    /// first control point, entry `resolution − 1` the last.
    pub fn lookup_table_value(&self, i: u32, resolution: u32) -> f64 {
        let (lo, hi) = self.domain();
        if resolution <= 1 {
            return lo;
        }
        lo + (hi - lo) * (i as f64 / (resolution - 1) as f64)
    }

    /// Samples the function into `resolution` RGBA entries: colour in RGB, extinction (clamped to
    /// [`SIGMA_MAX`]) in A. A linear filter between entries reproduces the function exactly when
    /// every control point falls on an entry and interpolation is by extinction.
    pub fn lookup_table(&self, resolution: u32) -> Result<Vec<[f32; 4]>> {
        if resolution == 0 {
            return Err(Error::InvalidTransferFunction("lookup table resolution is 0".into()));
        }
        Ok((0..resolution)
            .map(|i| {
                let (c, s) = self.evaluate(self.lookup_table_value(i, resolution));
                [c[0] as f32, c[1] as f32, c[2] as f32, (s.min(SIGMA_MAX as f64)) as f32]
            })
            .collect())
    }

    /// Largest colour component anywhere (bounds the error of early termination).
    pub fn max_color(&self) -> f64 {
        self.points.iter().flat_map(|p| p.color).fold(0.0, f64::max)
    }
}

/// A piecewise-linear function of the value, clamped outside its points; two points at one
/// value make a step (the left limit is the first of them, the right limit the last).
struct Piecewise<'a, const N: usize> {
    xs: Vec<f64>,
    ys: &'a [[f64; N]],
}

impl<const N: usize> Piecewise<'_, N> {
    fn lerp(&self, i: usize, x: f64) -> [f64; N] {
        let (a, b) = (self.ys[i], self.ys[i + 1]);
        let w = (x - self.xs[i]) / (self.xs[i + 1] - self.xs[i]);
        std::array::from_fn(|k| a[k] + (b[k] - a[k]) * w)
    }

    /// The limit from the right (the value the function takes at `x`).
    fn right(&self, x: f64) -> [f64; N] {
        let n = self.xs.len();
        if x < self.xs[0] {
            return self.ys[0];
        }
        // The last point at or below x.
        let i = self.xs.partition_point(|&p| p <= x) - 1;
        if self.xs[i] == x || i == n - 1 {
            self.ys[i]
        } else {
            self.lerp(i, x)
        }
    }

    /// The limit from the left.
    fn left(&self, x: f64) -> [f64; N] {
        let n = self.xs.len();
        if x > self.xs[n - 1] {
            return self.ys[n - 1];
        }
        // The first point at or above x.
        let i = self.xs.partition_point(|&p| p < x);
        if self.xs[i] == x || i == 0 {
            self.ys[i]
        } else {
            self.lerp(i - 1, x)
        }
    }
}

/// Checks that a list's values are finite and non-decreasing, naming `key` and the point.
fn check_abscissas(xs: &[f64], key: &str) -> Result<()> {
    if xs.is_empty() {
        return Err(Error::InvalidTransferFunction(format!("`{key}` has no points")));
    }
    for (i, &x) in xs.iter().enumerate() {
        if !x.is_finite() {
            return Err(Error::InvalidTransferFunction(format!("{key} point {i}: value {x} is not finite")));
        }
        if i > 0 && x < xs[i - 1] {
            return Err(Error::InvalidTransferFunction(format!(
                "{key} point {i}: value {x} is below the previous {}",
                xs[i - 1]
            )));
        }
    }
    Ok(())
}

/// [`TransferFunction::from_color_and_opacity`] with the lists' names for the errors (a
/// ParaView file calls them `RGBPoints` and `Points`).
pub(crate) fn merge_color_and_opacity(
    color: &[(f64, [f64; 3])],
    opacity: &[(f64, f64)],
    unit_distance: f64,
    color_key: &str,
    opacity_key: &str,
) -> Result<TransferFunction> {
    check_unit_distance(unit_distance)?;
    let cx: Vec<f64> = color.iter().map(|p| p.0).collect();
    let ox: Vec<f64> = opacity.iter().map(|p| p.0).collect();
    check_abscissas(&cx, color_key)?;
    check_abscissas(&ox, opacity_key)?;
    for (i, (_, c)) in color.iter().enumerate() {
        if c.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
            return Err(Error::InvalidTransferFunction(format!(
                "{color_key} point {i}: colour {c:?} must be finite and non-negative"
            )));
        }
    }
    for (i, &(_, a)) in opacity.iter().enumerate() {
        if !(0.0..=1.0).contains(&a) {
            return Err(Error::InvalidTransferFunction(format!(
                "{opacity_key} point {i}: opacity {a} is outside [0, 1]"
            )));
        }
    }
    let cy: Vec<[f64; 3]> = color.iter().map(|p| p.1).collect();
    let oy: Vec<[f64; 1]> = opacity.iter().map(|p| [p.1]).collect();
    let cf = Piecewise { xs: cx.clone(), ys: &cy };
    let of = Piecewise { xs: ox.clone(), ys: &oy };
    let mut knots: Vec<f64> = cx.into_iter().chain(ox).collect();
    knots.sort_by(f64::total_cmp);
    knots.dedup();
    let mut points = Vec::with_capacity(knots.len());
    for x in knots {
        let (cl, cr) = (cf.left(x), cf.right(x));
        let (ol, or) = (of.left(x)[0], of.right(x)[0]);
        if cl != cr || ol != or {
            points.push((x, cl, ol));
        }
        points.push((x, cr, or));
    }
    TransferFunction::from_opacity(&points, unit_distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cp(value: f64, c: f64, extinction: f64) -> ControlPoint {
        ControlPoint { value, color: [c; 3], extinction }
    }

    /// The lookup table holds colours in f32: 1e39 would be an infinity there.
    #[test]
    fn colours_beyond_f32_are_refused() {
        let err =
            TransferFunction::from_extinction(vec![cp(0.0, 1e39, 1.0), cp(1.0, 1.0, 1.0)]).unwrap_err().to_string();
        assert!(err.contains("point 0 has colour") && err.contains("f32"), "{err}");
        assert!(TransferFunction::from_extinction(vec![cp(0.0, 1e38, 1.0)]).is_ok());
    }

    #[test]
    fn opacity_conversion() {
        assert_eq!(opacity_to_extinction(0.0, 1.0).unwrap(), 0.0);
        assert_eq!(opacity_to_extinction(1.0, 1.0).unwrap(), f64::INFINITY);
        let s = opacity_to_extinction(0.5, 2.0).unwrap();
        assert!((s - std::f64::consts::LN_2 / 2.0).abs() < 1e-15);
        assert!((extinction_to_opacity(s, 2.0) - 0.5).abs() < 1e-15);
        // Tiny opacities keep their digits (ln_1p, not ln(1 - a)).
        let tiny = opacity_to_extinction(1e-12, 1.0).unwrap();
        assert!((tiny / 1e-12 - 1.0).abs() < 1e-11);
        assert!(opacity_to_extinction(1.5, 1.0).is_err());
        assert!(opacity_to_extinction(-0.1, 1.0).is_err());
        assert!(opacity_to_extinction(0.5, 0.0).is_err());
    }

    #[test]
    fn linear_extinction_and_clamping() {
        let tf = TransferFunction::from_extinction(vec![cp(0.0, 0.0, 0.0), cp(10.0, 1.0, 4.0)]).unwrap();
        assert_eq!(tf.extinction_at(-5.0), 0.0);
        assert_eq!(tf.extinction_at(2.5), 1.0);
        assert_eq!(tf.color_at(5.0), [0.5; 3]);
        assert_eq!(tf.extinction_at(99.0), 4.0);
    }

    #[test]
    fn opaque_points_never_nan() {
        let tf = TransferFunction::from_opacity(&[(0.0, [1.0; 3], 0.0), (1.0, [1.0; 3], 1.0)], 1.0).unwrap();
        assert_eq!(tf.extinction_at(1.0), f64::INFINITY);
        let mid = tf.extinction_at(0.5);
        assert!((mid - std::f64::consts::LN_2).abs() < 1e-15, "{mid}");
        for i in 0..=100 {
            assert!(!tf.extinction_at(i as f64 / 100.0).is_nan());
        }
        let lut = tf.lookup_table(5).unwrap();
        assert_eq!(lut[4][3], SIGMA_MAX);
        assert!(lut.iter().all(|e| e.iter().all(|x| x.is_finite())));
        let by_extinction =
            TransferFunction::from_extinction(vec![cp(0.0, 1.0, 1.0), cp(1.0, 1.0, f64::INFINITY)]).unwrap();
        assert_eq!(by_extinction.extinction_at(0.5), f64::INFINITY);
        assert_eq!(by_extinction.extinction_at(0.0), 1.0);
    }

    #[test]
    fn steps_take_the_right_side() {
        let tf = TransferFunction::from_extinction(vec![
            cp(0.0, 0.0, 0.0),
            cp(0.5, 0.0, 0.0),
            cp(0.5, 1.0, 7.0),
            cp(1.0, 1.0, 7.0),
        ])
        .unwrap();
        assert_eq!(tf.extinction_at(0.4999), 0.0);
        assert_eq!(tf.extinction_at(0.5), 7.0);
        assert_eq!(tf.extinction_at(0.75), 7.0);
    }

    #[test]
    fn rejects_malformed_points() {
        assert!(TransferFunction::from_extinction(vec![]).is_err());
        assert!(TransferFunction::from_extinction(vec![cp(1.0, 0.0, 0.0), cp(0.0, 0.0, 0.0)]).is_err());
        assert!(TransferFunction::from_extinction(vec![cp(f64::NAN, 0.0, 0.0)]).is_err());
        assert!(TransferFunction::from_extinction(vec![cp(0.0, -1.0, 0.0)]).is_err());
        assert!(TransferFunction::from_extinction(vec![cp(0.0, 0.0, f64::NAN)]).is_err());
    }

    #[test]
    fn lookup_table_hits_control_points() {
        let tf = TransferFunction::from_extinction(vec![cp(-1000.0, 0.0, 0.0), cp(1000.0, 1.0, 2.0)]).unwrap();
        let lut = tf.lookup_table(3).unwrap();
        assert_eq!(lut[0], [0.0, 0.0, 0.0, 0.0]);
        assert_eq!(lut[1], [0.5, 0.5, 0.5, 1.0]);
        assert_eq!(lut[2], [1.0, 1.0, 1.0, 2.0]);
        let constant = TransferFunction::constant([0.8; 3], 3.0).unwrap();
        assert_eq!(constant.lookup_table(2).unwrap()[1][3], 3.0);
    }

    #[test]
    fn separate_color_and_opacity_merge_exactly() {
        let color = [(0.0, [0.0, 0.0, 1.0]), (10.0, [1.0, 0.0, 0.0])];
        let opacity = [(2.0, 0.0), (4.0, 0.5), (4.0, 0.8), (8.0, 0.2)];
        let tf = TransferFunction::from_color_and_opacity(&color, &opacity, 2.0).unwrap();
        let values: Vec<f64> = tf.knots().collect();
        assert_eq!(values, [0.0, 2.0, 4.0, 4.0, 8.0, 10.0]);
        assert_eq!(tf.interpolation(), Interpolation::Opacity { unit_distance: 2.0 });
        // Both functions are reproduced everywhere, clamped outside their points.
        let colour = |v: f64| {
            let w = (v / 10.0).clamp(0.0, 1.0);
            [w, 0.0, 1.0 - w]
        };
        let alpha = |v: f64| match v {
            v if v < 2.0 => 0.0,
            v if v < 4.0 => 0.25 * (v - 2.0),
            v if v <= 8.0 => 0.8 - 0.15 * (v - 4.0),
            _ => 0.2,
        };
        for i in -20..=140 {
            let v = i as f64 / 10.0;
            let (c, s) = tf.evaluate(v);
            let want = colour(v);
            assert!((0..3).all(|k| (c[k] - want[k]).abs() < 1e-12), "{v}: {c:?} vs {want:?}");
            let a = extinction_to_opacity(s, 2.0);
            assert!((a - alpha(v)).abs() < 1e-12, "{v}: {a} vs {}", alpha(v));
        }
        // The step at 4 takes the right-hand side, its left limit is 0.5.
        assert!((extinction_to_opacity(tf.extinction_at(3.999_999), 2.0) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn separate_functions_name_the_list_and_point() {
        let color = [(0.0, [0.0; 3]), (1.0, [1.0; 3])];
        type Case<'a> = (&'a [(f64, [f64; 3])], &'a [(f64, f64)], &'a str);
        let cases: [Case; 6] = [
            (
                &color,
                &[(0.0, 0.0), (0.9, 0.1), (0.95, 0.2), (0.7, 0.3)],
                "opacity point 3: value 0.7 is below the previous 0.95",
            ),
            (&color, &[(0.0, 1.5)], "opacity point 0: opacity 1.5 is outside [0, 1]"),
            (&[(1.0, [0.0; 3]), (0.5, [0.0; 3])], &[(0.0, 0.0)], "color point 1: value 0.5 is below the previous 1"),
            (&[(0.0, [0.0, -1.0, 0.0])], &[(0.0, 0.0)], "color point 0: colour"),
            (&[], &[(0.0, 0.0)], "`color` has no points"),
            (&color, &[(f64::NAN, 0.0)], "opacity point 0: value NaN is not finite"),
        ];
        for (c, o, want) in cases {
            let e = TransferFunction::from_color_and_opacity(c, o, 1.0).unwrap_err().to_string();
            assert!(e.contains(want), "`{e}` does not mention `{want}`");
        }
    }
}
