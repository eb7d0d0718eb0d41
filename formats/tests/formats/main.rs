//! The file formats and the map format, end to end: round trips, bad and mutated input, and
//! interrupted writes (one test binary, linked once).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

mod io;
mod map;
mod mutations;
