//! Transfer-function JSON parser: any text, never a panic; an accepted function never gives NaN.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vkdvr::scene::loaders::parse_transfer_function;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(tf) = parse_transfer_function(text) {
            let (lo, hi) = tf.domain();
            for i in 0..=16 {
                assert!(!tf.extinction_at(lo + (hi - lo) * i as f64 / 16.0).is_nan());
            }
        }
    }
});
