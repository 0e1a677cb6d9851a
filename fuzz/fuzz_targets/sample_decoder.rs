//! One sample's protobuf bytes: counts and sizes are bounded before anything is allocated, and
//! a map larger than the shard's `dataset.map_size` is refused before it is unpacked.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = lodestar_shards::Sample::decode_within(data, 201);
    let _ = lodestar_shards::Sample::decode(data);
});
