//! The node kinds' integration tests, one binary (each module was a test crate of its
//! own, and each linked OpenCV and Polars anew). Run one with a filter, e.g.
//! `cargo test -p dragflow-nodes --test integration fuzz:: -- --nocapture`.

mod corners;
mod fuzz;
