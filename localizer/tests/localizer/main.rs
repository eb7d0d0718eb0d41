//! The localizers on synthetic streets: particle scoring (CPU and GPU), its refinement on
//! depth, and bird's-eye matching against exhaustive search and the true pose (one test binary, linked once).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

mod bev;
mod depth_fit;
mod particles;
