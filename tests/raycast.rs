//! Ray caster against closed forms, on the default device with validation on.

mod common;

use glam::DVec3;
use vkdvr::render::{RayCaster, SceneResources};
use vkdvr::scene::{builtin, Camera, Projection, RenderSettings, StepSize, TransferFunction};
use vkdvr::vk::TransferMode;

fn slab_settings(step: f64) -> RenderSettings {
    RenderSettings {
        step: StepSize::World(step),
        early_termination: None,
        background: [0.2, 0.3, 0.4],
        ..RenderSettings::default()
    }
}

/// Orthographic view along −z of a 1×1×L slab, image covering only the slab's face.
fn slab_camera() -> Camera {
    Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.7 })
}

#[test]
fn constant_slab_matches_closed_form_for_every_extinction_and_step() {
    for transfer in [TransferMode::Staged, TransferMode::Direct] {
        let ctx = common::context_with(transfer);
        let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
        let length = 2.0; // 8 voxels of 0.25 along z
        let color = [0.8, 0.5, 0.1];
        let mut caster = RayCaster::new(&ctx).unwrap();
        for sigma in [1e-6, 1e-4, 1e-2, 0.1, 1.0, 3.0, 10.0, 100.0, 1e4] {
            let tf = TransferFunction::constant(color, sigma).unwrap();
            let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
            for step in [0.013, 0.1, 0.3333, 0.7, 5.0] {
                let settings = slab_settings(step);
                let out = caster.render(&resources, &slab_camera(), &settings, 9, 7).unwrap();
                let t = (-sigma * length).exp();
                for (i, p) in out.pixels.iter().enumerate() {
                    for c in 0..3 {
                        let exact = color[c] * (1.0 - t) + t * settings.background[c];
                        assert!(
                            (p[c] as f64 - exact).abs() < 1e-5,
                            "{transfer:?} sigma {sigma} step {step} pixel {i} channel {c}: {} vs {exact}",
                            p[c]
                        );
                    }
                    assert!((p[3] as f64 - (1.0 - t)).abs() < 1e-5);
                }
            }
        }
        common::assert_no_validation_messages(&ctx);
    }
}
