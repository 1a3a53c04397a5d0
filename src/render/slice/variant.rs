//! The slice path's pipeline variant and its resources.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::render::params::{binding, shared_bindings, spec, TransmittanceUpdate};
use crate::render::plan::{ModeKind, RenderPlan};
use crate::render::resources::SceneResources;
use crate::render::slice::{AccumulatorFormat, SliceOrder, SliceSettings};
use crate::scene::{Camera, RenderSettings};
use crate::vk::image::format_features;
use crate::vk::raw as vk;
use crate::vk::{shaders, BindingKind, GpuContext, Image, ImageDesc, MemoryLocation};

/// The push constants of one dispatch (`SlicePushConstants` in `shaders/slice.glsl`; every member
/// a 16-byte vector, so `#[repr(C)]` matches std430).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SlicePushConstants {
    /// xyz: a point on slab boundary 0; w: slab thickness.
    pub plane_origin: [f32; 4],
    /// xyz: unit plane normal; w: the full-segment length the pre-integration table was built for.
    pub plane_normal: [f32; 4],
    /// First pixel (xy) and one past the last (zw) of the dispatched rectangle.
    pub rect: [u32; 4],
    /// x: first step of the dispatch; y: steps in it; z: steps in the traversal; w: the first
    /// page-table layer of a streamed volume's version for this dispatch.
    pub steps: [u32; 4],
    /// A streamed view-aligned frame's chunk (render/stream.rs): x, y: its low and high planes
    /// along its axis (world units).
    pub chunk_planes: [f32; 4],
    /// x: the chunk's axis; y: its [`crate::render::raycast::chunk_flags`], with `SLABS` set
    /// (0: the dispatch is not a chunk).
    pub chunk: [u32; 4],
}

const _: () = assert!(std::mem::size_of::<SlicePushConstants>() == 96);
const _: () = assert!(std::mem::align_of::<SlicePushConstants>() == 4);

impl SlicePushConstants {
    /// The bytes of the block.
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: repr(C), only 4-byte scalars and no padding (the size assert above), so every
        // byte is initialised.
        unsafe { std::slice::from_raw_parts(self as *const Self as *const u8, std::mem::size_of::<Self>()) }
    }
}

/// The slice path's render plan: the features a render uses, as a [`RenderPlan`] built by the
/// same rules as the ray caster's (so both paths compile in the same features), plus the
/// compositing order and the accumulator format. It chooses the entry point and its build
/// variant, the specialization constants and the resources; pipelines are cached by it. The
/// slice geometry is not part of it: both geometries run the same code with different planes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SliceVariant {
    /// The features compiled in (jitter is refused; early termination is off back to front).
    pub plan: RenderPlan,
    /// Back-to-front compositing.
    pub back_to_front: bool,
    /// Accumulator format (selects the entry point).
    pub accumulator: AccumulatorFormat,
}

impl SliceVariant {
    /// The variant a render needs (not yet checked: see [`SliceVariant::check`]).
    pub fn for_render(
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        slicing: &SliceSettings,
    ) -> Self {
        let back_to_front = slicing.order == SliceOrder::BackToFront;
        let mut plan = RenderPlan::new(resources, camera, settings);
        // Back to front, the front of the ray is still unseen: nothing can terminate early.
        plan.early_termination &= !back_to_front;
        // Each pixel composites the slabs between its first and last whose midpoints may be
        // occupied, where the slabs left out add exactly nothing (not pre-integrated: a table
        // segment's ends are not its midpoint).
        plan.empty_space_skipping &= plan.empty_adds_nothing();
        plan.transmittance = TransmittanceUpdate::Compensated;
        // A slab's segment is not bounded by the step but by the volume's diagonal.
        plan.bounded_depth = crate::render::plan::bounded_slab_depth(&resources.volume);
        Self { plan, back_to_front, accumulator: slicing.accumulator }
    }

    /// The same render with every feature compiled in and switched at run time.
    pub fn unspecialized(self) -> Self {
        Self { plan: self.plan.unspecialized(), ..self }
    }

    /// Refuses what the slice path cannot render, with the reason.
    pub fn check(&self) -> Result<()> {
        if self.plan.jitter {
            return Err(Error::InvalidSettings(
                "jitter is not supported by slice compositing (its planes are shared by all pixels)".into(),
            ));
        }
        let mode = self.plan.mode;
        if self.back_to_front && mode == ModeKind::Isosurface {
            return Err(Error::InvalidSettings(
                "the isosurface mode needs front-to-back slice compositing: its first hit is undefined \
                 while the slabs in front are unseen (back to front supports emission-absorption, \
                 additive, maximum, minimum and average)"
                    .into(),
            ));
        }
        if mode != ModeKind::EmissionAbsorption && self.accumulator != AccumulatorFormat::Rgba32F {
            return Err(Error::InvalidSettings(format!(
                "mode {mode:?} needs the RGBA32F slice accumulator (it stores data values and unbounded sums); \
                 {:?} is for the emission-absorption precision study",
                self.accumulator
            )));
        }
        Ok(())
    }

    /// True when the pipeline has the pre-integration table binding: pre-integrated plans and
    /// the unspecialized pipeline (which gets a 2 × 2 stand-in when the scene does not use it).
    pub fn table_binding(&self) -> bool {
        self.plan.preintegration.is_some() || self.plan.uber
    }

    /// True when the pipeline has the occupancy grid and the per-pixel slab ranges: skipping
    /// plans and the unspecialized pipeline.
    pub fn skipping_binding(&self) -> bool {
        self.plan.empty_space_skipping || self.plan.uber
    }

    /// True when the RGBA32F compensation image (colour and optical depth) is created and bound:
    /// the RGBA32F accumulator in emission-absorption (and the unspecialized pipeline, which has
    /// every mode); the other modes keep their whole state in the accumulator.
    pub fn compensation_image(&self) -> bool {
        self.accumulator == AccumulatorFormat::Rgba32F
            && (self.plan.mode == ModeKind::EmissionAbsorption || self.table_binding())
    }

    /// The entry point and build variant: the format qualifier of the accumulator, the table
    /// binding, the compensation image (all resource-interface changes).
    pub fn shader(&self) -> (&'static str, &'static [u8]) {
        let stem = match self.accumulator {
            AccumulatorFormat::Rgba32F => "slice",
            AccumulatorFormat::Rgba16F => "slice_rgba16f",
            AccumulatorFormat::Rgba8 => "slice_rgba8",
        };
        let interface = match (self.accumulator, self.table_binding(), self.compensation_image()) {
            (_, true, _) => "_preintegrated",
            (AccumulatorFormat::Rgba32F, false, false) => "_uncompensated",
            _ => "",
        };
        let name = format!(
            "{stem}{interface}{}{}{}.comp",
            if self.plan.bricked() { "_bricked" } else { "" },
            if self.skipping_binding() { "_skipping" } else { "" },
            self.plan.storage_volume.map_or("", |s| s.build_suffix())
        );
        // build.rs builds every combination (the variant lines of the slice shaders; a unit test
        // checks).
        shaders::by_name(&name).unwrap_or(shaders::SLICE_COMP)
    }

    /// `(constant id, value)` pairs: the ray caster's (the same features.glsl constants) and the
    /// order.
    pub fn specialization(&self) -> Vec<(u32, u32)> {
        let mut constants = self.plan.specialization();
        constants.push((spec::BACK_TO_FRONT, self.back_to_front as u32));
        constants
    }

    /// Features and whether each is on, in a fixed order: the render plan's, then the order.
    pub fn features(&self) -> Vec<(&'static str, bool)> {
        let mut features = self.plan.features();
        features.push(("back-to-front", self.back_to_front));
        features
    }

    /// Names of the features that are on.
    pub fn features_on(&self) -> Vec<&'static str> {
        self.features().into_iter().filter(|(_, on)| *on).map(|(n, _)| n).collect()
    }

    /// The resources this variant needs and their bytes: the render plan's, the accumulator and,
    /// where used, the compensation image.
    pub fn resources(&self, scene: &SceneResources, width: u32, height: u32) -> Vec<(String, u64)> {
        let pixels = width as u64 * height as u64;
        let mut list = self.plan.resources(scene, width, height);
        let (name, bytes) = match self.accumulator {
            AccumulatorFormat::Rgba32F => ("RGBA32F", 16),
            AccumulatorFormat::Rgba16F => ("RGBA16F", 8),
            AccumulatorFormat::Rgba8 => ("RGBA8", 4),
        };
        list.push((format!("slice accumulator {width}x{height} {name}"), pixels * bytes));
        if self.compensation_image() {
            list.push((format!("colour and optical-depth compensation {width}x{height} RGBA32F"), pixels * 16));
        }
        if self.skipping_binding() {
            list.push((format!("slab ranges {width}x{height} x 8 bytes (first and last occupied slab)"), pixels * 8));
        }
        list
    }

    /// A human-readable account of the variant, like [`RenderPlan::explain`] for the ray caster.
    pub fn explain(&self, scene: &SceneResources, width: u32, height: u32) -> String {
        crate::render::plan::format_explanation(
            "plan (slice compositing):",
            &self.features(),
            self.shader().0,
            &self.specialization(),
            &self.resources(scene, width, height),
            scene.bricks(),
        )
    }

    /// The descriptor bindings of the variant's build.
    pub fn bindings(&self) -> Vec<(u32, BindingKind)> {
        let mut b =
            shared_bindings(self.table_binding(), self.plan.bricked(), self.plan.storage_volume.is_some(), true);
        b.push((binding::ACCUMULATOR, BindingKind::StorageImage));
        if self.compensation_image() {
            b.push((binding::ACCUMULATOR_DEPTH, BindingKind::StorageImage));
        }
        if self.skipping_binding() {
            b.push((crate::render::params::feature_binding::OCCUPANCY, BindingKind::SampledImage));
            b.push((binding::SLAB_RANGES, BindingKind::StorageBuffer));
        }
        b
    }
}

/// Checks that `format` can be a storage image (read and write) on this device.
pub fn check_accumulator_support(ctx: &GpuContext, format: AccumulatorFormat) -> Result<()> {
    let features = format_features(ctx, format.vk_format(), vk::ImageTiling::OPTIMAL);
    if !features.contains(vk::FormatFeatureFlags::STORAGE_IMAGE) {
        return Err(Error::Unsupported(format!(
            "slice accumulator {format:?} ({:?}): the device has no STORAGE_IMAGE support for this format \
             with optimal tiling; use AccumulatorFormat::Rgba32F",
            format.vk_format()
        )));
    }
    Ok(())
}

/// The accumulation image(s) of one image size and format.
pub(crate) struct Accumulators {
    width: u32,
    height: u32,
    format: AccumulatorFormat,
    /// The accumulator.
    pub(crate) color: Image,
    /// The colour and optical-depth compensation, created for the first variant that binds it.
    pub(crate) depth: Option<Image>,
}

impl Accumulators {
    /// Creates the images; the caller has checked [`check_accumulator_support`].
    pub(crate) fn new(
        ctx: &Arc<GpuContext>,
        width: u32,
        height: u32,
        format: AccumulatorFormat,
        depth: bool,
    ) -> Result<Self> {
        let desc = |format| ImageDesc {
            image_type: vk::ImageType::TYPE_2D,
            format,
            extent: vk::Extent3D { width, height, depth: 1 },
            usage: vk::ImageUsageFlags::STORAGE,
            tiling: vk::ImageTiling::OPTIMAL,
            location: MemoryLocation::Device,
        };
        let color = Image::new(ctx, desc(format.vk_format()), "slice accumulator")?;
        let depth = if depth {
            let format = vk::Format::R32G32B32A32_SFLOAT;
            Some(Image::new(ctx, desc(format), "slice colour and optical-depth compensation")?)
        } else {
            None
        };
        Ok(Self { width, height, format, color, depth })
    }

    /// True when these images serve a render of this size, format and need for compensation.
    pub(crate) fn fits(&self, width: u32, height: u32, format: AccumulatorFormat, depth: bool) -> bool {
        self.width == width && self.height == height && self.format == format && (self.depth.is_some() || !depth)
    }
}
