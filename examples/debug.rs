use glam::DVec3;
use vkdvr::render::{RayCaster, SceneResources};
use vkdvr::scene::{builtin, Camera, Projection, RenderSettings, StepSize, TransferFunction};
use vkdvr::vk::*;
fn main() {
    env_logger::init();
    let ctx = GpuContext::new(&ContextOptions { validation: Validation::Required, ..Default::default() }).unwrap();
    let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let tf = TransferFunction::constant([0.8, 0.5, 0.1], 10.0).unwrap();
    let res = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let mut c = RayCaster::new(&ctx).unwrap();
    let cam = Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.9 });
    for et in [None, Some(0.01)] {
        let s = RenderSettings { step: StepSize::World(0.1), early_termination: et, ..Default::default() };
        let out = c.render(&res, &cam, &s, 3, 3).unwrap();
        println!("{:?} samples {} gpu {:?} path {:?}", out.pixels[0], out.samples, out.gpu_ns, out.readback);
    }
    println!("errors {} warnings {} {:?}", ctx.validation_report().errors(), ctx.validation_report().warnings(), ctx.validation_report().messages());
}
