//! Particle geometry through the binary: COLMAP interoperability with the real
//! `colmap` (Debian's 3.8, installed by scripts/setup.sh), malformed COLMAP files, mesh
//! import from PLY/OBJ/STL against closed forms, the photogrammetry chain's
//! independence of SfM's arbitrary scale, determinism, and refusals. The validation
//! pipeline's Table 1 targets are asserted in tests/tracking.rs with the rest of it.

use std::process::Command;

use crate::common::Project;
use serde_json::Value;

/// A small station (36 images, 20 k dense points) around the 20 mm cube.
const PHOTOS: &str = "[nodes.cube]\nkind = \"synth.shape\"\nshape = \"cube\"\nedge_mm = 20\nmass_g = 0.245\n\n\
[nodes.photos]\nkind = \"synth.photogrammetry\"\ninputs = { mesh = \"cube.mesh\" }\nimages = 36\nrings = 3\n\
dense_points = 20000\nsparse_points = 800\nseed = 5\n";

fn export(p: &Project, toml: &str, node: &str, dir: &str) {
    let r = p.dragflow(&["show", toml, node, "--out", dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

fn json_file(p: &Project, rel: &str) -> Value {
    serde_json::from_str(&p.read(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Runs `colmap ARGS` in the project, asserting success; returns stdout + stderr.
fn colmap(p: &Project, args: &[&str]) -> String {
    let out = Command::new("colmap")
        .args(args)
        .current_dir(p.path())
        .output()
        .expect("`colmap` must be installed (scripts/setup.sh installs Debian's colmap)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "colmap {args:?} failed:\n{text}");
    text
}

/// The value after `label:` in model_analyzer's output.
fn analyzer_value(text: &str, label: &str) -> f64 {
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{label}:")))
        .unwrap_or_else(|| panic!("model_analyzer printed no `{label}`:\n{text}"));
    let v = line
        .split(':')
        .nth(1)
        .unwrap()
        .trim()
        .trim_end_matches("px");
    v.parse().unwrap()
}

#[test]
fn colmap_reads_our_models_and_we_read_what_colmap_writes() {
    let p = Project::new();
    p.write("p.toml", PHOTOS);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "p.toml", "photos.model", "ours");
    export(&p, "p.toml", "photos.truth", "truth");
    let truth = json_file(&p, "truth/scene.json");
    // COLMAP accepts both of our formats and counts what we wrote.
    for dir in ["ours/sparse", "ours/sparse_text"] {
        let text = colmap(&p, &["model_analyzer", "--path", dir]);
        assert_eq!(analyzer_value(&text, "Cameras"), 1.0);
        assert_eq!(analyzer_value(&text, "Registered images"), 36.0, "{dir}");
        assert_eq!(
            analyzer_value(&text, "Points"),
            truth["sparse_points"].as_f64().unwrap(),
            "{dir}"
        );
        let err = analyzer_value(&text, "Mean reprojection error");
        assert!(
            err > 0.1 && err < 1.0,
            "keypoint noise 0.3 px gives {err} px"
        );
    }
    // COLMAP converts ours to text, binary and PLY.
    std::fs::create_dir_all(p.path().join("conv_txt")).unwrap();
    std::fs::create_dir_all(p.path().join("conv_bin")).unwrap();
    std::fs::create_dir_all(p.path().join("conv_ply")).unwrap();
    colmap(
        &p,
        &[
            "model_converter",
            "--input_path",
            "ours/sparse",
            "--output_path",
            "conv_txt",
            "--output_type",
            "TXT",
        ],
    );
    colmap(
        &p,
        &[
            "model_converter",
            "--input_path",
            "ours/sparse_text",
            "--output_path",
            "conv_bin",
            "--output_type",
            "BIN",
        ],
    );
    colmap(
        &p,
        &[
            "model_converter",
            "--input_path",
            "ours/sparse",
            "--output_path",
            "conv_ply/sparse.ply",
            "--output_type",
            "PLY",
        ],
    );
    // And we read COLMAP's files with the values we wrote.
    let read = |name: &str, glob: &str, extra: &str| {
        format!(
            "[nodes.{name}_files]\nkind = \"files\"\nglob = [\"{glob}\"]\n\n[nodes.{name}]\nkind = \"sfm.colmap\"\n\
             inputs = {{ model = \"{name}_files\" }}\n{extra}\n"
        )
    };
    let text = [
        read("ours_bin", "ours/sparse/*", ""),
        read("ours_txt", "ours/sparse_text/*", ""),
        read("their_txt", "conv_txt/*", ""),
        read("their_bin", "conv_bin/*", ""),
        read("their_ply", "conv_ply/*", ""),
        read("ours_dense", "ours/dense/*", ""),
    ]
    .join("\n");
    p.write("read.toml", &text);
    p.run_ok("read.toml", &["-q"]);
    for n in [
        "ours_bin",
        "ours_txt",
        "their_txt",
        "their_bin",
        "their_ply",
        "ours_dense",
    ] {
        export(
            &p,
            "read.toml",
            &format!("{n}.cloud"),
            &format!("out/{n}_cloud"),
        );
        export(
            &p,
            "read.toml",
            &format!("{n}.poses"),
            &format!("out/{n}_poses"),
        );
    }
    // Sparse clouds (positions, colours, errors) identical to the last byte.
    let bytes =
        |n: &str| std::fs::read(p.path().join(format!("out/{n}_cloud/points.ply"))).unwrap();
    assert_eq!(
        bytes("ours_bin"),
        bytes("ours_txt"),
        "text and binary hold the same values"
    );
    assert_eq!(
        bytes("ours_bin"),
        bytes("their_txt"),
        "COLMAP's text = ours"
    );
    assert_eq!(
        bytes("ours_bin"),
        bytes("their_bin"),
        "COLMAP's binary = ours"
    );
    // Poses: COLMAP renormalises quaternions on reading (last-bit changes).
    let ours = p.csv_rows("out/ours_bin_poses/table.csv");
    assert_eq!(ours.len(), 36);
    for other in ["ours_txt", "their_txt", "their_bin"] {
        let theirs = p.csv_rows(&format!("out/{other}_poses/table.csv"));
        assert_eq!(theirs.len(), ours.len());
        for (a, b) in ours.iter().zip(&theirs) {
            assert_eq!(a["name"], b["name"]);
            for k in ["qw", "qx", "qy", "qz", "tx", "ty", "tz", "cx", "cy", "cz"] {
                let (x, y): (f64, f64) = (a[k].parse().unwrap(), b[k].parse().unwrap());
                assert!(
                    (x - y).abs() <= 1e-12 * (1.0 + x.abs()),
                    "{other} {k}: {x} vs {y}"
                );
            }
            assert_eq!(a["observations"], b["observations"]);
        }
    }
    // COLMAP's PLY export: the same points as f32, no normals.
    let man = json_file(&p, "out/their_ply_cloud/cloud.json");
    assert_eq!(man["count"], truth["sparse_points"]);
    assert_eq!(man["normals"], false);
    // The dense cloud holds every scene point.
    let dense = json_file(&p, "out/ours_dense_cloud/cloud.json");
    let total: u64 = truth["dense_counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(dense["count"].as_u64().unwrap(), total);
    assert_eq!(dense["normals"], true);
}

/// Copies `src` (a file of the exported model) to `bad/NAME` after `edit`.
fn corrupt(p: &Project, src: &str, dst: &str, edit: impl Fn(Vec<u8>) -> Vec<u8>) {
    let bytes = std::fs::read(p.path().join(src)).unwrap();
    let out = p.path().join(dst);
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    std::fs::write(out, edit(bytes)).unwrap();
}

#[test]
fn malformed_colmap_files_name_the_file_and_the_place() {
    let p = Project::new();
    p.write("p.toml", PHOTOS);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "p.toml", "photos.model", "ours");
    let case = |dir: &str, needles: &[&str]| {
        let text = format!(
            "[nodes.f]\nkind = \"files\"\nglob = [\"{dir}/*\"]\n\n[nodes.sfm]\nkind = \"sfm.colmap\"\ninputs = {{ model = \"f\" }}\n"
        );
        p.write("bad.toml", &text);
        let r = p.dragflow(&["run", "bad.toml", "-q"]);
        assert_ne!(r.code, 0, "{dir} should fail");
        for n in needles {
            assert!(
                r.stderr.contains(n),
                "{dir}: stderr lacks `{n}`:\n{}",
                r.stderr
            );
        }
    };
    let copy = |dir: &str, ext: &str| {
        for f in ["cameras", "images", "points3D"] {
            let src = format!(
                "ours/sparse{}/{f}.{ext}",
                if ext == "txt" { "_text" } else { "" }
            );
            corrupt(&p, &src, &format!("{dir}/{f}.{ext}"), |b| b);
        }
    };
    // Truncated binary: the byte offset.
    copy("b1", "bin");
    corrupt(&p, "ours/sparse/images.bin", "b1/images.bin", |mut b| {
        b.truncate(b.len() / 2);
        b
    });
    case("b1", &["b1/images.bin", "byte"]);
    // A count larger than the file holds.
    copy("b2", "bin");
    corrupt(
        &p,
        "ours/sparse/points3D.bin",
        "b2/points3D.bin",
        |mut b| {
            b[..8].copy_from_slice(&u64::MAX.to_le_bytes());
            b
        },
    );
    case("b2", &["points3D.bin", "byte"]);
    // Unknown camera model in text: the line.
    copy("t1", "txt");
    corrupt(&p, "ours/sparse_text/cameras.txt", "t1/cameras.txt", |b| {
        String::from_utf8(b)
            .unwrap()
            .replace("SIMPLE_RADIAL", "BARREL")
            .into_bytes()
    });
    case("t1", &["cameras.txt", "line", "BARREL"]);
    // A non-numeric field in points3D.txt: the line.
    copy("t2", "txt");
    corrupt(
        &p,
        "ours/sparse_text/points3D.txt",
        "t2/points3D.txt",
        |b| {
            let text = String::from_utf8(b).unwrap();
            let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
            let i = lines.iter().position(|l| !l.starts_with('#')).unwrap();
            let mut f: Vec<String> = lines[i].split(' ').map(str::to_string).collect();
            f[1] = "1.2.3".into();
            lines[i] = f.join(" ");
            (lines.join("\n") + "\n").into_bytes()
        },
    );
    case("t2", &["points3D.txt", "line"]);
    // A missing file of the three.
    copy("t3", "txt");
    std::fs::remove_file(p.path().join("t3/images.txt")).unwrap();
    case("t3", &["incomplete", "images.txt"]);
    // Truncated fused.ply: the declared and the present vertices.
    corrupt(&p, "ours/dense/fused.ply", "d1/fused.ply", |mut b| {
        b.truncate(b.len() - 100);
        b
    });
    case("d1", &["fused.ply"]);
}

/// A 30 × 20 × 10 mm box as ASCII PLY, OBJ (quads) and binary STL.
fn box_files(p: &Project) {
    let (a, b, c) = (30.0, 20.0, 10.0);
    let v = [
        [0.0, 0.0, 0.0],
        [a, 0.0, 0.0],
        [a, b, 0.0],
        [0.0, b, 0.0],
        [0.0, 0.0, c],
        [a, 0.0, c],
        [a, b, c],
        [0.0, b, c],
    ];
    let quads = [
        [0, 3, 2, 1],
        [4, 5, 6, 7],
        [0, 1, 5, 4],
        [1, 2, 6, 5],
        [2, 3, 7, 6],
        [3, 0, 4, 7],
    ];
    let mut obj = String::from("# box\n");
    for x in &v {
        obj += &format!("v {} {} {}\n", x[0], x[1], x[2]);
    }
    for q in &quads {
        obj += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
    }
    p.write("meshes/obj/box.obj", &obj);
    let mut ply = "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n".to_string();
    for x in &v {
        ply += &format!("{} {} {}\n", x[0], x[1], x[2]);
    }
    for q in &quads {
        ply += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    p.write("meshes/ply/box.ply", &ply);
    let mut stl = vec![0u8; 80];
    stl.extend_from_slice(&12u32.to_le_bytes());
    for q in &quads {
        for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
            stl.extend_from_slice(&[0u8; 12]);
            for i in t {
                for c in v[i] {
                    stl.extend_from_slice(&(c as f32).to_le_bytes());
                }
            }
            stl.extend_from_slice(&[0, 0]);
        }
    }
    std::fs::create_dir_all(p.path().join("meshes/stl")).unwrap();
    std::fs::write(p.path().join("meshes/stl/box.stl"), stl).unwrap();
}

#[test]
fn imported_meshes_match_the_closed_forms() {
    let p = Project::new();
    box_files(&p);
    let mut text = String::new();
    for f in ["obj", "ply", "stl"] {
        text += &format!(
            "[nodes.{f}_file]\nkind = \"files\"\nglob = [\"meshes/{f}/*\"]\n\n[nodes.{f}]\nkind = \"mesh.import\"\n\
             inputs = {{ file = \"{f}_file\" }}\nunits = \"mm\"\n\n[nodes.{f}_geo]\nkind = \"mesh.properties\"\n\
             inputs = {{ mesh = \"{f}\" }}\nmass_g = 6\n\n"
        );
    }
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    let (a, b, c, m) = (0.03, 0.02, 0.01, 0.006);
    let rel = |x: f64, y: f64| (x / y - 1.0).abs();
    for f in ["obj", "ply", "stl"] {
        export(&p, "p.toml", &format!("{f}_geo"), &format!("out/{f}"));
        let g = json_file(&p, &format!("out/{f}/geometry.json"));
        let num = |k: &str| g[k].as_f64().unwrap();
        assert!(rel(num("volume_m3"), a * b * c) < 1e-9, "{f}");
        assert!(
            rel(num("area_m2"), 2.0 * (a * b + b * c + a * c)) < 1e-9,
            "{f}"
        );
        assert!(rel(num("density_kg_m3"), m / (a * b * c)) < 1e-9, "{f}");
        let i = &g["inertia_kg_m2"];
        let want = [
            m * (b * b + c * c) / 12.0,
            m * (a * a + c * c) / 12.0,
            m * (a * a + b * b) / 12.0,
        ];
        for k in 0..3 {
            assert!(
                rel(i[k][k].as_f64().unwrap(), want[k]) < 1e-9,
                "{f} I{k}{k}"
            );
        }
        let com = &g["com_m"];
        for (k, half) in [a / 2.0, b / 2.0, c / 2.0].iter().enumerate() {
            assert!(rel(com[k].as_f64().unwrap(), *half) < 1e-9);
        }
        assert!(
            rel(
                num("d_v_m"),
                (6.0 * a * b * c / std::f64::consts::PI).cbrt()
            ) < 1e-9
        );
    }
    // An open mesh is refused, naming the file.
    let obj = p.read("meshes/obj/box.obj");
    let open: String = obj.lines().take(13).map(|l| format!("{l}\n")).collect();
    p.write("meshes/open/open.obj", &open);
    p.write(
        "open.toml",
        "[nodes.f]\nkind = \"files\"\nglob = [\"meshes/open/*\"]\n\n[nodes.m]\nkind = \"mesh.import\"\ninputs = { file = \"f\" }\n",
    );
    let r = p.dragflow(&["run", "open.toml", "-q"]);
    assert_ne!(r.code, 0);
    assert!(
        r.stderr.contains("open.obj") && r.stderr.contains("not closed"),
        "{}",
        r.stderr
    );
    // A bad number names the line.
    p.write("meshes/bad/bad.obj", "v 0 0 0\nv 1 0 zero\n");
    p.write(
        "bad.toml",
        "[nodes.f]\nkind = \"files\"\nglob = [\"meshes/bad/*\"]\n\n[nodes.m]\nkind = \"mesh.import\"\ninputs = { file = \"f\" }\n",
    );
    let r = p.dragflow(&["run", "bad.toml", "-q"]);
    assert!(r.stderr.contains("bad.obj: line 2"), "{}", r.stderr);
}

/// The chain from a COLMAP model to a Geometry, with a given SfM scale.
fn chain(scale: f64, seed: u64) -> String {
    format!(
        "{}model_scale = {scale}\nseed = {seed}\ndense_points = 80000\n\n\
         [nodes.sfm]\nkind = \"sfm.colmap\"\ninputs = {{ model = \"photos.model\" }}\n\n\
         [nodes.clean]\nkind = \"pointcloud.clean\"\ninputs = {{ cloud = \"sfm.cloud\" }}\n\n\
         [nodes.surface]\nkind = \"mesh.reconstruct\"\ninputs = {{ cloud = \"clean.cloud\" }}\ndepth = 7\nscreening = 16\n\n\
         [nodes.metric]\nkind = \"mesh.scale\"\ninputs = {{ mesh = \"surface.mesh\", reference = \"sfm.cloud\" }}\n\n\
         [nodes.geo]\nkind = \"mesh.properties\"\ninputs = {{ mesh = \"metric.mesh\" }}\nmass_g = 0.245\n",
        PHOTOS
            .replace("seed = 5\n", "")
            .replace("dense_points = 20000\n", "")
    )
}

#[test]
fn geometry_does_not_depend_on_the_sfm_scale_and_reruns_are_identical() {
    let mut areas = Vec::new();
    for (scale, seed) in [(15.0, 7), (800.0, 8)] {
        let p = Project::new();
        p.write("p.toml", &chain(scale, seed));
        p.run_ok("p.toml", &["-q"]);
        export(&p, "p.toml", "geo", "out/geo");
        let g = json_file(&p, "out/geo/geometry.json");
        let area = g["area_m2"].as_f64().unwrap() * 1e6;
        let vol = g["volume_m3"].as_f64().unwrap() * 1e9;
        eprintln!("SfM scale {scale}: area {area:.2} mm² (2400), volume {vol:.2} mm³ (8000)");
        assert!(
            (area / 2400.0 - 1.0).abs() < 0.01,
            "area {area} at scale {scale}"
        );
        assert!(
            (vol / 8000.0 - 1.0).abs() < 0.01,
            "volume {vol} at scale {scale}"
        );
        areas.push(area);
        if scale == 15.0 {
            // The same parameters in a second project give the same bytes.
            let q = Project::new();
            q.write("p.toml", &chain(scale, seed));
            q.run_ok("p.toml", &["-q"]);
            for node in ["photos.model", "clean", "surface", "metric", "geo"] {
                let a = p.dragflow(&["show", "p.toml", node]);
                let b = q.dragflow(&["show", "p.toml", node]);
                let hash = |s: &str| {
                    s.lines().next().map(str::to_string).unwrap_or_default()
                        + s.lines().nth(1).unwrap_or_default()
                };
                assert_eq!(
                    hash(&a.stdout),
                    hash(&b.stdout),
                    "{node} differs between runs"
                );
            }
        }
    }
    // Two scales, two seeds: the same cube within the noise (2386.51 and 2384.40 mm² on
    // 2026-12-24, 0.088 % apart; the bound is 1.5 times that).
    assert!((areas[0] - areas[1]).abs() < 0.0013 * 2400.0, "{areas:?}");
}

#[test]
fn scaling_and_units_are_checked() {
    let p = Project::new();
    let text = format!(
        "{PHOTOS}\n[nodes.sfm]\nkind = \"sfm.colmap\"\ninputs = {{ model = \"photos.model\" }}\n\n\
         [nodes.clean]\nkind = \"pointcloud.clean\"\ninputs = {{ cloud = \"sfm.cloud\" }}\n\n\
         [nodes.sheet]\nkind = \"mesh.reconstruct\"\ninputs = {{ cloud = \"clean.cloud\" }}\nmethod = \"ball_pivoting\"\nthickness_mm = 0.1\n"
    );
    p.write("p.toml", &text);
    let r = p.dragflow(&["run", "p.toml", "-q"]);
    assert_ne!(r.code, 0);
    assert!(
        r.stderr.contains("thickness_mm needs a metric cloud"),
        "{}",
        r.stderr
    );
    // The targets are found and their distance is the model length; the truth's
    // centres agree.
    let text = format!(
        "{PHOTOS}\n[nodes.sfm]\nkind = \"sfm.colmap\"\ninputs = {{ model = \"photos.model\" }}\n\n\
         [nodes.metric]\nkind = \"mesh.scale\"\ninputs = {{ cloud = \"sfm.cloud\", reference = \"sfm.cloud\" }}\nalign = \"none\"\n"
    );
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "p.toml", "metric.cloud", "out/metric");
    export(&p, "p.toml", "photos.truth", "out/truth");
    let man = json_file(&p, "out/metric/cloud.json");
    let truth = json_file(&p, "out/truth/scene.json");
    let step = man["steps"].as_array().unwrap().last().unwrap();
    let scale = truth["scale"].as_f64().unwrap();
    let m_per_unit = step["detail"]["m_per_unit"].as_f64().unwrap();
    assert!(
        (m_per_unit * scale - 1.0).abs() < 2e-4,
        "scale {m_per_unit} vs 1/{scale}"
    );
    for (k, t) in truth["targets"].as_array().unwrap().iter().enumerate() {
        // The found target nearest to this true one (found targets come in order of hue).
        let d: f64 = step["detail"]["targets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (0..3)
                    .map(|i| {
                        (f["centre"][i].as_f64().unwrap() - t["centre"][i].as_f64().unwrap())
                            .powi(2)
                    })
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            d * (1.0 / scale) < 20e-6,
            "target {k} found {:.1} µm off",
            d / scale * 1e6
        );
    }
    // A mesh in model units has no mass properties.
    let text = format!(
        "{PHOTOS}\n[nodes.sfm]\nkind = \"sfm.colmap\"\ninputs = {{ model = \"photos.model\" }}\n\n\
         [nodes.clean]\nkind = \"pointcloud.clean\"\ninputs = {{ cloud = \"sfm.cloud\" }}\n\n\
         [nodes.surface]\nkind = \"mesh.reconstruct\"\ninputs = {{ cloud = \"clean.cloud\" }}\ndepth = 5\n\n\
         [nodes.geo]\nkind = \"mesh.properties\"\ninputs = {{ mesh = \"surface.mesh\" }}\nmass_g = 1\n"
    );
    p.write("p.toml", &text);
    let r = p.dragflow(&["run", "p.toml", "-q"]);
    assert!(r.stderr.contains("model units"), "{}", r.stderr);
}

#[test]
fn the_real_photo_example_pipeline_is_valid() {
    // The example runs COLMAP on real photos; here it is planned on a stand-in file:
    // kinds, parameters and connections must all check out.
    let p = Project::new();
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/colmap-photos.toml"),
    )
    .unwrap();
    p.write("pipelines/colmap-photos.toml", &text);
    p.write("pipelines/photos/img_0001.jpg", "not a photo");
    let r = p.dragflow(&["plan", "pipelines/colmap-photos.toml"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    for node in ["colmap", "sfm", "cloud", "surface", "metric", "geometry"] {
        assert!(r.stdout.contains(node), "plan lacks {node}:\n{}", r.stdout);
    }
}
