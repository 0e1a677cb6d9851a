//! Manifest parsing on arbitrary bytes: untrusted names, counts and sizes never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = lodestar_shards::Manifest::from_json(data, std::path::Path::new("fuzz.json"));
});
