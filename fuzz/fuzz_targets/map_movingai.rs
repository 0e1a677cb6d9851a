//! MovingAI `.map` text: a bad header, row or character is a named error, never a panic or an
//! allocation of the claimed size before the rows exist.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = lodestar_world::parse_movingai(text, std::path::Path::new("fuzz.map"));
    }
});
