//! `sfm.colmap`: a COLMAP reconstruction (a sparse model in text or binary form and/or a
//! dense `fused.ply`) as a `PointCloud` in SfM's model units and a table of the
//! registered cameras' poses.

use nalgebra::Vector3;
use polars::prelude::{Column, DataFrame};
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::fused_ply::parse_ply;
use super::io::parse_model;
use super::model::Reconstruction;
use crate::pointcloud::{POINT_CLOUD, PointCloud, Units, write_cloud_artifact};
use crate::table::{TABLE_FILE, write_table};

/// The `sfm.colmap` kind.
pub struct SfmColmap {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    format: String,
    dir: String,
    points: String,
}

impl SfmColmap {
    /// The kind with its spec.
    pub fn new() -> SfmColmap {
        SfmColmap {
            spec: KindSpec {
                name: "sfm.colmap".into(),
                version: 1,
                summary: "Read a COLMAP reconstruction: sparse model (.txt/.bin) and dense fused.ply".into(),
                doc: "The input file set holds a COLMAP sparse model (cameras, images, points3D as .bin or .txt) \
                      and/or a dense point cloud (fused.ply, or the one .ply in the set). Files are found by \
                      name below `dir` (\"\" = anywhere); several candidates are an error naming them. \
                      `points` picks the cloud: dense (fused.ply: positions, normals, colours), sparse \
                      (points3D: positions, colours, mean reprojection error), or auto (dense when present). \
                      The model is checked for consistency (cameras, tracks, keypoints). Output `cloud` in \
                      model units; output `poses`: one row per registered image (id, name, camera, \
                      world-to-camera quaternion and translation, camera centre, observations)."
                    .into(),
                inputs: vec![PortSpec::new("model", "FileSet", "COLMAP files (files kind, exec, synth.photogrammetry)")],
                any_inputs: None,
                outputs: vec![
                    PortSpec::new("cloud", POINT_CLOUD, "the points, model units"),
                    PortSpec::new("poses", "Table", "registered images and their poses"),
                ],
                params: vec![
                    ParamSpec::optional(
                        "format",
                        ParamType::Choice(vec!["auto".into(), "bin".into(), "txt".into()]),
                        json!("auto"),
                        "sparse model format (auto: binary when present, as COLMAP)",
                    ),
                    ParamSpec::optional("dir", ParamType::Str, json!(""), "only files below this folder of the set"),
                    ParamSpec::optional(
                        "points",
                        ParamType::Choice(vec!["auto".into(), "dense".into(), "sparse".into()]),
                        json!("auto"),
                        "which points make the cloud",
                    ),
                ],
            },
        }
    }
}

impl Default for SfmColmap {
    fn default() -> Self {
        SfmColmap::new()
    }
}

/// The files of the set below `dir` whose base name is `name`.
fn by_name<'a>(a: &'a Artifact, dir: &str, name: &str) -> Vec<&'a str> {
    let prefix = dir.trim_matches('/');
    a.tree
        .files
        .keys()
        .filter(|k| prefix.is_empty() || k.starts_with(&format!("{prefix}/")))
        .filter(|k| k.rsplit('/').next() == Some(name))
        .map(String::as_str)
        .collect()
}

/// At most one file; several are an error that lists them.
fn at_most_one<'a>(found: Vec<&'a str>, what: &str) -> Result<Option<&'a str>, NodeError> {
    match found.len() {
        0 => Ok(None),
        1 => Ok(Some(found[0])),
        _ => Err(NodeError::new(format!(
            "{} files could be the {what}: {} (choose one folder with `dir`)",
            found.len(),
            found.join(", ")
        ))),
    }
}

/// The sparse model's three files in the chosen format, if present.
fn sparse_files<'a>(
    a: &'a Artifact,
    p: &Params,
) -> Result<Option<([&'a str; 3], bool)>, NodeError> {
    let stems = ["cameras", "images", "points3D"];
    let mut formats = Vec::new();
    for (ext, binary) in [("bin", true), ("txt", false)] {
        if p.format != "auto" && p.format != ext {
            continue;
        }
        let mut found = Vec::new();
        for s in stems {
            found.push(at_most_one(
                by_name(a, &p.dir, &format!("{s}.{ext}")),
                &format!("{s}.{ext}"),
            )?);
        }
        let present = found.iter().filter(|f| f.is_some()).count();
        if present == 3 {
            let f = [found[0], found[1], found[2]].map(|x| x.unwrap_or_default());
            formats.push((f, binary));
        } else if present > 0 {
            let missing: Vec<String> = stems
                .iter()
                .zip(&found)
                .filter(|(_, f)| f.is_none())
                .map(|(s, _)| format!("{s}.{ext}"))
                .collect();
            return Err(NodeError::new(format!(
                "the sparse model is incomplete: no {}",
                missing.join(", ")
            )));
        }
    }
    Ok(formats.into_iter().next())
}

/// How errors name a file of the set: its path on disk when it is a file from outside
/// the cache (the `files` kind), else its name in the set.
fn origin(a: &Artifact, rel: &str) -> String {
    a.externals
        .get(rel)
        .map_or_else(|| rel.to_string(), |p| p.display().to_string())
}

fn read_sparse(
    ctx: &NodeContext<'_>,
    a: &Artifact,
    files: [&str; 3],
    binary: bool,
) -> Result<Reconstruction, NodeError> {
    let bytes: Vec<Vec<u8>> = files
        .iter()
        .map(|f| ctx.read_file(a, f))
        .collect::<Result<_, _>>()?;
    let names = files.map(|f| origin(a, f));
    let rec = parse_model(
        (&bytes[0], &names[0]),
        (&bytes[1], &names[1]),
        (&bytes[2], &names[2]),
        binary,
    )
    .map_err(|e| NodeError::new(e.to_string()))?;
    // The readers take `nan` and `inf` as COLMAP writes them; a point or pose that is
    // not finite would spread NaN through everything downstream.
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if let Some(p) = rec.points.iter().find(|p| !finite(&p.xyz)) {
        let [x, y, z] = p.xyz;
        return Err(NodeError::new(format!(
            "{}: 3D point {} has a position that is not finite ({x} {y} {z})",
            names[2], p.id
        )));
    }
    if let Some(i) = rec
        .images
        .iter()
        .find(|i| !finite(&i.qvec) || !finite(&i.tvec))
    {
        return Err(NodeError::new(format!(
            "{}: image {} has a pose that is not finite (q {:?}, t {:?})",
            names[1], i.id, i.qvec, i.tvec
        )));
    }
    Ok(rec)
}

fn sparse_cloud(rec: &Reconstruction) -> PointCloud {
    PointCloud {
        positions: rec.points.iter().map(|p| Vector3::from(p.xyz)).collect(),
        normals: None,
        colors: Some(rec.points.iter().map(|p| p.rgb).collect()),
        errors: Some(rec.points.iter().map(|p| p.error).collect()),
    }
}

/// One row per registered image.
fn poses_table(rec: Option<&Reconstruction>) -> Result<DataFrame, NodeError> {
    let images = rec.map(|r| r.images.as_slice()).unwrap_or(&[]);
    let f = |g: &dyn Fn(&super::model::Image) -> f64| images.iter().map(g).collect::<Vec<f64>>();
    let centres: Vec<[f64; 3]> = images.iter().map(|i| i.center()).collect();
    let c = |k: usize| centres.iter().map(|c| c[k]).collect::<Vec<f64>>();
    DataFrame::new_infer_height(vec![
        Column::new(
            "image_id".into(),
            images.iter().map(|i| i.id as i64).collect::<Vec<i64>>(),
        ),
        Column::new(
            "name".into(),
            images
                .iter()
                .map(|i| i.name.clone())
                .collect::<Vec<String>>(),
        ),
        Column::new(
            "camera_id".into(),
            images
                .iter()
                .map(|i| i.camera_id as i64)
                .collect::<Vec<i64>>(),
        ),
        Column::new("qw".into(), f(&|i| i.qvec[0])),
        Column::new("qx".into(), f(&|i| i.qvec[1])),
        Column::new("qy".into(), f(&|i| i.qvec[2])),
        Column::new("qz".into(), f(&|i| i.qvec[3])),
        Column::new("tx".into(), f(&|i| i.tvec[0])),
        Column::new("ty".into(), f(&|i| i.tvec[1])),
        Column::new("tz".into(), f(&|i| i.tvec[2])),
        Column::new("cx".into(), c(0)),
        Column::new("cy".into(), c(1)),
        Column::new("cz".into(), c(2)),
        Column::new(
            "observations".into(),
            images
                .iter()
                .map(|i| i.num_observations() as i64)
                .collect::<Vec<i64>>(),
        ),
    ])
    .map_err(|e| NodeError::new(format!("poses table: {e}")))
}

impl NodeKind for SfmColmap {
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
        let a = ctx.input("model")?.clone();
        let sparse = match sparse_files(&a, &p)? {
            Some((files, binary)) => Some(read_sparse(ctx, &a, files, binary)?),
            None => None,
        };
        let ply = match at_most_one(by_name(&a, &p.dir, "fused.ply"), "dense cloud")? {
            Some(f) => Some(f),
            None => {
                let prefix = p.dir.trim_matches('/');
                let all: Vec<&str> = a
                    .tree
                    .files
                    .keys()
                    .filter(|k| k.ends_with(".ply"))
                    .filter(|k| prefix.is_empty() || k.starts_with(&format!("{prefix}/")))
                    .map(String::as_str)
                    .collect();
                at_most_one(all, "dense cloud")?
            }
        };
        let want_dense = match p.points.as_str() {
            "dense" => true,
            "sparse" => false,
            _ => ply.is_some(),
        };
        let (cloud, source) = if want_dense {
            let f = ply.ok_or_else(|| {
                NodeError::new("points = \"dense\" but the file set holds no .ply")
            })?;
            let bytes = ctx.read_file(&a, f)?;
            let d = parse_ply(&bytes, &origin(&a, f)).map_err(|e| NodeError::new(e.to_string()))?;
            if let Some(k) = d
                .positions
                .iter()
                .position(|p| !p.iter().all(|c| c.is_finite()))
            {
                let [x, y, z] = d.positions[k];
                return Err(NodeError::new(format!(
                    "{}: vertex {k} has a position that is not finite ({x} {y} {z})",
                    origin(&a, f)
                )));
            }
            let cloud = PointCloud {
                positions: d.positions.iter().map(|x| Vector3::from(*x)).collect(),
                normals: d
                    .normals
                    .map(|n| n.iter().map(|x| Vector3::from(*x)).collect()),
                colors: d.colors,
                errors: None,
            };
            (cloud, format!("colmap dense {f}"))
        } else {
            let rec = sparse.as_ref().ok_or_else(|| {
                NodeError::new("no sparse model (cameras, images, points3D as .bin or .txt) and no .ply in the file set")
            })?;
            (sparse_cloud(rec), "colmap sparse".to_string())
        };
        if cloud.is_empty() {
            return Err(NodeError::new(format!(
                "{source}: the reconstruction has no points"
            )));
        }
        if let Some(bad) = cloud
            .positions
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(NodeError::new(format!(
                "{source}: point {bad} is not finite"
            )));
        }
        write_cloud_artifact(
            &ctx.out_dir("cloud")?,
            &cloud,
            Units::Model,
            &source,
            Vec::new(),
        )?;
        let mut table = poses_table(sparse.as_ref())?;
        write_table(&mut table, &ctx.out_dir("poses")?.join(TABLE_FILE))?;
        Ok(())
    }
}
