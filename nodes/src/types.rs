//! Every artifact type of the node kinds, declared once: its name, the type it refines,
//! what it holds and, for the per-frame tables the measurement passes along (a particle's
//! `Track`, its `Orientations`, `FlowAreas` and `Coefficients`), its columns with dtype,
//! unit and meaning. [`declare`] hands them to the registry, which checks connections
//! with them when a pipeline is loaded; `dragflow nodes KIND` prints them.
//!
//! A type may also carry hooks for `show` and `export` ([`TypeDecl`]): what a summary
//! says beyond the file list (a calibration's cameras and RMS) and what an export
//! writes beside the files (a view bank's masks as PNG), so those commands name no type.
//!
//! The declared columns are what the kinds write, not a description beside the code:
//! [`write_typed_table`] refuses a table of a declared type whose columns differ from the
//! declaration (a missing, extra or differently typed column), so a kind cannot drift
//! from its type without failing its tests.

use std::path::Path;
use std::sync::OnceLock;

use dragflow_cache::Store;
use dragflow_engine::types::{DType, TypeSpec, TypeTable};
use dragflow_engine::{Artifact, NodeError, Registry};
use polars::prelude::{DataFrame, DataType};

use crate::table::write_table;

/// `show`'s lines about an artifact beyond its file list, read from its files (`None`
/// where they cannot be read: `show` lists the files instead).
pub type SummaryHook = fn(&Store, &Artifact) -> Option<String>;

/// Files `export` writes into the folder beside an artifact's own; returns their names
/// relative to it.
pub type ExportHook = fn(&Store, &Artifact, &Path) -> Result<Vec<String>, NodeError>;

/// An artifact type as the nodes declare it: the spec the engine checks connections
/// with, and the hooks of `show` and `export`.
pub struct TypeDecl {
    /// Name, refinement, meaning and columns.
    pub spec: TypeSpec,
    /// `show`'s summary, where the type has more to say than its files.
    pub summary: Option<SummaryHook>,
    /// `export`'s additional files.
    pub export: Option<ExportHook>,
}

impl From<TypeSpec> for TypeDecl {
    fn from(spec: TypeSpec) -> TypeDecl {
        TypeDecl {
            spec,
            summary: None,
            export: None,
        }
    }
}

impl TypeDecl {
    /// With `show`'s summary.
    fn summary(mut self, hook: SummaryHook) -> TypeDecl {
        self.summary = Some(hook);
        self
    }

    /// With `export`'s additional files.
    fn export(mut self, hook: ExportHook) -> TypeDecl {
        self.export = Some(hook);
        self
    }
}

/// Every type, as [`declare`] registers them.
pub fn all() -> Vec<TypeDecl> {
    let plain = |name: &str, doc: &str| TypeDecl::from(TypeSpec::new(name, doc));
    vec![
        plain(
            "FileSet",
            "files of any kind (from disk, or a command's output)",
        ),
        TypeSpec::new(
            "ImageSet",
            "images, one file each (PNG, JPEG, TIFF, BMP, PNM)",
        )
        .refines("FileSet")
        .fed_by_base()
        .into(),
        plain("Table", "a table: one Parquet file, table.parquet"),
        track().into(),
        orientations().into(),
        flow_areas().into(),
        coefficients().into(),
        plain(
            crate::frames::STEREO_FRAMES,
            "a stereo frame sequence, decoded once",
        ),
        plain(
            crate::calib::model::STEREO_CALIBRATION,
            "a stereo calibration",
        )
        .summary(crate::calib::stereo_summary),
        plain(
            crate::calib::model::CALIBRATION,
            "a single camera's calibration",
        )
        .summary(crate::calib::mono_summary),
        plain(
            crate::synth::RIG,
            "a simulated rig's true cameras (rig.json)",
        ),
        plain(crate::mesh::MESH, "a closed triangle mesh (PLY)"),
        plain(
            crate::mesh::GEOMETRY,
            "a mesh's volume, area, inertia and sphericity",
        ),
        plain(
            crate::pointcloud::POINT_CLOUD,
            "a point cloud with normals (PLY)",
        ),
        plain(
            crate::render::VIEW_BANK,
            "silhouettes of a mesh from a sphere of views",
        )
        .export(crate::render::export_masks),
        plain(
            crate::matching::silhouettes::SILHOUETTES,
            "silhouettes cut along a track",
        ),
        plain(
            crate::coeffs::distributions::DISTRIBUTIONS,
            "per-fraction distributions of c_D and c_L (rows, particles, fractions, histograms)",
        ),
        plain(
            crate::coeffs::correlations::CORRELATIONS,
            "c_D against published correlations (frames and summary)",
        ),
        plain(crate::report::REPORT, "a validation report (report.json)"),
        plain(
            crate::report::plots::PLOTS,
            "plots (SVG and PNG) with an index",
        ),
        plain(crate::report::html::HTML_REPORT, "the HTML report"),
    ]
}

/// The declarations, built once.
fn decls() -> &'static [TypeDecl] {
    static DECLS: OnceLock<Vec<TypeDecl>> = OnceLock::new();
    DECLS.get_or_init(all)
}

/// The declaration of type `ty`, if the nodes declare it.
pub fn decl_of(ty: &str) -> Option<&'static TypeDecl> {
    decls().iter().find(|d| d.spec.name == ty)
}

/// The columns every per-frame result starts with.
fn per_frame(t: TypeSpec) -> TypeSpec {
    t.column(
        "frame",
        DType::Int,
        "",
        "frame number, as the images have it",
    )
    .column(
        "valid",
        DType::Bool,
        "",
        "whether the row holds a measurement",
    )
    .column("reason", DType::Text, "", "why not, where it does not")
}

/// e = q⁻¹ v/|v|: the flow direction in the particle's body frame, as three columns.
fn unit_vector(t: TypeSpec, what: &str) -> TypeSpec {
    t.column("ex", DType::Float, "1", &format!("{what}, x (body frame)"))
        .column("ey", DType::Float, "1", &format!("{what}, y (body frame)"))
        .column("ez", DType::Float, "1", &format!("{what}, z (body frame)"))
}

/// `track.stereo`'s table (and `track.centre`'s, with the centroid kept).
fn track() -> TypeSpec {
    use DType::{Bool, Float, Int, Text};
    TypeSpec::new(
        crate::track::TRACK,
        "a particle's stereo track, one row per frame pair",
    )
    .refines("Table")
    .column("frame", Int, "", "frame number, as the images have it")
    .column("t_s", Float, "s", "time of the frame")
    .column(
        "u_left_px",
        Float,
        "px",
        "centroid in the left image, column",
    )
    .column("v_left_px", Float, "px", "centroid in the left image, row")
    .column(
        "u_right_px",
        Float,
        "px",
        "centroid in the right image, column",
    )
    .column(
        "v_right_px",
        Float,
        "px",
        "centroid in the right image, row",
    )
    .column(
        "contours_left",
        Int,
        "",
        "outer contours found in the left search region",
    )
    .column(
        "contours_right",
        Int,
        "",
        "outer contours found in the right search region",
    )
    .column(
        "area_left_px",
        Float,
        "px²",
        "silhouette area in the left image",
    )
    .column(
        "area_right_px",
        Float,
        "px²",
        "silhouette area in the right image",
    )
    .column(
        "valid",
        Bool,
        "",
        "whether the frame has a triangulated position",
    )
    .column("reason", Text, "", "why not, where it does not")
    .column("x_m", Float, "m", "position, x (world)")
    .column(
        "y_m",
        Float,
        "m",
        "position, y: along the fall axis (the depth in the shaft)",
    )
    .column("z_m", Float, "m", "position, z (world)")
    .column(
        "vx_mps",
        Float,
        "m/s",
        "velocity, x (the `velocity` parameter's estimate)",
    )
    .column("vy_mps", Float, "m/s", "velocity, y")
    .column("vz_mps", Float, "m/s", "velocity, z")
    .column(
        "vx_ptv_mps",
        Float,
        "m/s",
        "velocity by eq. 7 (central difference), x",
    )
    .column("vy_ptv_mps", Float, "m/s", "velocity by eq. 7, y")
    .column("vz_ptv_mps", Float, "m/s", "velocity by eq. 7, z")
    .column("sigma_y_m", Float, "m", "standard uncertainty of y_m")
    .column(
        "sigma_vy_mps",
        Float,
        "m/s",
        "standard uncertainty of vy_mps",
    )
    .optional_column(
        "x_centroid_m",
        Float,
        "m",
        "the centroid's x, where track.centre replaced x_m by the centre of volume",
    )
    .optional_column(
        "y_centroid_m",
        Float,
        "m",
        "the centroid's y (track.centre)",
    )
    .optional_column(
        "z_centroid_m",
        Float,
        "m",
        "the centroid's z (track.centre)",
    )
}

/// `match.orientation`'s table.
fn orientations() -> TypeSpec {
    use DType::{Bool, Float, Int, Text};
    per_frame(TypeSpec::new(
        crate::matching::ORIENTATIONS,
        "a particle's orientation per frame (match.orientation)",
    ))
    .refines("Table")
    .column("qw", Float, "1", "rotation body → world, quaternion w")
    .column("qx", Float, "1", "quaternion x")
    .column("qy", Float, "1", "quaternion y")
    .column("qz", Float, "1", "quaternion z")
    .column("view", Int, "", "the bank view the match started from")
    .column(
        "iou_left",
        Float,
        "1",
        "IoU of the matched pose's silhouette, left camera",
    )
    .column("iou_right", Float, "1", "IoU, right camera")
    .column(
        "score",
        Float,
        "1",
        "the chosen pose's score by the method's own measure",
    )
    .column(
        "ambiguous",
        Bool,
        "",
        "whether a clearly different pose scores as well",
    )
    .column("method", Text, "", "refined or paper")
    .column("bank_views", Int, "", "views in the bank matched against")
    .column(
        "centre_x_m",
        Float,
        "m",
        "centre of volume in the matched pose, x",
    )
    .column("centre_y_m", Float, "m", "centre of volume, y")
    .column("centre_z_m", Float, "m", "centre of volume, z")
    .column(
        "centre_gap_m",
        Float,
        "m",
        "distance of the two cameras' rays through the centre",
    )
}

/// `flow.area`'s table.
fn flow_areas() -> TypeSpec {
    use DType::{Float, Int, Text};
    unit_vector(
        per_frame(TypeSpec::new(
            crate::flow::FLOW_AREAS,
            "a particle's flow area per frame (flow.area)",
        ))
        .refines("Table"),
        "flow direction e = q⁻¹v/|v|",
    )
    .column("speed_mps", Float, "m/s", "|v|, the speed")
    .column(
        "flow_area_m2",
        Float,
        "m²",
        "the mesh's exact silhouette area along e (what the coefficients use)",
    )
    .column(
        "flow_area_paper_m2",
        Float,
        "m²",
        "eq. 8: from the white pixels of the nearest bank view",
    )
    .column(
        "flow_view",
        Int,
        "",
        "the bank view nearest the flow direction",
    )
    .column("flow_view_angle_deg", Float, "°", "its angle from e")
    .column("method", Text, "", "how the area was computed")
    .column("bank_views", Int, "", "views in the bank")
    .column("mesh", Text, "", "the mesh projected")
}

/// `coeffs.force_balance`'s table.
fn coefficients() -> TypeSpec {
    use DType::{Float, Text};
    unit_vector(
        per_frame(TypeSpec::new(
            crate::coeffs::COEFFICIENTS,
            "a particle's drag and lift coefficients per frame (coeffs.force_balance)",
        ))
        .refines("Table")
        .column("t_s", Float, "s", "time of the frame")
        .column("speed_mps", Float, "m/s", "|v|, the speed")
        .column("vy_mps", Float, "m/s", "v_y, along the fall axis")
        .column("flow_area_m2", Float, "m²", "flow area"),
        "flow direction e = q⁻¹v/|v|",
    )
    .column("alpha_deg", Float, "°", "arcsin(|v_y|/|v|) (eq. 9)")
    .column("drag_n", Float, "N", "drag force")
    .column("lift_n", Float, "N", "lift force")
    .column("cd", Float, "1", "drag coefficient 2F_D/(ρ|v|²A_flow)")
    .column("cl", Float, "1", "lift coefficient 2F_L/(ρ|v|²A_flow)")
    .column("sigma_cd", Float, "1", "standard uncertainty of cd")
    .column("sigma_cl", Float, "1", "standard uncertainty of cl")
    .column("re", Float, "1", "Reynolds number ρ|v|d_v/μ")
    .column("ax_mps2", Float, "m/s²", "acceleration, x")
    .column("ay_mps2", Float, "m/s²", "acceleration, y")
    .column("az_mps2", Float, "m/s²", "acceleration, z")
    .column("model", Text, "", "the force balance: paper or full")
    .column("particle", Text, "", "the particle's name")
    .column("fraction", Text, "", "its fraction")
}

/// Registers every type with `registry`.
pub fn declare(registry: &mut Registry) {
    for d in decls() {
        registry.declare_type(d.spec.clone());
    }
}

/// The types, built once, for [`write_typed_table`].
fn table() -> &'static TypeTable {
    static TYPES: OnceLock<TypeTable> = OnceLock::new();
    TYPES.get_or_init(|| {
        let mut t = TypeTable::default();
        for d in decls() {
            t.declare(d.spec.clone());
        }
        t
    })
}

/// The dtype of a Polars column, where it is one a type can declare.
fn dtype_of(d: &DataType) -> Option<DType> {
    match d {
        DataType::Int64 => Some(DType::Int),
        DataType::Float64 => Some(DType::Float),
        DataType::Boolean => Some(DType::Bool),
        DataType::String => Some(DType::Text),
        _ => None,
    }
}

/// How `df`'s columns differ from the declaration of `ty` (empty: they agree; also
/// where `ty` declares no columns).
pub fn schema_differences(ty: &str, df: &DataFrame) -> Vec<String> {
    let columns = table().columns(ty);
    if columns.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::new();
    for c in &columns {
        match df.column(&c.name) {
            Err(_) if c.optional => {}
            Err(_) => out.push(format!("column `{}` is missing", c.name)),
            Ok(col) => {
                if dtype_of(col.dtype()) != Some(c.dtype) {
                    out.push(format!(
                        "column `{}` is {}, declared {}",
                        c.name,
                        col.dtype(),
                        c.dtype.name()
                    ));
                }
            }
        }
    }
    for name in df.get_column_names() {
        if !columns.iter().any(|c| c.name == name.as_str()) {
            out.push(format!("column `{name}` is not declared"));
        }
    }
    out
}

/// Writes a table of type `ty` to `path`, after checking its columns against the
/// declaration (a kind's bug, reported as the node's failure, not a table that lies).
pub fn write_typed_table(ty: &str, df: &mut DataFrame, path: &Path) -> Result<(), NodeError> {
    let diffs = schema_differences(ty, df);
    if !diffs.is_empty() {
        return Err(NodeError::new(format!(
            "the {ty} table does not match its declared columns (a bug in dragflow): {}",
            diffs.join("; ")
        )));
    }
    write_table(df, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars::prelude::{Column, IntoColumn, NamedFrom, Series};

    #[test]
    fn every_port_type_of_every_kind_is_declared_once() {
        let r = crate::registry();
        let names: Vec<String> = all().into_iter().map(|t| t.spec.name).collect();
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(
            sorted.len(),
            names.len(),
            "a type declared twice: {names:?}"
        );
        for k in r.kinds() {
            let s = k.spec();
            for p in s.inputs.iter().chain(&s.outputs) {
                assert!(
                    p.ty == dragflow_engine::spec::ANY || r.types().get(&p.ty).is_some(),
                    "{}.{} has the undeclared type {}",
                    s.name,
                    p.name,
                    p.ty
                );
            }
        }
    }

    #[test]
    fn the_old_refinements_hold() {
        let r = crate::registry();
        let t = r.types();
        assert!(t.compatible("FileSet", "ImageSet") && t.compatible("ImageSet", "FileSet"));
        for table in ["Track", "Orientations", "FlowAreas", "Coefficients"] {
            assert!(t.compatible(table, "Table"), "{table} feeds Table");
            assert!(!t.compatible("Table", table), "Table does not feed {table}");
        }
        assert!(!t.compatible("FileSet", "StereoCalibration"));
        assert!(!t.compatible("ImageSet", "Table"));
        assert!(!t.compatible("Mesh", "ImageSet"));
        assert!(t.compatible("Mesh", "Any"));
    }

    #[test]
    fn every_column_a_port_reads_is_declared_by_the_type_it_takes() {
        let r = crate::registry();
        for k in r.kinds() {
            let s = k.spec();
            for p in &s.inputs {
                if p.columns.is_empty() {
                    continue;
                }
                let missing = r.types().missing_columns(&p.ty, &p.columns);
                assert_eq!(missing, Some(vec![]), "{}.{}", s.name, p.name);
            }
        }
    }

    #[test]
    fn a_table_that_differs_from_its_declaration_is_refused_by_name() {
        let col = |name: &str, s: Series| -> Column { s.with_name(name.into()).into_column() };
        let mut df = DataFrame::new_infer_height(vec![
            col("frame", Series::new("".into(), [1i64, 2])),
            col("valid", Series::new("".into(), [true, false])),
            col("reason", Series::new("".into(), ["", "lost"])),
            col("qw", Series::new("".into(), [1i32, 1])),
            col("extra", Series::new("".into(), [0.0, 0.0])),
        ])
        .unwrap();
        let diffs = schema_differences("Orientations", &df);
        assert!(
            diffs.contains(&"column `qx` is missing".to_string()),
            "{diffs:?}"
        );
        assert!(
            diffs.iter().any(|d| d.starts_with("column `qw` is i32")),
            "{diffs:?}"
        );
        assert!(
            diffs.contains(&"column `extra` is not declared".to_string()),
            "{diffs:?}"
        );
        let dir = tempfile::tempdir().unwrap();
        let e =
            write_typed_table("Orientations", &mut df, &dir.path().join("t.parquet")).unwrap_err();
        assert!(e.message.contains("declared columns"), "{}", e.message);
        assert!(!dir.path().join("t.parquet").exists());
        // A type without declared columns takes any table.
        assert!(schema_differences("Table", &df).is_empty());
    }

    /// A stand-in kind: only its spec matters for loading.
    struct Stub(dragflow_engine::KindSpec);

    impl dragflow_engine::NodeKind for Stub {
        fn spec(&self) -> &dragflow_engine::KindSpec {
            &self.0
        }
        fn run(&self, _: &mut dragflow_engine::NodeContext<'_>) -> Result<(), NodeError> {
            Ok(())
        }
    }

    fn stub(
        name: &str,
        inputs: Vec<dragflow_engine::PortSpec>,
        outputs: Vec<dragflow_engine::PortSpec>,
    ) -> Stub {
        Stub(dragflow_engine::KindSpec {
            name: name.into(),
            version: 1,
            summary: String::new(),
            doc: String::new(),
            inputs,
            any_inputs: None,
            outputs,
            params: vec![],
        })
    }

    /// What adding a kind with a table type of its own takes: its declaration and its
    /// kinds, here in the nodes crate; the engine is not touched. The new type feeds a
    /// `Table` port, and a consumer reading a column it does not declare is refused when
    /// the pipeline is loaded, at the line of the connection.
    #[test]
    fn a_kind_with_a_new_table_type_is_declared_in_nodes_alone() {
        use dragflow_engine::PortSpec;
        let mut r = crate::registry();
        r.declare_type(
            TypeSpec::new("Spin", "a particle's rotation rate per frame")
                .refines("Table")
                .column("frame", DType::Int, "", "frame number")
                .column("omega_radps", DType::Float, "rad/s", "rotation rate"),
        );
        r.register(stub(
            "track.fake",
            vec![],
            vec![PortSpec::new("track", crate::track::TRACK, "")],
        ));
        r.register(stub(
            "spin.measure",
            vec![PortSpec::new("track", crate::track::TRACK, "").needs_columns(&["frame", "t_s"])],
            vec![PortSpec::new("spin", "Spin", "")],
        ));
        r.register(stub(
            "spin.tabulate",
            vec![PortSpec::new("table", "Table", "").needs_columns(&["frame"])],
            vec![],
        ));
        r.register(stub(
            "spin.misread",
            vec![PortSpec::new("spin", "Spin", "").needs_columns(&["omega_radps", "alpha_radps2"])],
            vec![],
        ));
        let dir = tempfile::tempdir().unwrap();
        let load = |text: &str| {
            let path = dir.path().join("p.toml");
            std::fs::write(&path, text).unwrap();
            let p =
                dragflow_engine::pipeline::load(&path, &[], &r).map_err(|d| d[0].to_string())?;
            dragflow_engine::graph::build(&p, &r)
                .map(|_| ())
                .map_err(|d| {
                    assert_eq!(d.len(), 1, "{d:?}");
                    (d[0].line, d[0].message.clone())
                })
                .map_err(|(line, m)| format!("{line}: {m}"))
        };
        let head = "[nodes.track]\nkind = \"track.fake\"\n\n[nodes.spin]\nkind = \"spin.measure\"\ninputs = { track = \"track\" }\n\n";
        assert_eq!(
            load(&format!(
                "{head}[nodes.tab]\nkind = \"spin.tabulate\"\ninputs = {{ table = \"spin\" }}\n"
            )),
            Ok(())
        );
        let e = load(&format!(
            "{head}[nodes.bad]\nkind = \"spin.misread\"\ninputs = {{ spin = \"spin\" }}\n"
        ))
        .unwrap_err();
        assert!(e.starts_with("10: "), "{e}");
        assert!(e.contains("without column `alpha_radps2`"), "{e}");
        assert!(!e.contains("omega_radps"), "{e}");
    }
}
