//! dragflow's node kinds, one module per stage, and the artifact codecs that `show`
//! uses to summarise and export artifacts.
//!
//! Foundation kinds: `files` (input files from disk, referenced by path and content
//! hash), `exec` (external commands such as COLMAP or MeshLab), `table.csv` and
//! `table.concat` (typed tables, with fan-in). `camera` holds the camera and stereo-rig
//! model that the simulator and the measurement nodes share.

pub mod artifacts;
pub mod calib;
pub mod camera;
pub(crate) mod choose;
pub mod coeffs;
pub mod compare;
pub mod exec;
pub(crate) mod flow;
pub(crate) mod frames;
pub mod image;
pub mod matching;
pub mod mesh;
mod params;
#[cfg(test)]
mod ply_readers;
pub(crate) mod pointcloud;
pub mod reference;
pub mod render;
pub(crate) mod report;
pub mod sfm;
pub(crate) mod source;
pub(crate) mod stats;
pub mod sweep;
pub mod synth;
pub mod table;
pub(crate) mod track;
pub(crate) mod types;

use dragflow_engine::Registry;

/// The registry of every kind this build knows.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    types::declare(&mut r);
    r.register(source::Files::new());
    r.register(exec::Exec::new());
    r.register(choose::Choose::new());
    r.register(table::TableCsv::new());
    r.register(table::TableConcat::new());
    r.register(synth::SynthCheckerboard::new());
    r.register(calib::CalibrateStereo::new());
    r.register(calib::CalibrateMono::new());
    r.register(calib::CalibrationImport::new());
    r.register(mesh::SynthShape::new());
    r.register(synth::SynthDrop::new());
    r.register(frames::Video::new());
    r.register(frames::ImageFrames::new());
    r.register(track::TrackStereo::new());
    r.register(track::TrackCentre::new());
    r.register(synth::SynthPhotogrammetry::new());
    r.register(sfm::SfmColmap::new());
    r.register(pointcloud::PointcloudClean::new());
    r.register(mesh::MeshReconstruct::new());
    r.register(mesh::MeshScale::new());
    r.register(mesh::MeshImport::new());
    r.register(mesh::MeshProperties::new());
    r.register(render::RenderViews::new());
    r.register(matching::MatchSilhouettes::new());
    r.register(matching::MatchOrientation::new());
    r.register(flow::FlowArea::new());
    r.register(coeffs::ForceBalance::new());
    r.register(coeffs::distributions::Distributions::new());
    r.register(coeffs::correlations::Correlations::new());
    r.register(report::ReportValidation::new());
    r.register(report::plots::ReportPlots::new());
    r.register(report::html::ReportHtml::new());
    r
}
