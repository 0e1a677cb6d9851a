//! Compiles the sample schema with `protox` (pure Rust, no `protoc` needed) and keeps its
//! FileDescriptorSet, which shards store as their MCAP schema.

use prost::Message;

fn main() {
    println!("cargo:rerun-if-changed=proto/lodestar/sample.proto");
    let fds = protox::compile(["lodestar/sample.proto"], ["proto"]).expect("compile proto/lodestar/sample.proto");
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    std::fs::write(out.join("sample_fds.bin"), fds.encode_to_vec()).expect("write descriptor set");
    prost_build::Config::new().compile_fds(fds).expect("generate Rust for the sample schema");
}
