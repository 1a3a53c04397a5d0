//! The reduced stability matrix on the default device, validation required: every case kind
//! at tiny sizes; fails on any non-finite pixel or exceeded bound.

mod common;

use vkdvr::stress::{run_matrix, MatrixOptions};

#[test]
fn reduced_stability_matrix_passes() {
    let ctx = common::context();
    let limits = &ctx.device_info().limits;
    let options = MatrixOptions::reduced(limits.max_image_dimension3_d, limits.sub_texel_precision_bits);
    let report = run_matrix(&ctx, &options, |_, _, _| {}).unwrap();
    // VKDVR_STRESS_REPORT=path writes the Markdown report there (for looking at a failure).
    if let Some(path) = std::env::var_os("VKDVR_STRESS_REPORT") {
        std::fs::write(&path, report.to_markdown()).unwrap();
    }
    assert!(report.all_finite(), "non-finite pixels:\n{}", report.failures().join("\n"));
    assert!(report.failures().is_empty(), "failures:\n{}", report.failures().join("\n"));
    common::assert_no_validation_messages(&ctx);
}
