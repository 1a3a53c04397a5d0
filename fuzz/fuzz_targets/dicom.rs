//! DICOM slice header parser (element lengths checked, then dicom-object, then the pixel-format
//! checks): any bytes, never a panic; an accepted header has a size and format the loader decodes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vkdvr::scene::loaders::parse_dicom_header;
use vkdvr::scene::volume::MAX_DIMENSION;

fuzz_target!(|data: &[u8]| {
    if let Ok(Some(h)) = parse_dicom_header(data) {
        assert!(h.rows > 0 && h.rows <= MAX_DIMENSION);
        assert!(h.columns > 0 && h.columns <= MAX_DIMENSION);
        assert!(matches!(h.bits_allocated, 8 | 16));
    }
});
