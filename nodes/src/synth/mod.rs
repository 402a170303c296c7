//! The simulator: synthetic data with known truth, through the same camera models the
//! measurement estimates. `synth.checkerboard` renders calibration images,
//! `synth.drop` the drop shaft (particles from `mesh`'s `synth.shape`).

pub mod board;
pub(crate) mod checkerboard;
pub(crate) mod drop;
pub(crate) mod photogrammetry;
pub(crate) mod random;
pub mod render;
pub mod sensor;

pub use checkerboard::{RIG, RIG_FILE, SynthCheckerboard};
pub use drop::SynthDrop;
pub use photogrammetry::SynthPhotogrammetry;
pub use sensor::{SensorParams, sensor_param_specs};
