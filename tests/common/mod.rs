//! Shared helpers for the GPU tests: a headless context on the default device with the
//! Khronos validation layer required, and the assertion that it stayed silent.
#![allow(dead_code)]

use std::sync::Arc;

use vkdvr::vk::{ContextOptions, GpuContext, TransferMode, Validation};

/// A context with validation required, honouring `VKDVR_DEVICE`.
pub fn context_with(transfer: TransferMode) -> Arc<GpuContext> {
    let options = ContextOptions {
        validation: Validation::Required,
        device_selector: std::env::var("VKDVR_DEVICE").ok().filter(|s| !s.is_empty()),
        transfer,
        ..ContextOptions::default()
    };
    match GpuContext::new(&options) {
        Ok(ctx) => ctx,
        Err(e) => panic!("cannot create a Vulkan context for the tests: {e}"),
    }
}

/// A context with the default transfer policy.
pub fn context() -> Arc<GpuContext> {
    context_with(TransferMode::Auto)
}

/// Fails the test if the validation layer reported any error or warning.
pub fn assert_no_validation_messages(ctx: &GpuContext) {
    let report = ctx.validation_report();
    assert!(ctx.validation_enabled(), "validation layer not loaded");
    assert!(
        report.errors() == 0 && report.warnings() == 0,
        "validation reported {} error(s) and {} warning(s):\n{}",
        report.errors(),
        report.warnings(),
        report.messages().join("\n")
    );
}
