//! Integration tests of tiltscan-learner: one test binary, one module per area.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod cli;
mod features;
mod malformed;
mod models;
mod pipeline;
mod report;
