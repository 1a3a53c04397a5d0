//! The JPEG-LS decoder (hand-written, T.87): any bytes, never a panic; the first two bytes pick
//! the size the caller expects, and an accepted stream decodes to exactly that many samples,
//! each within its precision.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vkdvr::scene::loaders::jpeg_ls;

fuzz_target!(|data: &[u8]| {
    let [w, h, stream @ ..] = data else { return };
    let expected = (*w as u32 + 1, *h as u32 + 1);
    if let Ok(image) = jpeg_ls::decode(stream, expected) {
        assert_eq!((image.width, image.height), expected);
        assert_eq!(image.samples.len() as u64, expected.0 as u64 * expected.1 as u64);
        assert!(image.samples.iter().all(|&v| (v as u32) < 1 << image.precision));
    }
});
