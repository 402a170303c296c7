//! Point clouds: the `PointCloud` artifact (`cloud`) and the `pointcloud.clean` kind
//! (`kind`). The cloud in memory, its cleanup steps and the k-d tree are
//! `dragflow_geometry::cloud`.

pub mod cloud;
mod kind;

pub use cloud::{POINT_CLOUD, PointCloud, StepRecord, Units, load_cloud, write_cloud_artifact};
pub use kind::PointcloudClean;
