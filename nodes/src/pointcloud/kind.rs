//! `pointcloud.clean`: the cleanup of paper §2.1 (Fig. 1b → 1c) in a fixed order, each
//! step reporting how many points it removed: near-black points, an optional crop box,
//! the largest connected cluster (drops the mounting once its shadowed joint is gone,
//! the scale bar and stray blobs), statistical outliers, voxel down-sampling, normals.

use nalgebra::Vector3;
use serde::Deserialize;
use serde_json::{Map, Value, json};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::cloud::{POINT_CLOUD, PointCloud, StepRecord, load_cloud, write_cloud_artifact};
use dragflow_geometry::cloud::clean::{
    Orientation, estimate_dark_threshold, estimate_normals, largest_cluster, median_spacing,
    remove_dark, remove_statistical_outliers, voxel_downsample,
};
use dragflow_geometry::cloud::kdtree::KdTree;

/// The `pointcloud.clean` kind.
pub struct PointcloudClean {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    dark_method: String,
    dark_threshold: f64,
    crop_min: Vec<f64>,
    crop_max: Vec<f64>,
    cluster: bool,
    cluster_radius: f64,
    outlier_k: i64,
    outlier_sigma: f64,
    voxel_size: f64,
    voxel_spacing: f64,
    smooth_k: i64,
    normals: String,
    normal_k: i64,
}

impl PointcloudClean {
    /// The kind with its spec.
    pub fn new() -> PointcloudClean {
        let f = |name: &str, default: f64, doc: &str| {
            ParamSpec::optional(name, ParamType::Float, json!(default), doc)
        };
        let floats = ParamType::List(Box::new(ParamType::Float));
        PointcloudClean {
            spec: KindSpec {
                name: "pointcloud.clean".into(),
                version: 2, // 2: the dark threshold from the cloud's histogram by default
                summary: "Clean a photogrammetric point cloud: dark points, mounting, outliers, voxels, normals".into(),
                doc: "Steps in order, each skipped when switched off: (1) remove near-black points (the \
                      background at the rim, the shadow that joins the mounting): dark_method = auto finds the \
                      threshold in the luma histogram (the middle of the valley between a dark population and \
                      the rest, below the median and mid-grey; nothing removed when there is no such valley), \
                      fixed takes dark_threshold (which auto refuses, so that a given threshold \
                      is never silently replaced), off keeps every point; (2) keep the box crop_min … crop_max (model units; empty = \
                      off); (3) keep the largest cluster of points linked by steps ≤ cluster_radius (0: 4 × \
                      the median neighbour spacing); (4) statistical outlier removal: mean distance to the \
                      outlier_k nearest neighbours above mean + outlier_sigma · σ (k = 0: off); (5) voxel \
                      down-sampling with voxel_size (model units; 0: voxel_spacing × the median spacing; both \
                      0: off); (6) with smooth_k > 0, every point projected onto the plane of its smooth_k \
                      nearest neighbours (flattens the two noisy faces of a foil into one sheet); (7) normals from normal_k neighbours, oriented by `normals`: input (agree with \
                      the cloud's own, e.g. COLMAP's), tree (minimum spanning tree, then outwards), radial \
                      (away from the centroid), auto (input when the cloud has normals, else tree), keep, or \
                      none. cloud.json lists every step with the points before, removed and after."
                    .into(),
                inputs: vec![PortSpec::new("cloud", POINT_CLOUD, "the raw cloud")],
                any_inputs: None,
                outputs: vec![PortSpec::new("cloud", POINT_CLOUD, "the cleaned cloud with normals")],
                params: vec![
                    ParamSpec::optional(
                        "dark_method",
                        ParamType::Choice(["auto", "fixed", "off"].iter().map(|s| s.to_string()).collect()),
                        json!("auto"),
                        "how the dark threshold is found",
                    ),
                    f("dark_threshold", 0.0, "luma below which a point is background (dark_method = fixed; 0: not given)")
                        .range(Some(0.0), Some(256.0)),
                    ParamSpec::optional("crop_min", floats.clone(), json!([]), "lower corner of the crop box"),
                    ParamSpec::optional("crop_max", floats, json!([]), "upper corner of the crop box"),
                    ParamSpec::optional("cluster", ParamType::Bool, json!(true), "keep only the largest cluster"),
                    f("cluster_radius", 0.0, "link distance of the clusters (0: automatic)").range(Some(0.0), None),
                    ParamSpec::optional("outlier_k", ParamType::Int, json!(20), "neighbours of the outlier test (0: off)")
                        .range(Some(0.0), Some(1000.0)),
                    f("outlier_sigma", 2.0, "outlier threshold in standard deviations").range(Some(0.0), None),
                    f("voxel_size", 0.0, "voxel edge, model units (0: from voxel_spacing)").range(Some(0.0), None),
                    f("voxel_spacing", 1.5, "voxel edge in median point spacings when voxel_size is 0 (0: off)")
                        .range(Some(0.0), Some(1000.0)),
                    ParamSpec::optional("smooth_k", ParamType::Int, json!(0), "project points onto the plane of this many neighbours (0: off; for foils)")
                        .range(Some(0.0), Some(1000.0)),
                    ParamSpec::optional(
                        "normals",
                        ParamType::Choice(
                            ["auto", "input", "tree", "radial", "keep", "none"].iter().map(|s| s.to_string()).collect(),
                        ),
                        json!("auto"),
                        "how normals are made and oriented",
                    ),
                    ParamSpec::optional("normal_k", ParamType::Int, json!(20), "neighbours of the normal estimate")
                        .range(Some(3.0), Some(1000.0)),
                ],
            },
        }
    }
}

impl Default for PointcloudClean {
    fn default() -> Self {
        PointcloudClean::new()
    }
}

/// Runs the steps, recording each.
struct Recorder {
    steps: Vec<StepRecord>,
    /// When the last step ended: the log says how long each took (the record does
    /// not, so the artifact stays the same from run to run).
    clock: std::time::Instant,
}

impl Recorder {
    fn record(
        &mut self,
        step: &str,
        before: usize,
        after: &PointCloud,
        detail: Map<String, Value>,
    ) {
        self.steps.push(StepRecord {
            step: step.into(),
            before,
            removed: before.saturating_sub(after.len()),
            after: after.len(),
            detail,
        });
        tracing::info!(
            "{step}: {before} → {} points in {:.2} s",
            after.len(),
            self.clock.elapsed().as_secs_f64()
        );
        self.clock = std::time::Instant::now();
    }
}

fn detail(pairs: &[(&str, Value)]) -> Map<String, Value> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

fn corner(v: &[f64], name: &str) -> Result<Vector3<f64>, NodeError> {
    match v {
        [x, y, z] => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(NodeError::new(format!(
            "{name} needs three numbers (x, y, z), got {}",
            v.len()
        ))),
    }
}

fn clean(p: &Params, mut cloud: PointCloud) -> Result<(PointCloud, Vec<StepRecord>), NodeError> {
    let mut rec = Recorder {
        steps: Vec::new(),
        clock: std::time::Instant::now(),
    };
    if let Some(colors) = cloud.colors.as_ref().filter(|_| p.dark_method != "off") {
        let before = cloud.len();
        let (threshold, mut info) = if p.dark_method == "fixed" {
            if p.dark_threshold <= 0.0 {
                return Err(NodeError::new(
                    "dark_method = \"fixed\" needs dark_threshold (a luma, e.g. 40)",
                ));
            }
            (
                Some(p.dark_threshold),
                detail(&[("method", json!("fixed"))]),
            )
        } else if p.dark_threshold > 0.0 {
            return Err(NodeError::new(format!(
                "dark_threshold = {} is given but dark_method is \"auto\": set dark_method = \"fixed\" to use it",
                p.dark_threshold
            )));
        } else {
            let e = estimate_dark_threshold(colors);
            tracing::info!("dark threshold: {}", e.reason);
            let info = detail(&[
                ("method", json!("auto")),
                ("median_luma", json!(e.median)),
                ("dark_peak_luma", json!(e.dark_peak)),
                ("valley_contrast", json!(e.contrast)),
                ("reason", json!(e.reason)),
            ]);
            (e.threshold, info)
        };
        info.insert("threshold".into(), json!(threshold));
        if let Some(t) = threshold.filter(|t| *t > 0.0) {
            cloud = remove_dark(&cloud, t);
        }
        rec.record("dark", before, &cloud, info);
    }
    if !p.crop_min.is_empty() || !p.crop_max.is_empty() {
        let (lo, hi) = (
            corner(&p.crop_min, "crop_min")?,
            corner(&p.crop_max, "crop_max")?,
        );
        let before = cloud.len();
        cloud = dragflow_geometry::cloud::clean::crop(&cloud, &lo, &hi);
        rec.record("crop", before, &cloud, Map::new());
    }
    let empty = |c: &PointCloud, after: &str| {
        if c.len() < 10 {
            Err(NodeError::new(format!(
                "only {} points left after the {after} step: check its settings",
                c.len()
            )))
        } else {
            Ok(())
        }
    };
    empty(&cloud, "dark/crop")?;
    let mut tree = KdTree::new(&cloud.positions);
    let spacing = median_spacing(&tree);
    if p.cluster {
        let radius = if p.cluster_radius > 0.0 {
            p.cluster_radius
        } else {
            4.0 * spacing
        };
        let before = cloud.len();
        let (kept, clusters) = largest_cluster(&cloud, &tree, radius);
        cloud = kept;
        rec.record(
            "cluster",
            before,
            &cloud,
            detail(&[("radius", json!(radius)), ("clusters", json!(clusters))]),
        );
        empty(&cloud, "cluster")?;
        tree = KdTree::new(&cloud.positions);
    }
    if p.outlier_k > 0 {
        let before = cloud.len();
        let (kept, limit) =
            remove_statistical_outliers(&cloud, &tree, p.outlier_k as usize, p.outlier_sigma);
        cloud = kept;
        rec.record(
            "outliers",
            before,
            &cloud,
            detail(&[("k", json!(p.outlier_k)), ("limit", json!(limit))]),
        );
        empty(&cloud, "outlier")?;
        tree = KdTree::new(&cloud.positions);
    }
    let voxel = if p.voxel_size > 0.0 {
        p.voxel_size
    } else {
        p.voxel_spacing * median_spacing(&tree)
    };
    if voxel > 0.0 {
        let before = cloud.len();
        cloud = voxel_downsample(&cloud, voxel);
        rec.record("voxel", before, &cloud, detail(&[("size", json!(voxel))]));
        empty(&cloud, "voxel")?;
        tree = KdTree::new(&cloud.positions);
    }
    if p.smooth_k > 0 {
        let n = cloud.len();
        cloud =
            dragflow_geometry::cloud::clean::project_to_planes(&cloud, &tree, p.smooth_k as usize);
        rec.record("smooth", n, &cloud, detail(&[("k", json!(p.smooth_k))]));
        tree = KdTree::new(&cloud.positions);
    }
    let orientation = match p.normals.as_str() {
        "none" => {
            cloud.normals = None;
            None
        }
        "keep" => None,
        "input" => Some(Orientation::Input),
        "tree" => Some(Orientation::Tree),
        "radial" => Some(Orientation::Radial),
        _ if cloud.normals.is_some() => Some(Orientation::Input),
        _ => Some(Orientation::Tree),
    };
    if let Some(o) = orientation {
        let normals =
            estimate_normals(&cloud, &tree, p.normal_k as usize, o).map_err(NodeError::new)?;
        cloud.normals = Some(normals);
        let n = cloud.len();
        rec.record(
            "normals",
            n,
            &cloud,
            detail(&[("orientation", json!(format!("{o:?}").to_lowercase()))]),
        );
    }
    Ok((cloud, rec.steps))
}

impl NodeKind for PointcloudClean {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<Params>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: Params = ctx.params_as()?;
        let (cloud, manifest) = load_cloud(ctx, ctx.input("cloud")?)?;
        let (cloud, steps) = clean(&p, cloud)?;
        let mut all = manifest.steps;
        all.extend(steps);
        write_cloud_artifact(
            &ctx.out_dir("cloud")?,
            &cloud,
            manifest.units,
            &manifest.source,
            all,
        )
    }
}
