//! Fuzz map opening (manifest parsing and checks) and GeoJSON annotation parsing.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = priormap_formats::map::FeatureCollection::from_json(text);
        let dir = std::env::temp_dir().join(format!("priormap-fuzz-{}", std::process::id()));
        if std::fs::create_dir_all(&dir).is_ok() && std::fs::write(dir.join("manifest.json"), text).is_ok() {
            if let Ok(map) = priormap_formats::map::Map::open(&dir) {
                let _ = map.manifest().bounds();
            }
        }
    }
});
