//! The engine on its own, with small stand-in kinds whose ports carry the artifact types
//! of the measurement pipeline (no OpenCV needed): typed wiring, sweeps, fan-out.

use std::collections::BTreeMap;
use std::path::Path;

use dragflow_engine::graph::build;
use dragflow_engine::pipeline::{load, parse_override};
use dragflow_engine::{
    KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec, Registry,
};
use serde_json::json;

struct Stub(KindSpec);

impl NodeKind for Stub {
    fn spec(&self) -> &KindSpec {
        &self.0
    }
    fn run(&self, _ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        Ok(())
    }
}

fn kind(name: &str, inputs: Vec<PortSpec>, outputs: Vec<PortSpec>, params: Vec<ParamSpec>) -> Stub {
    Stub(KindSpec {
        name: name.into(),
        version: 1,
        summary: String::new(),
        doc: String::new(),
        inputs,
        any_inputs: None,
        outputs,
        params,
    })
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(kind(
        "mesh.make",
        vec![],
        vec![PortSpec::new("mesh", "Mesh", "")],
        vec![
            ParamSpec::optional("edge_mm", ParamType::Float, json!(20.0), "")
                .unit("mm")
                .range(Some(0.0), None),
        ],
    ));
    r.register(kind(
        "calib.make",
        vec![],
        vec![PortSpec::new("calibration", "StereoCalibration", "")],
        vec![ParamSpec::optional("label", ParamType::Str, json!(""), "")],
    ));
    r.register(kind(
        "track.stereo",
        vec![PortSpec::new("calibration", "StereoCalibration", "")],
        vec![PortSpec::new("track", "Track", "")],
        vec![
            ParamSpec::optional("threshold", ParamType::Int, json!(40), "")
                .range(Some(0.0), Some(255.0)),
            ParamSpec::optional(
                "mode",
                ParamType::Choice(vec!["fit".into(), "ptv".into()]),
                json!("fit"),
                "",
            ),
        ],
    ));
    r.register(kind(
        "drop.make",
        vec![PortSpec::new("particle", "Mesh", "")],
        vec![PortSpec::new("track", "Track", "")],
        vec![],
    ));
    r.register(kind(
        "gather",
        vec![PortSpec::new("tracks", "Track", "").many()],
        vec![PortSpec::new("table", "Table", "")],
        vec![],
    ));
    r
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_mesh_wired_into_a_stereo_calibration_port_is_refused_at_its_reference() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "p.toml",
        "[nodes.mesh]\nkind = \"mesh.make\"\n\n[nodes.track]\nkind = \"track.stereo\"\ninputs = { calibration = \"mesh\" }\n",
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    let errs = build(&pipeline, &reg).err().expect("type error");
    assert_eq!(errs.len(), 1);
    let e = &errs[0];
    assert_eq!((e.line, e.col), (6, 26));
    assert_eq!(
        e.message,
        "type mismatch: `mesh.mesh` produces Mesh, but input `calibration` of `track` (track.stereo) takes StereoCalibration"
    );
    assert_eq!(
        e.hint.as_deref(),
        Some("connect a node that produces StereoCalibration")
    );
}

#[test]
fn choices_ranges_and_overrides_are_checked() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "p.toml",
        "[nodes.c]\nkind = \"calib.make\"\n\n[nodes.track]\nkind = \"track.stereo\"\ninputs = { calibration = \"c\" }\nmode = \"fitt\"\n",
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    let errs = build(&pipeline, &reg).err().unwrap();
    assert_eq!(errs[0].message, "`fitt` is not one of fit, ptv");
    assert_eq!(errs[0].hint.as_deref(), Some("did you mean `fit`?"));
    let ok = [
        parse_override("track.mode=ptv").unwrap(),
        parse_override("track.threshold=300").unwrap(),
    ];
    let pipeline = load(&p, &ok, &reg).unwrap();
    let errs = build(&pipeline, &reg).err().unwrap();
    assert_eq!(errs.len(), 1);
    assert!(
        errs[0].message.contains("above the maximum 255"),
        "{}",
        errs[0].message
    );
    assert_eq!(errs[0].file, Path::new("<command line>"));
}

#[test]
fn sweep_points_are_the_cartesian_product_in_order() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "p.toml",
        "[params]\nn = 1000\n\n[nodes.c]\nkind = \"calib.make\"\n\n[nodes.track]\nkind = \"track.stereo\"\ninputs = { calibration = \"c\" }\n\n[sweep]\n\"track.threshold\" = [40, 45]\n\"params.n\" = [1000, 10000, 100000]\n",
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    let labels: Vec<String> = pipeline
        .sweep_points()
        .iter()
        .map(dragflow_engine::pipeline::Pipeline::sweep_label)
        .collect();
    assert_eq!(labels.len(), 6);
    assert_eq!(labels[0], "track.threshold=40,params.n=1000");
    assert_eq!(labels[5], "track.threshold=45,params.n=100000");
    // Each point loads as an ordinary pipeline with those overrides.
    for point in pipeline.sweep_points() {
        let p2 = load(&p, &point, &reg).unwrap();
        let g = build(&p2, &reg).unwrap();
        let th = &g.instances[g.find("track").unwrap()].params["threshold"];
        assert!(th == &json!(40) || th == &json!(45));
    }
}

#[test]
fn the_sweeps_summary_settings_are_read_and_bad_ones_named_at_their_line() {
    let d = tempfile::tempdir().unwrap();
    let head = "[nodes.c]\nkind = \"calib.make\"\n\n[nodes.track]\nkind = \"track.stereo\"\ninputs = { calibration = \"c\" }\n\n[sweep]\n\"track.threshold\" = [40, 45]\n";
    let p = write(
        d.path(),
        "p.toml",
        &format!(
            "{head}reference = [\"track.threshold=45\"]\nresolution = [\"track.threshold:smaller\"]\nconverged_rtol = 0.02\nrelative = true\n"
        ),
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    let s = &pipeline.sweep_settings;
    assert_eq!(s.reference, ["track.threshold=45"]);
    assert_eq!(s.resolution, ["track.threshold:smaller"]);
    assert_eq!((s.converged_rtol, s.relative), (Some(0.02), true));
    // The settings are not dimensions.
    assert_eq!(pipeline.sweep.len(), 1);
    let bad = write(
        d.path(),
        "bad.toml",
        &format!(
            "{head}converged_rtol = -1\nrelative = \"yes\"\nresolution = \"track.threshold\"\n"
        ),
    );
    let errors = match load(&bad, &[], &reg) {
        Err(e) => e,
        Ok(_) => panic!("bad settings were accepted"),
    };
    let text: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
    let all = text.join("\n");
    assert_eq!(errors.len(), 3, "{all}");
    for (msg, line) in [
        ("sweep `converged_rtol` must be a number ≥ 0", 10),
        ("sweep `relative` must be true or false", 11),
        ("sweep `resolution` must be a list of strings", 12),
    ] {
        assert!(all.contains(msg), "{all}");
        assert!(all.contains(&format!("bad.toml:{line}:")), "{line}: {all}");
    }
}

#[test]
fn merged_sweep_points_share_identical_instances_and_name_the_variants() {
    use dragflow_engine::sweep::{PointGraph, merge};
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "p.toml",
        "[params]\nn = 1000\n\n[nodes.c]\nkind = \"calib.make\"\n\n[nodes.track]\nkind = \"track.stereo\"\ninputs = { calibration = \"c\" }\n\n[sweep]\n\"track.threshold\" = [40, 45]\n\"params.n\" = [1000, 10000]\n",
    );
    let reg = registry();
    // Two nodes configured alike stay two instances.
    let twin = write(
        d.path(),
        "twin.toml",
        "[nodes.c]\nkind = \"calib.make\"\n\n[nodes.c2]\nkind = \"calib.make\"\n",
    );
    let one = || PointGraph {
        values: Vec::new(),
        graph: build(&load(&twin, &[], &reg).unwrap(), &reg).unwrap(),
    };
    let twins = merge(vec![one(), one()]);
    let mut ids: Vec<&str> = twins
        .graph
        .instances
        .iter()
        .map(|i| i.id.as_str())
        .collect();
    ids.sort_unstable();
    assert_eq!(ids, ["c", "c2"]);
    assert_ne!(
        twins.points[0].instances["c"],
        twins.points[0].instances["c2"]
    );
    let pipeline = load(&p, &[], &reg).unwrap();
    let points: Vec<PointGraph> = pipeline
        .sweep_points()
        .into_iter()
        .map(|point| PointGraph {
            values: point
                .iter()
                .map(|o| (format!("{}.{}", o.target, o.param), o.value.to_json()))
                .collect(),
            graph: build(&load(&p, &point, &reg).unwrap(), &reg).unwrap(),
        })
        .collect();
    let merged = merge(points);
    let ids: Vec<&str> = merged
        .graph
        .instances
        .iter()
        .map(|i| i.id.as_str())
        .collect();
    // `c` does not depend on anything swept: one instance for the four points. `track`
    // depends on the threshold only (params.n is not used by it): two variants.
    assert_eq!(
        ids,
        ["c", "track@track.threshold=40", "track@track.threshold=45"]
    );
    assert_eq!(merged.users[0], [0, 1, 2, 3]);
    assert_eq!(merged.users[1], [0, 1]);
    assert_eq!(merged.points[3].instances["track"], 2);
    assert_eq!(merged.points[3].label, "track.threshold=45,params.n=10000");
    assert_eq!(merged.graph.dependents[0], [1, 2]);
    assert_eq!(merged.graph.by_node["track"], [1, 2]);
    // Producers stay wired to the shared instance.
    assert_eq!(merged.graph.instances[2].inputs[0].sources[0].instance, 0);
}

#[test]
fn ten_thousand_instances_expand_and_gather_in_manifest_order() {
    let d = tempfile::tempdir().unwrap();
    let mut csv = String::from("id,fraction,edge_mm\n");
    for i in 0..10_000 {
        csv.push_str(&format!(
            "p{i:05},{},{}\n",
            ["foils", "cardboard", "plastics"][i % 3],
            10 + i % 7
        ));
    }
    write(d.path(), "m.csv", &csv);
    let p = write(
        d.path(),
        "p.toml",
        r#"
[items.particle]
csv = "m.csv"

[items.fraction]
from = "particle"
field = "fraction"

[nodes.c]
kind = "calib.make"

[nodes.mesh]
kind = "mesh.make"
foreach = "particle"
edge_mm = "${particle.edge_mm}"

[nodes.track]
kind = "track.stereo"
foreach = "particle"
inputs = { calibration = "c" }

[nodes.per_fraction]
kind = "gather"
foreach = "fraction"
inputs = { tracks = "track" }

[nodes.all]
kind = "gather"
inputs = { tracks = "track" }
"#,
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    let g = build(&pipeline, &reg).unwrap();
    assert_eq!(g.instances.len(), 1 + 10_000 + 10_000 + 3 + 1);
    let m = &g.instances[g.find("mesh[particle=p00013]").unwrap()];
    assert_eq!(
        m.params["edge_mm"],
        json!(16.0),
        "manifest text read as a number"
    );
    let all = &g.instances[g.find("all").unwrap()];
    assert_eq!(all.inputs[0].sources.len(), 10_000);
    assert!(all.inputs[0].gather);
    let ids: Vec<&str> = all.inputs[0]
        .sources
        .iter()
        .map(|s| g.instances[s.instance].id.as_str())
        .collect();
    assert_eq!(ids[0], "track[particle=p00000]");
    assert_eq!(ids[9_999], "track[particle=p09999]");
    let foils = &g.instances[g.find("per_fraction[fraction=foils]").unwrap()];
    assert_eq!(foils.inputs[0].sources.len(), 3334);
    let counts: BTreeMap<&str, usize> = ["cardboard", "foils", "plastics"]
        .iter()
        .map(|f| {
            (
                *f,
                g.instances[g.find(&format!("per_fraction[fraction={f}]")).unwrap()].inputs[0]
                    .sources
                    .len(),
            )
        })
        .collect();
    assert_eq!(counts.values().sum::<usize>(), 10_000);
}

#[test]
fn a_manifest_naming_another_axis_item_receives_that_items_artifact() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "particles.csv",
        "particle,fraction,mode\np1,foils,ptv\np2,cardboard,fit\n",
    );
    write(
        d.path(),
        "drops.csv",
        "drop,particle,seed\nd1,p2,1\nd2,p1,2\nd3,p2,3\n",
    );
    let text = |drops: &str| {
        format!(
            r#"
[items.particle]
csv = "particles.csv"

[items.drop]
csv = "{drops}"

[nodes.mesh]
kind = "mesh.make"
foreach = "particle"

[nodes.fall]
kind = "drop.make"
foreach = "drop"
inputs = {{ particle = "mesh" }}

[nodes.label]
kind = "track.stereo"
foreach = "drop"
inputs = {{ calibration = "c" }}
mode = "${{particle.mode}}"

[nodes.c]
kind = "calib.make"

[nodes.per_particle]
kind = "gather"
foreach = "particle"
inputs = {{ tracks = "fall" }}

[nodes.all]
kind = "gather"
inputs = {{ tracks = "fall" }}
"#
        )
    };
    let p = write(d.path(), "p.toml", &text("drops.csv"));
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    let g = build(&pipeline, &reg).unwrap();
    for (drop, particle) in [("d1", "p2"), ("d2", "p1"), ("d3", "p2")] {
        let fall = &g.instances[g.find(&format!("fall[drop={drop}]")).unwrap()];
        assert_eq!(fall.inputs.len(), 1);
        assert!(!fall.inputs[0].gather, "one artifact, not a gathered list");
        let sources: Vec<&str> = fall.inputs[0]
            .sources
            .iter()
            .map(|s| g.instances[s.instance].id.as_str())
            .collect();
        assert_eq!(sources, [format!("mesh[particle={particle}]")]);
    }
    assert_eq!(
        g.instances[g.find("all").unwrap()].inputs[0].sources.len(),
        3
    );
    // The other way round: a node over particles gathers the drops that name it.
    for (particle, drops) in [
        ("p1", vec!["fall[drop=d2]"]),
        ("p2", vec!["fall[drop=d1]", "fall[drop=d3]"]),
    ] {
        let per = &g.instances[g
            .find(&format!("per_particle[particle={particle}]"))
            .unwrap()];
        assert!(per.inputs[0].gather);
        let got: Vec<&str> = per.inputs[0]
            .sources
            .iter()
            .map(|s| g.instances[s.instance].id.as_str())
            .collect();
        assert_eq!(got, drops);
    }
    // A drop's parameters read its particle's fields through the same lookup.
    for (drop, mode) in [("d1", "fit"), ("d2", "ptv"), ("d3", "fit")] {
        let label = &g.instances[g.find(&format!("label[drop={drop}]")).unwrap()];
        assert_eq!(label.params["mode"], json!(mode));
    }

    write(d.path(), "bad.csv", "drop,particle\nd1,p1\nd2,p3\n");
    let p = write(d.path(), "bad.toml", &text("bad.csv"));
    // One error, at the cell, before any node reads it (not one per node that does).
    let errors = load(&p, &[], &reg).err().unwrap();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].file.ends_with("bad.csv"), "{}", errors[0]);
    assert_eq!((errors[0].line, errors[0].col), (3, 4), "{}", errors[0]);
    assert!(
        errors[0]
            .message
            .contains("drop `d2` names particle `p3`, which")
            && errors[0].message.ends_with("particles.csv does not list"),
        "{}",
        errors[0]
    );
}

#[test]
fn a_manifest_path_may_name_a_pipeline_parameter_that_set_changes() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "small.csv", "particle\np1\np2\n");
    write(d.path(), "large.csv", "particle\np1\np2\np3\np4\n");
    let p = write(
        d.path(),
        "p.toml",
        r#"
[params]
particles = "small"

[items.particle]
csv = "${params.particles}.csv"

[nodes.mesh]
kind = "mesh.make"
foreach = "particle"
"#,
    );
    let reg = registry();
    let g = build(&load(&p, &[], &reg).unwrap(), &reg).unwrap();
    assert_eq!(g.instances.len(), 2);
    let set = [parse_override("params.particles=large").unwrap()];
    let g = build(&load(&p, &set, &reg).unwrap(), &reg).unwrap();
    assert_eq!(g.instances.len(), 4);
    let set = [parse_override("params.particles=missing").unwrap()];
    let errors = load(&p, &set, &reg).err().unwrap();
    assert!(
        format!("{}", errors[0]).contains("missing.csv"),
        "{}",
        errors[0]
    );
    let bad = write(
        d.path(),
        "bad.toml",
        "[items.particle]\ncsv = \"${params.nope}.csv\"\n[nodes.mesh]\nkind = \"mesh.make\"\nforeach = \"particle\"\n",
    );
    let errors = load(&bad, &[], &reg).err().unwrap();
    assert!(
        format!("{}", errors[0]).contains("unknown parameter `params.nope`"),
        "{}",
        errors[0]
    );
}

#[test]
fn an_included_pipeline_lends_its_nodes_axes_and_parameters_and_errors_name_its_file() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "particles.csv", "particle\np1\np2\n");
    write(
        d.path(),
        "study.toml",
        r#"[pipeline]
name = "study"

[params]
edge = 20.0
threshold = 40

[items.particle]
csv = "particles.csv"

[nodes.mesh]
kind = "mesh.make"
foreach = "particle"
edge_mm = "${params.edge}"

[nodes.calib]
kind = "calib.make"
"#,
    );
    let p = write(
        d.path(),
        "validation.toml",
        r#"[pipeline]
include = ["study.toml"]

[params]
edge = 25.0

[nodes.track]
kind = "track.stereo"
inputs = { calibration = "calib" }
"#,
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    assert_eq!(pipeline.name, "validation");
    assert_eq!(pipeline.params["edge"], json!(25.0));
    assert_eq!(pipeline.params["threshold"], json!(40));
    assert_eq!(pipeline.axes["particle"].items.len(), 2);
    let g = build(&pipeline, &reg).unwrap();
    // Two meshes (one per particle), the calibration and the track.
    assert_eq!(g.instances.len(), 4);
    let texts: Vec<_> = pipeline
        .source
        .texts()
        .map(|(p, _)| p.to_path_buf())
        .collect();
    assert_eq!(texts.len(), 2);
    assert!(texts[1].ends_with("study.toml"), "{texts:?}");

    // An error in an included node points into the included file.
    write(
        d.path(),
        "study.toml",
        "[nodes.calib]\nkind = \"calib.make\"\n\n[nodes.mesh]\nkind = \"mesh.make\"\nedge_mm = -3.0\n",
    );
    let errs = build(&load(&p, &[], &reg).unwrap(), &reg).err().unwrap();
    assert_eq!(errs.len(), 1);
    assert!(errs[0].file.ends_with("study.toml"), "{}", errs[0]);
    assert_eq!(errs[0].line, 6, "{}", errs[0]);
    assert!(errs[0].message.contains("below the minimum"), "{}", errs[0]);

    // A node declared in both files is refused at the second, naming the first.
    let twice = write(
        d.path(),
        "twice.toml",
        "[pipeline]\ninclude = \"study.toml\"\n\n[nodes.calib]\nkind = \"calib.make\"\n",
    );
    let errs = load(&twice, &[], &reg).err().unwrap();
    assert_eq!(errs.len(), 1);
    assert_eq!(errs[0].message, "node `calib` is declared twice");
    assert!(errs[0].file.ends_with("twice.toml"), "{}", errs[0]);
    assert!(
        errs[0].hint.as_deref().unwrap().contains("study.toml:1"),
        "{}",
        errs[0]
    );

    // A missing file and a file outside the directory are refused at the name.
    let missing = write(
        d.path(),
        "missing.toml",
        "[pipeline]\ninclude = [\"nope.toml\"]\n[nodes.c]\nkind = \"calib.make\"\n",
    );
    let errs = load(&missing, &[], &reg).err().unwrap();
    assert!(
        errs[0].message.contains("cannot read included file"),
        "{}",
        errs[0]
    );
    assert_eq!((errs[0].line, errs[0].col), (2, 12));
    let sub = d.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    write(&sub, "other.toml", "[nodes.o]\nkind = \"calib.make\"\n");
    let outside = write(
        d.path(),
        "outside.toml",
        "[pipeline]\ninclude = [\"sub/other.toml\"]\n[nodes.c]\nkind = \"calib.make\"\n",
    );
    let errs = load(&outside, &[], &reg).err().unwrap();
    assert!(
        errs[0].message.contains("not in this pipeline's directory"),
        "{}",
        errs[0]
    );
}

#[test]
fn a_node_may_name_the_pipelines_hash_which_covers_its_files_and_overrides() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "p.toml",
        "[pipeline]\nname = \"lab\"\n\n[nodes.c]\nkind = \"calib.make\"\nlabel = \"${pipeline.name} ${pipeline.hash}\"\n",
    );
    let reg = registry();
    let label = |sets: &[&str]| {
        let o: Vec<_> = sets.iter().map(|s| parse_override(s).unwrap()).collect();
        let pipeline = load(&p, &o, &reg).unwrap();
        let g = build(&pipeline, &reg).unwrap();
        let got = g.instances[0].params["label"].as_str().unwrap().to_string();
        (got, pipeline.hash())
    };
    let (plain, hash) = label(&[]);
    assert_eq!(plain, format!("lab {}", hash.to_hex()));
    // The hash of the file's bytes, as run records have it.
    let text = std::fs::read(&p).unwrap();
    assert_eq!(hash, dragflow_cache::hash_bytes(&text));
    // An override is part of the pipeline as run.
    let (set, set_hash) = label(&["c.label=x"]);
    assert_eq!(set, "x");
    assert_ne!(set_hash, hash);
    let bad = write(
        d.path(),
        "bad.toml",
        "[nodes.c]\nkind = \"calib.make\"\nlabel = \"${pipeline.nope}\"\n",
    );
    let errs = build(&load(&bad, &[], &reg).unwrap(), &reg).err().unwrap();
    assert!(
        errs[0].message.contains("unknown `${pipeline.nope}`"),
        "{}",
        errs[0]
    );
    assert!(
        errs[0].hint.as_deref().unwrap().contains("hash, name"),
        "{:?}",
        errs[0].hint
    );
}

/// The stand-ins of a branching particle chain: a COLMAP-like cloud, a surface made from
/// it, and a node that takes whichever of two meshes exists.
fn branching_registry() -> Registry {
    let mut r = registry();
    r.register(kind(
        "cloud.make",
        vec![],
        vec![PortSpec::new("cloud", "PointCloud", "")],
        vec![ParamSpec::optional("path", ParamType::Str, json!(""), "")],
    ));
    r.register(kind(
        "surface.make",
        vec![PortSpec::new("cloud", "PointCloud", "")],
        vec![PortSpec::new("mesh", "Mesh", "")],
        vec![],
    ));
    r.register(kind(
        "pick",
        vec![
            PortSpec::new("a", "Mesh", "").optional(),
            PortSpec::new("b", "Mesh", "").optional(),
        ],
        vec![PortSpec::new("mesh", "Mesh", "")],
        vec![],
    ));
    r
}

const BRANCHES: &str = r#"
[params]
calibration = "boards"

[items.particle]
csv = "particles.csv"

[items.drop]
csv = "drops.csv"

[nodes.cloud]
kind = "cloud.make"
foreach = "particle"
when = "${particle.colmap}"
path = "${particle.colmap}"

[nodes.surface]
kind = "surface.make"
foreach = "particle"
inputs = { cloud = "cloud" }

[nodes.imported]
kind = "mesh.make"
foreach = "particle"
when = "${particle.mesh} != "

[nodes.geometry]
kind = "pick"
foreach = "particle"
inputs = { a = "surface", b = "imported" }

[nodes.fall]
kind = "drop.make"
foreach = "drop"
inputs = { particle = "geometry" }

[nodes.surfaces]
kind = "gather"
inputs = { tracks = "fall" }

[nodes.calib_boards]
kind = "calib.make"
when = "${params.calibration} == boards"

[nodes.calib_file]
kind = "calib.make"
when = "${params.calibration} == file"

[nodes.track_boards]
kind = "track.stereo"
inputs = { calibration = "calib_boards" }
"#;

#[test]
fn when_leaves_out_instances_and_their_required_dependents_and_unconnects_optional_inputs() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "particles.csv",
        "particle,colmap,mesh\np1,colmap/p1,\np2,,p2.ply\np3,colmap/p3,\n",
    );
    write(
        d.path(),
        "drops.csv",
        "drop,particle\nd1,p1\nd2,p2\nd3,p3\n",
    );
    let p = write(d.path(), "p.toml", BRANCHES);
    let reg = branching_registry();
    let g = build(&load(&p, &[], &reg).unwrap(), &reg).unwrap();
    let ids: Vec<&str> = g.instances.iter().map(|i| i.id.as_str()).collect();
    for present in [
        "cloud[particle=p1]",
        "cloud[particle=p3]",
        "surface[particle=p1]",
        "surface[particle=p3]",
        "imported[particle=p2]",
        "geometry[particle=p1]",
        "geometry[particle=p2]",
        "geometry[particle=p3]",
        "calib_boards",
        "track_boards",
    ] {
        assert!(ids.contains(&present), "{present} missing from {ids:?}");
    }
    // p2 has no COLMAP workspace: no cloud, and so no surface (its required input).
    for absent in [
        "cloud[particle=p2]",
        "surface[particle=p2]",
        "imported[particle=p1]",
        "imported[particle=p3]",
        "calib_file",
    ] {
        assert!(!ids.contains(&absent), "{absent} in {ids:?}");
    }
    assert_eq!(g.by_node["calib_file"].len(), 0);
    // Each geometry instance reads the branch that exists for it, on its own port.
    let wired = |id: &str| -> Vec<(String, String)> {
        let inst = &g.instances[g.find(id).unwrap()];
        inst.inputs
            .iter()
            .flat_map(|i| {
                i.sources
                    .iter()
                    .map(|s| (i.port.clone(), g.instances[s.instance].id.clone()))
            })
            .collect()
    };
    assert_eq!(
        wired("geometry[particle=p1]"),
        [("a".to_string(), "surface[particle=p1]".to_string())]
    );
    assert_eq!(
        wired("geometry[particle=p2]"),
        [("b".to_string(), "imported[particle=p2]".to_string())]
    );
    assert_eq!(
        wired("fall[drop=d2]"),
        [("particle".to_string(), "geometry[particle=p2]".to_string())]
    );
    assert_eq!(wired("surfaces").len(), 3);
    // Parameters of a left-out item are not resolved (p2's empty path is never read).
    let cloud = &g.instances[g.find("cloud[particle=p3]").unwrap()];
    assert_eq!(cloud.params["path"], json!("colmap/p3"));

    // A pipeline parameter flips a branch without a manifest.
    let flipped = load(
        &p,
        &[parse_override("params.calibration=file").unwrap()],
        &reg,
    )
    .unwrap();
    let g = build(&flipped, &reg).unwrap();
    assert_eq!(g.by_node["calib_boards"].len(), 0);
    assert_eq!(
        g.by_node["track_boards"].len(),
        0,
        "its required input is gone"
    );
    assert_eq!(g.by_node["calib_file"].len(), 1);

    // A condition naming a column the manifest lacks is an error at the `when`.
    let bad = write(
        d.path(),
        "bad.toml",
        &BRANCHES.replace("${particle.mesh} != ", "${particle.meshfile}"),
    );
    let errors = build(&load(&bad, &[], &reg).unwrap(), &reg).err().unwrap();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].message.starts_with("`when` of node `imported`"),
        "{}",
        errors[0]
    );
    assert_eq!(errors[0].line, 25, "{}", errors[0]);
    // A `when` that is not a string is refused where it is written.
    let typed = write(
        d.path(),
        "typed.toml",
        &BRANCHES.replace("when = \"${particle.mesh} != \"", "when = true"),
    );
    let errors = load(&typed, &[], &reg).err().unwrap();
    assert_eq!(errors[0].message, "`when` must be a string");
}

#[test]
fn conditions_are_text_comparisons_or_a_truthy_value() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "rows.csv",
        "row,v\nempty,\nzero,0\nno,No\nfalse,false\noff,OFF\nyes,yes\nname,colmap/p1\none,1\n",
    );
    let reg = registry();
    let case = |when: &str| -> Vec<String> {
        let p = write(
            d.path(),
            "c.toml",
            &format!(
                "[items.row]\ncsv = \"rows.csv\"\n\n[nodes.m]\nkind = \"mesh.make\"\nforeach = \"row\"\nwhen = \"{when}\"\n"
            ),
        );
        let g = build(&load(&p, &[], &reg).unwrap(), &reg).unwrap();
        g.instances
            .iter()
            .map(|i| i.item.as_ref().unwrap().1.key.clone())
            .collect()
    };
    assert_eq!(case("${row.v}"), ["yes", "name", "one"]);
    assert_eq!(case("${row.v} == 0"), ["zero"]);
    assert_eq!(
        case(" ${row.v} != "),
        ["zero", "no", "false", "off", "yes", "name", "one"]
    );
    assert_eq!(case("${row.row} == ${row.v}"), ["false", "yes"]);
}

#[test]
fn one_bad_manifest_cell_gives_one_error_not_one_per_dependent() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "particles.csv",
        "particle,edge\np1,20\np2,twenty\n",
    );
    write(d.path(), "drops.csv", "drop,particle\nd1,p1\nd2,p2\n");
    let p = write(
        d.path(),
        "p.toml",
        r#"
[items.particle]
csv = "particles.csv"

[items.drop]
csv = "drops.csv"

[nodes.mesh]
kind = "mesh.make"
foreach = "particle"
edge_mm = "${particle.edge}"

[nodes.fall]
kind = "drop.make"
foreach = "drop"
inputs = { particle = "mesh" }

[nodes.all]
kind = "gather"
inputs = { tracks = "fall" }
"#,
    );
    let reg = registry();
    let errors = build(&load(&p, &[], &reg).unwrap(), &reg).err().unwrap();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].message.contains("p2"), "{}", errors[0]);
}

#[test]
fn includes_nest_each_file_is_read_once_and_a_cycle_is_named() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "measure.toml",
        "[params]\nedge = 20.0\n\n[nodes.calib]\nkind = \"calib.make\"\n\n[nodes.track]\nkind = \"track.stereo\"\ninputs = { calibration = \"calib\" }\n",
    );
    write(
        d.path(),
        "study.toml",
        "[pipeline]\ninclude = [\"measure.toml\"]\n\n[params]\nedge = 25.0\n\n[nodes.mesh]\nkind = \"mesh.make\"\nedge_mm = \"${params.edge}\"\n",
    );
    // validation → study → measure, and validation names measure again: read once.
    let p = write(
        d.path(),
        "validation.toml",
        "[pipeline]\ninclude = [\"study.toml\", \"measure.toml\"]\n\n[nodes.check]\nkind = \"mesh.make\"\n",
    );
    let reg = registry();
    let pipeline = load(&p, &[], &reg).unwrap();
    assert_eq!(
        pipeline.params["edge"],
        json!(25.0),
        "the includer overrides"
    );
    let files: Vec<_> = pipeline
        .source
        .texts()
        .map(|(p, _)| p.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    assert_eq!(files, ["validation.toml", "measure.toml", "study.toml"]);
    let g = build(&pipeline, &reg).unwrap();
    let mut ids: Vec<&str> = g.instances.iter().map(|i| i.id.as_str()).collect();
    ids.sort();
    assert_eq!(ids, ["calib", "check", "mesh", "track"]);
    assert_eq!(
        g.instances[g.find("mesh").unwrap()].params["edge_mm"],
        json!(25.0)
    );

    // measure → study → measure is a cycle, named at the include that closes it.
    write(
        d.path(),
        "measure.toml",
        "[pipeline]\ninclude = [\"study.toml\"]\n\n[nodes.calib]\nkind = \"calib.make\"\n",
    );
    let errors = load(&p, &[], &reg).err().unwrap();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert_eq!(
        errors[0].message,
        "study.toml includes itself (through the files it includes)"
    );
    assert!(errors[0].file.ends_with("measure.toml"), "{}", errors[0]);
    assert_eq!(errors[0].line, 2);
}
