//! A frame's command trace lists what the frame recorded: counts of dispatches and barriers
//! follow the plan, the per-pass timings cover the frame, the JSON parses, validation stays
//! silent, and every barrier's purpose is annotated in `docs/one_frame.py`.

mod common;

use glam::DVec3;
use vkdvr::render::trace::command_name;
use vkdvr::render::{FrameTrace, RenderPath, Renderer, SceneResources, SliceSettings};
use vkdvr::scene::{builtin, Camera, Preintegration, Projection, RenderSettings, TransferFunction};
use vkdvr::vk::{TraceCommand, TransferMode};

fn scene() -> (vkdvr::scene::Volume, TransferFunction, Camera) {
    let volume = builtin::marschner_lobb(12).unwrap();
    let tf = TransferFunction::from_opacity(&[(0.0, [0.1, 0.2, 0.9], 0.0), (1.0, [1.0, 0.7, 0.2], 0.8)], 0.1).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.0, 30.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 35.0 });
    (volume, tf, camera)
}

fn barrier_purposes(trace: &FrameTrace) -> Vec<&'static str> {
    trace
        .commands
        .iter()
        .filter_map(|c| match c {
            TraceCommand::PipelineBarrier2 { purpose, .. } => Some(*purpose),
            _ => None,
        })
        .collect()
}

/// The ray caster records one dispatch; slices ⌈N/K⌉ with a barrier between consecutive ones;
/// each dispatch and the clear and output are timed passes; the JSON has every command.
#[test]
fn the_trace_lists_exactly_what_the_frame_recorded() {
    for transfer in [TransferMode::Auto, TransferMode::Staged] {
        let ctx = common::context_with(transfer);
        let (volume, tf, camera) = scene();
        let resources = SceneResources::new(&ctx, &volume, &tf, 64).unwrap();
        let mut renderer = Renderer::new(&ctx).unwrap();
        renderer.set_tracing(true);
        let settings = RenderSettings::default();
        for path in [
            RenderPath::RayCast,
            RenderPath::Slices(SliceSettings { slices_per_dispatch: 5, ..SliceSettings::default() }),
            RenderPath::Slices(SliceSettings { slices_per_dispatch: 1, ..SliceSettings::default() }),
        ] {
            let out = renderer.render(&path, &resources, &camera, &settings, 20, 16).unwrap();
            let trace = out.trace.as_ref().expect("tracing was on");
            let dispatches = out.plan.dispatches() as usize;
            if let Some(slabs) = out.plan.slabs() {
                let RenderPath::Slices(s) = path else { unreachable!() };
                assert_eq!(dispatches, slabs.slices.div_ceil(s.slices_per_dispatch) as usize);
                assert!(dispatches > 1, "{dispatches} dispatches: the test wants several");
            } else {
                assert_eq!(dispatches, 1);
            }
            assert_eq!(trace.count("Dispatch"), dispatches, "{}", path.name());
            // One pipeline bind per frame (slab dispatches reuse it), one push per slab.
            assert_eq!(trace.count("BindPipeline"), 1);
            assert_eq!(trace.count("BindDescriptorSet"), 1);
            let pushes = if matches!(path, RenderPath::Slices(_)) { dispatches } else { 0 };
            assert_eq!(trace.count("PushConstants"), pushes);
            let purposes = barrier_purposes(trace);
            let between = purposes.iter().filter(|p| p.starts_with("slabs:")).count();
            assert_eq!(between, dispatches - 1, "{purposes:?}");
            assert_eq!(purposes[0], "frame: discard the previous frame's images");
            // Staged readback copies the result and the counters; direct maps them.
            let copies = trace.count("CopyImageToBuffer") + trace.count("CopyBuffer");
            assert_eq!(copies, if out.readback == vkdvr::vk::transfer::TransferPath::Staged { 2 } else { 0 });
            assert_eq!(trace.count("BeginPass"), trace.count("EndPass"));
            // Timed passes: the clear (if the frame clears), each dispatch, the output. The clear
            // is a copy of the background around the dispatched rectangle, or a clear of the
            // whole image where nothing is dispatched.
            let clears = out.passes.iter().filter(|p| p.name == "clear").count();
            assert!(clears <= 1, "{:?}", out.passes);
            assert_eq!(trace.count("ClearColorImage") + trace.count("CopyBufferToImage"), clears, "{trace}");
            assert_eq!(out.passes.len(), clears + dispatches + 1, "{:?}", out.passes);
            let dispatch_ns: u64 = out.passes[clears..clears + dispatches].iter().map(|p| p.gpu_ns).sum();
            let clear_ns: u64 = out.passes[..clears].iter().map(|p| p.gpu_ns).sum();
            assert_eq!(out.gpu_ns, Some(clear_ns + dispatch_ns), "the frame's GPU time is its passes up to the output");
            // The JSON has every command, tagged.
            let json: serde_json::Value = serde_json::from_str(&serde_json::to_string(trace).unwrap()).unwrap();
            let commands = json["commands"].as_array().unwrap();
            assert_eq!(commands.len(), trace.commands.len());
            for (c, j) in trace.commands.iter().zip(commands) {
                assert_eq!(j["command"], command_name(c));
            }
            // And the text names the resources, not handles.
            let text = trace.to_string();
            assert!(text.contains("result image") && text.contains("transfer-function table"), "{text}");
        }
        // Not tracing: no trace, same pixels.
        let traced = renderer.render(&RenderPath::RayCast, &resources, &camera, &settings, 20, 16).unwrap();
        renderer.set_tracing(false);
        let plain = renderer.render(&RenderPath::RayCast, &resources, &camera, &settings, 20, 16).unwrap();
        assert!(plain.trace.is_none());
        assert_eq!(plain.pixels, traced.pixels);
        common::assert_no_validation_messages(&ctx);
    }
}

/// A frame that builds a pre-integration table lists the build as a setup submission, with its
/// own dispatch and barriers, before the frame, as it lists the uploads it triggers.
#[test]
fn a_table_build_is_traced_as_setup_work() {
    let ctx = common::context();
    let (volume, tf, camera) = scene();
    let resources = SceneResources::new(&ctx, &volume, &tf, 64).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    renderer.set_tracing(true);
    let settings = RenderSettings { preintegration: Some(Preintegration { resolution: 16 }), ..Default::default() };
    let first = renderer.render(&RenderPath::RayCast, &resources, &camera, &settings, 8, 8).unwrap();
    let trace = first.trace.unwrap();
    // The first frame also uploads what it binds on first use (the packed volume, the
    // occupancy grid), each a setup submission of its own.
    let tables: Vec<_> = trace.setup.iter().filter(|s| s.what.starts_with("pre-integration table")).collect();
    assert_eq!(tables.len(), 1, "{:?}", trace.setup.iter().map(|s| &s.what).collect::<Vec<_>>());
    assert!(trace.setup.iter().any(|s| s.what.contains("upload of neighbour-packed volume")), "{:?}", trace.setup);
    assert!(trace.setup.iter().all(|s| s.gpu_ns.is_some() && s.wall_ns > 0));
    let build = tables[0];
    assert!(build.what.contains("16x16"), "{}", build.what);
    assert_eq!(build.commands.iter().filter(|c| command_name(c) == "Dispatch").count(), 1);
    assert!(trace.to_string().contains("setup submission: pre-integration table 16x16"));
    // Cached: the next frame has no setup.
    let second = renderer.render(&RenderPath::RayCast, &resources, &camera, &settings, 8, 8).unwrap();
    assert!(second.trace.unwrap().setup.is_empty());
    common::assert_no_validation_messages(&ctx);
}

/// Every barrier purpose a frame can record is annotated in the generator of
/// `docs/one-frame.md`, so the document cannot silently fall behind the code.
#[test]
fn every_barrier_purpose_is_annotated_in_the_one_frame_document() {
    let annotations = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/one_frame.py")).unwrap();
    let ctx = common::context_with(TransferMode::Staged);
    let (volume, tf, camera) = scene();
    let resources = SceneResources::new(&ctx, &volume, &tf, 64).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    renderer.set_tracing(true);
    let settings = RenderSettings { preintegration: Some(Preintegration { resolution: 8 }), ..Default::default() };
    let mut seen = std::collections::BTreeSet::new();
    for path in
        [RenderPath::RayCast, RenderPath::Slices(SliceSettings { slices_per_dispatch: 4, ..Default::default() })]
    {
        let trace = renderer.render(&path, &resources, &camera, &settings, 8, 8).unwrap().trace.unwrap();
        seen.extend(barrier_purposes(&trace));
        for s in &trace.setup {
            for c in &s.commands {
                if let TraceCommand::PipelineBarrier2 { purpose, .. } = c {
                    seen.insert(*purpose);
                }
            }
        }
    }
    assert!(seen.len() >= 6, "{seen:?}");
    for purpose in seen {
        assert!(annotations.contains(&format!("\"{purpose}\"")), "`{purpose}` is not annotated in docs/one_frame.py");
    }
    common::assert_no_validation_messages(&ctx);
}
