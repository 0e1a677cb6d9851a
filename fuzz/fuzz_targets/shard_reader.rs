//! The shard reader on arbitrary bytes: it must never panic or allocate without bound.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lodestar_shards::ShardReader;

fuzz_target!(|data: &[u8]| {
    if let Ok(reader) = ShardReader::from_bytes("fuzz".into(), data.to_vec()) {
        let _ = reader.verify();
        let _ = reader.get(0);
        for s in reader.samples().take(4) {
            let _ = s;
        }
    }
    let _ = lodestar_shards::Sample::decode(data);
});
