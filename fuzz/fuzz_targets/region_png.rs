//! Region pictures (`--region`): at most 4096 pixels a side, resampled to a square without
//! overflow (a 1×N picture once expanded to N² bits).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = lodestar_world::decode_region_png(data, std::path::Path::new("fuzz.png"));
});
