//! Fuzz the ply reader: any bytes give a cloud or an error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use priormap_formats::io::{read_cloud_bytes, ReadOptions};

fuzz_target!(|data: &[u8]| {
    let _ = read_cloud_bytes(std::path::Path::new("fuzz.ply"), data.to_vec(), &ReadOptions::default());
});
