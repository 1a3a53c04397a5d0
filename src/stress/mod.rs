//! The stability matrix: stiff and extreme cases of `NUMERICS.md` ("Stiff and extreme cases"),
//! each rendered by every GPU path and checked against an exact answer with a stated bound.
//!
//! No Vulkan here: cases are scenes (volume, transfer function, camera, settings, image size),
//! and the renderers are driven through [`crate::render`].
//!
//! # What a case checks
//!
//! Every pixel of every path must be finite and in range (colour in `[0, max colour + bg]`,
//! alpha in `[0, 1]`, up to a slack of `1e-6 · (max colour + bg)` for f32 rounding of the
//! colour sum), and within the case's bound of the expected answer on every channel (RGB and
//! A = 1 − T).
//!
//! The expected answer is, where one exists, a closed form per pixel ([`Expected::ConstantMedium`]):
//! a constant medium gives `I = c (1 − e^(−σL)) + e^(−σL) bg` with `L` the f64 length of the
//! pixel's ray inside the box (intersected with the crop box, after the near plane), from
//! [`crate::scene::intersect_box`]. Otherwise it is the f64 reference integrator
//! ([`crate::reference::render_image`], [`Expected::Reference`]); a case may also expect the
//! renderer to refuse the input ([`Expected::Refused`]).
//!
//! # Bounds
//!
//! A bound ([`Bound`]) is an absolute error per channel: an f32 part stated per case (usually
//! `1e-5 · (max colour + bg)`), plus the terms the case's physics adds (early termination's
//! `ε (max colour + bg)`, a step transfer function's uncertain step position, ...), plus, for
//! closed forms, the pixel's *geometric spread*: how much the exact answer changes over the
//! rays an f32 renderer cannot tell from the pixel's ray (origin moved by 4 f32 ulps of the
//! scene's scale along any axis, direction by 4 ulps, and the length inside the box by 4 ulps
//! of the box's size). The spread is what makes grazing rays and edges ill-conditioned; it is
//! zero for a well-conditioned pixel. Bounds are never widened to make a case pass: a case
//! that fails is reported as failing.
//!
//! Some measurements are reported but not counted as failures of the renderer: the naive
//! `T ← T (1 − α)` update (kept only as the bad case), Euler opacity (never used by the
//! renderer; computed on the CPU), and the low-precision slice accumulators of the precision
//! study.

mod cases;
mod expected;
mod report;
mod run;
mod schemes;

pub use cases::{cases, MatrixOptions};
pub use report::{Fix, FIXES};
pub use run::{run_case, run_matrix};
pub use schemes::{euler_table, SchemeRow};

use serde::Serialize;

use crate::render::params::TransmittanceUpdate;
use crate::render::{AccumulatorFormat, SliceGeometry, SliceOrder, SliceSettings};
use crate::scene::{Camera, RenderSettings, TransferFunction, Volume};

/// What part of `NUMERICS.md` a case exercises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Group {
    /// Extinction from 1e-8 to 1e8 per unit, σΔ from 1e-10 to 1e6, opacities exactly 0 and 1.
    Extinction,
    /// Up to 1e6 samples per ray: compensated against naive transmittance.
    Samples,
    /// Euler opacity `α = σΔ` against the exponential: CPU only, the unstable scheme.
    Euler,
    /// Early ray termination bias.
    EarlyTermination,
    /// Slice accumulator precision (RGBA8 / RGBA16F / RGBA32F).
    Accumulator,
    /// Step transfer functions and narrow peaks.
    TransferFunction,
    /// Degenerate cameras, rays, scales, spacings and volume shapes.
    Geometry,
    /// Non-finite, denormal, huge and constant data.
    Data,
    /// Degenerate image sizes.
    Image,
}

impl Group {
    /// A short heading for reports.
    pub fn title(self) -> &'static str {
        match self {
            Group::Extinction => "Extinction and step (σ, σΔ)",
            Group::Samples => "Many samples per ray",
            Group::Euler => "Euler opacity (CPU)",
            Group::EarlyTermination => "Early ray termination",
            Group::Accumulator => "Slice accumulators",
            Group::TransferFunction => "Stiff transfer functions",
            Group::Geometry => "Geometry",
            Group::Data => "Data",
            Group::Image => "Image sizes",
        }
    }
}

/// A rendering path a case runs with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RenderPath {
    /// The ray caster with a transmittance update.
    RayCast(TransmittanceUpdate),
    /// The slice compositor with these settings.
    Slice(SliceSettings),
}

impl RenderPath {
    /// A short label for reports.
    pub fn label(&self) -> String {
        match self {
            RenderPath::RayCast(TransmittanceUpdate::Compensated) => "raycast".into(),
            RenderPath::RayCast(TransmittanceUpdate::Product) => "raycast (naive T(1-α))".into(),
            RenderPath::Slice(s) => {
                let geometry = match s.geometry {
                    SliceGeometry::ObjectAligned { slices_per_voxel } => format!("object r={slices_per_voxel}"),
                    SliceGeometry::ObjectAlignedAtStep => "object at step".into(),
                    SliceGeometry::ViewAligned => "view".into(),
                };
                let order = match s.order {
                    SliceOrder::FrontToBack => "",
                    SliceOrder::BackToFront => " back-to-front",
                };
                let k = if s.slices_per_dispatch == SliceSettings::WHOLE_VOLUME {
                    "all".to_string()
                } else {
                    s.slices_per_dispatch.to_string()
                };
                let acc = match s.accumulator {
                    AccumulatorFormat::Rgba32F => "RGBA32F",
                    AccumulatorFormat::Rgba16F => "RGBA16F",
                    AccumulatorFormat::Rgba8 => "RGBA8",
                };
                format!("slice {geometry}{order} K={k} {acc}")
            }
        }
    }

    /// True for the slice compositor.
    pub fn is_slice(&self) -> bool {
        matches!(self, RenderPath::Slice(_))
    }
}

/// One path of a case, and whether its result counts.
#[derive(Debug, Clone)]
pub struct PathSpec {
    /// The path.
    pub path: RenderPath,
    /// False for measurements that are only reported (the naive product update, the
    /// low-precision accumulators): their errors are expected and never fail the matrix.
    pub counted: bool,
    /// `Some(substrings)`: this path must refuse the case (a setting it does not support) with
    /// an error containing them, instead of rendering it.
    pub refusal: Option<Vec<String>>,
    /// A remark for the report (the value NUMERICS.md gives, ...).
    pub note: String,
}

impl PathSpec {
    /// A counted path.
    pub fn counted(path: RenderPath) -> Self {
        Self { path, counted: true, refusal: None, note: String::new() }
    }

    /// A path that is only reported.
    pub fn reported(path: RenderPath, note: impl Into<String>) -> Self {
        Self { path, counted: false, refusal: None, note: note.into() }
    }
}

/// The exact answer a case is checked against.
#[derive(Debug, Clone)]
pub enum Expected {
    /// A constant medium of colour `color` and extinction `extinction` (possibly `+∞`):
    /// the closed form per pixel, with the geometric spread added to the bound.
    ConstantMedium {
        /// The medium's colour.
        color: [f64; 3],
        /// Its extinction per world unit.
        extinction: f64,
    },
    /// The f64 reference integrator at this relative tolerance.
    Reference {
        /// Relative tolerance of [`crate::reference::render_image`].
        tolerance: f64,
    },
    /// The renderer must refuse the input with an error containing every one of these strings.
    Refused {
        /// Substrings the error message must contain.
        contains: Vec<String>,
    },
}

impl Expected {
    /// A short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Expected::ConstantMedium { .. } => "closed form",
            Expected::Reference { .. } => "f64 reference",
            Expected::Refused { .. } => "refusal",
        }
    }
}

/// The error a case allows, per channel.
#[derive(Debug, Clone, Serialize)]
pub struct Bound {
    /// Absolute error allowed on every channel of every pixel.
    pub absolute: f64,
    /// True when each pixel's geometric spread is added (closed forms only).
    pub geometric: bool,
    /// Where the bound comes from, in words.
    pub why: String,
}

/// A rendered case: a scene, what it must give, and the paths that render it.
#[derive(Debug, Clone)]
pub struct RenderCase {
    /// The volume.
    pub volume: Volume,
    /// The transfer function.
    pub transfer_function: TransferFunction,
    /// The camera.
    pub camera: Camera,
    /// The settings (early termination off unless the case is about it).
    pub settings: RenderSettings,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// The exact answer.
    pub expected: Expected,
    /// The allowed error.
    pub bound: Bound,
    /// The paths to run.
    pub paths: Vec<PathSpec>,
}

/// What a case is.
#[derive(Debug, Clone)]
pub enum CaseKind {
    /// A render checked against an exact answer.
    Render(Box<RenderCase>),
    /// Building a volume must fail (non-finite data): `outcome` is what building it gave
    /// (`Ok` with the volume's name if it was wrongly accepted), `contains` what the error
    /// message must say.
    Refusal {
        /// `Err(message)` when refused.
        outcome: std::result::Result<String, String>,
        /// Substrings the message must contain (the count and the first position).
        contains: Vec<String>,
    },
    /// Euler and exponential opacity side by side on the CPU.
    Scheme(Vec<SchemeRow>),
}

/// One case of the matrix.
#[derive(Debug, Clone)]
pub struct Case {
    /// Unique name.
    pub name: String,
    /// Its group.
    pub group: Group,
    /// What it does and why it matters, one sentence.
    pub description: String,
    /// The case itself.
    pub kind: CaseKind,
}

/// The measurement of one path on one case.
#[derive(Debug, Clone, Serialize)]
pub struct PathResult {
    /// The path's label.
    pub path: String,
    /// Whether the result counts (see [`PathSpec::counted`]).
    pub counted: bool,
    /// Largest absolute error over every channel of every pixel (`NaN` if any pixel was not
    /// finite; `None` when nothing was rendered).
    pub max_error: Option<f64>,
    /// Mean signed error over the RGB channels of every pixel (the bias).
    pub mean_signed_error: Option<f64>,
    /// Largest error in transmittance relative to the exact transmittance, over pixels with
    /// `T > 1e-3`.
    pub max_relative_transmittance_error: Option<f64>,
    /// The bound at the pixel with the largest error-to-bound ratio.
    pub bound_at_worst: Option<f64>,
    /// Largest ratio of error to the pixel's bound (pass: ≤ 1).
    pub worst_ratio: Option<f64>,
    /// Largest geometric spread over the image (0 for well-conditioned images).
    pub max_spread: Option<f64>,
    /// Every channel of every pixel is finite.
    pub finite: bool,
    /// Every pixel is in range.
    pub in_range: bool,
    /// Samples the GPU took (TF lookups) over the image.
    pub samples: u64,
    /// Wall-clock time of the render, milliseconds.
    pub wall_ms: f64,
    /// The result.
    pub pass: bool,
    /// An error, a refusal, or another remark.
    pub note: String,
}

/// The results of one case.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case's name.
    pub name: String,
    /// Its group.
    pub group: Group,
    /// Its description.
    pub description: String,
    /// What it was checked against.
    pub expected: String,
    /// The bound's description and absolute part.
    pub bound: Option<Bound>,
    /// Image size, `width x height`.
    pub image: String,
    /// One entry per path.
    pub paths: Vec<PathResult>,
    /// The Euler table, for [`CaseKind::Scheme`].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scheme: Vec<SchemeRow>,
}

impl CaseResult {
    /// True when every counted path passed.
    pub fn pass(&self) -> bool {
        self.paths.iter().filter(|p| p.counted).all(|p| p.pass)
    }
}

/// The whole matrix.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The device's name and type.
    pub device: String,
    /// `maxImageDimension3D` of the device.
    pub max_image_dimension_3d: u32,
    /// True for the reduced matrix of the tests.
    pub reduced: bool,
    /// Every case.
    pub cases: Vec<CaseResult>,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// Validation-layer `(errors, warnings)` after the run, if the layer was on.
    pub validation: Option<(u64, u64)>,
}

impl Report {
    /// Counted path results that failed, as `case / path: note`.
    pub fn failures(&self) -> Vec<String> {
        self.cases
            .iter()
            .flat_map(|c| {
                c.paths.iter().filter(|p| p.counted && !p.pass).map(move |p| {
                    format!(
                        "{} / {}: max error {}, bound at worst {}, ratio {}, finite {}, in range {}{}",
                        c.name,
                        p.path,
                        report::fmt_opt(p.max_error),
                        report::fmt_opt(p.bound_at_worst),
                        report::fmt_opt(p.worst_ratio),
                        p.finite,
                        p.in_range,
                        if p.note.is_empty() { String::new() } else { format!(" ({})", p.note) }
                    )
                })
            })
            .collect()
    }

    /// Every pixel of every counted path was finite.
    pub fn all_finite(&self) -> bool {
        self.cases.iter().flat_map(|c| &c.paths).filter(|p| p.counted).all(|p| p.finite)
    }
}
