//! `track.centre`: the track of the particle's centre of volume, from the matched poses.
//!
//! `track.stereo` triangulates the centroids of the two silhouettes. For a compact
//! particle both are images of (nearly) its centre, but a sheet or a crumpled piece seen
//! from two directions casts silhouettes whose centroids are images of different points,
//! and the difference changes as it turns: the track wobbles about the centre, which
//! adds to the measured speed and, twice differentiated, to the acceleration (so to the
//! lift of the full balance). `match.orientation` knows each frame's pose and renders the
//! mesh there; the displacement that puts the rendered silhouette onto the observed one
//! in each camera gives a ray through the centre per camera, and the two rays' closest
//! point is the centre (`centre_x_m` … in the orientations). This kind puts those
//! positions into the track and fits the velocities again, as track.stereo does.

use nalgebra::Vector3;
use polars::prelude::{Column, DataFrame};
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::TRACK;
use super::velocity::row_velocities;
use crate::matching::ORIENTATIONS;
use crate::table::{Columns, TABLE_FILE, write_table};

/// The `track.centre` kind.
pub struct TrackCentre {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    velocity: String,
    window: usize,
    fit_order: usize,
    max_shift_m: f64,
}

impl TrackCentre {
    /// The kind with its spec.
    pub fn new() -> TrackCentre {
        TrackCentre {
            spec: KindSpec {
                name: "track.centre".into(),
                version: 1,
                summary: "The track of the particle's centre of volume, from the matched poses".into(),
                doc: "The track with x/y/z_m replaced by the centre of volume that match.orientation found \
                      for each frame (centre_x/y/z_m: the closest point of the two cameras' rays through the \
                      centre, the silhouette rendered in the matched pose moved onto the observed one), and \
                      the velocities fitted again over those positions (`velocity`, `window`, `fit_order` as \
                      track.stereo). The silhouettes' centroids stay in x/y/z_centroid_m. A frame without a \
                      matched centre, or one farther than max_shift_m from the centroid, is not valid \
                      (reason says why): mixing the two would put steps into the track."
                    .into(),
                inputs: vec![
                    PortSpec::new("track", TRACK, "the centroid track (track.stereo)").needs_columns(&[
                        "frame", "valid", "t_s", "reason", "x_m", "y_m", "z_m", "sigma_y_m",
                    ]),
                    PortSpec::new("orientations", ORIENTATIONS, "its matched poses (match.orientation)")
                        .needs_columns(&["frame", "centre_x_m", "centre_y_m", "centre_z_m"]),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("track", TRACK, "one row per frame, the track's columns")],
                params: vec![
                    ParamSpec::optional(
                        "velocity",
                        ParamType::Choice(vec!["fit".into(), "ptv".into()]),
                        json!("fit"),
                        "what vx/vy/vz_mps hold: local polynomial fit, or eq. 7",
                    ),
                    ParamSpec::optional("window", ParamType::Int, json!(11), "frames per local fit").range(Some(3.0), Some(1001.0)),
                    ParamSpec::optional("fit_order", ParamType::Int, json!(2), "degree of the local polynomial").range(Some(1.0), Some(5.0)),
                    ParamSpec::optional(
                        "max_shift_m",
                        ParamType::Float,
                        json!(0.05),
                        "a centre farther than this from the centroids' position is a failed match",
                    )
                    .unit("m")
                    .range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for TrackCentre {
    fn default() -> Self {
        TrackCentre::new()
    }
}

/// The frame rate of a track from its times (frames are numbered at the frame rate).
fn frame_rate(frames: &[i64], t: &[f64]) -> Option<f64> {
    let pts: Vec<(i64, f64)> = frames
        .iter()
        .zip(t)
        .filter(|(_, t)| t.is_finite())
        .map(|(f, t)| (*f, *t))
        .collect();
    let (first, last) = (pts.first()?, pts.last()?);
    let (df, dt) = ((last.0 - first.0) as f64, last.1 - first.1);
    (df > 0.0 && dt > 0.0).then_some(df / dt)
}

impl NodeKind for TrackCentre {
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
        let track = Columns::load(ctx, ctx.input("track")?, "track")?;
        let orient = Columns::load(ctx, ctx.input("orientations")?, "orientations")?;
        let (frames, valid, t) = (track.i64("frame")?, track.valid()?, track.f64("t_s")?);
        let reasons = track.strs("reason")?;
        let centroid = track.vec3(["x_m", "y_m", "z_m"])?;
        let sigma_y = track.f64("sigma_y_m")?;
        let centre_of: std::collections::BTreeMap<i64, Vector3<f64>> = orient
            .i64("frame")?
            .into_iter()
            .zip(orient.vec3(["centre_x_m", "centre_y_m", "centre_z_m"])?)
            .collect();
        let fps = frame_rate(&frames, &t).ok_or_else(|| {
            NodeError::new("track: t_s does not give a frame rate (fewer than two timed frames)")
        })?;
        let n = frames.len();
        let mut pos: Vec<Option<Vector3<f64>>> = vec![None; n];
        let mut reason = reasons.clone();
        for k in 0..n {
            if !valid[k] {
                continue;
            }
            match centre_of.get(&frames[k]) {
                Some(c) if c.iter().all(|x| x.is_finite()) => {
                    let shift = (c - centroid[k]).norm();
                    if shift <= p.max_shift_m {
                        pos[k] = Some(*c);
                    } else {
                        reason[k] = format!(
                            "the matched centre is {:.1} mm from the centroids' position (max_shift_m {:.1} mm)",
                            shift * 1e3,
                            p.max_shift_m * 1e3
                        );
                    }
                }
                _ => reason[k] = "no matched pose, so no centre".into(),
            }
        }
        let used: Vec<usize> = (0..n).filter(|&k| pos[k].is_some()).collect();
        let at: Vec<Vector3<f64>> = pos.iter().map(|x| x.unwrap_or_default()).collect();
        let v = row_velocities(
            n,
            &used,
            &frames,
            &at,
            &sigma_y,
            fps,
            p.window,
            p.fit_order,
            p.velocity == "ptv",
        );
        tracing::info!(
            "centre of volume in {} of {} valid frames",
            used.len(),
            valid.iter().filter(|v| **v).count()
        );
        let col = |v: &[Option<Vector3<f64>>], axis: usize| -> Vec<f64> {
            v.iter().map(|x| x.map_or(f64::NAN, |x| x[axis])).collect()
        };
        // A track that already differs from the declared columns (an `exec` node's, say)
        // is passed on with its own columns; one that conforms must still conform.
        let conforming = crate::types::schema_differences(TRACK, &track.df).is_empty();
        let mut df: DataFrame = track.df.clone();
        let mut set = |name: &str, c: Column| -> Result<(), NodeError> {
            df.with_column(c.with_name(name.into()))
                .map(|_| ())
                .map_err(|e| NodeError::new(format!("track table: {e}")))
        };
        for (axis, a) in ["x", "y", "z"].iter().enumerate() {
            let old: Vec<f64> = centroid.iter().map(|c| c[axis]).collect();
            set(&format!("{a}_centroid_m"), Column::new("".into(), old))?;
            set(&format!("{a}_m"), Column::new("".into(), col(&pos, axis)))?;
            set(
                &format!("v{a}_mps"),
                Column::new("".into(), col(&v.chosen, axis)),
            )?;
            set(
                &format!("v{a}_ptv_mps"),
                Column::new("".into(), col(&v.ptv, axis)),
            )?;
        }
        set("sigma_vy_mps", Column::new("".into(), v.sigma_vy.clone()))?;
        set(
            "valid",
            Column::new(
                "".into(),
                pos.iter().map(Option::is_some).collect::<Vec<bool>>(),
            ),
        )?;
        set("reason", Column::new("".into(), reason))?;
        let path = ctx.out_dir("track")?.join(TABLE_FILE);
        if conforming {
            crate::types::write_typed_table(TRACK, &mut df, &path)
        } else {
            write_table(&mut df, &path)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_rate_comes_from_the_times() {
        let frames = [3i64, 4, 6, 9];
        let t: Vec<f64> = frames.iter().map(|f| *f as f64 / 500.0 + 0.0001).collect();
        assert!((frame_rate(&frames, &t).unwrap() - 500.0).abs() < 1e-9);
        assert!(frame_rate(&[1], &[0.1]).is_none());
        assert!(frame_rate(&[1, 2], &[f64::NAN, 0.2]).is_none());
    }
}
