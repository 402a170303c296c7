//! Point clouds: the cloud in memory ([`PointCloud`]), the neighbour index ([`kdtree`])
//! and the cleanup steps ([`clean`]: dark points, crop, largest cluster, statistical
//! outliers, voxel grid, plane projection, normals).

pub mod clean;
pub mod kdtree;

use nalgebra::Vector3;

/// A point cloud in memory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Positions.
    pub positions: Vec<Vector3<f64>>,
    /// Unit normals, if known.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Colours, if known.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Mean reprojection error of each point (pixels), for SfM points.
    pub errors: Option<Vec<f64>>,
}

impl PointCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud is empty.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The cloud with only the points whose flag is set (in order).
    pub fn select(&self, keep: &[bool]) -> PointCloud {
        fn pick<T: Clone>(v: &[T], keep: &[bool]) -> Vec<T> {
            v.iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .map(|(x, _)| x.clone())
                .collect()
        }
        PointCloud {
            positions: pick(&self.positions, keep),
            normals: self.normals.as_ref().map(|n| pick(n, keep)),
            colors: self.colors.as_ref().map(|c| pick(c, keep)),
            errors: self.errors.as_ref().map(|e| pick(e, keep)),
        }
    }
}
