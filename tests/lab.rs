//! "Real recordings plug in", tested: the simulator's outputs written to disk the way a
//! laboratory's instruments leave them (checkerboard pairs as image files, one particle's
//! photogrammetry as a binary COLMAP workspace, one as a text workspace, one as a PLY
//! mesh; one drop as 8-bit PNG sequences, one as 16-bit TIFF sequences, one as a pair of
//! lossless videos), run through `pipelines/lab.toml` from an empty cache, give the
//! per-frame, per-particle and per-fraction tables of the simulated study on the same
//! particles and drops. The decoded pixels are the same in every one of these forms
//! (PNG and FFV1 are lossless, 8-bit values stored as v·257 in 16 bits scale back to v),
//! and so are the meshes and clouds (COLMAP's text export prints every digit), so the
//! tables are asserted equal to the last digits (the tolerance below says how far).

use std::collections::BTreeMap;
use std::path::Path;

use crate::common::Project;
use crate::common::images::write_ffv1;

type Row = BTreeMap<String, String>;

/// The study's particles and drops used here: a model particle, a plastic and a foil
/// (the foil's sheet mesh exercises the mesh-file path with an open surface's sheet).
const PARTICLES: [&str; 3] = ["cube", "p01", "f01"];

/// The bank resolution of both runs (the study's 2000 gives the same equality, slower).
const VIEWS: &str = "params.views=500";

fn export(p: &Project, pipeline: &str, target: &str, dir: &str) {
    let r = p.dragflow(&["show", pipeline, target, "--out", dir, "--set", VIEWS]);
    assert_eq!(r.code, 0, "show {target}: {}", r.stderr);
}

/// Copies the files of `from` whose names end in `ext` into `to`, renamed by `rename`.
fn copy_files(from: &Path, to: &Path, ext: &str, rename: impl Fn(&str) -> String) -> usize {
    std::fs::create_dir_all(to).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(from)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(ext))
        .collect();
    names.sort();
    for n in &names {
        std::fs::copy(from.join(n), to.join(rename(n))).unwrap();
    }
    names.len()
}

/// A manifest of the study's rows for `PARTICLES` only.
fn subset(root: &Path, file: &str, column: usize) -> String {
    let text = std::fs::read_to_string(root.join("study").join(file)).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for l in lines {
        if PARTICLES.contains(&l.split(',').nth(column).unwrap()) {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

fn num(r: &Row, c: &str) -> f64 {
    r.get(c)
        .unwrap_or_else(|| panic!("no column {c}"))
        .parse()
        .unwrap_or(f64::NAN)
}

/// Relative difference, 0 where both are equal (NaN included: an invalid frame).
fn rel(a: f64, b: f64) -> f64 {
    if a == b || (a.is_nan() && b.is_nan()) {
        0.0
    } else {
        (a - b).abs() / b.abs().max(1e-12)
    }
}

#[test]
fn a_laboratorys_files_through_lab_toml_give_the_simulated_studys_tables() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let p = Project::new();
    for f in ["study.toml", "measure.toml"] {
        p.write(f, &std::fs::read_to_string(root.join(f)).unwrap());
    }
    p.write("study/particles.csv", &subset(&root, "particles.csv", 0));
    p.write("study/drops.csv", &subset(&root, "drops.csv", 1));
    p.run_ok("study.toml", &["-q", "--set", VIEWS]);

    // ---- the laboratory's folder, made the way its users make one ---------------------
    let r = p.dragflow(&["init", "lab", "shaft"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let shaft = p.path().join("shaft");
    assert_eq!(
        std::fs::read_to_string(shaft.join("measure.toml")).unwrap(),
        std::fs::read_to_string(root.join("measure.toml")).unwrap(),
        "init writes the measurement the repository tests"
    );
    // Checkerboard pairs as the calibration software saved them.
    for side in ["left", "right"] {
        export(
            &p,
            "study.toml",
            &format!("boards.{side}"),
            &format!("x/boards/{side}"),
        );
        let n = copy_files(
            &p.path().join(format!("x/boards/{side}")),
            &shaft.join(format!("lab/calibration/{side}")),
            ".png",
            |n| format!("board_{n}"),
        );
        assert_eq!(n, 20, "{side} boards");
    }
    // The cube's photogrammetry as COLMAP's binary workspace, p01's as its text export.
    for (particle, sparse, ext) in [("cube", "sparse", ".bin"), ("p01", "sparse_text", ".txt")] {
        let x = format!("x/photos/{particle}");
        export(
            &p,
            "study.toml",
            &format!("photos[particle={particle}].model"),
            &x,
        );
        let ws = shaft.join(format!("colmap/{particle}"));
        assert_eq!(
            copy_files(
                &p.path().join(&x).join(sparse),
                &ws.join("sparse/0"),
                ext,
                str::to_string
            ),
            3
        );
        copy_files(
            &p.path().join(&x).join("dense"),
            &ws.join("dense"),
            ".ply",
            str::to_string,
        );
    }
    // The foil as a finished mesh, in metres.
    export(&p, "study.toml", "surface[particle=f01]", "x/f01");
    std::fs::create_dir_all(shaft.join("meshes")).unwrap();
    std::fs::copy(
        p.path().join("x/f01/mesh.ply"),
        shaft.join("meshes/f01.ply"),
    )
    .unwrap();

    // The recordings: PNG sequences numbered by the camera (frame 1 on), 16-bit TIFF
    // sequences, and a pair of lossless videos.
    let mut fps = BTreeMap::new();
    for particle in PARTICLES {
        let drop = format!("{particle}-1");
        let x = p.path().join(format!("x/rec/{drop}"));
        export(
            &p,
            "study.toml",
            &format!("fall[drop={drop}].frames"),
            &format!("x/rec/{drop}"),
        );
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(x.join("frames.json")).unwrap()).unwrap();
        fps.insert(particle, manifest["fps"].as_f64().unwrap());
        for side in ["left", "right"] {
            let from = x.join(side);
            let to = shaft.join(format!("rec/{drop}/{side}"));
            match particle {
                "cube" => {
                    let n = copy_files(&from, &to, ".png", |n| {
                        let k: u64 = n.trim_end_matches(".png").parse().unwrap();
                        format!("{drop}_{side}_{}.png", k + 1)
                    });
                    assert!(n > 100, "{n} frames");
                }
                "p01" => {
                    std::fs::create_dir_all(&to).unwrap();
                    for e in std::fs::read_dir(&from).unwrap() {
                        let path = e.unwrap().path();
                        let img = image::open(&path).unwrap().to_luma8();
                        let wide = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(
                            img.width(),
                            img.height(),
                            |x, y| image::Luma([u16::from(img.get_pixel(x, y)[0]) * 257]),
                        );
                        let stem = path.file_stem().unwrap().to_string_lossy().to_string();
                        wide.save(to.join(format!("{stem}.tif"))).unwrap();
                    }
                }
                _ => {
                    let frames = std::fs::read_dir(&from).unwrap().count();
                    std::fs::create_dir_all(to.parent().unwrap()).unwrap();
                    write_ffv1(
                        &from,
                        frames,
                        fps[particle],
                        &shaft.join(format!("rec/{drop}/{side}.mkv")),
                    );
                }
            }
        }
    }

    // ---- the manifests a lab would write ------------------------------------------------
    let study_particles = p.csv_rows("study/particles.csv");
    let mut particles = String::from(
        "particle,fraction,mass_g,colmap,mesh,mesh_units,method,thickness_mm,smooth_k,voxel_spacing,normals,max_row_px\n",
    );
    for r in &study_particles {
        let id = r["particle"].as_str();
        let (colmap, mesh, units) = match id {
            "f01" => (String::new(), "meshes/f01.ply".to_string(), "m"),
            _ => (format!("colmap/{id}"), String::new(), ""),
        };
        particles.push_str(&format!(
            "{id},{},{},{colmap},{mesh},{units},{},{},{},{},{},{}\n",
            r["fraction"],
            r["mass_g"],
            r["method"],
            r["thickness_mm"],
            r["smooth_k"],
            r["voxel_spacing"],
            r["normals"],
            r["max_row_px"]
        ));
    }
    std::fs::write(shaft.join("lab/particles.csv"), particles).unwrap();
    let mut drops =
        String::from("drop,particle,recording,left,right,fps,right_offset_frames,sample_bits\n");
    for particle in PARTICLES {
        let d = format!("{particle}-1");
        let (recording, left, right, rate) = match particle {
            "f01" => (
                "video",
                format!("rec/{d}/left.mkv"),
                format!("rec/{d}/right.mkv"),
                0.0,
            ),
            _ => (
                "images",
                format!("rec/{d}/left"),
                format!("rec/{d}/right"),
                fps[particle],
            ),
        };
        drops.push_str(&format!(
            "{d},{particle},{recording},{left},{right},{rate},0,0\n"
        ));
    }
    std::fs::write(shaft.join("lab/drops.csv"), drops).unwrap();

    // ---- the lab's run, from an empty cache -------------------------------------------------
    let r = p.dragflow(&[
        "--cache",
        "lab-cache",
        "run",
        "shaft/lab.toml",
        "-q",
        "--json",
        "--set",
        VIEWS,
    ]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    // Each particle took its own branch: no cloud for the mesh file, no import for COLMAP.
    let statuses = r.statuses();
    for id in [
        "sfm[particle=cube]",
        "sfm[particle=p01]",
        "imported[particle=f01]",
        "sequences[drop=cube-1]",
        "videos[drop=f01-1]",
        "calib_boards",
    ] {
        assert_eq!(
            statuses.get(id).map(String::as_str),
            Some("ran"),
            "{id}: {statuses:?}"
        );
    }
    for id in [
        "sfm[particle=f01]",
        "imported[particle=cube]",
        "videos[drop=cube-1]",
        "sequences[drop=f01-1]",
        "calib_file",
    ] {
        assert!(!statuses.contains_key(id), "{id} should not exist");
    }

    for (pipeline, cache, out) in [
        ("study.toml", None, "out/study"),
        ("shaft/lab.toml", Some("lab-cache"), "out/lab"),
    ] {
        let mut args = vec![];
        if let Some(c) = cache {
            args.extend(["--cache", c]);
        }
        args.extend([
            "show",
            pipeline,
            "distributions",
            "--out",
            out,
            "--set",
            VIEWS,
        ]);
        let r = p.dragflow(&args);
        assert_eq!(r.code, 0, "{}", r.stderr);
    }

    // ---- the tables, compared ------------------------------------------------------------
    let study = p.csv_rows("out/study/rows.csv");
    let lab = p.csv_rows("out/lab/rows.csv");
    assert_eq!(study.len(), lab.len(), "the same frames");
    assert!(study.len() > 200, "{} frames", study.len());
    // v_y and Re are equal to the last bit in every form; c_D and c_L within a few units
    // in the last place (measured: ≤ 9e-16 relative), for the text workspace (which prints
    // every digit COLMAP's binary one holds) as for the others.
    let tolerance = |_particle: &str| 1e-14;
    let mut worst: BTreeMap<String, f64> = BTreeMap::new();
    for (s, l) in study.iter().zip(&lab) {
        assert_eq!((&s["particle"], &s["frame"]), (&l["particle"], &l["frame"]));
        assert_eq!(s["fraction"], l["fraction"]);
        for c in ["cd", "cl"] {
            if !s.contains_key(c) {
                continue;
            }
            let d = rel(num(l, c), num(s, c));
            let w = worst.entry(format!("{} {c}", s["particle"])).or_default();
            *w = w.max(d);
        }
        for exact in ["outlier", "vy_mps", "re"] {
            assert_eq!(
                s[exact], l[exact],
                "{exact}, frame {} of {}",
                s["frame"], s["particle"]
            );
        }
    }
    for (key, d) in &worst {
        let particle = key.split(' ').next().unwrap();
        assert!(
            d <= &tolerance(particle),
            "{key}: relative difference {d:.2e}"
        );
    }
    eprintln!("largest relative differences lab vs study: {worst:?}");
    // Per fraction, the means and spreads the report prints.
    let (sf, lf) = (
        p.csv_rows("out/study/fractions.csv"),
        p.csv_rows("out/lab/fractions.csv"),
    );
    assert_eq!(sf.len(), 3);
    for (s, l) in sf.iter().zip(&lf) {
        assert_eq!(s["fraction"], l["fraction"]);
        let tol = tolerance(&s["fraction"]);
        for c in [
            "count", "cd_mean", "cd_std", "cl_mean", "cl_std", "cd_q1", "cd_q3",
        ] {
            if let (Some(_), Some(_)) = (s.get(c), l.get(c)) {
                let d = rel(num(l, c), num(s, c));
                assert!(
                    d <= tol,
                    "{} {c}: {} vs {} ({d:.2e})",
                    s["fraction"],
                    l[c],
                    s[c]
                );
            }
        }
    }
}
