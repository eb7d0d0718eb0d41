//! The `priormap` command line, end to end: one test binary for every command, so that the
//! build links it once and the test harness runs all of them side by side.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

mod annotate;
mod autolabel;
mod build;
mod cli;
mod demo;
mod eval;
mod localize;
mod localize_frame;
mod session;
mod simulate;
mod support;
mod transfer;
