//! The case list. Each case states its expected answer and its bound; see the module docs of
//! [`crate::stress`] for the conventions.

use glam::DVec3;

use crate::error::Result;
use crate::render::params::TransmittanceUpdate;
use crate::render::{AccumulatorFormat, SliceGeometry, SliceOrder, SliceSettings};
use crate::scene::builtin;
use crate::scene::{
    Camera, ControlPoint, CropBox, Filtering, Projection, RenderSettings, StepSize, TransferFunction, Volume, VoxelData,
};
use crate::stress::{euler_table, Bound, Case, CaseKind, Expected, Group, PathSpec, RenderCase, RenderPath};

/// What the matrix is run with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatrixOptions {
    /// The reduced matrix of the tests: every case kind, fewer variants, smaller sample counts.
    pub reduced: bool,
    /// The device's `maxImageDimension3D` (the long volume uses it along x).
    pub max_image_dimension_3d: u32,
    /// The device's `subTexelPrecisionBits` (bounds of hardware-filtered cases).
    pub sub_texel_bits: u32,
}

impl MatrixOptions {
    /// The full matrix for a device with these limits.
    pub fn full(max_image_dimension_3d: u32, sub_texel_bits: u32) -> Self {
        Self { reduced: false, max_image_dimension_3d, sub_texel_bits }
    }

    /// The reduced matrix of the tests.
    pub fn reduced(max_image_dimension_3d: u32, sub_texel_bits: u32) -> Self {
        Self { reduced: true, max_image_dimension_3d, sub_texel_bits }
    }
}

/// The colour of the media (not grey, so channel mix-ups show).
const COLOR: [f64; 3] = [0.8, 0.5, 0.1];
/// The background.
const BACKGROUND: [f64; 3] = [0.2, 0.3, 0.4];
/// `max colour + max background`: the scale of every colour error.
const SCALE: f64 = 0.8 + 0.4;
/// The f32 part of every bound, relative to [`SCALE`]: rounding of the ray, of the intersection,
/// of the opacity (1.5e-7 relative), of `exp` (3 + 2|x| ulp) and of the colour sum.
const F32_RELATIVE: f64 = 1e-5;

fn f32_bound() -> f64 {
    F32_RELATIVE * SCALE
}

/// Slices per dispatch of the matrix's slice renders (a few dispatches per case).
const K: u32 = 256;

fn ray_caster() -> PathSpec {
    PathSpec::counted(RenderPath::RayCast(TransmittanceUpdate::Compensated))
}

fn slice(geometry: SliceGeometry, slices_per_dispatch: u32, accumulator: AccumulatorFormat) -> RenderPath {
    RenderPath::Slice(SliceSettings { geometry, order: SliceOrder::FrontToBack, slices_per_dispatch, accumulator })
}

fn object_slices() -> PathSpec {
    PathSpec::counted(slice(SliceGeometry::ObjectAligned { slices_per_voxel: 1 }, K, AccumulatorFormat::Rgba32F))
}

fn view_slices() -> PathSpec {
    PathSpec::counted(slice(SliceGeometry::ViewAligned, K, AccumulatorFormat::Rgba32F))
}

/// Closed-form cases: the ray caster and both slice geometries (view-aligned slices are the
/// settings' step apart, object-aligned ones at the voxel-centre planes).
fn all_paths() -> Vec<PathSpec> {
    vec![ray_caster(), object_slices(), view_slices()]
}

/// Reference cases, whose bounds follow from the step: the ray caster and view-aligned slices.
fn stepped_paths() -> Vec<PathSpec> {
    vec![ray_caster(), view_slices()]
}

fn settings(step: f64) -> RenderSettings {
    RenderSettings {
        step: StepSize::World(step),
        early_termination: None,
        background: BACKGROUND,
        lut_resolution: 256,
        ..RenderSettings::default()
    }
}

fn ortho(eye: DVec3, target: DVec3, height: f64) -> Camera {
    let up = if (eye - target).normalize().y.abs() > 0.99 { DVec3::Z } else { DVec3::Y };
    Camera::look_at(eye, target, up, Projection::Orthographic { height })
}

fn perspective(eye: DVec3, target: DVec3, fov: f64) -> Camera {
    let up = if (eye - target).normalize().y.abs() > 0.99 { DVec3::Z } else { DVec3::Y };
    Camera::look_at(eye, target, up, Projection::Perspective { fov_y_degrees: fov })
}

/// A constant volume of `dims` voxels of `spacing` (every voxel 0.5) and a constant TF.
fn constant_scene(dims: [u32; 3], spacing: [f64; 3], extinction: f64) -> Result<(Volume, TransferFunction)> {
    Ok((builtin::constant(dims, spacing, 0.5)?, TransferFunction::constant(COLOR, extinction)?))
}

fn geometric(why: &str) -> Bound {
    Bound {
        absolute: f32_bound(),
        geometric: true,
        why: format!("{F32_RELATIVE:e} (max c + bg) + geometric spread; {why}"),
    }
}

#[allow(clippy::too_many_arguments)]
fn closed_form_case(
    name: String,
    group: Group,
    description: &str,
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    settings: RenderSettings,
    (width, height): (u32, u32),
    bound: Bound,
) -> Result<Case> {
    // Constant volume: the medium is the TF at the one value.
    let value = volume.value_range().0;
    let (color, extinction) = tf.evaluate(value);
    Ok(Case {
        name,
        group,
        description: description.into(),
        kind: CaseKind::Render(Box::new(RenderCase {
            volume,
            transfer_function: tf,
            camera,
            settings,
            width,
            height,
            expected: Expected::ConstantMedium { color, extinction },
            bound,
            paths: all_paths(),
        })),
    })
}

#[allow(clippy::too_many_arguments)]
fn reference_case(
    name: String,
    group: Group,
    description: &str,
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    settings: RenderSettings,
    (width, height): (u32, u32),
    bound: Bound,
) -> Case {
    Case {
        name,
        group,
        description: description.into(),
        kind: CaseKind::Render(Box::new(RenderCase {
            volume,
            transfer_function: tf,
            camera,
            settings,
            width,
            height,
            expected: Expected::Reference { tolerance: 1e-10 },
            bound,
            paths: stepped_paths(),
        })),
    }
}

fn sci(x: f64) -> String {
    let e = x.log10().round();
    if (x - 10f64.powf(e)).abs() <= 1e-9 * x {
        format!("1e{e}")
    } else {
        format!("{x:.3e}")
    }
}

/// Every case of the matrix.
pub fn cases(options: &MatrixOptions) -> Result<Vec<Case>> {
    let mut out = Vec::new();
    extinction_cases(options, &mut out)?;
    sample_cases(options, &mut out)?;
    out.push(Case {
        name: "Euler vs exponential opacity".into(),
        group: Group::Euler,
        description: "α = σΔ against α = 1 − e^(−σΔ) on a slab of 7 steps, f64 on the CPU: Euler leaves [0, 1] for \
                      σΔ > 1; the renderer never uses it"
            .into(),
        kind: CaseKind::Scheme(euler_table()),
    });
    early_termination_cases(options, &mut out)?;
    accumulator_cases(options, &mut out)?;
    transfer_function_cases(options, &mut out)?;
    geometry_cases(options, &mut out)?;
    data_cases(options, &mut out)?;
    image_cases(options, &mut out)?;
    Ok(out)
}

/// The face-on slab `[-1, 1]³` seen by an orthographic camera along −z: every ray crosses
/// `L = 2`, well-conditioned.
fn slab_camera(scale: f64) -> Camera {
    ortho(DVec3::new(0.0, 0.0, 5.0 * scale), DVec3::ZERO, 1.4 * scale)
}

fn extinction_cases(options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    let exps: Vec<i32> = (-4..=4).map(|k| 2 * k).collect();
    let pairs: Vec<(f64, f64)> = if options.reduced {
        vec![(1e-8, 1e-10), (1e-2, 1e-6), (1.0, 1e-2), (1e4, 1.0), (1e6, 1e4), (1e8, 1e6)]
    } else {
        let mut p = Vec::new();
        for &s in &exps {
            for x in [-10, -8, -6, -4, -2, 0, 2, 4, 6] {
                p.push((10f64.powi(s), 10f64.powi(x)));
            }
        }
        p
    };
    let max_steps = if options.reduced { 2e4 } else { 4e4 };
    for (sigma, x) in pairs {
        let step = x / sigma;
        // 2 / step samples per ray; beyond max_steps the case belongs to the sample-count group.
        // A step longer than the ray (L = 2) would make σΔ a misnomer: its one segment is σL.
        if 2.0 / step > max_steps || step > 2.0 {
            continue;
        }
        let (volume, tf) = constant_scene([2, 2, 2], [1.0; 3], sigma)?;
        out.push(closed_form_case(
            format!("σ = {} per unit, σΔ = {}", sci(sigma), sci(x)),
            Group::Extinction,
            "constant slab L = 2, face-on; exponential opacity must be exact at every σΔ (series below 0.5); \
             the ray caster and view-aligned slices Δ apart",
            volume,
            tf,
            slab_camera(1.0),
            settings(step),
            (4, 4),
            geometric("face-on, so the spread is ~0"),
        )?);
        if let Some(Case { kind: CaseKind::Render(r), .. }) = out.last_mut() {
            r.paths = stepped_paths();
        }
    }
    // Opacity exactly 0 and exactly 1 (σ = +∞, clamped to SIGMA_MAX in the table).
    let opacity_tf = TransferFunction::from_opacity(&[(0.0, COLOR, 0.0), (1.0, COLOR, 1.0)], 1.0)?;
    for (value, what) in [(0.0f32, "opacity exactly 0: σ = 0, the background"), (1.0, "opacity exactly 1: σ = +∞")]
    {
        let volume = builtin::constant([2, 2, 2], [1.0; 3], value)?;
        out.push(closed_form_case(
            format!("TF opacity {value}"),
            Group::Extinction,
            what,
            volume,
            opacity_tf.clone(),
            slab_camera(1.0),
            settings(0.05),
            (4, 4),
            geometric("σ = +∞ in f64, SIGMA_MAX on the GPU: both opaque after any positive length"),
        )?);
    }
    // σ = +∞ over a long ray at world scale 1e6: τ = SIGMA_MAX · L exceeds f32 range.
    let scale = 1e6;
    let volume = builtin::constant([1, 1, 512], [scale; 3], 1.0)?;
    for (step, what) in [
        (0.5 * scale, "many segments: τ summed past f32 max"),
        (4.0e8, "one segment of 5.12e8: σ·len = 1e30 · 5e8 overflows f32"),
    ] {
        let camera = ortho(DVec3::new(0.0, 0.0, 600.0 * scale), DVec3::ZERO, 0.7 * scale);
        out.push(closed_form_case(
            format!("σ = +∞ at world scale 1e6, Δ = {}", sci(step)),
            Group::Extinction,
            what,
            volume.clone(),
            opacity_tf.clone(),
            camera,
            settings(step),
            (2, 2),
            geometric("opaque: I = c"),
        )?);
    }
    Ok(())
}

fn sample_cases(options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    let counts: &[u32] = if options.reduced { &[10_000, 100_000] } else { &[10_000, 100_000, 1_000_000] };
    for &n in counts {
        let (volume, tf) = constant_scene([2, 2, 2], [1.0; 3], 0.5)?;
        let mut case = closed_form_case(
            format!("τ = 1 slab, N = {}", sci(n as f64)),
            Group::Samples,
            "τ = 1 over L = 2 in N equal steps: the compensated update keeps ~7 digits; the naive T ← T(1 − α) \
             (reported only) loses them as N grows",
            volume,
            tf,
            slab_camera(1.0),
            settings(2.0 / n as f64),
            (2, 2),
            geometric("compensated τ, T = exp(−τ)"),
        )?;
        if let CaseKind::Render(r) = &mut case.kind {
            r.paths = vec![
                ray_caster(),
                PathSpec::reported(
                    RenderPath::RayCast(TransmittanceUpdate::Product),
                    "the naive update, kept only as the bad case",
                ),
                PathSpec::counted(slice(SliceGeometry::ViewAligned, 1024, AccumulatorFormat::Rgba32F)),
                PathSpec::counted(slice(
                    SliceGeometry::ViewAligned,
                    SliceSettings::WHOLE_VOLUME,
                    AccumulatorFormat::Rgba32F,
                )),
            ];
        }
        out.push(case);
    }
    Ok(())
}

fn early_termination_cases(options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    let eps: &[f64] = if options.reduced { &[1.0 / 510.0, 0.1] } else { &[1.0 / 510.0, 1e-2, 0.1, 0.5] };
    for &e in eps {
        // τ = 12 over L = 2: the ray ends far below every ε.
        let (volume, tf) = constant_scene([2, 2, 2], [1.0; 3], 6.0)?;
        let mut s = settings(0.01);
        s.early_termination = Some(e);
        let bound = Bound {
            absolute: f32_bound() + e * SCALE.max(1.0),
            geometric: true,
            why: format!(
                "{F32_RELATIVE:e} (max c + bg) + ε·max(1, max c + bg) (stopping at T < ε drops at most ε of the \
                 rest) + geometric spread"
            ),
        };
        out.push(closed_form_case(
            format!("early termination ε = {}", if e == 1.0 / 510.0 { "1/510".into() } else { format!("{e}") }),
            Group::EarlyTermination,
            "τ = 12 slab against the closed form without termination: measured bias within ε (max c + bg)",
            volume,
            tf,
            slab_camera(1.0),
            s,
            (4, 4),
            bound,
        )?);
    }
    Ok(())
}

/// NUMERICS.md's accumulator table (slab c = 0.8, τ = 3, exact I = 0.7602; back to front, round
/// to nearest): slices, then the error of UNORM8 and FP16.
const NUMERICS_ACCUMULATORS: [(u32, &str, &str); 4] =
    [(64, "+6e-4", "+8e-5"), (256, "−0.125", "−2.8e-3"), (1024, "−0.627", "−4.3e-2"), (4096, "−0.760", "−0.26")];

fn accumulator_cases(options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    // A 1-unit slab along z in 16 voxel layers; r slices per voxel give N = 16 r slices.
    let volume = builtin::constant([2, 2, 16], [0.25, 0.25, 1.0 / 16.0], 0.5)?;
    let tf = TransferFunction::constant([0.8; 3], 3.0)?;
    let camera = ortho(DVec3::new(0.0, 0.0, 3.0), DVec3::ZERO, 0.4);
    let rows = if options.reduced { &NUMERICS_ACCUMULATORS[..2] } else { &NUMERICS_ACCUMULATORS[..] };
    for &(n, unorm8, fp16) in rows {
        let mut s = settings(1.0 / n as f64);
        s.background = [0.0; 3];
        let mut case = closed_form_case(
            format!("slab c = 0.8, τ = 3, N = {n} slices"),
            Group::Accumulator,
            "NUMERICS.md's accumulator table: back to front, the state rounded to the accumulator after every \
             slice (K = 1); exact I = 0.7602",
            volume.clone(),
            tf.clone(),
            camera,
            s,
            (4, 4),
            Bound {
                absolute: F32_RELATIVE * 0.8,
                geometric: true,
                why: format!("{F32_RELATIVE:e} · max c + geometric spread (RGBA32F and the ray caster)"),
            },
        )?;
        let geometry = SliceGeometry::ObjectAligned { slices_per_voxel: n / 16 };
        let back = |accumulator| {
            RenderPath::Slice(SliceSettings {
                geometry,
                order: SliceOrder::BackToFront,
                slices_per_dispatch: 1,
                accumulator,
            })
        };
        if let CaseKind::Render(r) = &mut case.kind {
            r.paths = vec![
                ray_caster(),
                PathSpec::counted(back(AccumulatorFormat::Rgba32F)),
                PathSpec::reported(back(AccumulatorFormat::Rgba16F), format!("NUMERICS.md (round to nearest): {fp16}")),
                PathSpec::reported(back(AccumulatorFormat::Rgba8), format!("NUMERICS.md: {unorm8}")),
            ];
        }
        out.push(case);
    }
    Ok(())
}

/// The optical-depth error bound of a midpoint-sampled ray through piecewise-linear σ(t):
/// each kink (slope jump `J`) inside a segment of length Δ errs by at most `J Δ² / 8`.
fn kink_bound(kinks: f64, slope_jump: f64, step: f64) -> f64 {
    // The segments are at most Δ long for the ray caster, and Δ / cos θ for view-aligned slices
    // under perspective (θ the angle between a ray and forward); the callers pass the longer.
    kinks * slope_jump * step * step / 8.0
}

/// The longest segment a path cuts at `step`: `step` for the ray caster and for orthographic
/// slices, `step / cos θ` at the image corner for view-aligned slices under perspective.
fn longest_segment(camera: &Camera, (width, height): (u32, u32), step: f64) -> f64 {
    match camera.projection {
        Projection::Orthographic { .. } => step,
        Projection::Perspective { .. } => {
            let (hw, hh) = camera.half_extents(width, height);
            step * (1.0 + hw * hw + hh * hh).sqrt()
        }
    }
}

/// `max(|c − bg|, 1) · (1 − e^(−δτ))`: the error of a constant-colour medium whose optical depth
/// is off by at most δτ, on every channel (`I = c (1 − T) + T bg`; alpha `1 − T` is off by
/// `1 − e^(−δτ)` itself).
fn tau_to_color(delta_tau: f64) -> f64 {
    let spread = COLOR.iter().zip(BACKGROUND).map(|(c, b)| (c - b).abs()).fold(0.0, f64::max).max(1.0);
    spread * -(-delta_tau).exp_m1()
}

fn transfer_function_cases(options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    // A ramp along z: 0 at the first voxel centre, 1 at the last, linear in between.
    let n = 64u32;
    let dz = 2.0 / n as f64;
    let ramp = builtin::linear_ramp([2, 2, n], [1.0, 1.0, dz], 2)?;
    let slope = 1.0 / ((n - 1) as f64 * dz); // ds/dz
    let view = DVec3::new(0.3, 0.2, 1.0).normalize();
    let camera = ortho(view * 5.0, DVec3::ZERO, 0.8);
    let slope_ray = slope * view.z; // |ds/dt| along every ray
    let bits = options.sub_texel_bits as f64;

    // Step TF: σ jumps from 0 to σ0 at s0.
    let (s0, sigma0) = (0.37, 2.0);
    let step_tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: COLOR, extinction: 0.0 },
        ControlPoint { value: s0, color: COLOR, extinction: 0.0 },
        ControlPoint { value: s0, color: COLOR, extinction: sigma0 },
        ControlPoint { value: 1.0, color: COLOR, extinction: sigma0 },
    ])?;
    let step = 0.01;
    let lut = 1024u32;
    let mut s = settings(step);
    s.lut_resolution = lut;
    // Where the step is seen along the ray: within Δ/2 (the midpoint decides the segment), one
    // table entry (the table ramps between the entries around s0), and the filter's weight
    // resolution (value error of one voxel difference · 2^-bits).
    let lut_width = 1.0 / (lut - 1) as f64;
    let filter_ds = (1.0 / (n - 1) as f64) * 2f64.powf(-bits);
    let dt = step / 2.0 + (lut_width + filter_ds) / slope_ray;
    out.push(reference_case(
        "step TF on a ramp".into(),
        Group::TransferFunction,
        "σ jumps 0 → 2 at s = 0.37 on a linear ramp, oblique rays; the step's position is uncertain by Δ/2 + one \
         table entry + the filter's weight resolution",
        ramp.clone(),
        step_tf,
        camera,
        s,
        (4, 4),
        Bound {
            absolute: f32_bound() + tau_to_color(sigma0 * dt),
            geometric: false,
            why: format!(
                "{F32_RELATIVE:e} (max c + bg) + |c − bg|(1 − e^(−σ0 δt)), δt = Δ/2 + (1/(N_lut − 1) + \
                 2^-{bits} / (n − 1)) / |ds/dt| = {dt:.3e}"
            ),
        },
    ));

    // Tent peaks 0.002 of the range wide, τ = 1 through each; manual filtering (f32 weights).
    let peaks: Vec<(&str, f64, u32, Filtering)> = if options.reduced {
        vec![("on table entries", 8.0 / 4095.0, 4096, Filtering::Manual), ("0.002", 0.002, 4096, Filtering::Manual)]
    } else {
        vec![
            ("on table entries", 8.0 / 4095.0, 4096, Filtering::Manual),
            ("0.002", 0.002, 4096, Filtering::Manual),
            ("0.002, hardware filter", 0.002, 4096, Filtering::Hardware),
        ]
    };
    for (label, w, lut, filtering) in peaks {
        let v0 = if label == "on table entries" { 2100.0 / 4095.0 } else { 0.5123 };
        let world_width = w / slope_ray;
        let sigma_peak = 2.0 / world_width; // τ through the tent = σp W / 2 = 1
        let tf = TransferFunction::from_extinction(vec![
            ControlPoint { value: 0.0, color: COLOR, extinction: 0.0 },
            ControlPoint { value: v0 - w / 2.0, color: COLOR, extinction: 0.0 },
            ControlPoint { value: v0, color: COLOR, extinction: sigma_peak },
            ControlPoint { value: v0 + w / 2.0, color: COLOR, extinction: 0.0 },
            ControlPoint { value: 1.0, color: COLOR, extinction: 0.0 },
        ])?;
        let step = world_width / 40.0;
        let mut s = settings(step);
        s.lut_resolution = lut;
        s.filtering = filtering;
        // Midpoint rule: kinks with slope jumps summing to 4 k, k = 2 σp / W: δτ ≤ k Δ² / 2.
        let k = 2.0 * sigma_peak / world_width;
        let mid = kink_bound(1.0, 4.0 * k, step);
        // The table's interpolant of the tent: 0 when the knots are entries, else the same rule
        // in value space, σp e² / (w |s'|).
        let e = 1.0 / (lut - 1) as f64;
        let table = if label == "on table entries" { 0.0 } else { sigma_peak * e * e / (w * slope_ray) };
        // Value error of the reconstruction: ∫ |dσ/ds| |δs| dt = 4 δs / w.
        let ds = match filtering {
            Filtering::Manual | Filtering::Packed => 4.0 * f32::EPSILON as f64,
            Filtering::Hardware => (1.0 / (n - 1) as f64) * 2f64.powf(-bits),
        };
        let value = 4.0 * ds / w;
        let delta_tau = mid + table + value;
        out.push(reference_case(
            format!("peak {label}"),
            Group::TransferFunction,
            "a tent of σ 0.002 of the value range wide (τ = 1 through it) on a ramp, 40 steps across it",
            ramp.clone(),
            tf,
            camera,
            s,
            (4, 4),
            Bound {
                absolute: f32_bound() + tau_to_color(delta_tau),
                geometric: false,
                why: format!(
                    "{F32_RELATIVE:e} (max c + bg) + |c − bg| δτ, δτ = midpoint kinks {mid:.2e} + table {table:.2e} \
                     + reconstruction 4δs/w {value:.2e}"
                ),
            },
        ));
    }

    // Opacity TF reaching exactly 1 inside the volume: σ = +∞ on a plateau.
    let tf = TransferFunction::from_opacity(&[(0.0, COLOR, 0.0), (0.6, COLOR, 1.0), (1.0, COLOR, 1.0)], 0.5)?;
    let up = ortho(DVec3::new(0.0, 0.0, -5.0), DVec3::ZERO, 0.8);
    out.push(reference_case(
        "opacity TF reaching 1".into(),
        Group::TransferFunction,
        "opacity linear from 0 to 1 at s = 0.6 (σ → +∞, log singularity), then opaque: T = 0, no NaN",
        ramp,
        tf,
        up,
        settings(0.01),
        (4, 4),
        Bound {
            absolute: f32_bound(),
            geometric: false,
            why: "every ray reaches the opaque plateau, so I = c (1 − 0) exactly; f32 part only".into(),
        },
    ));
    Ok(())
}

fn geometry_cases(options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    let sigma = 0.7;
    let slab = || constant_scene([2, 2, 2], [1.0; 3], sigma);
    let mut push = |name: &str, description: &str, camera: Camera, s: RenderSettings, size: (u32, u32)| -> Result<()> {
        let (volume, tf) = slab()?;
        out.push(closed_form_case(
            name.into(),
            Group::Geometry,
            description,
            volume,
            tf,
            camera,
            s,
            size,
            geometric("closed form over the f64 ray"),
        )?);
        Ok(())
    };
    let d = settings(0.05);
    push(
        "camera inside",
        "perspective eye inside the box",
        perspective(DVec3::new(0.1, 0.2, 0.3), DVec3::new(0.5, -0.4, -1.0), 70.0),
        d.clone(),
        (8, 6),
    )?;
    push(
        "eye on a face, looking in",
        "perspective eye exactly on the face z = 1",
        perspective(DVec3::new(0.2, 0.1, 1.0), DVec3::new(0.2, 0.1, 0.0), 90.0),
        d.clone(),
        (8, 6),
    )?;
    push(
        "eye on a face, looking out",
        "perspective eye on the face z = 1 looking away: L = 0 everywhere",
        perspective(DVec3::new(0.2, 0.1, 1.0), DVec3::new(0.2, 0.1, 2.0), 90.0),
        d.clone(),
        (8, 6),
    )?;
    push(
        "eye at a corner",
        "perspective eye exactly at the corner (1, 1, 1)",
        perspective(DVec3::ONE, DVec3::ZERO, 90.0),
        d.clone(),
        (8, 6),
    )?;
    push(
        "rays on faces and edges",
        "orthographic along −z, pixel centres exactly on x = ±1, y = ±1 (rays along faces and edges)",
        ortho(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, 3.0),
        d.clone(),
        (3, 3),
    )?;
    push(
        "grazing at 1e-4 rad",
        "orthographic rays 1e-4 rad off the face x = 1, entering or leaving through it",
        ortho(DVec3::new(1.0 + 5e-4, 0.0, 5.0), DVec3::new(1.0, 0.0, 0.0), 0.0005),
        d.clone(),
        (16, 4),
    )?;
    let axes: Vec<DVec3> = if options.reduced {
        vec![DVec3::X, DVec3::NEG_Y]
    } else {
        vec![DVec3::X, DVec3::NEG_X, DVec3::Y, DVec3::NEG_Y, DVec3::Z, DVec3::NEG_Z]
    };
    for a in axes {
        push(
            &format!("view along axis {a}"),
            "perspective view exactly along an axis: ray components exactly 0 (parallel slabs)",
            perspective(a * 4.0, DVec3::ZERO, 40.0),
            d.clone(),
            (5, 5),
        )?;
    }
    let diagonals: Vec<DVec3> = if options.reduced {
        vec![DVec3::new(1.0, 1.0, 0.0)]
    } else {
        vec![DVec3::new(1.0, 1.0, 0.0), DVec3::new(1.0, 0.0, 1.0), DVec3::new(0.0, -1.0, 1.0), DVec3::ONE]
    };
    for g in diagonals {
        push(
            &format!("view on 45° diagonal {g}"),
            "view direction exactly on a 45° diagonal (ties in choosing a slice axis)",
            perspective(g * 3.0, DVec3::ZERO, 50.0),
            d.clone(),
            (5, 5),
        )?;
        push(
            &format!("orthographic on 45° diagonal {g}"),
            "orthographic view exactly on a 45° diagonal",
            ortho(g * 3.0, DVec3::ZERO, 3.0),
            d.clone(),
            (5, 5),
        )?;
    }
    for (g, what) in [
        (DVec3::new(1.0 + 1e-12, 1.0, 0.0), "within the tie tolerance"),
        (DVec3::new(1.0, 1.0 + 1e-6, 0.0), "just past the tie tolerance: the other slice axis"),
    ] {
        push(
            &format!("view just off 45° ({what})"),
            "a view a few ulps (or 1e-6) off the x = y diagonal: slice-axis choice must be stable and both axes exact",
            perspective(g * 3.0, DVec3::ZERO, 50.0),
            d.clone(),
            (5, 5),
        )?;
    }
    let mut near = perspective(DVec3::new(0.0, 0.0, 3.0), DVec3::ZERO, 40.0);
    near.near = 2.5;
    push("near plane inside", "perspective with the near plane at depth 2.5, inside the box", near, d.clone(), (6, 6))?;
    let far = DVec3::new(6e3, 8e3, 1.7e4 + 0.3137);
    push(
        "distant perspective camera",
        "the box seen obliquely from 1e4 box sizes away (fov 0.004°): t ~ 2e4, so f32 ray parameters lose 2e-3 \
         absolute",
        perspective(far, DVec3::ZERO, 2.0 * (0.7 / far.length()).atan().to_degrees()),
        d.clone(),
        (4, 4),
    )?;
    push(
        "distant orthographic camera",
        "orthographic rays starting 1e5 away",
        ortho(DVec3::new(0.0, 3e4, 1e5), DVec3::ZERO, 1.4),
        d.clone(),
        (4, 4),
    )?;

    // World scales: spacing, camera and step scaled, σ scaled inversely (τ unchanged).
    for scale in [1e-6, 1e6] {
        let (volume, tf) = constant_scene([2, 2, 2], [scale; 3], sigma / scale)?;
        for (camera, what) in [
            (ortho(DVec3::new(0.3, 0.2, 5.0) * scale, DVec3::ZERO, 2.2 * scale), "orthographic"),
            (perspective(DVec3::new(2.0, 1.5, 3.0) * scale, DVec3::ZERO, 40.0), "perspective"),
        ] {
            out.push(closed_form_case(
                format!("world scale {}, {what}", sci(scale)),
                Group::Geometry,
                "volume spacing, camera and step scaled, σ scaled by the inverse: the same image",
                volume.clone(),
                tf.clone(),
                camera,
                settings(0.05 * scale),
                (6, 6),
                geometric("scale-invariant"),
            )?);
        }
    }

    // Anisotropic spacing 1000:1.
    let (volume, tf) = constant_scene([4, 4, 4], [1.0, 1.0, 1e-3], 250.0)?;
    let mut s = settings(0.0);
    s.step = StepSize::Voxels(0.5);
    out.push(closed_form_case(
        "anisotropic spacing 1000:1".into(),
        Group::Geometry,
        "a 4 × 4 × 0.004 slab (spacing 1, 1, 1e-3), τ = 1 across its thickness, oblique perspective",
        volume,
        tf,
        perspective(DVec3::new(3.0, 2.0, 1.0), DVec3::ZERO, 60.0),
        s.clone(),
        (6, 6),
        geometric("closed form over the f64 ray"),
    )?);
    let ramp = builtin::linear_ramp([4, 4, 8], [1.0, 1.0, 1e-3], 2)?;
    let tf = linear_tf(0.0, 1.0, 100.0, 300.0)?;
    // σ(t) is linear between the first and last voxel-centre planes along z and constant in the
    // clamped half voxels outside: two kinks, each a slope jump of at most |dσ/ds| |ds/dz|.
    let dsdz = 1.0 / (7.0 * 1e-3);
    let camera = perspective(DVec3::new(3.0, 2.0, 1.0), DVec3::ZERO, 20.0);
    let kinks = kink_bound(2.0, 200.0 * dsdz, longest_segment(&camera, (6, 6), 0.5e-3));
    out.push(reference_case(
        "anisotropic ramp 1000:1".into(),
        Group::Geometry,
        "a ramp across the 1e-3 axis, oblique view",
        ramp,
        tf,
        camera,
        s,
        (6, 6),
        ramp_bound(kinks, 200.0, 1.0 / 7.0, 0.012, options),
    ));

    // Volume shapes.
    let (one, tf) = constant_scene([1, 1, 1], [2.0; 3], sigma)?;
    out.push(closed_form_case(
        "volume 1×1×1".into(),
        Group::Geometry,
        "a single voxel (every coordinate clamped)",
        one,
        tf,
        perspective(DVec3::new(2.0, 1.5, 3.0), DVec3::ZERO, 50.0),
        settings(0.05),
        (6, 6),
        geometric("closed form over the f64 ray"),
    )?);
    let small: [(&str, [u32; 3], [f64; 3], usize); 2] =
        [("volume 2×2×2", [2, 2, 2], [1.0; 3], 0), ("volume 1×1×256", [1, 1, 256], [2.0, 2.0, 2.0 / 256.0], 2)];
    for (name, dims, spacing, axis) in small {
        let volume = builtin::linear_ramp(dims, spacing, axis)?;
        let cells = dims[axis] as f64 - 1.0;
        let dsdx = 1.0 / (cells.max(1.0) * spacing[axis]);
        let step = 0.02;
        let camera = perspective(DVec3::new(2.0, 1.5, 3.0), DVec3::ZERO, 50.0);
        // Linear between the outermost centres, clamped outside: two kinks of |dσ/ds| |ds/dx|.
        let kinks = kink_bound(2.0, 2.0 * dsdx, longest_segment(&camera, (6, 6), step));
        out.push(reference_case(
            name.into(),
            Group::Geometry,
            "a ramp on a degenerate grid, oblique perspective",
            volume,
            linear_tf(0.0, 1.0, 0.2, 2.2)?,
            camera,
            settings(step),
            (6, 6),
            ramp_bound(kinks, 2.0, 1.0 / cells.max(1.0), 3.5, options),
        ));
    }
    // One at the device's largest 3D image dimension along x.
    let nx = options.max_image_dimension_3d.min(crate::scene::volume::MAX_DIMENSION);
    let data: Vec<u8> = (0..nx).map(|i| ((i as f64 * 255.0) / (nx - 1).max(1) as f64).round() as u8).collect();
    let long = Volume::new("long", [nx, 1, 1], [2.0 / nx as f64, 1.0, 1.0], VoxelData::U8(data))?;
    let step = 1e-3;
    // Rounded to u8, the value rises by 0 or 1 per voxel: s(t) is piecewise linear with slopes 0
    // and 1 / spacing, at most two kinks per rise (255 rises) plus the clamped ends, each a slope
    // jump of at most |dσ/ds| / spacing = (2 / 255) · nx / 2.
    let dsdx = 1.0 / (2.0 / nx as f64);
    let camera = perspective(DVec3::new(0.3, 0.8, 2.5), DVec3::ZERO, 40.0);
    let kinks = kink_bound(2.0 * 255.0 + 2.0, (2.0 / 255.0) * dsdx, longest_segment(&camera, (6, 6), step));
    out.push(reference_case(
        format!("volume {nx}×1×1 u8 (maxImageDimension3D)"),
        Group::Geometry,
        "a u8 ramp as long as the device allows along x, oblique view",
        long,
        linear_tf(0.0, 255.0, 0.2, 2.2)?,
        camera,
        settings(step),
        (6, 6),
        ramp_bound(kinks, 2.0 / 255.0, 1.0, 3.0, options),
    ));
    Ok(())
}

/// A TF of constant colour with σ linear from `s_lo` to `s_hi` over `[v0, v1]`.
fn linear_tf(v0: f64, v1: f64, s_lo: f64, s_hi: f64) -> Result<TransferFunction> {
    TransferFunction::from_extinction(vec![
        ControlPoint { value: v0, color: COLOR, extinction: s_lo },
        ControlPoint { value: v1, color: COLOR, extinction: s_hi },
    ])
}

/// The bound of a constant-colour ramp case: f32, the midpoint rule at σ's kinks, and the
/// hardware filter's weight resolution (`dsigma_ds` · one voxel's value difference · 2^-bits,
/// over the longest ray `length`). The table is exact (σ linear between its two end entries).
fn ramp_bound(kinks: f64, dsigma_ds: f64, voxel_difference: f64, length: f64, options: &MatrixOptions) -> Bound {
    let filter = dsigma_ds * voxel_difference * 2f64.powf(-(options.sub_texel_bits as f64)) * length;
    Bound {
        absolute: f32_bound() + tau_to_color(kinks + filter),
        geometric: false,
        why: format!(
            "{F32_RELATIVE:e} (max c + bg) + |c − bg| δτ, δτ = midpoint rule at kinks {kinks:.2e} + filter weights \
             {filter:.2e}"
        ),
    }
}

fn data_cases(_options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    let refusal = |name: &str, values: Vec<f32>, contains: &[&str]| Case {
        name: name.into(),
        group: Group::Data,
        description: "non-finite f32 voxels are refused at load, with the count and the first position".into(),
        kind: CaseKind::Refusal {
            outcome: Volume::new(name, [2, 2, 1], [1.0; 3], VoxelData::F32(values))
                .map(|v| v.name().to_string())
                .map_err(|e| e.to_string()),
            contains: contains.iter().map(|s| s.to_string()).collect(),
        },
    };
    out.push(refusal("NaN voxels", vec![0.0, f32::NAN, 1.0, f32::NAN], &["2 non-finite", "(1, 0, 0)"]));
    out.push(refusal("±Inf voxels", vec![1.0, 2.0, f32::INFINITY, f32::NEG_INFINITY], &["2 non-finite", "(0, 1, 0)"]));

    // Denormal voxels with a TF over [0, 1]: they are 0 for every purpose, never NaN.
    let denormals: Vec<f32> = (0..2 * 2 * 8).map(|i| [0.0, 1e-45, 1e-40, -1e-42, 1.1e-38][i % 5]).collect();
    let volume = Volume::new("denormals", [2, 2, 8], [1.0, 1.0, 0.25], VoxelData::F32(denormals))?;
    out.push(reference_case(
        "denormal voxels".into(),
        Group::Data,
        "voxels 1e-45 … 1.1e-38 (denormal or the smallest normals) under a TF over [0, 1]",
        volume,
        linear_tf(0.0, 1.0, 1.0, 3.0)?,
        ortho(DVec3::new(0.3, 0.2, 5.0), DVec3::ZERO, 1.4),
        settings(0.05),
        (4, 4),
        Bound {
            absolute: f32_bound(),
            geometric: false,
            why: "σ varies by 3e-38 over the data: the medium is constant to f32; f32 part only".into(),
        },
    ));
    // A TF whose whole domain is denormal: its reciprocal width is not an f32.
    let tiny =
        Volume::new("tiny", [2, 2, 2], [1.0; 3], VoxelData::F32(vec![0.0, 5e-40, 1e-39, 0.0, 0.0, 5e-40, 1e-39, 0.0]))?;
    out.push(Case {
        name: "TF domain of denormal width".into(),
        group: Group::Data,
        description: "a transfer function over [0, 1e-39]: 1 / width overflows f32, so the GPU cannot map values to \
                      the table; the renderer must refuse it"
            .into(),
        kind: CaseKind::Render(Box::new(RenderCase {
            volume: tiny,
            transfer_function: linear_tf(0.0, 1e-39, 0.5, 2.0)?,
            camera: slab_camera(1.0),
            settings: settings(0.05),
            width: 2,
            height: 2,
            expected: Expected::Refused { contains: vec!["transfer function".into(), "f32".into()] },
            bound: Bound { absolute: 0.0, geometric: false, why: "must refuse".into() },
            paths: all_paths(),
        })),
    });
    // Values near ±1e30 with a TF spanning them.
    let n = 16u32;
    let huge: Vec<f32> = (0..2 * 2 * n).map(|i| (-1e30 + 2e30 * ((i / 4) as f64 / (n - 1) as f64)) as f32).collect();
    let volume = Volume::new("huge", [2, 2, n], [1.0, 1.0, 2.0 / n as f64], VoxelData::F32(huge))?;
    let dsdz = 2e30 / ((n - 1) as f64 * 2.0 / n as f64);
    let dsigma = 1.8 / 2e30;
    let kinks = kink_bound(2.0, dsigma * dsdz, 0.02);
    let mut b = ramp_bound(kinks, dsigma, 2e30 / (n - 1) as f64, 3.0, _options);
    b.why = format!("values ±1e30: {}", b.why);
    out.push(reference_case(
        "values near ±1e30".into(),
        Group::Data,
        "an f32 ramp from −1e30 to 1e30 under a TF spanning it",
        volume,
        linear_tf(-1e30, 1e30, 0.2, 2.0)?,
        ortho(DVec3::new(0.3, 0.2, 5.0), DVec3::ZERO, 1.4),
        settings(0.02),
        (4, 4),
        b,
    ));
    // Constant volumes under non-constant TFs: the closed form at the TF's value.
    let kinked = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.1, 0.2, 0.3], extinction: 0.0 },
        ControlPoint { value: 0.5, color: COLOR, extinction: 2.0 },
        ControlPoint { value: 1.0, color: [0.1, 0.2, 0.3], extinction: 0.0 },
    ])?;
    for (value, name) in [(0.37f32, "constant volume between knots"), (0.5, "constant volume on a TF kink")] {
        let volume = builtin::constant([3, 3, 3], [2.0 / 3.0; 3], value)?;
        let mut s = settings(0.05);
        // 0.5 falls on entry 512 of 1025.
        s.lut_resolution = 1025;
        out.push(closed_form_case(
            name.into(),
            Group::Data,
            "every voxel one value; the medium is the TF at that value (table exact: knots on entries)",
            volume,
            kinked.clone(),
            perspective(DVec3::new(2.0, 1.5, 3.0), DVec3::ZERO, 50.0),
            s,
            (6, 6),
            geometric("closed form at the TF's value"),
        )?);
    }
    Ok(())
}

fn image_cases(_options: &MatrixOptions, out: &mut Vec<Case>) -> Result<()> {
    for (w, h) in [(1u32, 1u32), (2048, 1), (1, 2048)] {
        let (volume, tf) = constant_scene([2, 2, 2], [1.0; 3], 0.7)?;
        out.push(closed_form_case(
            format!("image {w}×{h}"),
            Group::Image,
            "degenerate image sizes: one pixel, one row, one column",
            volume,
            tf,
            perspective(DVec3::new(0.5, 0.3, 4.0), DVec3::ZERO, 40.0),
            settings(0.05),
            (w, h),
            geometric("closed form over the f64 ray"),
        )?);
    }
    // A cropped slab: the closed form over the box ∩ crop box.
    let (volume, tf) = constant_scene([2, 2, 2], [1.0; 3], 0.7)?;
    let mut s = settings(0.05);
    s.crop_box = Some(CropBox { min: DVec3::new(-0.5, -2.0, -0.25), max: DVec3::new(0.75, 0.5, 2.0) });
    let case = closed_form_case(
        "cropped slab".into(),
        Group::Geometry,
        "a crop box cutting the slab: the closed form over the box ∩ crop",
        volume,
        tf,
        perspective(DVec3::new(1.5, 1.0, 3.0), DVec3::ZERO, 50.0),
        s,
        (6, 6),
        geometric("closed form over the f64 ray in box ∩ crop"),
    )?;
    out.push(case);
    Ok(())
}
