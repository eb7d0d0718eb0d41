//! Fuzz the map tile decoder: any bytes give a tile or an error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = priormap_formats::map::tile::decode(std::path::Path::new("fuzz.pmt"), data);
});
