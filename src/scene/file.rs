//! Scene files (TOML): the volume, the transfer function, the camera, the image and the
//! settings. The format is documented in the README; examples live in `scenes/`.
//!
//! ```toml
//! [volume]
//! builtin = "marschner-lobb"   # or: file = "data.nhdr"
//! size = 41
//!
//! [transfer_function]
//! opacity = [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.8, 0.6, 0.5]]  # value, r, g, b, a per unit
//!
//! [camera]
//! projection = "perspective"
//! fov = 30.0
//! orbit = { azimuth = 30.0, elevation = 20.0, distance = 5.0 }
//!
//! [image]
//! width = 256
//! height = 256
//!
//! [render]
//! step = 0.5
//!
//! [slice]                      # the slice path's settings (`vkdvr render --path slice`)
//! geometry = "object"          # or "object-step" (the object axis, one slab per [render] step
//!                              # along the view), "view" (spacing = [render] step)
//! slices_per_voxel = 1
//! order = "front-to-back"
//! slices_per_dispatch = 1024   # or "all"
//! accumulator = "rgba32f"
//! ```

use std::path::{Path, PathBuf};

use glam::{DAffine3, DVec3};
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::render::{AccumulatorFormat, SliceGeometry, SliceOrder, SliceSettings};
use crate::scene::builtin::{self, GaussianBlob};
use crate::scene::loaders::OutOfCore;
use crate::scene::settings::{
    BoxConvention, ClipPlane, CompositingMode, CropBox, Filtering, Light, Preintegration, RenderSettings, Shading,
    StepSize,
};
use crate::scene::transfer_function::{ControlPoint, TransferFunction};
use crate::scene::{Camera, Projection, Volume};

/// A parsed scene, with its volume loaded.
#[derive(Debug, Clone)]
pub struct Scene {
    /// A short name (the file stem, or "demo").
    pub name: String,
    /// The volume.
    pub volume: Volume,
    /// The transfer function.
    pub transfer_function: TransferFunction,
    /// The camera.
    pub camera: Camera,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Render settings.
    pub settings: RenderSettings,
    /// `[render] step_error`: choose the step for this RGB RMSE budget
    /// ([`crate::render::choose_step`], from multiples of `settings.step`) before rendering.
    /// The library's [`crate::Renderer`] renders `settings.step` as given; the command line
    /// applies this.
    pub step_error: Option<f64>,
    /// `[render] step_filter`: whether the step rule may change the filter at the step it
    /// chooses ([`crate::render::FilterChoice`]); it applies only with a budget
    /// ([`Scene::check_step_filter`]).
    pub step_filter: crate::render::FilterChoice,
    /// Settings of the slice path (the `[slice]` section; defaults when absent).
    pub slice: SliceSettings,
    /// The frame the scene file's coordinates were given in.
    pub frame: SceneFrame,
    /// The map from the volume frame, in which [`Scene::camera`] and [`Scene::settings`] are
    /// held (what both paths render in), to the frame of the scene file: the volume's placement
    /// under [`SceneFrame::World`], the identity under [`SceneFrame::Index`].
    pub volume_to_scene: DAffine3,
}

/// The frame of a scene file's coordinates (camera, clip planes, crop box, light): `[volume]
/// frame = "world"` (the default) or `"index"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneFrame {
    /// The volume file's world: its placement (space directions and origin, affine,
    /// orientation and position) applied, so flipped axes are not mirrored and oblique grids lie
    /// as the file says. Files without a placement are centred on the origin, index axes along
    /// the world axes.
    #[default]
    World,
    /// The index frame: the cell box centred on the origin, index axes as coordinate axes, the
    /// placement ignored (the image is mirrored along an axis that the file flips).
    Index,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    volume: VolumeSection,
    transfer_function: TransferFunctionSection,
    #[serde(default)]
    camera: CameraSection,
    #[serde(default)]
    image: ImageSection,
    #[serde(default)]
    render: RenderSection,
    #[serde(default)]
    slice: SliceSection,
}

/// The `[slice]` section: settings of the slice path.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SliceSection {
    /// "object" (object-aligned) or "view" (view-aligned).
    geometry: Option<String>,
    /// Object-aligned slices per voxel layer.
    slices_per_voxel: Option<u32>,
    /// "front-to-back" or "back-to-front".
    order: Option<String>,
    /// K, or "all".
    slices_per_dispatch: Option<DispatchSpec>,
    /// "rgba32f", "rgba16f" or "rgba8".
    accumulator: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum DispatchSpec {
    Count(i64),
    Named(String),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct VolumeSection {
    builtin: Option<String>,
    file: Option<PathBuf>,
    /// Grid size for built-ins (cube side, or `[x, y, z]`).
    size: Option<SizeSpec>,
    /// Constant built-in value.
    value: Option<f32>,
    /// Ramp axis: "x", "y" or "z".
    axis: Option<String>,
    /// World spacing for `constant` and `ramp` (default: box [-1, 1]^3).
    spacing: Option<[f64; 3]>,
    blobs: Option<Vec<BlobSpec>>,
    /// Value-noise lattice spacing in voxels.
    cell: Option<u32>,
    /// Value-noise seed.
    seed: Option<u32>,
    /// Raw files: voxel type, dims, spacing, endianness.
    #[serde(rename = "type")]
    voxel_type: Option<String>,
    dims: Option<[u32; 3]>,
    endian: Option<String>,
    /// DICOM folders: the SeriesInstanceUID to load (default: the largest series).
    series: Option<String>,
    /// "world" (the default: the file's placement) or "index" (the index frame).
    frame: Option<String>,
    /// "auto" (the default), "always" or "never": whether the voxels stay in the file and are
    /// read brick by brick (raw files and raw-encoded NRRD).
    out_of_core: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum SizeSpec {
    Cube(u32),
    Dims([u32; 3]),
}

impl SizeSpec {
    fn dims(&self) -> [u32; 3] {
        match *self {
            SizeSpec::Cube(n) => [n; 3],
            SizeSpec::Dims(d) => d,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BlobSpec {
    centre: [f64; 3],
    sigma: f64,
    amplitude: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TransferFunctionSection {
    /// `[value, r, g, b, opacity per unit_distance]` points, opacity linear between them; with
    /// `color` (or a ParaView colour file), `[value, opacity per unit_distance]`.
    opacity: Option<Vec<Vec<f64>>>,
    /// `[value, r, g, b]` points: a separate colour function (VTK's convention).
    color: Option<Vec<Vec<f64>>>,
    /// `[value, r, g, b, extinction per world unit]` points, extinction linear between them.
    extinction: Option<Vec<[f64; 5]>>,
    /// The distance opacities refer to (default 1 world unit).
    unit_distance: Option<f64>,
    /// A JSON control-point file like `shared/data/tf/*.json`, or a ParaView colour-map preset.
    file: Option<PathBuf>,
    /// A named preset.
    preset: Option<String>,
}

/// Rows of exactly `n` numbers from the `key` list, with an error naming the key and the point.
fn fixed_rows<const N: usize>(rows: &[Vec<f64>], key: &str, form: &str) -> Result<Vec<[f64; N]>> {
    rows.iter()
        .enumerate()
        .map(|(i, row)| {
            <[f64; N]>::try_from(row.as_slice()).map_err(|_| {
                Error::InvalidTransferFunction(format!(
                    "{key} point {i} has {} numbers; expected {N}: {form}",
                    row.len()
                ))
            })
        })
        .collect()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraSection {
    #[serde(default = "perspective")]
    projection: String,
    #[serde(default = "default_fov")]
    fov: f64,
    /// Orthographic image height in world units (default: fits the volume).
    height: Option<f64>,
    eye: Option<[f64; 3]>,
    /// Default: the centre of the volume.
    target: Option<[f64; 3]>,
    /// Default: superior for anatomical data in the world frame, else +y.
    up: Option<[f64; 3]>,
    orbit: Option<OrbitSpec>,
    #[serde(default)]
    near: f64,
}

impl Default for CameraSection {
    fn default() -> Self {
        Self {
            projection: perspective(),
            fov: default_fov(),
            height: None,
            eye: None,
            target: None,
            up: None,
            orbit: None,
            near: 0.0,
        }
    }
}

fn perspective() -> String {
    "perspective".into()
}
fn default_fov() -> f64 {
    30.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct OrbitSpec {
    #[serde(default)]
    azimuth: f64,
    #[serde(default)]
    elevation: f64,
    /// Distance from the target; default: 2.2 × the volume's diagonal.
    distance: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ImageSection {
    #[serde(default = "default_size")]
    width: u32,
    #[serde(default = "default_size")]
    height: u32,
}

impl Default for ImageSection {
    fn default() -> Self {
        Self { width: default_size(), height: default_size() }
    }
}

fn default_size() -> u32 {
    512
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RenderSection {
    /// Step in voxels (fraction of the smallest spacing).
    step: Option<f64>,
    /// Step in world units (overrides `step`).
    step_world: Option<f64>,
    /// An RGB RMSE budget: the coarsest multiple of the step whose estimated error is within it.
    step_error: Option<f64>,
    /// "scene" (the default) or "fastest": whether the step rule may change the filter.
    step_filter: Option<String>,
    /// Transmittance threshold for early ray termination; 0 turns it off.
    early_termination: Option<f64>,
    jitter_seed: Option<u32>,
    background: Option<[f64; 3]>,
    lut_resolution: Option<u32>,
    /// "packed" (the default), "manual" or "hardware".
    filtering: Option<String>,
    /// "emission-absorption", "maximum", "minimum", "average", "additive", "isosurface".
    mode: Option<String>,
    /// Iso value for `mode = "isosurface"`, in data units.
    iso: Option<f64>,
    /// Blinn–Phong shading; `true` for the defaults or a table.
    shading: Option<ShadingSpec>,
    /// Gradient-opacity reference magnitude (data units per world unit).
    gradient_opacity: Option<f64>,
    /// Pre-integration: `true` (256 entries) or the table resolution.
    preintegration: Option<PreintegrationSpec>,
    /// Clip planes `[nx, ny, nz, d]`, keeping `n · p <= d`.
    clip_planes: Option<Vec<[f64; 4]>>,
    /// Crop box in world units.
    crop_box: Option<CropSpec>,
    /// Skip bricks the transfer function leaves empty (default true).
    empty_space_skipping: Option<bool>,
    /// `"cells"` (default) or `"voxel-centres"` (VTK's box).
    #[serde(rename = "box")]
    box_convention: Option<String>,
    /// Bytes the volume's device images may take; beyond, the volume is bricked.
    memory_budget: Option<u64>,
    /// Brick the volume with bricks of this many voxels per side.
    brick_size: Option<u32>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum ShadingSpec {
    On(bool),
    Table(ShadingTable),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ShadingTable {
    /// "headlight" or a direction `[x, y, z]` towards the light.
    light: Option<LightSpec>,
    ambient: Option<f64>,
    diffuse: Option<f64>,
    specular: Option<f64>,
    shininess: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum LightSpec {
    Named(String),
    Direction([f64; 3]),
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum PreintegrationSpec {
    On(bool),
    Resolution(u32),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CropSpec {
    min: [f64; 3],
    max: [f64; 3],
}

/// The largest scene file read (64 MiB): a scene is a few sections of keys, and even one with
/// inline control points by the thousand is well under a megabyte.
pub const MAX_SCENE_FILE_BYTES: u64 = 64 << 20;

/// Largest image side a scene file may ask for (devices limit further).
pub const MAX_IMAGE_SIDE: u32 = 16384;

impl Scene {
    /// Reads and parses a scene file; relative paths in it are relative to its folder.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, None)
    }

    /// [`Scene::load`], with `out_of_core` in place of the file's `[volume] out_of_core` where
    /// given (the command line's `--out-of-core`).
    pub fn load_with(path: &Path, out_of_core: Option<OutOfCore>) -> Result<Self> {
        let text = crate::scene::loaders::read_text(path, MAX_SCENE_FILE_BYTES)
            .map_err(|problem| Error::SceneFile { path: path.to_path_buf(), problem })?;
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("scene").to_string();
        Self::parse_with(&text, &name, path.parent().unwrap_or(Path::new(".")), path, out_of_core)
    }

    /// Parses scene text. `base` resolves relative paths; `origin` names the file in errors.
    pub fn parse(text: &str, name: &str, base: &Path, origin: &Path) -> Result<Self> {
        Self::parse_with(text, name, base, origin, None)
    }

    fn parse_with(text: &str, name: &str, base: &Path, origin: &Path, out_of_core: Option<OutOfCore>) -> Result<Self> {
        let fail = |problem: String| Error::SceneFile { path: origin.to_path_buf(), problem };
        let file: SceneFile = toml::from_str(text).map_err(|e| fail(e.to_string()))?;
        let out_of_core = match (out_of_core, file.volume.out_of_core.as_deref()) {
            (Some(o), _) => o,
            (None, None) => OutOfCore::Auto,
            (None, Some(text)) => text.parse().map_err(|e: String| fail(format!("[volume] {e}")))?,
        };
        let volume = build_volume(&file.volume, base, out_of_core).map_err(|e| wrap(e, origin))?;
        let transfer_function = build_transfer_function(&file.transfer_function, base, volume.value_range())
            .map_err(|e| wrap(e, origin))?;
        let settings = build_settings(&file.render).map_err(&fail)?;
        let (width, height) = (file.image.width, file.image.height);
        if !(1..=MAX_IMAGE_SIDE).contains(&width) || !(1..=MAX_IMAGE_SIDE).contains(&height) {
            return Err(fail(format!("image {width}x{height}: each side must be in 1..={MAX_IMAGE_SIDE}")));
        }
        let slice = build_slice(&file.slice).map_err(|m| fail(format!("[slice]: {m}")))?;
        let frame = match file.volume.frame.as_deref() {
            None | Some("world") => SceneFrame::World,
            Some("index") => SceneFrame::Index,
            Some(other) => {
                return Err(fail(format!(
                    "[volume] frame = \"{other}\": expected \"world\" (the file's placement, the default) or \"index\""
                )))
            }
        };
        // The paths render in the volume frame: a world-frame scene is carried into it by the
        // inverse of the (right-handed) placement.
        let (volume, volume_to_scene, space) = match frame {
            SceneFrame::World => {
                // The origin never reaches the GPU itself (the scene is carried into the volume
                // frame in f64), but a world around it is beyond the f32 range of the camera and
                // the planes, which were refused later with errors about values the file never
                // wrote (the default camera's eye, around the volume's centre): name the cause.
                if let Some(o) = volume.placement().origin {
                    if !o.to_array().into_iter().all(crate::scene::fits_f32) {
                        return Err(fail(format!(
                            "[volume] the placement origin {:?} is not finite in f32 (at most 3.4e38), so the world \
                             around it cannot be rendered; frame = \"index\" renders the volume in index coordinates",
                            o.to_array()
                        )));
                    }
                }
                let (volume, _) = volume.right_handed();
                let map = volume.volume_to_world();
                let space = volume.placement().space;
                (volume, map, space)
            }
            SceneFrame::Index => (volume, DAffine3::IDENTITY, crate::scene::Space::Unnamed),
        };
        let camera = build_camera(&file.camera, &volume, &volume_to_scene, space).map_err(|e| wrap(e, origin))?;
        camera.frame().map_err(|e| wrap(e, origin))?;
        let scene_to_volume = volume_to_scene.inverse();
        let camera = camera.transformed(&scene_to_volume);
        let settings = settings.in_volume_frame(&volume_to_scene).map_err(|e| wrap(e, origin))?;
        settings.validate(&volume).map_err(|e| wrap(e, origin))?;
        let step_error = file.render.step_error;
        if let Some(budget) = step_error {
            crate::render::StepRule::new(budget).validate().map_err(|e| fail(format!("[render] step_error: {e}")))?;
        }
        // Checked against a budget where the budget is known: the command line's --step-error
        // may supply it (main.rs, Scene::check_step_filter).
        let step_filter = match file.render.step_filter.as_deref() {
            None => crate::render::FilterChoice::Scene,
            Some(text) => text.parse().map_err(|e| fail(format!("[render] step_filter {e}")))?,
        };
        Ok(Self {
            name: name.to_string(),
            volume,
            transfer_function,
            camera,
            width,
            height,
            settings,
            step_error,
            step_filter,
            slice,
            frame,
            volume_to_scene,
        })
    }

    /// The command line's `--step-error` and `--step-filter` over the scene's keys, then
    /// [`Scene::check_step_filter`].
    pub fn override_step_rule(
        &mut self,
        step_error: Option<f64>,
        step_filter: Option<crate::render::FilterChoice>,
    ) -> std::result::Result<(), String> {
        self.step_error = step_error.or(self.step_error);
        self.step_filter = step_filter.unwrap_or(self.step_filter);
        self.check_step_filter()
    }

    /// An error where `step_filter` asks the step rule for something and there is no budget
    /// for it to work with (`step_error`, or the command line's `--step-error` once applied).
    pub fn check_step_filter(&self) -> std::result::Result<(), String> {
        if self.step_filter != crate::render::FilterChoice::Scene && self.step_error.is_none() {
            return Err(format!(
                "{}: [render] step_filter (or --step-filter) says what the step rule may do, and there is no step \
                 error budget ([render] step_error or --step-error)",
                self.name
            ));
        }
        Ok(())
    }

    /// The step rule of `[render] step_error` and `step_filter`; `None` without a budget.
    pub fn step_rule(&self) -> Option<crate::render::StepRule> {
        self.step_error
            .map(|budget| crate::render::StepRule { filter: self.step_filter, ..crate::render::StepRule::new(budget) })
    }

    /// The scene's frame on `path`: its camera, settings and image size.
    pub fn frame<'a>(&'a self, path: &'a crate::render::RenderPath) -> crate::render::Frame<'a> {
        crate::render::Frame {
            path,
            camera: &self.camera,
            settings: &self.settings,
            width: self.width,
            height: self.height,
        }
    }

    /// The built-in demo scene.
    pub fn demo() -> Result<Self> {
        Self::parse(DEMO_SCENE, "demo", Path::new("."), Path::new("<built-in demo>"))
    }
}

/// The demo scene's text (also in `scenes/demo.toml`).
pub const DEMO_SCENE: &str = include_str!("../../scenes/demo.toml");

fn wrap(e: Error, origin: &Path) -> Error {
    match e {
        e @ (Error::SceneFile { .. }
        | Error::VolumeFile { .. }
        | Error::TransferFunctionFile { .. }
        | Error::Io { .. }) => e,
        other => Error::SceneFile { path: origin.to_path_buf(), problem: other.to_string() },
    }
}

fn build_volume(v: &VolumeSection, base: &Path, out_of_core: OutOfCore) -> Result<Volume> {
    let invalid = |m: String| Error::InvalidVolume(m);
    if v.builtin.is_some() && v.out_of_core.is_some() {
        return Err(invalid("`out_of_core` is for volume files, not built-ins (they are made in memory)".into()));
    }
    match (&v.builtin, &v.file) {
        (Some(_), Some(_)) => Err(invalid("give either `builtin` or `file`, not both".into())),
        (None, None) => Err(invalid("the [volume] section needs `builtin` or `file`".into())),
        (None, Some(file)) => {
            let path = base.join(file);
            if let Some(uid) = &v.series {
                if v.voxel_type.is_some() || v.dims.is_some() {
                    return Err(invalid("`series` is for DICOM folders, not with `type` and `dims`".into()));
                }
                if out_of_core == OutOfCore::Always {
                    return Err(invalid("out of core reads raw files and raw-encoded NRRD, not DICOM series".into()));
                }
                return crate::scene::sources::load_dicom_series(&path, uid);
            }
            match (&v.voxel_type, v.dims) {
                (Some(t), Some(dims)) => crate::scene::sources::load_raw_described(
                    &path,
                    dims,
                    t,
                    v.spacing,
                    v.endian.as_deref(),
                    out_of_core,
                ),
                (None, None) => crate::scene::loaders::load_with_options(&path, out_of_core).map(|(v, _)| v),
                _ => Err(invalid("a raw file needs both `type` and `dims`".into())),
            }
        }
        (Some(name), None) => {
            let dims = v.size.as_ref().map(SizeSpec::dims);
            let box_spacing = |d: [u32; 3]| [2.0 / d[0] as f64, 2.0 / d[1] as f64, 2.0 / d[2] as f64];
            match name.as_str() {
                "marschner-lobb" => {
                    let d = dims.unwrap_or([41; 3]);
                    builtin::sample_field("marschner-lobb", d, builtin::marschner_lobb_value)
                }
                "constant" => {
                    let d = dims.unwrap_or([8; 3]);
                    builtin::constant(d, v.spacing.unwrap_or(box_spacing(d)), v.value.unwrap_or(1.0))
                }
                "ramp" => {
                    let d = dims.unwrap_or([32; 3]);
                    let axis = match v.axis.as_deref().unwrap_or("z") {
                        "x" => 0,
                        "y" => 1,
                        "z" => 2,
                        other => return Err(invalid(format!("ramp axis `{other}`: use x, y or z"))),
                    };
                    builtin::linear_ramp(d, v.spacing.unwrap_or(box_spacing(d)), axis)
                }
                "blobs" | "demo" => {
                    let d = dims.unwrap_or([96; 3]);
                    let blobs = match &v.blobs {
                        Some(list) => list
                            .iter()
                            .map(|b| {
                                if !(b.sigma.is_finite() && b.sigma > 0.0 && b.amplitude.is_finite()) {
                                    return Err(invalid(format!(
                                        "blob sigma {} / amplitude {} invalid",
                                        b.sigma, b.amplitude
                                    )));
                                }
                                Ok(GaussianBlob {
                                    centre: DVec3::from(b.centre),
                                    sigma: b.sigma,
                                    amplitude: b.amplitude,
                                })
                            })
                            .collect::<Result<Vec<_>>>()?,
                        None => builtin::demo_blobs(),
                    };
                    builtin::gaussian_blobs(d, &blobs)
                }
                "noise" => builtin::value_noise(dims.map_or(128, |d| d[0]), v.cell.unwrap_or(16), v.seed.unwrap_or(1)),
                other => Err(invalid(format!(
                    "unknown built-in volume `{other}`; built-ins: marschner-lobb, constant, ramp, blobs, demo, noise"
                ))),
            }
        }
    }
}

fn build_transfer_function(t: &TransferFunctionSection, base: &Path, range: (f64, f64)) -> Result<TransferFunction> {
    use crate::scene::loaders::TransferFunctionFile;
    let invalid = |m: &str| Error::InvalidTransferFunction(m.to_string());
    let unit_distance = t.unit_distance.unwrap_or(1.0);
    // Separate opacity points `[value, opacity]`, used with `color` or a ParaView colour file.
    let scalar_opacity = |what: &str| -> Result<Vec<(f64, f64)>> {
        let rows = t.opacity.as_deref().ok_or_else(|| {
            invalid(&format!("{what} needs `opacity = [[value, opacity], ...]` (opacity per unit_distance)"))
        })?;
        Ok(fixed_rows::<2>(rows, "opacity", &format!("[value, opacity] (with {what})"))?
            .into_iter()
            .map(|[v, a]| (v, a))
            .collect())
    };
    if let Some(color) = &t.color {
        if t.extinction.is_some() || t.file.is_some() || t.preset.is_some() {
            return Err(invalid("`color` goes with `opacity` only, not with `extinction`, `file` or `preset`"));
        }
        let color: Vec<_> = fixed_rows::<4>(color, "color", "[value, r, g, b]")?
            .into_iter()
            .map(|[v, r, g, b]| (v, [r, g, b]))
            .collect();
        let opacity = scalar_opacity("`color`")?;
        return TransferFunction::from_color_and_opacity(&color, &opacity, unit_distance);
    }
    if let Some(file) = &t.file {
        if t.extinction.is_some() || t.preset.is_some() {
            return Err(invalid("give exactly one of `opacity`, `extinction`, `file` or `preset`"));
        }
        let path = base.join(file);
        let problem = |problem: String| Error::TransferFunctionFile { path: path.clone(), problem };
        return match crate::scene::sources::read_transfer_function_file(&path)? {
            TransferFunctionFile::Points(tf) => {
                if t.opacity.is_some() || t.unit_distance.is_some() {
                    return Err(invalid(&format!(
                        "{} holds complete control points (colour and opacity): `opacity` and `unit_distance` \
                         are only for ParaView colour presets",
                        file.display()
                    )));
                }
                Ok(tf)
            }
            TransferFunctionFile::ParaView(preset) => {
                let opacity = match t.opacity {
                    Some(_) => Some(scalar_opacity("a ParaView colour file")?),
                    None => None,
                };
                preset.transfer_function(opacity.as_deref(), unit_distance).map_err(|e| problem(e.0))
            }
        };
    }
    let given = [t.opacity.is_some(), t.extinction.is_some(), t.preset.is_some()];
    if given.iter().filter(|&&g| g).count() != 1 {
        return Err(invalid(
            "give exactly one of `opacity`, `extinction`, `file` or `preset` (or `color` with `opacity`)",
        ));
    }
    if let Some(points) = &t.opacity {
        let rows =
            fixed_rows::<5>(points, "opacity", "[value, r, g, b, opacity] (or give `color` for separate functions)")?;
        let pts: Vec<_> = rows.iter().map(|p| (p[0], [p[1], p[2], p[3]], p[4])).collect();
        return TransferFunction::from_opacity(&pts, unit_distance);
    }
    if let Some(points) = &t.extinction {
        let pts =
            points.iter().map(|p| ControlPoint { value: p[0], color: [p[1], p[2], p[3]], extinction: p[4] }).collect();
        return TransferFunction::from_extinction(pts);
    }
    match &t.preset {
        Some(name) => crate::scene::sources::preset(name, range),
        None => Err(invalid("no transfer function given")),
    }
}

/// The camera in the scene file's frame: targets the volume's centre unless told otherwise; for
/// anatomical data in the world frame, up is superior and orbit azimuth 0 faces the patient.
fn build_camera(
    c: &CameraSection,
    volume: &Volume,
    volume_to_scene: &DAffine3,
    space: crate::scene::Space,
) -> Result<Camera> {
    let diagonal = volume.extent().length();
    let projection = match c.projection.as_str() {
        // Checked here, not only in the camera: the default orbit distance divides by
        // sin(fov / 2), and a bad fov would surface as an infinite eye instead.
        "perspective" if !(c.fov > 0.0 && c.fov < 180.0) => {
            return Err(Error::InvalidCamera(format!("[camera] fov {}° is not in (0°, 180°)", c.fov)))
        }
        "perspective" => Projection::Perspective { fov_y_degrees: c.fov },
        "orthographic" => Projection::Orthographic { height: c.height.unwrap_or(diagonal * 1.05) },
        other => return Err(Error::InvalidCamera(format!("projection `{other}`: use perspective or orthographic"))),
    };
    let target = c.target.map_or_else(|| volume_to_scene.transform_point3(DVec3::ZERO), DVec3::from);
    let anatomy = space.anterior_superior();
    let up = c.up.map(DVec3::from).or(anatomy.map(|(_, superior)| superior)).unwrap_or(DVec3::Y);
    let mut camera = match (&c.eye, &c.orbit) {
        (Some(_), Some(_)) => return Err(Error::InvalidCamera("give either `eye` or `orbit`, not both".into())),
        (Some(eye), None) => Camera::look_at(DVec3::from(*eye), target, up, projection),
        (None, orbit) => {
            let (az, el, dist) = orbit.as_ref().map_or((30.0, 20.0, None), |o| (o.azimuth, o.elevation, o.distance));
            // Default distance: the volume's bounding sphere fills the field of view.
            let distance = dist.unwrap_or_else(|| match projection {
                Projection::Perspective { fov_y_degrees } => 0.5 * diagonal / (0.5 * fov_y_degrees.to_radians()).sin(),
                Projection::Orthographic { .. } => 2.0 * diagonal,
            });
            match anatomy {
                Some((anterior, _)) => Camera::orbit_from(target, distance, az, el, up, anterior, projection),
                None => Camera::orbit(target, distance, az, el, up, projection),
            }
        }
    };
    camera.near = c.near;
    Ok(camera)
}

fn build_settings(r: &RenderSection) -> std::result::Result<RenderSettings, String> {
    let mut s = RenderSettings::default();
    if let Some(step) = r.step {
        s.step = StepSize::Voxels(step);
    }
    if let Some(step) = r.step_world {
        s.step = StepSize::World(step);
    }
    if let Some(eps) = r.early_termination {
        // 0 turns termination off (README); NaN or a negative value is a mistake, and mapping
        // it to "off" as well would hide it.
        if !(0.0..1.0).contains(&eps) {
            return Err(format!("[render] early_termination {eps} is not in [0, 1) (0 turns it off)"));
        }
        s.early_termination = (eps > 0.0).then_some(eps);
    }
    s.jitter_seed = r.jitter_seed;
    if let Some(bg) = r.background {
        s.background = bg;
    }
    if let Some(n) = r.lut_resolution {
        s.lut_resolution = n;
    }
    match r.filtering.as_deref() {
        None | Some("packed") => {}
        Some("hardware") => s.filtering = Filtering::Hardware,
        Some("manual") => s.filtering = Filtering::Manual,
        Some(other) => return Err(format!("filtering `{other}`: use packed, manual or hardware")),
    }
    s.mode = match (r.mode.as_deref(), r.iso) {
        (None | Some("emission-absorption"), None) => CompositingMode::EmissionAbsorption,
        (Some("maximum"), None) => CompositingMode::Maximum,
        (Some("minimum"), None) => CompositingMode::Minimum,
        (Some("average"), None) => CompositingMode::Average,
        (Some("additive"), None) => CompositingMode::Additive,
        (Some("isosurface"), Some(value)) => CompositingMode::Isosurface { value },
        (Some("isosurface"), None) => return Err("mode = \"isosurface\" needs `iso`".into()),
        (_, Some(_)) => return Err("`iso` is only for mode = \"isosurface\"".into()),
        (Some(other), None) => {
            return Err(format!(
                "mode `{other}`: use emission-absorption, maximum, minimum, average, additive or isosurface"
            ))
        }
    };
    s.shading = match &r.shading {
        None | Some(ShadingSpec::On(false)) => None,
        Some(ShadingSpec::On(true)) => Some(Shading::default()),
        Some(ShadingSpec::Table(t)) => {
            let d = Shading::default();
            let light = match &t.light {
                None => Light::Headlight,
                Some(LightSpec::Named(n)) if n == "headlight" => Light::Headlight,
                Some(LightSpec::Named(n)) => return Err(format!("light `{n}`: use \"headlight\" or [x, y, z]")),
                Some(LightSpec::Direction(v)) => Light::Directional { towards: DVec3::from(*v) },
            };
            Some(Shading {
                light,
                ambient: t.ambient.unwrap_or(d.ambient),
                diffuse: t.diffuse.unwrap_or(d.diffuse),
                specular: t.specular.unwrap_or(d.specular),
                shininess: t.shininess.unwrap_or(d.shininess),
            })
        }
    };
    s.gradient_opacity = r.gradient_opacity;
    s.preintegration = match r.preintegration {
        None | Some(PreintegrationSpec::On(false)) => None,
        Some(PreintegrationSpec::On(true)) => Some(Preintegration::default()),
        Some(PreintegrationSpec::Resolution(n)) => Some(Preintegration { resolution: n }),
    };
    s.clip_planes = r
        .clip_planes
        .iter()
        .flatten()
        .map(|p| ClipPlane { normal: DVec3::new(p[0], p[1], p[2]), offset: p[3] })
        .collect();
    s.crop_box = r.crop_box.as_ref().map(|c| CropBox { min: DVec3::from(c.min), max: DVec3::from(c.max) });
    s.box_convention = match r.box_convention.as_deref() {
        None | Some("cells") => BoxConvention::Cells,
        Some("voxel-centres") | Some("voxel-centers") => BoxConvention::VoxelCentres,
        Some(other) => {
            return Err(format!(
                "box = \"{other}\": expected \"cells\" (the voxels' cells, the default) or \"voxel-centres\" (the box \
                 spanned by the voxel centres, as VTK)"
            ))
        }
    };
    if let Some(skip) = r.empty_space_skipping {
        s.empty_space_skipping = skip;
    }
    s.memory_budget = r.memory_budget.or(s.memory_budget);
    s.brick_size = r.brick_size.or(s.brick_size);
    Ok(s)
}

/// The slice path's settings from the `[slice]` section; missing keys keep
/// [`SliceSettings::default`].
fn build_slice(section: &SliceSection) -> std::result::Result<SliceSettings, String> {
    let geometry = match (section.geometry.as_deref(), section.slices_per_voxel) {
        (None | Some("object"), r) => SliceGeometry::ObjectAligned { slices_per_voxel: r.unwrap_or(1) },
        (Some("object-step"), None) => SliceGeometry::ObjectAlignedAtStep,
        (Some("view"), None) => SliceGeometry::ViewAligned,
        (Some("object-step"), Some(_)) => {
            return Err(
                "`slices_per_voxel` is for geometry = \"object\"; \"object-step\" slabs follow [render] step".into()
            )
        }
        (Some("view"), Some(_)) => {
            return Err(
                "`slices_per_voxel` is for geometry = \"object\"; view-aligned slices are [render] step apart".into()
            )
        }
        (Some(other), _) => return Err(format!("geometry `{other}`: use \"object\", \"object-step\" or \"view\"")),
    };
    let mut s = SliceSettings { geometry, ..SliceSettings::default() };
    if let Some(order) = section.order.as_deref() {
        s.order = match order {
            "front-to-back" => SliceOrder::FrontToBack,
            "back-to-front" => SliceOrder::BackToFront,
            other => return Err(format!("order `{other}`: use \"front-to-back\" or \"back-to-front\"")),
        };
    }
    s.slices_per_dispatch = match &section.slices_per_dispatch {
        None => s.slices_per_dispatch,
        Some(DispatchSpec::Named(n)) if n == "all" => SliceSettings::WHOLE_VOLUME,
        Some(DispatchSpec::Named(n)) => return Err(format!("slices_per_dispatch `{n}`: use a count >= 1 or \"all\"")),
        Some(DispatchSpec::Count(k)) => match u32::try_from(*k) {
            Ok(k) if k >= 1 => k,
            _ => return Err(format!("slices_per_dispatch {k}: use a count in 1..={} or \"all\"", u32::MAX - 1)),
        },
    };
    if let Some(a) = section.accumulator.as_deref() {
        s.accumulator = match a {
            "rgba32f" => AccumulatorFormat::Rgba32F,
            "rgba16f" => AccumulatorFormat::Rgba16F,
            "rgba8" => AccumulatorFormat::Rgba8,
            other => return Err(format!("accumulator `{other}`: use \"rgba32f\", \"rgba16f\" or \"rgba8\"")),
        };
    }
    s.validate().map_err(|e| e.to_string())?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scene> {
        Scene::parse(text, "t", Path::new("."), Path::new("t.toml"))
    }

    #[test]
    fn step_error_is_read_and_absent_by_default() {
        let base = "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n";
        assert_eq!(parse(base).unwrap().step_error, None);
        let s = parse(&format!("{base}[render]\nstep = 0.25\nstep_error = 0.004\n")).unwrap();
        assert_eq!(s.step_error, Some(0.004));
        assert_eq!(s.settings.step, StepSize::Voxels(0.25));
        assert_eq!(s.step_filter, crate::render::FilterChoice::Scene);
        assert_eq!(s.step_rule().map(|r| r.filter), Some(crate::render::FilterChoice::Scene));
        let s = parse(&format!("{base}[render]\nstep_error = 0.004\nstep_filter = \"fastest\"\n")).unwrap();
        assert_eq!(s.step_rule().map(|r| (r.budget, r.filter)), Some((0.004, crate::render::FilterChoice::Fastest)));
        let err = parse(&format!("{base}[render]\nstep_error = 0.004\nstep_filter = \"quick\"\n")).unwrap_err();
        assert!(err.to_string().contains("[render] step_filter `quick`: use \"scene\" or \"fastest\""), "{err}");
        // Without a budget the key parses (the command line may give one) and is refused where
        // the budget is known.
        let s = parse(&format!("{base}[render]\nstep_filter = \"fastest\"\n")).unwrap();
        assert!(s.step_rule().is_none());
        let err = s.check_step_filter().unwrap_err();
        assert!(err.contains("there is no step error budget"), "{err}");
    }

    #[test]
    fn early_termination_zero_is_off() {
        let base = "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\n";
        assert_eq!(parse(&format!("{base}early_termination = 0\n")).unwrap().settings.early_termination, None);
        let s = parse(&format!("{base}early_termination = 0.01\n")).unwrap();
        assert_eq!(s.settings.early_termination, Some(0.01));
    }

    #[test]
    fn demo_scene_parses() {
        let demo = Scene::demo().unwrap();
        assert!(demo.width > 0 && demo.volume.voxel_count() > 0);
    }

    #[test]
    fn minimal_scene_and_defaults() {
        let s =
            parse("[volume]\nbuiltin = \"marschner-lobb\"\nsize = 9\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n")
                .unwrap();
        assert_eq!(s.volume.dims(), [9, 9, 9]);
        assert_eq!((s.width, s.height), (512, 512));
        assert!(matches!(s.camera.projection, Projection::Perspective { .. }));
    }

    #[test]
    fn feature_options_parse() {
        let s = parse(
            "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\n\
             mode = \"isosurface\"\niso = 0.5\nshading = { light = [0, 1, 0], specular = 0 }\n\
             clip_planes = [[1, 0, 0, 0.2]]\ncrop_box = { min = [-1, -1, -1], max = [1, 1, 0.5] }\n\
             box = \"voxel-centres\"\nmemory_budget = 1048576\nbrick_size = 48\n",
        )
        .unwrap();
        assert_eq!(s.settings.box_convention, BoxConvention::VoxelCentres);
        assert_eq!((s.settings.memory_budget, s.settings.brick_size), (Some(1 << 20), Some(48)));
        assert_eq!(s.settings.mode, CompositingMode::Isosurface { value: 0.5 });
        let sh = s.settings.shading.unwrap();
        assert_eq!(sh.specular, 0.0);
        assert_eq!(sh.light, Light::Directional { towards: DVec3::Y });
        assert_eq!(s.settings.clip_planes.len(), 1);
        assert!(s.settings.crop_box.is_some());
        let p = parse(
            "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\npreintegration = 128\n",
        )
        .unwrap();
        assert_eq!(p.settings.preintegration, Some(Preintegration { resolution: 128 }));
        let bad = parse(
            "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nmode = \"isosurface\"\n",
        );
        assert!(bad.unwrap_err().to_string().contains("needs `iso`"));
    }

    #[test]
    fn slice_section_parses() {
        let base = "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n";
        assert_eq!(parse(base).unwrap().slice, SliceSettings::default());
        let s = parse(&format!(
            "{base}[slice]\ngeometry = \"object\"\nslices_per_voxel = 4\norder = \"back-to-front\"\n\
             slices_per_dispatch = \"all\"\naccumulator = \"rgba16f\"\n"
        ))
        .unwrap()
        .slice;
        assert_eq!(s.geometry, SliceGeometry::ObjectAligned { slices_per_voxel: 4 });
        assert_eq!(s.order, SliceOrder::BackToFront);
        assert_eq!(s.slices_per_dispatch, SliceSettings::WHOLE_VOLUME);
        assert_eq!(s.accumulator, AccumulatorFormat::Rgba16F);
        let o = parse(&format!("{base}[slice]\ngeometry = \"object-step\"\n")).unwrap().slice;
        assert_eq!(o.geometry, SliceGeometry::ObjectAlignedAtStep);
        let v = parse(&format!("{base}[slice]\ngeometry = \"view\"\nslices_per_dispatch = 8\n")).unwrap().slice;
        assert_eq!((v.geometry, v.slices_per_dispatch), (SliceGeometry::ViewAligned, 8));
        let bad = [
            ("geometry = \"diagonal\"", "geometry `diagonal`"),
            ("geometry = \"view\"\nslices_per_voxel = 2", "`slices_per_voxel` is for"),
            ("geometry = \"object-step\"\nslices_per_voxel = 2", "`slices_per_voxel` is for"),
            ("slices_per_voxel = 0", "slices per voxel 0"),
            ("slices_per_voxel = 5000", "slices per voxel 5000"),
            ("slices_per_dispatch = 0", "slices_per_dispatch 0"),
            ("slices_per_dispatch = -3", "slices_per_dispatch -3"),
            ("slices_per_dispatch = \"many\"", "slices_per_dispatch `many`"),
            ("order = \"sideways\"", "order `sideways`"),
            ("accumulator = \"rgba4\"", "accumulator `rgba4`"),
            ("thickness = 2", "unknown field"),
        ];
        for (line, needle) in bad {
            let err = parse(&format!("{base}[slice]\n{line}\n")).unwrap_err().to_string();
            assert!(err.contains(needle) && err.contains("t.toml"), "expected `{needle}` in: {err}");
        }
    }

    #[test]
    fn bad_scenes_name_the_problem() {
        let cases = [
            ("[volume]\nbuiltin = \"nope\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n", "unknown built-in"),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nbox = \"cell\"\n",
                "expected \"cells\"",
            ),
            ("[volume]\nbuiltin = \"constant\"\n[transfer_function]\n", "exactly one"),
            ("[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,1.5]]\n", "outside [0, 1]"),
            ("[volume]\nbuiltin = \"constant\"\nsize = 0\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n", "zero"),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[image]\nwidth = 0\n",
                "each side",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nstep = -1\n",
                "step",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nstep_error = 0\n",
                "step_error: invalid render settings: step error budget 0 must be finite and positive",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nstep_error = nan\n",
                "step error budget NaN",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[camera]\neye = [0,0,0]\n",
                "coincide",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nearly_termination = nan\n",
                "[render] early_termination NaN is not in [0, 1)",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[render]\nearly_termination = -0.1\n",
                "[render] early_termination -0.1 is not in [0, 1)",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[camera]\nfov = 0.0\n",
                "[camera] fov 0° is not in (0°, 180°)",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[camera]\nfov = 180\n",
                "[camera] fov 180° is not in (0°, 180°)",
            ),
            (
                "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n[camera]\nnear = 1e39\n",
                "near distance 1e39 is not finite in f32",
            ),
            ("[volume]\nbuiltin = \"constant\"\ncolour = 3\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n", "unknown field"),
            ("not toml at all [", "t.toml"),
        ];
        for (text, needle) in cases {
            let err = parse(text).unwrap_err().to_string();
            assert!(err.contains(needle), "expected `{needle}` in: {err}");
            assert!(err.contains("t.toml"), "error should name the file: {err}");
        }
    }

    #[test]
    fn separate_color_and_opacity_functions() {
        let tf = |section: &str| {
            parse(&format!("[volume]\nbuiltin = \"constant\"\n[transfer_function]\n{section}\n"))
                .map(|s| s.transfer_function)
        };
        let t = tf("color = [[0, 0,0,1], [1, 1,0,0]]\nopacity = [[0.5, 0], [1, 0.5]]\nunit_distance = 0.5").unwrap();
        assert_eq!(t.knots().collect::<Vec<_>>(), [0.0, 0.5, 1.0]);
        assert_eq!(t.color_at(0.25), [0.25, 0.0, 0.75]);
        assert!((t.extinction_at(1.0) - 2.0 * std::f64::consts::LN_2).abs() < 1e-15);
        assert_eq!(t.extinction_at(0.25), 0.0);
        let bad = [
            ("color = [[0, 0,0,1]]", "`color` needs `opacity"),
            ("color = [[0, 0,0,1]]\nopacity = [[0, 1,1,1, 0.5]]", "opacity point 0 has 5 numbers; expected 2"),
            ("color = [[0, 0,1]]\nopacity = [[0, 0.5]]", "color point 0 has 3 numbers; expected 4"),
            (
                "color = [[0, 0,0,1]]\nopacity = [[0.9, 0], [0.7, 0.5]]",
                "opacity point 1: value 0.7 is below the previous 0.9",
            ),
            ("color = [[0, 0,0,1]]\nopacity = [[0, 0.5]]\npreset = \"grayscale\"", "`color` goes with `opacity` only"),
            ("opacity = [[0, 0.5]]", "opacity point 0 has 2 numbers; expected 5"),
        ];
        for (section, needle) in bad {
            let err = tf(section).unwrap_err().to_string();
            assert!(err.contains(needle) && err.contains("t.toml"), "expected `{needle}` in: {err}");
        }
    }

    /// A volume placed beyond the f32 range is refused in world coordinates, naming its origin,
    /// and renders in index coordinates, where the placement is ignored.
    #[test]
    fn placement_origins_beyond_f32_are_refused_in_the_world_frame() {
        let dir = std::env::temp_dir().join(format!("vkdvr-scene-origin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let nrrd = |name: &str, origin: &str| {
            let mut bytes = format!(
                "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nendian: little\nencoding: raw\n\
                 space: 3D-right-handed\nspace directions: (1,0,0) (0,1,0) (0,0,1)\nspace origin: {origin}\n\n"
            )
            .into_bytes();
            bytes.extend((0..8).flat_map(|i| (i as f32 / 7.0).to_le_bytes()));
            std::fs::write(dir.join(name), bytes).unwrap();
        };
        nrrd("far.nrrd", "(1e39,0,0)");
        nrrd("near.nrrd", "(-120.5,30,7)");
        let scene = |file: &str, frame: &str| {
            Scene::parse(
                &format!("[volume]\nfile = \"{file}\"\n{frame}\n[transfer_function]\nopacity = [[0,1,1,1,0.5]]\n"),
                "t",
                &dir,
                Path::new("t.toml"),
            )
        };
        let err = scene("far.nrrd", "").unwrap_err().to_string();
        assert!(
            err.contains("placement origin [1e39, 0.0, 0.0] is not finite in f32") && err.contains("t.toml"),
            "{err}"
        );
        assert!(err.contains("frame = \"index\""), "{err}");
        let index = scene("far.nrrd", "frame = \"index\"").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(index.volume_to_scene, DAffine3::IDENTITY);
        let world = scene("near.nrrd", "").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(world.volume_to_scene.translation, DVec3::new(-120.0, 30.5, 7.5));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn paraview_files_with_and_without_their_own_opacity() {
        let dir = std::env::temp_dir().join(format!("vkdvr-scene-pv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("colours.json"),
            r#"[{"Name": "c", "ColorSpace": "RGB", "RGBPoints": [0, 0,0,0, 1, 1,1,1]}]"#,
        )
        .unwrap();
        std::fs::write(
            dir.join("full.json"),
            r#"[{"Name": "f", "RGBPoints": [0, 1,0,0, 1, 0,1,0], "Points": [0, 0, 0.5, 0, 1, 0.5, 0.5, 0]}]"#,
        )
        .unwrap();
        std::fs::write(dir.join("points.json"), "[[0, 0,0,0, 0], [1, 1,1,1, 0.5]]").unwrap();
        let scene = |section: &str| {
            Scene::parse(
                &format!("[volume]\nbuiltin = \"constant\"\n[transfer_function]\n{section}\n"),
                "t",
                &dir,
                Path::new("t.toml"),
            )
            .map(|s| s.transfer_function)
        };
        let t = scene("file = \"full.json\"\nunit_distance = 2").unwrap();
        assert_eq!(t.color_at(0.5), [0.5, 0.5, 0.0]);
        assert!((t.extinction_at(1.0) - std::f64::consts::LN_2 / 2.0).abs() < 1e-15);
        let t = scene("file = \"colours.json\"\nopacity = [[0, 0], [1, 0.5]]").unwrap();
        assert!((t.extinction_at(1.0) - std::f64::consts::LN_2).abs() < 1e-15);
        assert_eq!(t.color_at(0.25), [0.25; 3]);
        let bad = [
            ("file = \"colours.json\"", "no opacity `Points`"),
            ("file = \"full.json\"\nopacity = [[0, 0.5]]", "keep one of them"),
            ("file = \"points.json\"\nunit_distance = 2", "only for ParaView colour presets"),
            ("file = \"colours.json\"\nopacity = [[0, 0, 0, 0, 0.5]]", "opacity point 0 has 5 numbers"),
        ];
        for (section, needle) in bad {
            let err = scene(section).unwrap_err().to_string();
            assert!(err.contains(needle), "expected `{needle}` in: {err}");
        }
        let err = scene("file = \"colours.json\"").unwrap_err().to_string();
        assert!(err.contains("colours.json"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
