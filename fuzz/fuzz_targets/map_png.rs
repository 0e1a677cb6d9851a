//! Map pictures: the header's size is checked before decoding, so no file decodes past
//! 16384² pixels.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = lodestar_world::decode_png_map(data, std::path::Path::new("fuzz.png"), Default::default());
});
