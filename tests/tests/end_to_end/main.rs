//! The workspace end to end: the crates' layering, and the real public data in
//! `../shared/data` (readers, registration, localization), each test saying when it was
//! skipped for want of it (one test binary, linked once).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

mod layering;
mod particles_real;
mod real_data;
mod registration;
