//! Camera and rig models shared by the simulator and the measurement nodes.

mod model;
mod params;
mod rig;

pub use model::Camera;
pub use params::{RigParams, rig_param_specs};
pub use rig::{Rig, left_to_world, world_to_left};
