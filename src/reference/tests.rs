//! Closed-form and convergence tests of the reference and the replay (no GPU).
//!
//! The closed forms are those of `NUMERICS.md`, adapted to the trilinear geometry: a ramp of
//! `n` voxels over `[−1, 1]` is constant in the half voxel (`h/2`, `h = 2/n`) next to each face
//! and linear over the `L' = 2 − h` between the outermost voxel centres.

use glam::DVec3;

use super::*;
use crate::error::Error;
use crate::scene::builtin::{self, GaussianBlob};
use crate::scene::camera::{intersect_box, Camera, Projection, Ray};
use crate::scene::settings::{RenderSettings, StepSize};
use crate::scene::transfer_function::{ControlPoint, TransferFunction};
use crate::scene::volume::Volume;

const BG: [f64; 3] = [0.1, 0.3, 0.7];

fn cp(value: f64, color: [f64; 3], extinction: f64) -> ControlPoint {
    ControlPoint { value, color, extinction }
}

fn ray(origin: DVec3, direction: DVec3) -> Ray {
    Ray { origin, direction: direction.normalize(), t_min: 0.0 }
}

/// Relative difference (absolute where the expected value is 0).
fn rel(got: f64, expected: f64) -> f64 {
    let d = (got - expected).abs();
    if expected == 0.0 {
        d
    } else {
        d / expected.abs()
    }
}

fn max_rel(got: [f64; 3], expected: [f64; 3]) -> f64 {
    (0..3).map(|i| rel(got[i], expected[i])).fold(0.0, f64::max)
}

/// `c (1 − T) + T bg` for a constant colour and total transmittance `T`.
fn constant_colour_answer(c: [f64; 3], t: f64, bg: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| c[i] * (1.0 - t) + t * bg[i])
}

fn box_range(volume: &Volume, r: &Ray) -> (f64, f64) {
    let (lo, hi) = volume.world_box();
    intersect_box(r, lo, hi).expect("test ray hits the box")
}

/// Rays through the box `[−1, 1]³` from several directions, none parallel to an axis.
fn oblique_rays() -> Vec<Ray> {
    vec![
        ray(DVec3::new(-3.0, 0.4, 0.2), DVec3::new(1.0, -0.1, 0.05)),
        ray(DVec3::new(2.0, 2.5, -1.5), DVec3::new(-0.7, -1.0, 0.6)),
        ray(DVec3::new(0.3, -0.2, 4.0), DVec3::new(0.05, 0.02, -1.0)),
        ray(DVec3::new(-2.0, -2.0, -2.0), DVec3::new(1.0, 1.0, 1.0)),
    ]
}

// ---------------------------------------------------------------------------------------------
// Constant slab.

#[test]
fn constant_slab_matches_closed_form_for_all_extinctions() {
    // Box [−1, 1]³ with a different voxel grid per axis, so oblique rays cross many cells.
    let volume = builtin::constant([3, 4, 5], [2.0 / 3.0, 0.5, 0.4], 0.5).unwrap();
    let c = [0.9, 0.5, 0.2];
    let mut rays = oblique_rays();
    rays.push(ray(DVec3::new(0.1, 0.2, -5.0), DVec3::Z));
    let mut worst = 0.0f64;
    for k in -8..=8 {
        let sigma = 10f64.powi(k);
        let tf = TransferFunction::constant(c, sigma).unwrap();
        for r in &rays {
            let (t0, t1) = box_range(&volume, r);
            let got = integrate_ray(&volume, &tf, r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
            let t = (-sigma * (t1 - t0)).exp();
            let expected = constant_colour_answer(c, t, BG);
            worst = worst.max(max_rel(got.color, expected));
            assert!(rel(got.transmittance, t) <= 1e-12, "σ = {sigma}: T {} vs {t}", got.transmittance);
            assert!(got.converged);
        }
    }
    eprintln!("constant_slab_matches_closed_form_for_all_extinctions: measured {:e}", worst);
    assert!(worst <= 1e-12, "worst relative error {worst:e}");

    let opaque = TransferFunction::constant(c, f64::INFINITY).unwrap();
    for r in &rays {
        let (t0, t1) = box_range(&volume, r);
        let got = integrate_ray(&volume, &opaque, r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
        assert_eq!(got.transmittance, 0.0);
        assert_eq!(got.color, c);
    }
}

// ---------------------------------------------------------------------------------------------
// Linear ramps (9 voxels along x over [−1, 1]: values i/8, exact in f32).

const RAMP_N: u32 = 9;

fn ramp() -> Volume {
    builtin::linear_ramp([RAMP_N, 2, 3], [2.0 / RAMP_N as f64, 1.0, 2.0 / 3.0], 0).unwrap()
}

/// Voxel size `h` and the length `L'` between the outermost centres.
fn ramp_geometry() -> (f64, f64) {
    let h = 2.0 / RAMP_N as f64;
    (h, 2.0 - h)
}

/// An axis-parallel ray along +x through the ramp, entering at x = −1 when t = 1.
fn ramp_axis_ray() -> Ray {
    ray(DVec3::new(-2.0, 0.13, -0.21), DVec3::X)
}

/// An oblique ray entering at x = −1 and leaving at x = +1 (through the x faces).
fn ramp_oblique_ray() -> Ray {
    let d = DVec3::new(1.0, 0.2, -0.1).normalize();
    ray(DVec3::new(-1.0, -0.3, 0.2) - d, d)
}

#[test]
fn linear_extinction_on_a_ramp_with_clamped_borders() {
    let volume = ramp();
    let (h, l) = ramp_geometry();
    let c = [0.7, 0.4, 0.95];
    let mut worst = 0.0f64;
    for (s0, s1) in [(0.3, 2.5), (0.0, 40.0), (1e-3, 1e-4), (7.0, 0.0)] {
        let tf = TransferFunction::from_extinction(vec![cp(0.0, c, s0), cp(1.0, c, s1)]).unwrap();
        // τ along x: σ0 over the first half voxel, the mean over L', σ1 over the last half.
        let tau_x = s0 * h / 2.0 + 0.5 * (s0 + s1) * l + s1 * h / 2.0;
        for r in [ramp_axis_ray(), ramp_oblique_ray()] {
            let (t0, t1) = box_range(&volume, &r);
            let tau = tau_x / r.direction.x;
            let got = integrate_ray(&volume, &tf, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
            let expected = constant_colour_answer(c, (-tau).exp(), BG);
            worst = worst.max(max_rel(got.color, expected)).max(rel(got.transmittance, (-tau).exp()));
        }
    }
    eprintln!("linear_extinction_on_a_ramp_with_clamped_borders: measured {:e}", worst);
    assert!(worst <= 1e-9, "worst relative error {worst:e}");
    assert!(worst <= 1e-13, "expected near rounding, got {worst:e}");
}

/// `(1 − Ψ, Ψ − e^(−x))` with `Ψ = (1 − e^(−x))/x`, by their Taylor series for small x.
fn psi_terms(x: f64) -> (f64, f64) {
    if x < 0.1 {
        // 1 − Ψ = Σ_{n≥1} (−1)^{n+1} xⁿ/(n+1)!,  Ψ − e^(−x) = Σ_{n≥1} (−1)^{n+1} n xⁿ/(n+1)!.
        let (mut a, mut b, mut p, mut f) = (0.0, 0.0, 1.0, 1.0);
        for n in 1..25 {
            p *= -x;
            f *= (n + 1) as f64;
            a -= p / f;
            b -= n as f64 * p / f;
        }
        (a, b)
    } else {
        let psi = -(-x).exp_m1() / x;
        (1.0 - psi, psi - (-x).exp())
    }
}

#[test]
fn constant_extinction_with_linear_colour() {
    let volume = ramp();
    let (h, l) = ramp_geometry();
    let (cf, cb) = ([0.9, 0.1, 0.3], [0.2, 0.8, 0.6]);
    let r = ramp_axis_ray();
    // The ramp's interior, between the outermost voxel centres.
    let (x_first, x_last) = (-1.0 + h / 2.0, 1.0 - h / 2.0);
    let (t_first, t_last) = (x_first + 2.0, x_last + 2.0);
    let mut worst = 0.0f64;
    for x in [1e-6, 1e-2, 1.0, 10.0, 1e3, 1e6] {
        let sigma = x / l;
        let tf = TransferFunction::from_extinction(vec![cp(0.0, cf, sigma), cp(1.0, cb, sigma)]).unwrap();
        let (one_minus_psi, psi_minus_t) = psi_terms(x);
        let t_inner = (-x).exp();
        let inner = [0, 1, 2].map(|i| cf[i] * one_minus_psi + cb[i] * psi_minus_t);
        // NUMERICS.md's segment formula, on the interior only.
        let got = integrate_ray(&volume, &tf, &r, t_first, t_last, BG, DEFAULT_TOLERANCE).unwrap();
        let expected = [0, 1, 2].map(|i| inner[i] + t_inner * BG[i]);
        worst = worst.max(max_rel(got.color, expected));
        // The whole box: constant colour cf, then the interior, then cb, composed exactly.
        let t_half = (-sigma * h / 2.0).exp();
        let a_half = -(-sigma * h / 2.0).exp_m1();
        let expected_box = [0, 1, 2].map(|i| {
            let back = cb[i] * a_half + t_half * BG[i];
            cf[i] * a_half + t_half * (inner[i] + t_inner * back)
        });
        let (t0, t1) = box_range(&volume, &r);
        let got = integrate_ray(&volume, &tf, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
        worst = worst.max(max_rel(got.color, expected_box));
    }
    eprintln!("constant_extinction_with_linear_colour: measured {:e}", worst);
    assert!(worst <= 1e-9, "worst relative error {worst:e}");
}

#[test]
fn step_transfer_function_on_a_ramp() {
    let volume = ramp();
    let (h, l) = ramp_geometry();
    let c = [0.3, 0.6, 0.9];
    let s0 = 0.3;
    let step = |sigma: f64| {
        TransferFunction::from_extinction(vec![cp(0.0, c, 0.0), cp(s0, c, 0.0), cp(s0, c, sigma), cp(1.0, c, sigma)])
            .unwrap()
    };
    let mut worst = 0.0f64;
    for sigma in [0.1, 1.0, 7.0, 1e4] {
        let tf = step(sigma);
        // σ from s = s0 (at x_first + s0 L') to the +x face: (1 − s0) L' + h/2.
        let tau_x = sigma * ((1.0 - s0) * l + h / 2.0);
        for r in [ramp_axis_ray(), ramp_oblique_ray()] {
            let (t0, t1) = box_range(&volume, &r);
            let tau = tau_x / r.direction.x;
            let got = integrate_ray(&volume, &tf, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
            worst = worst.max(max_rel(got.color, constant_colour_answer(c, (-tau).exp(), BG)));
        }
    }
    eprintln!("step_transfer_function_on_a_ramp: measured {:e}", worst);
    assert!(worst <= 1e-9, "worst relative error {worst:e}");
    // An opaque step: I = c exactly, T = 0.
    let tf = step(f64::INFINITY);
    for r in [ramp_axis_ray(), ramp_oblique_ray()] {
        let (t0, t1) = box_range(&volume, &r);
        let got = integrate_ray(&volume, &tf, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
        assert_eq!(got.transmittance, 0.0);
        assert_eq!(got.color, c);
    }
}

#[test]
fn opacity_one_at_a_knot_is_an_integrable_singularity() {
    // Opacity linear from 0 to 1 per unit distance u: σ(s) = −ln(1 − s)/u, ∫0^1 σ ds = 1/u.
    let volume = ramp();
    let (h, l) = ramp_geometry();
    let c = [0.5, 0.75, 1.0];
    let u = 0.8;
    let tf = TransferFunction::from_opacity(&[(0.0, c, 0.0), (1.0, c, 1.0)], u).unwrap();
    let r = ramp_axis_ray();
    let (t_first, t_last) = (-1.0 + h / 2.0 + 2.0, 1.0 - h / 2.0 + 2.0);
    let got = integrate_ray(&volume, &tf, &r, t_first, t_last, BG, DEFAULT_TOLERANCE).unwrap();
    let t = (-l / u).exp();
    let err = max_rel(got.color, constant_colour_answer(c, t, BG)).max(rel(got.transmittance, t));
    eprintln!("opacity_one_at_a_knot_is_an_integrable_singularity: measured {:e}", err);
    assert!(err <= 1e-9, "relative error {err:e}");
    // Through the whole box the last half voxel has s = 1: σ = ∞ over a positive length.
    let (t0, t1) = box_range(&volume, &r);
    let got = integrate_ray(&volume, &tf, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
    assert_eq!(got.transmittance, 0.0);
    assert!(max_rel(got.color, c) <= 1e-15, "{:?}", got.color);
}

// ---------------------------------------------------------------------------------------------
// Gaussian blob, analytic field.

/// τ of a Gaussian σ = a·exp(−|p − p0|²/(2 s²)) along `r` over `[t1, t2]` (NUMERICS.md).
fn gaussian_tau(a: f64, blob: &GaussianBlob, r: &Ray, t1: f64, t2: f64) -> f64 {
    let s = blob.sigma;
    let tc = (blob.centre - r.origin).dot(r.direction);
    let b2 = (blob.centre - r.origin - r.direction * tc).length_squared();
    let k = s * std::f64::consts::SQRT_2;
    a * (-b2 / (2.0 * s * s)).exp()
        * s
        * (std::f64::consts::PI / 2.0).sqrt()
        * (erf((t2 - tc) / k) - erf((t1 - tc) / k))
}

#[test]
fn gaussian_blob_matches_erf_closed_form() {
    let blob = GaussianBlob { centre: DVec3::new(0.1, -0.05, 0.02), sigma: 0.2, amplitude: 1.0 };
    let c = [0.8, 0.6, 0.3];
    let (lo, hi) = (DVec3::splat(-1.0), DVec3::splat(1.0));
    let mut rays = oblique_rays();
    rays.push(ray(DVec3::new(-3.0, 0.1, 0.02), DVec3::X)); // through the centre
    rays.push(ray(DVec3::new(0.5, 3.0, 0.3), DVec3::new(0.0, -1.0, 0.0)));
    let mut worst = 0.0f64;
    for k in [0.5, 5.0, 500.0] {
        // σ = k·s on [0, 1], and the blob stays in (0, 1]: σ(p) is a Gaussian of peak k.
        let tf = TransferFunction::from_extinction(vec![cp(0.0, c, 0.0), cp(1.0, c, k)]).unwrap();
        for r in &rays {
            let (t0, t1) = intersect_box(r, lo, hi).unwrap();
            let tau = gaussian_tau(k, &blob, r, t0, t1);
            let got = integrate_ray(&blob, &tf, r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
            let t = (-tau).exp();
            worst = worst.max(max_rel(got.color, constant_colour_answer(c, t, BG)));
            worst = worst.max(rel(got.transmittance, t) / tau.max(1.0));
        }
    }
    eprintln!("gaussian_blob_matches_erf_closed_form: measured {:e}", worst);
    assert!(worst <= 1e-9, "worst relative error {worst:e}");
}

// ---------------------------------------------------------------------------------------------
// Marschner–Lobb: self-convergence, and the two field paths against each other.

fn ml_tf() -> TransferFunction {
    TransferFunction::from_extinction(vec![
        cp(0.0, [0.1, 0.2, 0.9], 0.0),
        cp(0.45, [0.2, 0.5, 0.9], 0.0),
        cp(0.55, [1.0, 0.8, 0.2], 60.0),
        cp(0.65, [0.9, 0.3, 0.1], 5.0),
        cp(1.0, [1.0, 1.0, 1.0], 20.0),
    ])
    .unwrap()
}

fn ml_rays() -> Vec<Ray> {
    let mut rays = oblique_rays();
    rays.push(ray(DVec3::new(0.31, -0.17, 3.0), -DVec3::Z));
    rays.push(ray(DVec3::new(-3.0, 0.05, 0.4), DVec3::new(1.0, 0.01, -0.2)));
    rays
}

/// Largest relative change over rays and channels between two runs.
fn largest_change(a: &[RayResult], b: &[RayResult]) -> f64 {
    a.iter().zip(b).flat_map(|(x, y)| (0..3).map(move |i| rel(x.color[i], y.color[i]))).fold(0.0, f64::max)
}

/// Integrates `rays` through `[−1, 1]³` at each tolerance.
fn at_tolerances<F: ScalarField + ?Sized>(field: &F, tf: &TransferFunction, tolerances: &[f64]) -> Vec<Vec<RayResult>> {
    let (lo, hi) = (DVec3::splat(-1.0), DVec3::splat(1.0));
    tolerances
        .iter()
        .map(|&tol| {
            ml_rays()
                .iter()
                .map(|r| {
                    let (t0, t1) = intersect_box(r, lo, hi).unwrap();
                    integrate_ray(field, tf, r, t0, t1, BG, tol).unwrap()
                })
                .collect()
        })
        .collect()
}

#[test]
fn self_convergence_on_marschner_lobb() {
    let tf = ml_tf();
    let tolerances = [1e-6, 1e-8, 1e-10, 1e-12, 1e-13];
    // The sampled volume: inside a cell σ and c are cubics in t, so G7K15 is exact to rounding
    // at every tolerance; the changes must at least stay within each tolerance.
    let volume = builtin::marschner_lobb(40).unwrap();
    let runs = at_tolerances(&volume, &tf, &tolerances);
    let best = &runs[tolerances.len() - 1];
    for (run, tol) in runs.iter().zip(&tolerances[..tolerances.len() - 1]) {
        let change = largest_change(run, best);
        eprintln!("self_convergence (volume): tolerance {tol:e} changes the answer by {change:e}");
        assert!(change <= *tol, "tolerance {tol:e}: changed by {change:e}");
    }
    assert!(best.iter().all(|r| r.converged && r.color.iter().all(|c| c.is_finite())));
    // The analytic Marschner–Lobb signal: long smooth pieces, where the tolerance does the work.
    // Each change is within its tolerance and they fall as the tolerance tightens.
    let runs = at_tolerances(&builtin::marschner_lobb_value, &tf, &tolerances);
    let best = &runs[tolerances.len() - 1];
    let changes: Vec<f64> = runs[..tolerances.len() - 1].iter().map(|run| largest_change(run, best)).collect();
    eprintln!("self_convergence (analytic): tolerances {tolerances:?} change the answer by {changes:?}");
    for (change, tol) in changes.iter().zip(&tolerances) {
        assert!(change <= tol, "tolerance {tol:e}: changed by {change:e}");
    }
    for pair in changes.windows(2) {
        assert!(pair[1] < pair[0] || pair[0] < 1e-14, "changes do not fall: {changes:?}");
    }
    assert!(changes[0] > 1e-12, "the loosest tolerance should show: {changes:?}");
}

#[test]
fn volume_and_analytic_paths_agree() {
    // The same trilinear field, once walked cell by cell and once as an opaque function whose
    // kinks the adaptive quadrature must find by itself.
    let volume = builtin::marschner_lobb(10).unwrap();
    let as_function = |p: DVec3| volume.sample(p);
    let tf = ml_tf();
    let mut worst = 0.0f64;
    for r in ml_rays() {
        let (t0, t1) = box_range(&volume, &r);
        let a = integrate_ray(&volume, &tf, &r, t0, t1, BG, 1e-11).unwrap();
        let b = integrate_ray(&as_function, &tf, &r, t0, t1, BG, 1e-11).unwrap();
        worst = worst.max(max_rel(a.color, b.color));
    }
    eprintln!("volume_and_analytic_paths_agree: measured {:e}", worst);
    assert!(worst <= 1e-9, "paths differ by {worst:e}");
}

#[test]
fn infinite_extinction_is_the_limit_of_huge_extinction() {
    let volume = builtin::marschner_lobb(20).unwrap();
    let tf_with = |sigma: f64| {
        TransferFunction::from_extinction(vec![
            cp(0.0, [0.2, 0.3, 0.4], 0.5),
            cp(0.6, [0.9, 0.5, 0.1], 1.0),
            cp(0.6, [0.9, 0.5, 0.1], sigma),
            cp(1.0, [0.1, 0.9, 0.5], sigma),
        ])
        .unwrap()
    };
    let (opaque, stiff) = (tf_with(f64::INFINITY), tf_with(1e12));
    let mut hidden = 0;
    for r in ml_rays() {
        let (t0, t1) = box_range(&volume, &r);
        let a = integrate_ray(&volume, &opaque, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
        let b = integrate_ray(&volume, &stiff, &r, t0, t1, BG, DEFAULT_TOLERANCE).unwrap();
        assert!(a.color.iter().chain(&b.color).all(|c| c.is_finite()));
        // Behind a σ = 1e12 layer the colour differs from the opaque limit by O(|c'|/σ).
        assert!(max_rel(a.color, b.color) <= 1e-9, "{:?} vs {:?}", a.color, b.color);
        hidden += (a.transmittance == 0.0) as u32;
    }
    assert!(hidden >= 3, "too few rays reach the opaque layer");
}

// ---------------------------------------------------------------------------------------------
// Images and argument checks.

fn slab_camera() -> Camera {
    Camera::look_at(DVec3::new(2.5, 1.5, 4.0), DVec3::ZERO, DVec3::Y, Projection::Perspective { fov_y_degrees: 45.0 })
}

#[test]
fn render_image_of_a_slab_and_its_misses() {
    let volume = builtin::constant([4, 4, 4], [0.5; 3], 1.0).unwrap();
    let (c, sigma) = ([0.75, 0.5, 0.25], 1.5);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let camera = slab_camera();
    let (w, h) = (24, 16);
    let image = render_image(&volume, &tf, &camera, w, h, BG, DEFAULT_TOLERANCE).unwrap();
    let frame = camera.frame().unwrap();
    let (lo, hi) = volume.world_box();
    let (mut hits, mut misses) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let px = image[(y * w + x) as usize];
            match intersect_box(&camera.pixel_ray(&frame, x, y, w, h), lo, hi) {
                Some((t0, t1)) => {
                    let t = (-sigma * (t1 - t0)).exp();
                    let e = constant_colour_answer(c, t, BG);
                    assert!(max_rel([px[0], px[1], px[2]], e) <= 1e-12 && rel(px[3], 1.0 - t) <= 1e-12);
                    hits += 1;
                }
                None => {
                    assert_eq!(px, [BG[0], BG[1], BG[2], 0.0]);
                    misses += 1;
                }
            }
        }
    }
    assert!(hits > 50 && misses > 50, "{hits} hits, {misses} misses");
    // Row 0 is the top: looking level at a point above the box, the box fills the lower rows.
    let high = Camera::look_at(
        DVec3::new(0.0, 1.2, 5.0),
        DVec3::new(0.0, 1.2, 0.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 45.0 },
    );
    let image = render_image(&volume, &tf, &high, w, h, BG, DEFAULT_TOLERANCE).unwrap();
    let row_alpha = |y: u32| (0..w).map(|x| image[(y * w + x) as usize][3]).fold(0.0, f64::max);
    assert_eq!(row_alpha(0), 0.0);
    assert!(row_alpha(h - 1) > 0.5);
}

#[test]
fn bad_arguments_are_errors() {
    let volume = builtin::constant([2, 2, 2], [1.0; 3], 0.0).unwrap();
    let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
    let camera = slab_camera();
    assert!(matches!(render_image(&volume, &tf, &camera, 0, 4, BG, 1e-10), Err(Error::InvalidSettings(_))));
    assert!(matches!(render_image(&volume, &tf, &camera, 4, 4, BG, 0.0), Err(Error::InvalidSettings(_))));
    assert!(matches!(render_image(&volume, &tf, &camera, 4, 4, [f64::NAN; 3], 1e-10), Err(Error::InvalidSettings(_))));
    let degenerate = Camera::look_at(DVec3::ONE, DVec3::ONE, DVec3::Y, Projection::Orthographic { height: 1.0 });
    assert!(matches!(render_image(&volume, &tf, &degenerate, 4, 4, BG, 1e-10), Err(Error::InvalidCamera(_))));
    let long = Ray { origin: DVec3::ZERO, direction: DVec3::new(2.0, 0.0, 0.0), t_min: 0.0 };
    assert!(integrate_ray(&volume, &tf, &long, 0.0, 1.0, BG, 1e-10).is_err());
    let r = ray(DVec3::ZERO, DVec3::X);
    assert!(integrate_ray(&volume, &tf, &r, 0.0, f64::INFINITY, BG, 1e-10).is_err());
    // An empty range is the background.
    let empty = integrate_ray(&volume, &tf, &r, 0.5, 0.5, BG, 1e-10).unwrap();
    assert_eq!((empty.color, empty.transmittance), (BG, 1.0));
    let scheme = ReplayScheme { step: 0.0, jitter: 0.0, early_termination: None, background: BG };
    assert!(replay_ray(&volume, &TfSampler::exact(&tf), &r, 0.0, 1.0, &scheme).is_err());
    let bad = RenderSettings { lut_resolution: 1, ..RenderSettings::default() };
    assert!(replay_raycast(&volume, &tf, &camera, 4, 4, &bad, TfMode::LookupTable).is_err());
}

// ---------------------------------------------------------------------------------------------
// The discrete replay.

#[test]
fn replay_equals_closed_form_on_a_slab_for_every_step() {
    let volume = builtin::constant([3, 4, 5], [2.0 / 3.0, 0.5, 0.4], 0.25).unwrap();
    // Colour and σ exact in f32, so the lookup table holds them exactly.
    let c = [0.75, 0.5, 0.125];
    let mut worst = 0.0f64;
    for sigma in [1.0 / 1024.0, 0.5, 3.0, 1024.0] {
        let tf = TransferFunction::constant(c, sigma).unwrap();
        let samplers = [TfSampler::exact(&tf), TfSampler::lookup_table(&tf, 256).unwrap()];
        for r in oblique_rays() {
            let (t0, t1) = box_range(&volume, &r);
            let expected = constant_colour_answer(c, (-sigma * (t1 - t0)).exp(), BG);
            for step in [2.5, 0.3, 0.1, 0.0137, 1e-3] {
                for jitter in [0.0, 0.37, 0.999] {
                    let scheme = ReplayScheme { step, jitter, early_termination: None, background: BG };
                    for sampler in &samplers {
                        let got = replay_ray(&volume, sampler, &r, t0, t1, &scheme).unwrap();
                        worst = worst.max(max_rel(got.color, expected));
                    }
                }
            }
        }
    }
    eprintln!("replay_equals_closed_form_on_a_slab_for_every_step: measured {:e}", worst);
    assert!(worst <= 1e-12, "worst relative error {worst:e}");
    // σ = ∞ in exact mode: α = 1 on the first segment, never NaN.
    let tf = TransferFunction::constant(c, f64::INFINITY).unwrap();
    let r = &oblique_rays()[0];
    let (t0, t1) = box_range(&volume, r);
    let scheme = ReplayScheme { step: 0.1, jitter: 0.5, early_termination: None, background: BG };
    let got = replay_ray(&volume, &TfSampler::exact(&tf), r, t0, t1, &scheme).unwrap();
    assert_eq!((got.color, got.transmittance), (c, 0.0));
}

#[test]
fn replay_image_with_jitter_equals_closed_form_on_a_slab() {
    let volume = builtin::constant([4, 4, 4], [0.5; 3], 1.0).unwrap();
    let (c, sigma) = ([0.75, 0.5, 0.25], 1.5);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let camera = slab_camera();
    let settings = RenderSettings {
        step: StepSize::Voxels(0.7),
        early_termination: None,
        jitter_seed: Some(7),
        background: BG,
        ..RenderSettings::default()
    };
    let (w, h) = (12, 8);
    let replay = replay_raycast(&volume, &tf, &camera, w, h, &settings, TfMode::LookupTable).unwrap();
    let reference = render_image(&volume, &tf, &camera, w, h, BG, DEFAULT_TOLERANCE).unwrap();
    for (a, b) in replay.iter().zip(&reference) {
        for i in 0..4 {
            assert!(rel(a[i], b[i]) <= 1e-12, "{a:?} vs {b:?}");
        }
    }
}

/// Observed orders `log2(e(Δ)/e(Δ/2))` of a sequence of errors at halving steps.
fn orders(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|e| (e[0] / e[1]).log2()).collect()
}

#[test]
fn replay_converges_with_order_two_on_a_smooth_field() {
    let blob = GaussianBlob { centre: DVec3::new(0.1, -0.05, 0.02), sigma: 0.3, amplitude: 1.0 };
    let tf =
        TransferFunction::from_extinction(vec![cp(0.0, [0.2, 0.4, 1.0], 0.0), cp(1.0, [1.0, 0.5, 0.1], 4.0)]).unwrap();
    let (lo, hi) = (DVec3::splat(-1.0), DVec3::splat(1.0));
    let sampler = TfSampler::exact(&tf);
    for r in &oblique_rays()[..3] {
        let (t0, t1) = intersect_box(r, lo, hi).unwrap();
        let reference = integrate_ray(&blob, &tf, r, t0, t1, BG, 1e-12).unwrap();
        let errors: Vec<f64> = (0..6)
            .map(|j| {
                let scheme =
                    ReplayScheme { step: 0.2 / 2f64.powi(j), jitter: 0.0, early_termination: None, background: BG };
                let got = replay_ray(&blob, &sampler, r, t0, t1, &scheme).unwrap();
                (0..3).map(|i| (got.color[i] - reference.color[i]).abs()).sum::<f64>()
            })
            .collect();
        let p = orders(&errors);
        eprintln!("replay_converges_with_order_two_on_a_smooth_field: orders {p:?}, errors {:?}", errors);
        for &order in &p[2..] {
            assert!((order - 2.0).abs() < 0.1, "orders {p:?}, errors {errors:?}");
        }
    }
}

#[test]
fn replay_image_converges_to_reference_on_marschner_lobb() {
    let volume = builtin::marschner_lobb(40).unwrap();
    let tf = TransferFunction::from_extinction(vec![
        cp(0.0, [0.1, 0.2, 0.9], 0.0),
        cp(0.4, [0.2, 0.5, 0.9], 0.5),
        cp(0.6, [1.0, 0.8, 0.2], 6.0),
        cp(1.0, [1.0, 1.0, 1.0], 2.0),
    ])
    .unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.0, 30.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 30.0 });
    let (w, h) = (10, 10);
    let reference = render_image(&volume, &tf, &camera, w, h, BG, 1e-11).unwrap();
    let rmse: Vec<f64> = [0.5, 0.25, 0.125, 0.0625]
        .iter()
        .map(|&f| {
            let settings = RenderSettings {
                step: StepSize::Voxels(f),
                early_termination: None,
                background: BG,
                ..RenderSettings::default()
            };
            let img = replay_raycast(&volume, &tf, &camera, w, h, &settings, TfMode::Exact).unwrap();
            let sum: f64 =
                img.iter().zip(&reference).flat_map(|(a, b)| (0..3).map(move |i| (a[i] - b[i]).powi(2))).sum();
            (sum / (3 * w * h) as f64).sqrt()
        })
        .collect();
    let p = orders(&rmse);
    // Cell and TF kinks make single halvings noisy; the order over the whole range is cleaner.
    let overall = (rmse[0] / rmse[rmse.len() - 1]).log2() / (rmse.len() - 1) as f64;
    eprintln!("replay_image_converges_to_reference_on_marschner_lobb: orders {p:?} (overall {overall}), rmse {rmse:?}");
    assert!(p.iter().all(|&order| (order - 2.0).abs() < 0.5), "orders {p:?}, rmse {rmse:?}");
    assert!((overall - 2.0).abs() < 0.15, "overall order {overall}, rmse {rmse:?}");
}

#[test]
fn lookup_table_equals_exact_when_knots_sit_on_entries() {
    let volume = builtin::marschner_lobb(12).unwrap();
    // Knots at 0, 0.25, 0.5, 1: entries of a 5-entry table; values exact in f32.
    let tf = TransferFunction::from_extinction(vec![
        cp(0.0, [0.25, 0.5, 1.0], 0.0),
        cp(0.25, [0.5, 0.5, 0.5], 2.0),
        cp(0.5, [1.0, 0.75, 0.0], 8.0),
        cp(1.0, [0.0, 1.0, 0.25], 4.0),
    ])
    .unwrap();
    let (exact, lut) = (TfSampler::exact(&tf), TfSampler::lookup_table(&tf, 5).unwrap());
    let coarse = TfSampler::lookup_table(&tf, 4).unwrap();
    let scheme = ReplayScheme { step: 0.02, jitter: 0.0, early_termination: None, background: BG };
    let mut coarse_differs = false;
    for r in ml_rays() {
        let (t0, t1) = box_range(&volume, &r);
        let a = replay_ray(&volume, &exact, &r, t0, t1, &scheme).unwrap();
        let b = replay_ray(&volume, &lut, &r, t0, t1, &scheme).unwrap();
        assert!(max_rel(a.color, b.color) <= 1e-13, "{:?} vs {:?}", a.color, b.color);
        let c = replay_ray(&volume, &coarse, &r, t0, t1, &scheme).unwrap();
        coarse_differs |= max_rel(a.color, c.color) > 1e-4;
    }
    // A table whose entries miss the knots does not reproduce the function.
    assert!(coarse_differs);
}

#[test]
fn early_termination_stops_below_epsilon_with_bounded_bias() {
    let volume = builtin::marschner_lobb(20).unwrap();
    let tf = ml_tf();
    let sampler = TfSampler::exact(&tf);
    let eps = 0.01;
    let mut stopped = 0;
    for r in ml_rays() {
        let (t0, t1) = box_range(&volume, &r);
        let full = ReplayScheme { step: 0.01, jitter: 0.0, early_termination: None, background: BG };
        let early = ReplayScheme { early_termination: Some(eps), ..full };
        let a = replay_ray(&volume, &sampler, &r, t0, t1, &full).unwrap();
        let b = replay_ray(&volume, &sampler, &r, t0, t1, &early).unwrap();
        // NUMERICS.md: the bias is at most ε (max colour + background).
        let bound = eps * (tf.max_color() + BG.iter().copied().fold(0.0, f64::max));
        let bias = (0..3).map(|i| (a.color[i] - b.color[i]).abs()).fold(0.0, f64::max);
        assert!(bias <= bound, "bias {bias:e} exceeds {bound:e}");
        if b.transmittance < eps && b.transmittance > a.transmittance {
            stopped += 1;
        }
    }
    assert!(stopped >= 2, "only {stopped} rays terminated early");
}
