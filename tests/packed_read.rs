//! The neighbour-packed copy of a 16-bit or f32 volume is read as a storage image (`imageLoad`)
//! where the device can, else by `texelFetch` (render/resources.rs: packed_volume_storage).
//! Both reads give the same texels, so the images are the same to the bit. Its own test binary:
//! the switch between the two is the process's `VKDVR_PACKED_READ`, read when resources are
//! made, and no other test may run beside it.

mod common;

use glam::DVec3;
use vkdvr::render::{image_difference, RenderPath, Renderer, SceneResources};
use vkdvr::scene::{
    builtin, Camera, ControlPoint, Projection, RenderSettings, StepSize, TransferFunction, Volume, VoxelData, VoxelType,
};

#[test]
fn storage_and_fetched_reads_of_the_packed_volume_give_the_same_images() {
    let ctx = common::context();
    let noise = builtin::value_noise(24, 3, 5).unwrap();
    let VoxelData::U8(bytes) = noise.data().unwrap() else { panic!("value noise is u8") };
    let camera = Camera::look_at(
        DVec3::new(28.0, -20.0, 36.0),
        DVec3::ZERO,
        DVec3::Z,
        Projection::Perspective { fov_y_degrees: 35.0 },
    );
    let settings = RenderSettings { step: StepSize::Voxels(0.45), ..RenderSettings::default() };
    let mut renderer = Renderer::new(&ctx).unwrap();
    let mut storage_reads = 0;
    for t in [VoxelType::U16, VoxelType::I16, VoxelType::F32] {
        let data = match t {
            VoxelType::U16 => VoxelData::U16(bytes.iter().map(|&b| b as u16 * 251).collect()),
            VoxelType::I16 => VoxelData::I16(bytes.iter().map(|&b| b as i16 * 97 - 11000).collect()),
            _ => VoxelData::F32(bytes.iter().map(|&b| b as f32 / 255.0 - 0.2).collect()),
        };
        let volume = Volume::new("noise", noise.dims(), [1.0, 0.9, 1.2], data).unwrap();
        let (lo, hi) = volume.value_range();
        let point = |value: f64, color: [f64; 3], extinction: f64| ControlPoint { value, color, extinction };
        let tf = TransferFunction::from_extinction(vec![
            point(lo, [0.1, 0.2, 0.9], 0.0),
            point(lo + 0.4 * (hi - lo), [0.9, 0.5, 0.1], 0.3),
            point(hi, [1.0, 1.0, 0.8], 0.05),
        ])
        .unwrap();
        std::env::remove_var("VKDVR_PACKED_READ");
        let stored = SceneResources::new(&ctx, &volume, &tf, 512).unwrap();
        std::env::set_var("VKDVR_PACKED_READ", "fetch");
        let fetched = SceneResources::new(&ctx, &volume, &tf, 512).unwrap();
        std::env::remove_var("VKDVR_PACKED_READ");
        assert_eq!(fetched.packed_volume_storage(), None, "{t:?}");
        storage_reads += stored.packed_volume_storage().is_some() as u32;
        for path in [RenderPath::RayCast, RenderPath::slices()] {
            let a = renderer.render(&path, &stored, &camera, &settings, 28, 24).unwrap();
            let b = renderer.render(&path, &fetched, &camera, &settings, 28, 24).unwrap();
            assert!(a.plan.render_plan().packed_volume && b.plan.render_plan().packed_volume, "{t:?}");
            assert_eq!(a.plan.render_plan().storage_volume, stored.packed_volume_storage(), "{t:?}");
            assert_eq!(b.plan.render_plan().storage_volume, None, "{t:?}");
            let (_, max) = image_difference(&a.pixels, &b.pixels);
            assert_eq!(max, 0.0, "{t:?} {path:?}: storage and fetched reads differ by {max}");
            assert!(a.pixels.iter().any(|p| p[3] > 0.05), "{t:?} {path:?}: the image is empty");
            assert_eq!(a.samples, b.samples, "{t:?} {path:?}");
        }
    }
    // On lavapipe (the CI device) all three are storage reads; a device without storage support
    // for these formats fetches them, and the comparison above is then of one path with itself.
    eprintln!("{storage_reads} of 3 voxel types read as storage images");
    common::assert_no_validation_messages(&ctx);
}
