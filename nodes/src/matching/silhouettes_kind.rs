//! `match.silhouettes`: the particle's silhouettes along a track, cut once for every
//! `match.orientation` that reads them.

use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Finer, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::kind::world_cameras;
use super::load_extent;
use super::observe::ObserveParams;
use super::silhouettes::{
    Header, SILHOUETTES, SILHOUETTES_FILE, Wanted, cut, encode, track_frames,
};
use crate::calib::{JSON_FILE, STEREO_CALIBRATION, StereoCalibration};
use crate::frames::{PairSource, STEREO_FRAMES};
use crate::mesh::MESH;
use crate::table::Columns;
use crate::track::{TRACK, Threshold, threshold_param_specs};

/// The parameters of the cut (besides the threshold's), shared by `match.silhouettes`
/// and `match.orientation`, which cuts the silhouettes itself when it is given frames.
pub fn cut_param_specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::optional("supersample", ParamType::Int, json!(4), "silhouette samples per image pixel and axis")
            .range(Some(1.0), Some(16.0))
            .resolution(Finer::Larger),
        ParamSpec::optional("min_area_px", ParamType::Float, json!(3.0), "smallest silhouette")
            .unit("px")
            .range(Some(0.0), None),
        ParamSpec::optional(
            "edge_level",
            ParamType::Float,
            json!(0.3),
            "cut the silhouette at this share of the particle's bright level (90th percentile) where that \
             is above `threshold`: a low threshold dilates the outline through the blur, a high one loses \
             faces in shade (0: at `threshold`)",
        )
        .range(Some(0.0), Some(1.0)),
    ]
}

/// The parameters of [`cut_param_specs`] and the threshold's, as the cut takes them.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct CutParams {
    /// Grey threshold (see `threshold_method`).
    pub threshold: f64,
    /// fixed, otsu or auto.
    pub threshold_method: String,
    /// Grid samples per image pixel and axis.
    pub supersample: usize,
    /// Smallest silhouette, px.
    pub min_area_px: f64,
    /// Share of the bright level the outline is cut at.
    pub edge_level: f64,
}

impl CutParams {
    /// How `observe` cuts with these parameters.
    pub fn observe_params(&self) -> ObserveParams {
        ObserveParams {
            threshold: Threshold::from_params(&self.threshold_method, self.threshold),
            supersample: self.supersample,
            min_area_px: self.min_area_px,
            edge_level: self.edge_level,
        }
    }

    /// The parameters a node gets when none of them is set (the specs' defaults).
    pub fn defaults() -> Result<CutParams, NodeError> {
        let values: serde_json::Map<String, serde_json::Value> =
            [threshold_param_specs(), cut_param_specs()]
                .concat()
                .into_iter()
                .filter_map(|s| Some((s.name.clone(), s.default.clone()?)))
                .collect();
        serde_json::from_value(serde_json::Value::Object(values))
            .map_err(|e| NodeError::new(format!("the cut's default parameters: {e}")))
    }
}

/// The stereo calibration at input `calibration`, and the hash of its file (what a cut
/// records, so that its silhouettes are not read against another calibration).
pub fn read_calibration(ctx: &NodeContext<'_>) -> Result<(StereoCalibration, [u8; 32]), NodeError> {
    let bytes = ctx.read_file(ctx.input("calibration")?, JSON_FILE)?;
    let cal =
        serde_json::from_slice(&bytes).map_err(|e| NodeError::new(format!("{JSON_FILE}: {e}")))?;
    Ok((cal, *blake3::hash(&bytes).as_bytes()))
}

/// The valid frames with a finite position of the track at input `track`, sorted.
pub fn read_track_frames(ctx: &NodeContext<'_>) -> Result<Vec<Wanted>, NodeError> {
    let track = Columns::load(ctx, ctx.input("track")?, "track")?;
    Ok(track_frames(
        &track.i64("frame")?,
        &track.valid()?,
        &track.vec3(["x_m", "y_m", "z_m"])?,
    ))
}

/// The frames at input `frames`, checked to be the calibration's size.
pub fn frame_source<'a>(
    ctx: &'a NodeContext<'_>,
    cal: &StereoCalibration,
) -> Result<PairSource<'a>, NodeError> {
    let source = PairSource::from_frames(ctx, ctx.input("frames")?, &ctx.scratch().join("frames"))?;
    if let Some(size) = source.size
        && size != (cal.image_width, cal.image_height)
    {
        return Err(NodeError::new(format!(
            "the frames are {}×{} px but the calibration is for {}×{} images (first frame: {})",
            size.0,
            size.1,
            cal.image_width,
            cal.image_height,
            source.origin(0, 0)
        )));
    }
    Ok(source)
}

/// The `match.silhouettes` kind.
pub struct MatchSilhouettes {
    spec: KindSpec,
}

impl MatchSilhouettes {
    /// The kind with its spec.
    pub fn new() -> MatchSilhouettes {
        MatchSilhouettes {
            spec: KindSpec {
                name: "match.silhouettes".into(),
                version: 1,
                summary: "The particle's silhouettes in both cameras along a track, for match.orientation".into(),
                doc: "For every valid frame of `track`: the silhouette in each camera image near the tracked position \
                      (threshold as track.stereo), resampled onto the plane across the camera's ray (`supersample` \
                      samples per pixel, sub-pixel outline), exactly as match.orientation cuts them when it is given \
                      `frames`. Connected to match.orientation's `silhouettes` instead, one cut serves every \
                      orientation of the track: in a sweep over the bank resolution or the refinement's parameters \
                      the frames are decoded and cut once. The mesh gives the particle's size, which bounds the \
                      search around the tracked position. A frame whose image cannot be read or holds no \
                      silhouette keeps why, and match.orientation reports it."
                    .into(),
                inputs: vec![
                    PortSpec::new("track", TRACK, "the particle's track (track.stereo)"),
                    PortSpec::new("frames", STEREO_FRAMES, "the frames it was tracked in"),
                    PortSpec::new("calibration", STEREO_CALIBRATION, "the stereo calibration"),
                    PortSpec::new("mesh", MESH, "the particle's mesh (metres)"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new(
                    "silhouettes",
                    SILHOUETTES,
                    "both cameras' silhouettes per valid frame (silhouettes.bin)",
                )],
                params: [threshold_param_specs(), cut_param_specs()].concat(),
            },
        }
    }
}

impl Default for MatchSilhouettes {
    fn default() -> Self {
        MatchSilhouettes::new()
    }
}

impl NodeKind for MatchSilhouettes {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<CutParams>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: CutParams = ctx.params_as()?;
        let extent = load_extent(ctx, ctx.input("mesh")?)?;
        let bytes = {
            let (cal, calibration) = read_calibration(ctx)?;
            let wanted = read_track_frames(ctx)?;
            let mut source = frame_source(ctx, &cal)?;
            let total = source.count as u64;
            let frames = cut(
                ctx,
                &mut source,
                &world_cameras(&cal),
                &wanted,
                extent.radius,
                &p.observe_params(),
                2,
                total,
            );
            let failed = frames.iter().filter(|f| f.error.is_some()).count();
            tracing::info!(
                "silhouettes cut in {} of {} frames",
                frames.len() - failed,
                frames.len()
            );
            let header = Header {
                cameras: 2,
                radius_m: extent.radius,
                calibration,
                cut: p,
            };
            encode(&header, &frames)
        };
        let path = ctx.out_dir("silhouettes")?.join(SILHOUETTES_FILE);
        std::fs::write(&path, bytes).map_err(|e| NodeError::new(format!("{}: {e}", path.display())))
    }
}
