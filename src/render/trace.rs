//! A frame's command trace and per-pass GPU timings: what the frame recorded, as the recorder
//! recorded it ([`crate::vk::Recorder`]), and where its GPU time went.

use std::fmt::{self, Write as _};

use serde::Serialize;

use crate::vk::record::SetupWork;
use crate::vk::TraceCommand;

/// GPU time of one pass of a frame, from the timestamps around it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct PassTiming {
    /// The pass, e.g. "ray march", "slabs 0..64", "output".
    pub name: String,
    /// Its GPU time.
    pub gpu_ns: u64,
}

/// Everything one frame recorded.
#[derive(Debug, Clone, Serialize)]
pub struct FrameTrace {
    /// "raycast" or "slice".
    pub path: &'static str,
    /// Features compiled in.
    pub features: Vec<&'static str>,
    /// Features the specialization left out.
    pub left_out: Vec<&'static str>,
    /// Submissions made while preparing the frame (uploads of the occupancy grid or the packed
    /// volume on first use, pre-integration table builds), before it.
    pub setup: Vec<SetupWork>,
    /// The frame's commands, in order.
    pub commands: Vec<TraceCommand>,
    /// GPU time per pass (filled after the frame completed).
    pub passes: Vec<PassTiming>,
}

impl FrameTrace {
    /// Number of commands of one kind, by the JSON tag (`"Dispatch"`, `"PipelineBarrier2"`...).
    pub fn count(&self, command: &str) -> usize {
        self.commands.iter().filter(|c| command_name(c) == command).count()
    }
}

/// The tag of a command, as in the JSON.
pub fn command_name(c: &TraceCommand) -> &'static str {
    match c {
        TraceCommand::BeginPass { .. } => "BeginPass",
        TraceCommand::EndPass => "EndPass",
        TraceCommand::PipelineBarrier2 { .. } => "PipelineBarrier2",
        TraceCommand::BindPipeline { .. } => "BindPipeline",
        TraceCommand::BindDescriptorSet { .. } => "BindDescriptorSet",
        TraceCommand::PushConstants { .. } => "PushConstants",
        TraceCommand::Dispatch { .. } => "Dispatch",
        TraceCommand::ClearColorImage { .. } => "ClearColorImage",
        TraceCommand::FillBuffer { .. } => "FillBuffer",
        TraceCommand::CopyBufferToImage { .. } => "CopyBufferToImage",
        TraceCommand::CopyImageToBuffer { .. } => "CopyImageToBuffer",
        TraceCommand::CopyBuffer { .. } => "CopyBuffer",
        TraceCommand::BlitImage2 { .. } => "BlitImage2",
        TraceCommand::ResetQueryPool { .. } => "ResetQueryPool",
        TraceCommand::WriteTimestamp2 { .. } => "WriteTimestamp2",
    }
}

/// One command in words, on one line (or a few, for barriers and descriptor sets).
pub fn describe(c: &TraceCommand, indent: &str) -> String {
    let mut s = String::new();
    let side = |a: &crate::vk::record::AccessTrace| format!("{} / {}", a.stage, a.access);
    match c {
        TraceCommand::BeginPass { name } => {
            let _ = write!(s, "{indent}▸ {name}");
        }
        TraceCommand::EndPass => {
            let _ = write!(s, "{indent}◂");
        }
        TraceCommand::PipelineBarrier2 { purpose, images, buffers, dropped } => {
            let note = if *dropped { " — DROPPED by VKDVR_DROP_BARRIER" } else { "" };
            let _ = write!(s, "{indent}vkCmdPipelineBarrier2 ({purpose}){note}");
            for b in images {
                let _ = write!(
                    s,
                    "\n{indent}    image {}: {} -> {}; src {} -> dst {}",
                    b.image,
                    b.old_layout,
                    b.new_layout,
                    side(&b.src),
                    side(&b.dst)
                );
            }
            for b in buffers {
                let _ = write!(s, "\n{indent}    buffer {}: src {} -> dst {}", b.buffer, side(&b.src), side(&b.dst));
            }
        }
        TraceCommand::BindPipeline { pipeline, specialization } => {
            let constants: Vec<String> = specialization.iter().map(|(id, v)| format!("{id}={v}")).collect();
            let _ = write!(s, "{indent}vkCmdBindPipeline COMPUTE {pipeline} [{}]", constants.join(" "));
        }
        TraceCommand::BindDescriptorSet { bindings } => {
            let _ = write!(s, "{indent}vkCmdBindDescriptorSets set 0:");
            for b in bindings {
                let _ = write!(s, "\n{indent}    {:>2} {:<22} {}", b.binding, b.kind, b.resource);
            }
        }
        TraceCommand::PushConstants { bytes } => {
            let _ = write!(s, "{indent}vkCmdPushConstants {bytes} bytes");
        }
        TraceCommand::Dispatch { groups, invocations } => {
            let _ = write!(
                s,
                "{indent}vkCmdDispatch {} x {} x {} groups ({invocations} invocations)",
                groups[0], groups[1], groups[2]
            );
        }
        TraceCommand::ClearColorImage { image, color } => {
            let _ = write!(s, "{indent}vkCmdClearColorImage {image} to {color:?}");
        }
        TraceCommand::FillBuffer { buffer, bytes, value } => {
            let _ = write!(s, "{indent}vkCmdFillBuffer {buffer}, {bytes} bytes of 0x{value:08x}");
        }
        TraceCommand::CopyBufferToImage { buffer, image, bytes } => {
            let _ = write!(s, "{indent}vkCmdCopyBufferToImage {buffer} -> {image}, {bytes} bytes");
        }
        TraceCommand::CopyImageToBuffer { image, buffer, bytes } => {
            let _ = write!(s, "{indent}vkCmdCopyImageToBuffer {image} -> {buffer}, {bytes} bytes");
        }
        TraceCommand::CopyBuffer { src, dst, bytes } => {
            let _ = write!(s, "{indent}vkCmdCopyBuffer {src} -> {dst}, {bytes} bytes");
        }
        TraceCommand::BlitImage2 { src, dst, src_extent, dst_extent, filter } => {
            let _ = write!(
                s,
                "{indent}vkCmdBlitImage2 {src} {}x{} -> {dst} {}x{} ({filter})",
                src_extent[0], src_extent[1], dst_extent[0], dst_extent[1]
            );
        }
        TraceCommand::ResetQueryPool { count } => {
            let _ = write!(s, "{indent}vkCmdResetQueryPool {count} timestamps");
        }
        TraceCommand::WriteTimestamp2 { query, stage } => {
            let _ = write!(s, "{indent}vkCmdWriteTimestamp2 #{query} after {stage}");
        }
    }
    s
}

impl fmt::Display for FrameTrace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "frame trace ({}; features: {})", self.path, self.features.join(", "))?;
        writeln!(f, "  left out by specialization: {}", self.left_out.join(", "))?;
        for setup in &self.setup {
            let gpu = setup.gpu_ns.map_or(String::new(), |ns| format!(", {:.3} ms GPU", ns as f64 * 1e-6));
            let time = format!("{gpu}, {:.3} ms wall", setup.wall_ns as f64 * 1e-6);
            writeln!(f, "  setup submission: {}{time}", setup.what)?;
            for c in &setup.commands {
                writeln!(f, "{}", describe(c, "    "))?;
            }
        }
        let (dispatches, barriers) = (self.count("Dispatch"), self.count("PipelineBarrier2"));
        writeln!(f, "  {} commands: {dispatches} dispatches, {barriers} barriers", self.commands.len())?;
        let mut depth = 1;
        for c in &self.commands {
            if matches!(c, TraceCommand::EndPass) {
                depth -= 1;
            }
            writeln!(f, "{}", describe(c, &"  ".repeat(depth.max(1))))?;
            if matches!(c, TraceCommand::BeginPass { .. }) {
                depth += 1;
            }
        }
        if !self.passes.is_empty() {
            writeln!(f, "  GPU time per pass (timestamps):")?;
            for p in &self.passes {
                writeln!(f, "    {:<28} {:>10.3} ms", p.name, p.gpu_ns as f64 * 1e-6)?;
            }
        }
        Ok(())
    }
}
