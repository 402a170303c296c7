//! dragflow's integration tests, one binary (as ripgrep does): each module below was a
//! test crate of its own, and each of those linked OpenCV and Polars anew. Linked once,
//! a change to a node kind costs one link, not two dozen, and the target folder holds one
//! test executable instead of a gigabyte per file.
//!
//! Run one module with a filter: `cargo test --test integration study::` (add
//! `-- --nocapture` to see what it prints). The helpers every module shares live in
//! `common`; the pipelines, bad inputs, baselines and broken projects they run are files
//! beside this one (`pipelines/`, `bad-inputs/`, `baselines/`, `broken/`).

mod common;

mod bad_inputs;
mod broken;
mod cache_integrity;
mod calibration;
mod coefficients;
mod commands;
mod concurrency;
mod cotenant;
mod determinism;
mod exec;
mod figures;
mod geometry;
mod incremental;
mod lab;
mod linkage;
mod matching;
mod reproduce;
mod sharing;
mod slurm;
mod station;
mod storage_faults;
mod study;
mod sweep;
mod torture;
mod tracking;
mod truth_boundary;
