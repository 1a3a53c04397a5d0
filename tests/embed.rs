//! Embedding: a host written in plain ash (`examples/embed.rs`, compiled into this test) adopts
//! its Vulkan into vkdvr, records frames into its own command buffers and images, and gets the
//! same pixels as the renderer's own headless path; bad use is refused with a clear error.

mod common;

#[path = "../examples/embed.rs"]
mod embed;

use vkdvr::ash::vk;
use vkdvr::render::{image_difference, Frame, RenderPath, Renderer, SceneResources};
use vkdvr::scene::Scene;
use vkdvr::vk::{ContextOptions, FrameCommands, GpuContext, ImageFit, ImageState, TargetImage};

/// The host's three frames (orbit, transfer-function change on the second), rendered through
/// the adopted context with validation and synchronization validation on the host's instance,
/// equal the owned context's render of the same settings.
#[test]
fn host_frames_equal_the_owned_render_and_validation_stays_silent() {
    let host = embed::Host::new(true).unwrap();
    assert!(host.validated);
    let mut scene = Scene::demo().unwrap();
    let size = 96;
    scene.width = size;
    scene.height = size;
    let frames = embed::run(&host, &scene, size, None).unwrap();
    assert_eq!(embed::validation_messages(), (0, 0), "the host's validation layer reported messages");
    assert_eq!(frames.len(), 3);

    let ctx = common::context();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let mut previous: Option<&[[f32; 4]]> = None;
    for (i, frame) in frames.iter().enumerate() {
        let resources =
            SceneResources::new(&ctx, &scene.volume, &frame.transfer_function, scene.settings.lut_resolution).unwrap();
        let owned =
            renderer.render(&RenderPath::RayCast, &resources, &frame.camera, &scene.settings, size, size).unwrap();
        let (rmse, max) = image_difference(&owned.pixels, &frame.pixels);
        assert!(rmse <= 1e-6, "frame {i}: RMSE {rmse:e} (max {max:e}) against the owned render");
        assert_eq!(frame.samples, owned.samples, "frame {i}");
        assert!(frame.gpu_ns.is_some_and(|ns| ns > 0), "frame {i} has no GPU time");
        // The frames differ (the camera turned, the colours changed): the comparison means
        // something.
        if let Some(p) = previous {
            assert!(image_difference(p, &frame.pixels).1 > 0.05, "frame {i} equals the one before");
        }
        previous = Some(&frame.pixels);
    }
    common::assert_no_validation_messages(&ctx);
}

/// A host device that lacks what the renderer needs is refused with every reason, before
/// anything is created.
#[test]
fn a_host_device_without_what_the_renderer_needs_is_refused() {
    let host = embed::Host::new(true).unwrap();
    let mut handover = host.handover();
    handover.synchronization2_enabled = false;
    handover.api_version = vk::API_VERSION_1_2;
    handover.queue_family_index = 99;
    let err = GpuContext::adopt(handover, &ContextOptions::default()).unwrap_err().to_string();
    for reason in ["synchronization2 was not enabled", "Vulkan 1.2.0 < 1.3", "queue family 99 does not exist"] {
        assert!(err.contains(reason), "{err}");
    }
    assert_eq!(embed::validation_messages(), (0, 0));
}

/// Bad targets and command buffers are errors naming the problem, not validation messages.
#[test]
fn bad_targets_and_command_buffers_are_clear_errors() {
    let host = embed::Host::new(true).unwrap();
    let ctx = GpuContext::adopt(host.handover(), &ContextOptions::default()).unwrap();
    let scene = Scene::demo().unwrap();
    let volume = vkdvr::scene::builtin::marschner_lobb(8).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &scene.transfer_function, 64).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let image = embed::HostImage::new(&host, 8, 8).unwrap();
    let good = TargetImage {
        image: image.image,
        format: embed::HostImage::FORMAT,
        extent: vk::Extent2D { width: 8, height: 8 },
        usage: embed::HostImage::USAGE,
        before: ImageState::UNDEFINED,
        after: ImageState::TRANSFER_SRC,
        fit: ImageFit::Exact,
    };
    let path = RenderPath::RayCast;
    let frame = Frame { path: &path, camera: &scene.camera, settings: &scene.settings, width: 8, height: 8 };
    let alloc = vk::CommandBufferAllocateInfo::default()
        .command_pool(host.pool)
        .level(vk::CommandBufferLevel::PRIMARY)
        .command_buffer_count(1);
    // SAFETY: the host's pool on its device.
    let cmd = unsafe { host.device.allocate_command_buffers(&alloc) }.unwrap()[0];
    let mut commands = FrameCommands::begin(&ctx, cmd).unwrap();
    let cases = [
        (TargetImage { usage: vk::ImageUsageFlags::TRANSFER_SRC, ..good }, "lacks TRANSFER_DST"),
        (TargetImage { format: vk::Format::R8G8B8A8_UINT, ..good }, "integer format"),
        (
            TargetImage { extent: vk::Extent2D { width: 9, height: 8 }, ..good },
            "the target is 9x8 but the frame is 8x8",
        ),
        (TargetImage { extent: vk::Extent2D { width: 0, height: 8 }, ..good }, "not in 1 ..="),
        (TargetImage { after: ImageState::UNDEFINED, ..good }, "layout after the frame"),
        (TargetImage { image: vk::Image::null(), ..good }, "handle is null"),
    ];
    for (target, expected) in cases {
        let err = renderer.record(&mut commands, &resources, &frame, &target).unwrap_err().to_string();
        assert!(err.contains(expected), "expected `{expected}` in: {err}");
    }
    // A good target records.
    renderer.record(&mut commands, &resources, &frame, &good).unwrap();
    commands.end(&ctx).unwrap();
    // Ended: recording again is refused, as is ending twice.
    let err = renderer.record(&mut commands, &resources, &frame, &good).unwrap_err().to_string();
    assert!(err.contains("not recording"), "{err}");
    assert!(commands.end(&ctx).is_err());
    // SAFETY: never submitted, so not pending.
    unsafe { host.device.free_command_buffers(host.pool, &[cmd]) };
    drop(renderer);
    drop(resources);
    drop(ctx);
    assert_eq!(embed::validation_messages(), (0, 0));
}
