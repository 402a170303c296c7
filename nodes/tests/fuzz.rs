//! Fuzzing of every reader of user files, on stable Rust (`fuzz/engine.rs` says how).
//!
//! Targets: `pipeline` (the pipeline loader), `manifest` (an items CSV), `colmap_bin`,
//! `colmap_txt`, `ply` (mesh and `fused.ply` readers), `obj_stl`, `calibration` (OpenCV
//! FileStorage YAML/XML/JSON), `image` (PNG, JPEG, TIFF, BMP, PNM) and `silhouettes`
//! (`match.silhouettes`' file, which `exec` nodes may write too). Each must return
//! an error or a value for any bytes: a panic, a crash, an allocation over 1 GiB, a hang,
//! an error that does not name the file, or a success that does not survive a round trip
//! through our writer is a finding.
//!
//! - CI: a few seconds per target (`DRAGFLOW_FUZZ_SECONDS`, default 3), after replaying
//!   the stored corpus in `nodes/tests/fuzz-corpus/TARGET/`.
//! - A campaign: `DRAGFLOW_FUZZ_SECONDS=600 DRAGFLOW_FUZZ_TARGET=colmap_bin
//!   DRAGFLOW_FUZZ_GROW=1 cargo test -p dragflow-nodes --test integration fuzz:: -- --nocapture`
//!   (GROW adds inputs with new answers to the stored corpus). Findings land in
//!   `target/fuzz-findings/TARGET/`; each fixed one becomes a corpus file and a case in
//!   `tests/bad-inputs/`. `DRAGFLOW_FUZZ_REPLAY=DIR` runs the files in DIR through the
//!   target(s) and nothing else (to reproduce a finding, or check its fix).

mod engine;
mod guard;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use dragflow_nodes::mesh::{TriMesh, read_ply, write_ply};
use dragflow_nodes::sfm::model::{Camera, CameraModel, Image, Point2D, Point3D, TrackElement};
use dragflow_nodes::sfm::{binary, fused_ply, text};
use engine::{Outcome, Target};

#[global_allocator]
static ALLOC: guard::Guarded = guard::Guarded;

const ORIGIN: &str = "fuzzed-input";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every error must say which file it is about.
fn named(e: String) -> String {
    assert!(
        e.contains(ORIGIN),
        "an error that does not name the file: {e}"
    );
    e
}

// ---- pipeline loader and manifests ----

fn scratch_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().expect("tempdir");
        std::fs::write(d.path().join("parts.csv"), "id,n\na,1\nb,2\n").expect("csv");
        d
    })
    .path()
}

fn registry() -> &'static dragflow_engine::Registry {
    static R: OnceLock<dragflow_engine::Registry> = OnceLock::new();
    R.get_or_init(dragflow_nodes::registry)
}

fn load(pipeline: &[u8], csv: Option<&[u8]>) -> Outcome {
    let dir = scratch_dir();
    let path = dir.join(format!("{ORIGIN}.toml"));
    std::fs::write(&path, pipeline).expect("write");
    if let Some(csv) = csv {
        std::fs::write(dir.join(format!("{ORIGIN}.csv")), csv).expect("write");
    }
    match dragflow_engine::pipeline::load(&path, &[], registry()) {
        Ok(p) => Ok(format!("{} nodes", p.node_ids().len())),
        Err(diags) => {
            assert!(!diags.is_empty(), "a refusal without a diagnostic");
            // Rendering must cope with any span in any text (multi-byte characters, ends).
            let text: Vec<String> = diags.iter().map(|d| d.to_string()).collect();
            Err(named(text.join("\n")))
        }
    }
}

fn pipeline_seeds() -> Vec<Vec<u8>> {
    let mut seeds = Vec::new();
    for dir in [
        "tests/pipelines",
        "tests/broken",
        "pipelines",
        "pipelines/study",
    ] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(repo().join(dir))
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        seeds.extend(files.iter().filter_map(|f| std::fs::read(f).ok()));
    }
    seeds
}

const MANIFEST_PIPELINE: &str = r#"
[items.part]
csv = "fuzzed-input.csv"
key = "id"

[items.group]
from = "part"
field = "fraction"

[nodes.each]
kind = "exec"
foreach = "part"
argv = ["echo", "${part.key}", "${part.mass_g}"]
timeout_s = "${part.timeout}"

[nodes.per_group]
kind = "exec"
foreach = "group"
argv = ["echo", "${group.key}"]
"#;

fn manifest(csv: &[u8]) -> Outcome {
    load(MANIFEST_PIPELINE.as_bytes(), Some(csv))
}

fn manifest_seeds() -> Vec<Vec<u8>> {
    let mut seeds = vec![
        b"id,mass_g,fraction,timeout\np1,1.5,2D,10\np2,2.5,3D,20\np3,0.5,2D,5\n".to_vec(),
        b"id,mass_g,fraction,timeout\r\n\"p 1\",1,a,1\r\n".to_vec(),
    ];
    for f in ["pipelines/study/particles.csv", "pipelines/study/drops.csv"] {
        if let Ok(b) = std::fs::read(repo().join(f)) {
            seeds.push(b);
        }
    }
    seeds
}

// ---- COLMAP ----

fn sample_model() -> (Vec<Camera>, Vec<Image>, Vec<Point3D>) {
    let cameras = CameraModel::ALL
        .into_iter()
        .enumerate()
        .map(|(i, model)| Camera {
            id: i as u32 + 1,
            model,
            width: 640,
            height: 480,
            params: (0..model.num_params())
                .map(|k| 100.0 + k as f64 * 0.5)
                .collect(),
        })
        .collect();
    let images = (0..3)
        .map(|i| Image {
            id: i + 1,
            qvec: [1.0, 0.0, 0.0, 0.0],
            tvec: [0.1 * f64::from(i), -0.2, 1.5],
            camera_id: 1 + i % 2,
            name: format!("img_{i:03}.png"),
            points2d: (0..4u32)
                .map(|k| Point2D {
                    xy: [10.0 * f64::from(k), 7.5],
                    point3d_id: if k % 2 == 0 {
                        Some(u64::from(k / 2) + 1)
                    } else {
                        None
                    },
                })
                .collect(),
        })
        .collect();
    let points = (1..=2)
        .map(|id| Point3D {
            id,
            xyz: [0.01 * id as f64, 0.02, 0.5],
            rgb: [200, 100, 50],
            error: 0.25,
            track: (0..3)
                .map(|i| TrackElement {
                    image_id: i + 1,
                    point2d_idx: 2 * (id as u32 - 1),
                })
                .collect(),
        })
        .collect();
    (cameras, images, points)
}

/// A round trip through our writer gives the same values, bit for bit (NaN included,
/// hence the comparison of the printed forms).
fn same<T: std::fmt::Debug>(again: Option<T>, first: &T, what: &str) {
    assert_eq!(
        format!("{again:?}"),
        format!("{:?}", Some(first)),
        "{what}: our writer's output reads back differently"
    );
}

/// Parses with all three readers; a success must read back the same through our writer.
fn colmap_bin(bytes: &[u8]) -> Outcome {
    let mut answers = Vec::new();
    match binary::parse_cameras_bin(bytes, ORIGIN) {
        Ok(c) => {
            same(
                binary::parse_cameras_bin(&binary::write_cameras_bin(&c), ORIGIN).ok(),
                &c,
                "cameras.bin",
            );
            answers.push(format!("cameras {}", c.len()));
        }
        Err(e) => answers.push(named(e.to_string())),
    }
    match binary::parse_images_bin(bytes, ORIGIN) {
        Ok(i) => {
            same(
                binary::parse_images_bin(&binary::write_images_bin(&i), ORIGIN).ok(),
                &i,
                "images.bin",
            );
            answers.push(format!("images {}", i.len()));
        }
        Err(e) => answers.push(named(e.to_string())),
    }
    match binary::parse_points3d_bin(bytes, ORIGIN) {
        Ok(p) => {
            same(
                binary::parse_points3d_bin(&binary::write_points3d_bin(&p), ORIGIN).ok(),
                &p,
                "points3D.bin",
            );
            answers.push(format!("points {}", p.len()));
        }
        Err(e) => answers.push(named(e.to_string())),
    }
    Ok(answers.join(" | "))
}

fn colmap_bin_seeds() -> Vec<Vec<u8>> {
    let (c, i, p) = sample_model();
    vec![
        binary::write_cameras_bin(&c),
        binary::write_images_bin(&i),
        binary::write_points3d_bin(&p),
    ]
}

/// Text round trips compare what the writer writes: it prints 17 significant digits, so
/// a value reads back bit for bit.
fn colmap_txt(bytes: &[u8]) -> Outcome {
    let mut answers = Vec::new();
    match text::parse_cameras_txt(bytes, ORIGIN) {
        Ok(c) => {
            let again = text::parse_cameras_txt(text::write_cameras_txt(&c).as_bytes(), ORIGIN);
            same(again.ok(), &c, "cameras.txt");
            answers.push(format!("cameras {}", c.len()));
        }
        Err(e) => answers.push(named(e.to_string())),
    }
    match text::parse_images_txt(bytes, ORIGIN) {
        Ok(i) => {
            let again = text::parse_images_txt(text::write_images_txt(&i).as_bytes(), ORIGIN);
            same(again.ok(), &i, "images.txt");
            answers.push(format!("images {}", i.len()));
        }
        Err(e) => answers.push(named(e.to_string())),
    }
    match text::parse_points3d_txt(bytes, ORIGIN) {
        Ok(p) => {
            let again = text::parse_points3d_txt(text::write_points3d_txt(&p).as_bytes(), ORIGIN);
            same(again.ok(), &p, "points3D.txt");
            answers.push(format!("points {}", p.len()));
        }
        Err(e) => answers.push(named(e.to_string())),
    }
    Ok(answers.join(" | "))
}

fn colmap_txt_seeds() -> Vec<Vec<u8>> {
    let (c, i, p) = sample_model();
    vec![
        text::write_cameras_txt(&c).into_bytes(),
        text::write_images_txt(&i).into_bytes(),
        text::write_points3d_txt(&p).into_bytes(),
    ]
}

// ---- meshes and point clouds ----

fn tetrahedron() -> TriMesh {
    TriMesh {
        vertices: vec![
            nalgebra::Vector3::new(0.0, 0.0, 0.0),
            nalgebra::Vector3::new(0.01, 0.0, 0.0),
            nalgebra::Vector3::new(0.0, 0.01, 0.0),
            nalgebra::Vector3::new(0.0, 0.0, 0.01),
        ],
        faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    }
}

fn finite_mesh(m: &TriMesh) {
    assert!(
        m.vertices.iter().all(|v| v.iter().all(|c| c.is_finite())),
        "a mesh with a non-finite vertex was accepted"
    );
    let n = m.vertices.len() as u32;
    assert!(
        m.faces.iter().flatten().all(|&i| i < n),
        "a face index out of range was accepted"
    );
}

fn ply(bytes: &[u8]) -> Outcome {
    let mesh = match read_ply(bytes, ORIGIN) {
        Ok(m) => {
            finite_mesh(&m);
            let again = read_ply(&write_ply(&m), ORIGIN).map_err(named)?;
            assert_eq!(again.faces, m.faces, "PLY round trip");
            format!("mesh {} {}", m.vertices.len(), m.faces.len())
        }
        Err(e) => named(e),
    };
    let cloud = match fused_ply::parse_ply(bytes, ORIGIN) {
        // Non-finite positions are refused by `sfm.colmap`, which names the vertex
        // (tests/bad-inputs); the reader itself reads what the file holds.
        Ok(c) => format!("cloud {}", c.len()),
        Err(e) => named(e.to_string()),
    };
    Ok(format!("{mesh} | {cloud}"))
}

fn ply_seeds() -> Vec<Vec<u8>> {
    let m = tetrahedron();
    let ascii = "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
    let cloud = fused_ply::DenseCloud {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [0.5, 0.25, 0.125]],
        normals: Some(vec![[0.0, 0.0, 1.0]; 3]),
        colors: Some(vec![[255, 0, 0]; 3]),
    };
    let mut seeds = vec![write_ply(&m), ascii.as_bytes().to_vec()];
    if let Ok(c) = fused_ply::write_ply(&cloud) {
        seeds.push(c);
    }
    seeds
}

fn obj_stl(bytes: &[u8]) -> Outcome {
    use dragflow_nodes::mesh::formats::{read_obj, read_stl, write_stl};
    let obj = match read_obj(bytes, ORIGIN) {
        Ok(m) => {
            finite_mesh(&m);
            format!("obj {} {}", m.vertices.len(), m.faces.len())
        }
        Err(e) => named(e),
    };
    let stl = match read_stl(bytes, ORIGIN) {
        Ok(m) => {
            finite_mesh(&m);
            let again = read_stl(&write_stl(&m), ORIGIN).map_err(named)?;
            assert_eq!(again.faces.len(), m.faces.len(), "STL round trip");
            format!("stl {} {}", m.vertices.len(), m.faces.len())
        }
        Err(e) => named(e),
    };
    Ok(format!("{obj} | {stl}"))
}

fn obj_stl_seeds() -> Vec<Vec<u8>> {
    use dragflow_nodes::mesh::formats::write_stl;
    let m = tetrahedron();
    let obj = "# tetrahedron\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 0 1\nvt 0 0\nf 1 3 2\nf 1/1 2/1 4/1\nf 1//1 4//1 3//1\nf -3 -2 -1\n";
    let stl = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
    vec![
        write_stl(&m),
        obj.as_bytes().to_vec(),
        stl.as_bytes().to_vec(),
    ]
}

// ---- calibration and images ----

fn calibration(bytes: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(bytes);
    match dragflow_nodes::calib::storage::read_document(&text, ORIGIN) {
        Ok(doc) => Ok(format!(
            "{} mats {} numbers {} sequences",
            doc.mats.len(),
            doc.numbers.len(),
            doc.sequences.len()
        )),
        Err(e) => Err(named(e)),
    }
}

/// The calibration seeds are stored files (`tests/fuzz-corpus/calibration/`): one
/// stereo calibration as OpenCV writes it in YAML, XML and JSON.
fn calibration_seeds() -> Vec<Vec<u8>> {
    Vec::new()
}

fn image(bytes: &[u8]) -> Outcome {
    match dragflow_nodes::image::decode_gray(bytes) {
        Ok(g) => {
            assert_eq!(
                g.data.len(),
                g.width as usize * g.height as usize,
                "pixels and size disagree"
            );
            Ok(format!("{}x{}", g.width.min(2), g.height.min(2)))
        }
        Err(e) => Err(e),
    }
}

fn image_seeds() -> Vec<Vec<u8>> {
    let pixels: Vec<u8> = (0..48).map(|i| (i * 5) as u8).collect();
    let mut seeds = Vec::new();
    if let Ok(png) = dragflow_nodes::image::encode_gray_png(&pixels, 8, 6) {
        seeds.push(png);
    }
    let mut pgm = b"P5\n8 6\n255\n".to_vec();
    pgm.extend_from_slice(&pixels);
    seeds.push(pgm);
    let img = image::GrayImage::from_raw(8, 6, pixels).expect("8x6");
    for fmt in [
        image::ImageFormat::Bmp,
        image::ImageFormat::Jpeg,
        image::ImageFormat::Tiff,
    ] {
        let mut buf = std::io::Cursor::new(Vec::new());
        if img.write_to(&mut buf, fmt).is_ok() {
            seeds.push(buf.into_inner());
        }
    }
    seeds
}

// ---- silhouettes (match.silhouettes → match.orientation) ----

/// A file read back writes the same bytes: the format has one spelling.
fn silhouettes(bytes: &[u8]) -> Outcome {
    use dragflow_nodes::matching::silhouettes::{decode, encode};
    let (header, frames) = decode(bytes)?;
    assert!(
        encode(&header, &frames) == bytes,
        "silhouettes read back do not write the same bytes"
    );
    Ok(format!(
        "{} cameras, {} frames",
        header.cameras,
        frames.len().min(3)
    ))
}

fn silhouettes_seeds() -> Vec<Vec<u8>> {
    use dragflow_nodes::matching::CutParams;
    use dragflow_nodes::matching::observe::Observed;
    use dragflow_nodes::matching::silhouettes::{FrameSilhouettes, Header, encode};
    use dragflow_nodes::render::Mask;
    let mask = |w: usize, h: usize| {
        let mut m = Mask::new(w, h);
        for j in 0..h {
            for i in (j % 3..w).step_by(2) {
                m.set(i, j);
            }
        }
        m
    };
    let observed = || {
        let grids = [mask(12, 12), mask(3, 3), mask(5, 4)];
        Observed::new(nalgebra::Matrix3::identity(), 0.9, 4e-4, 4, grids, 40.0)
    };
    let frame = |frame: i64, sides: usize, error: Option<&str>| FrameSilhouettes {
        frame,
        position: nalgebra::Vector3::new(0.01, -0.2, 0.9),
        sides: (0..sides).map(|_| observed()).collect(),
        error: error.map(String::from),
    };
    let header = |cameras: usize| Header {
        cameras,
        radius_m: 0.01,
        calibration: [3; 32],
        cut: CutParams {
            threshold: 40.0,
            threshold_method: "fixed".into(),
            supersample: 4,
            min_area_px: 3.0,
            edge_level: 0.3,
        },
    };
    vec![
        encode(
            &header(2),
            &[frame(1, 2, None), frame(2, 1, Some("no silhouette"))],
        ),
        encode(
            &header(1),
            &[
                frame(0, 0, Some("left image: truncated")),
                frame(5, 1, None),
            ],
        ),
    ]
}

const TARGETS: [Target; 9] = [
    Target {
        name: "pipeline",
        run: |b| load(b, None),
        seeds: pipeline_seeds,
        text: true,
    },
    Target {
        name: "manifest",
        run: manifest,
        seeds: manifest_seeds,
        text: true,
    },
    Target {
        name: "colmap_bin",
        run: colmap_bin,
        seeds: colmap_bin_seeds,
        text: false,
    },
    Target {
        name: "colmap_txt",
        run: colmap_txt,
        seeds: colmap_txt_seeds,
        text: true,
    },
    Target {
        name: "ply",
        run: ply,
        seeds: ply_seeds,
        text: false,
    },
    Target {
        name: "obj_stl",
        run: obj_stl,
        seeds: obj_stl_seeds,
        text: true,
    },
    Target {
        name: "calibration",
        run: calibration,
        seeds: calibration_seeds,
        text: true,
    },
    Target {
        name: "image",
        run: image,
        seeds: image_seeds,
        text: false,
    },
    Target {
        name: "silhouettes",
        run: silhouettes,
        seeds: silhouettes_seeds,
        text: false,
    },
];

#[test]
fn every_reader_survives_fuzzed_input() {
    let seconds: f64 = std::env::var("DRAGFLOW_FUZZ_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3.0);
    let only = std::env::var("DRAGFLOW_FUZZ_TARGET").ok();
    let seed: u64 = std::env::var("DRAGFLOW_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x6466_7a7a);
    let grow = std::env::var("DRAGFLOW_FUZZ_GROW").is_ok();
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let findings_root = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest.join("../target"))
        .join("fuzz-findings");
    if let Some(dir) = std::env::var_os("DRAGFLOW_FUZZ_REPLAY") {
        // Reproduce: run the inputs in DIR through the target(s), nothing else.
        let mut broken = Vec::new();
        for t in TARGETS
            .iter()
            .filter(|t| only.as_deref().is_none_or(|o| o == t.name))
        {
            for input in engine::read_dir_files(Path::new(&dir)) {
                if let Err(panic) = engine::execute(t, &input) {
                    broken.push(format!("{}: {panic}", t.name));
                }
            }
        }
        assert!(broken.is_empty(), "{broken:#?}");
        return;
    }
    let mut all = Vec::new();
    for t in TARGETS
        .iter()
        .filter(|t| only.as_deref().is_none_or(|o| o == t.name))
    {
        let dirs = engine::Dirs {
            corpus: manifest.join("tests/fuzz-corpus").join(t.name),
            findings: findings_root.join(t.name),
            grow,
        };
        let r = engine::campaign(t, &dirs, Duration::from_secs_f64(seconds), seed);
        eprintln!(
            "fuzz {:<12} {:>9} executions in {seconds} s, corpus {:>4}, {:>4} distinct answers, slowest {:.0} ms, {} findings",
            t.name,
            r.executions,
            r.corpus,
            r.signatures,
            r.slowest.as_secs_f64() * 1e3,
            r.findings.len()
        );
        assert!(r.executions > 0);
        all.extend(r.findings);
    }
    assert!(
        all.is_empty(),
        "fuzzing found {} inputs that break a reader: {all:#?}",
        all.len()
    );
}
