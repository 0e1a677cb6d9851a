//! ROS map_server YAML: thresholds, flags and the image path are checked (the image must lie in
//! the map's own folder); anything else is a named error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = lodestar_world::parse_ros_yaml(text, std::path::Path::new("fuzz.yaml"));
    }
});
