//! VTK XML image data (.vti) header scan: any bytes, never a panic; an accepted header has sane
//! dimensions and finite, positive spacing.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vkdvr::scene::loaders::parse_vti_header;
use vkdvr::scene::volume::MAX_VOXELS;

fuzz_target!(|data: &[u8]| {
    if let Ok(h) = parse_vti_header(data) {
        assert!(h.dims.iter().all(|&d| d > 0));
        assert!(h.dims.iter().map(|&d| d as u64).product::<u64>() <= MAX_VOXELS);
        assert!(h.spacing.iter().all(|s| s.is_finite() && *s > 0.0));
    }
});
