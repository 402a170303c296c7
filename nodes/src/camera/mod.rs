//! Camera and rig models shared by the simulator and the measurement nodes.

mod model;
mod rig;

pub use model::Camera;
pub use rig::{Rig, left_to_world, world_to_left};
