//! The `PointCloud` artifact: `points.ply` (binary little-endian PLY that MeshLab,
//! CloudCompare and Open3D open: double x y z, then float nx ny nz, uchar red green
//! blue and float error where present; read back through the shared PLY reader, which
//! takes other layouts and encodings too) and `cloud.json` (count, units, what the
//! points carry, and the cleanup steps that made it).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use dragflow_engine::{Artifact, NodeContext, NodeError};
pub use dragflow_geometry::cloud::PointCloud;

use dragflow_geometry::ply::{
    Body, BodyError, Element, Format, Header, HeaderError, HeaderProblem, PointLayout, Record,
    scalar_index,
};

/// Artifact type of a point cloud.
pub const POINT_CLOUD: &str = "PointCloud";
/// The points of a `PointCloud` artifact.
pub const POINTS_FILE: &str = "points.ply";
/// The manifest of a `PointCloud` artifact.
pub const CLOUD_FILE: &str = "cloud.json";

/// Units of coordinates: SfM's arbitrary model units, or metres after scaling.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Structure from motion's own, arbitrary scale.
    Model,
    /// Metres.
    M,
}

/// One cleanup step as `cloud.json` records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step name (`black`, `crop`, `cluster`, `outliers`, `voxel`, `normals`).
    pub step: String,
    /// Points before the step.
    pub before: usize,
    /// Points removed (or merged, for the voxel grid).
    pub removed: usize,
    /// Points after the step.
    pub after: usize,
    /// The step's effective settings and findings, e.g. the voxel size it used.
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub detail: serde_json::Map<String, serde_json::Value>,
}

/// What `cloud.json` says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CloudManifest {
    /// Number of points.
    pub count: usize,
    /// Coordinate units.
    pub units: Units,
    /// Whether points carry normals, colours, reprojection errors.
    pub normals: bool,
    /// See `normals`.
    pub colors: bool,
    /// See `normals`.
    pub errors: bool,
    /// Where the points came from (`colmap dense`, `colmap sparse`, …).
    pub source: String,
    /// Cleanup steps applied, in order.
    #[serde(default)]
    pub steps: Vec<StepRecord>,
}

/// Encodes a cloud as binary little-endian PLY.
pub fn encode_cloud(c: &PointCloud) -> Vec<u8> {
    let mut h =
        String::from("ply\nformat binary_little_endian 1.0\ncomment dragflow point cloud\n");
    h += &format!("element vertex {}\n", c.len());
    h += "property double x\nproperty double y\nproperty double z\n";
    if c.normals.is_some() {
        h += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if c.colors.is_some() {
        h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    if c.errors.is_some() {
        h += "property float error\n";
    }
    h += "end_header\n";
    let mut out = h.into_bytes();
    for i in 0..c.len() {
        for v in c.positions[i].iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(n) = &c.normals {
            for v in n[i].iter() {
                out.extend_from_slice(&(*v as f32).to_le_bytes());
            }
        }
        if let Some(col) = &c.colors {
            out.extend_from_slice(&col[i]);
        }
        if let Some(e) = &c.errors {
            out.extend_from_slice(&(e[i] as f32).to_le_bytes());
        }
    }
    out
}

/// Decodes a point cloud: what [`encode_cloud`] writes, and any PLY the shared reader
/// (`crate::ply`) takes with a `vertex` element of `x y z`, and optionally `nx ny nz`,
/// `red green blue` (or `diffuse_red`…, or `r g b`) and `error`, in any scalar type and
/// encoding; other properties and elements are skipped. Positions that are not finite
/// are refused, naming the point. `origin` names the file in errors.
pub fn decode_cloud(bytes: &[u8], origin: &str) -> Result<PointCloud, String> {
    let header = Header::parse(bytes).map_err(|e| header_error(&e, origin))?;
    let layout = PointLayout::find(&header).map_err(|m| format!("{origin}: {m}"))?;
    let vertex = &header.elements[layout.element];
    let error = scalar_index(vertex, &["error"]).map_err(|m| format!("{origin}: {m}"))?;
    let mut body = Body::new(bytes, &header);
    for el in &header.elements[..layout.element] {
        body.skip(el).map_err(|e| body_error(&e, origin))?;
    }
    check_room(&body, vertex, header.format, origin)?;
    // `check_room` bounded the count by the body's length.
    let n = vertex.count as usize;
    let mut c = PointCloud {
        positions: Vec::with_capacity(n),
        normals: layout.has_normals().then(|| Vec::with_capacity(n)),
        colors: layout.has_colors().then(|| Vec::with_capacity(n)),
        errors: error.map(|_| Vec::with_capacity(n)),
    };
    let mut rec = Record::new(vertex, |_| false);
    for k in 0..vertex.count {
        body.read(vertex, k, &mut rec)
            .map_err(|e| body_error(&e, origin))?;
        let p = Vector3::from(layout.position(&rec));
        if !p.iter().all(|v| v.is_finite()) {
            return Err(format!(
                "{origin}: {}: point {k} is not finite ({} {} {})",
                rec.start, p.x, p.y, p.z
            ));
        }
        c.positions.push(p);
        if let (Some(v), Some(nrm)) = (c.normals.as_mut(), layout.normal(&rec)) {
            v.push(Vector3::from(nrm));
        }
        if let (Some(v), Some(col)) = (c.colors.as_mut(), layout.color(&rec)) {
            v.push(col);
        }
        if let Some(v) = c.errors.as_mut() {
            v.push(rec.value(error));
        }
    }
    Ok(c)
}

/// Checks the declared count against the body before anything is allocated. A binary
/// cloud of fixed-size points (what `encode_cloud` writes) is told in bytes, as it
/// always was; any other says how many points the file does hold.
fn check_room(body: &Body, vertex: &Element, format: Format, origin: &str) -> Result<(), String> {
    if let (Format::Binary(_), Some(rec)) = (format, vertex.fixed_size()) {
        let need = vertex.count.checked_mul(rec as u64);
        let left = body.remaining();
        if need.is_none_or(|n| n > left as u64) {
            let need = need.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string());
            return Err(format!(
                "{origin}: {}: {} points of {rec} bytes need {need} bytes, the file holds {left}",
                body.place(),
                vertex.count
            ));
        }
        return Ok(());
    }
    if body.check_room(vertex).is_err() {
        // Skipping (which allocates nothing) finds where the body runs out.
        if let Some(e) = body.locate_end(vertex) {
            return Err(body_error(&e, origin));
        }
    }
    Ok(())
}

/// Words a header error, as this reader always has where tests check it.
fn header_error(e: &HeaderError, origin: &str) -> String {
    match (&e.problem, e.line) {
        (HeaderProblem::NoEndHeader, _) => format!("{origin}: no end_header"),
        (HeaderProblem::NotText, _) => format!("{origin}: header is not text"),
        (p, Some(n)) => format!("{origin}: line {n}: {p}"),
        (p, None) => format!("{origin}: {p}"),
    }
}

fn body_error(e: &BodyError, origin: &str) -> String {
    format!("{origin}: {}: {}", e.at, e.message())
}

/// Writes a cloud and its manifest into an output directory.
pub fn write_cloud_artifact(
    dir: &std::path::Path,
    cloud: &PointCloud,
    units: Units,
    source: &str,
    steps: Vec<StepRecord>,
) -> Result<(), NodeError> {
    let manifest = CloudManifest {
        count: cloud.len(),
        units,
        normals: cloud.normals.is_some(),
        colors: cloud.colors.is_some(),
        errors: cloud.errors.is_some(),
        source: source.to_string(),
        steps,
    };
    let json = serde_json::to_vec_pretty(&manifest)
        .map_err(|e| NodeError::new(format!("{CLOUD_FILE}: {e}")))?;
    std::fs::write(dir.join(CLOUD_FILE), json)
        .map_err(|e| NodeError::new(format!("writing {CLOUD_FILE}: {e}")))?;
    std::fs::write(dir.join(POINTS_FILE), encode_cloud(cloud))
        .map_err(|e| NodeError::new(format!("writing {POINTS_FILE}: {e}")))
}

/// Reads a `PointCloud` artifact.
pub fn load_cloud(
    ctx: &NodeContext<'_>,
    a: &Artifact,
) -> Result<(PointCloud, CloudManifest), NodeError> {
    for name in [CLOUD_FILE, POINTS_FILE] {
        if !a.tree.files.contains_key(name) {
            return Err(NodeError::new(format!(
                "the point cloud has no {name} (a PointCloud holds {POINTS_FILE} and {CLOUD_FILE})"
            )));
        }
    }
    let json = ctx.read_file(a, CLOUD_FILE)?;
    let manifest: CloudManifest =
        serde_json::from_slice(&json).map_err(|e| NodeError::new(format!("{CLOUD_FILE}: {e}")))?;
    let bytes = ctx.read_file(a, POINTS_FILE)?;
    let cloud = decode_cloud(&bytes, POINTS_FILE).map_err(NodeError::new)?;
    if cloud.len() != manifest.count {
        return Err(NodeError::new(format!(
            "{POINTS_FILE} holds {} points, {CLOUD_FILE} says {}",
            cloud.len(),
            manifest.count
        )));
    }
    Ok((cloud, manifest))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation() {
        let c = PointCloud {
            positions: vec![Vector3::new(1.0, 2.0, 3.5), Vector3::new(-1e-3, 0.25, 7.0)],
            normals: Some(vec![
                Vector3::new(0.0, 0.0, 1.0),
                Vector3::new(1.0, 0.0, 0.0),
            ]),
            colors: Some(vec![[1, 2, 3], [250, 0, 9]]),
            errors: Some(vec![0.5, 1.25]),
        };
        let bytes = encode_cloud(&c);
        assert_eq!(decode_cloud(&bytes, "p.ply").unwrap(), c);
        let bare = PointCloud {
            positions: c.positions.clone(),
            ..Default::default()
        };
        assert_eq!(decode_cloud(&encode_cloud(&bare), "p.ply").unwrap(), bare);
        let err = decode_cloud(&bytes[..bytes.len() - 3], "p.ply").unwrap_err();
        assert!(err.contains("p.ply: byte") && err.contains("need"), "{err}");
        // A count whose size overflows is refused before anything is allocated.
        let huge = b"ply\nformat binary_little_endian 1.0\nelement vertex 1152921504606846976\n\
                     property double x\nproperty double y\nproperty double z\nend_header\n";
        let err = decode_cloud(huge, "h.ply").unwrap_err();
        assert!(err.contains("need more than 2^64 bytes"), "{err}");
        let mut nan = bare.clone();
        nan.positions[1].y = f64::NAN;
        let err = decode_cloud(&encode_cloud(&nan), "n.ply").unwrap_err();
        assert!(
            err.contains("n.ply: byte") && err.contains("point 1 is not finite"),
            "{err}"
        );
    }
}
