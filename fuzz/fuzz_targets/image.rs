//! Image decoding under the input limits: any bytes decode to a plane within the pixel cap or
//! give an error, never a panic or an allocation beyond the cap.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vctx::image::{decode_gray_with, Limits};

fuzz_target!(|data: &[u8]| {
    let limits = Limits {
        max_pixels: 1 << 20,
        max_bytes: 1 << 22,
        lenient: data.first().is_some_and(|b| b & 1 == 1),
    };
    if let Ok(p) = decode_gray_with(data, &limits) {
        assert!((p.width * p.height) as u64 <= limits.max_pixels);
        assert_eq!(p.data.len(), p.width * p.height);
    }
});
