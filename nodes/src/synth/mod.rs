//! The simulator: synthetic data with known truth, through the same camera models the
//! measurement estimates. `synth.checkerboard` renders calibration images.

pub mod board;
pub mod checkerboard;
pub mod render;
pub mod sensor;

pub use checkerboard::{RIG, RIG_FILE, SynthCheckerboard};
pub use sensor::{SensorParams, sensor_param_specs};
