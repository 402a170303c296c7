//! The floor of frame tracking: only decoding the PNG (or TIFF) frames of a stereo
//! sequence, with the decoder `track.stereo` and `frames` use and the same parallelism,
//! nothing else. Files ending in `.zst` are 8-bit frames as `frames` stores the ones it
//! decoded (zstd-packed samples): for them it times what a reader does instead, the
//! unpacking.
//!
//!   cargo run --release --example decode_floor -- LEFT_DIR RIGHT_DIR
//!
//! Prints `pairs seconds` for the pairs found (sorted names, both directories).

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

fn names(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| {
        p.extension()
            .is_some_and(|e| e == "png" || e == "tif" || e == "tiff" || e == "zst")
    });
    v.sort();
    v
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(l), Some(r)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: decode_floor LEFT_DIR RIGHT_DIR");
        std::process::exit(2);
    };
    let (l, r) = (names(Path::new(l)), names(Path::new(r)));
    let pairs: Vec<_> = l.into_iter().zip(r).collect();
    let start = Instant::now();
    let pixels: usize = pairs
        .par_chunks(16)
        .map(|chunk| {
            chunk
                .par_iter()
                .map(|(a, b)| {
                    let dec = |p: &Path| {
                        std::fs::read(p)
                            .map_err(|e| e.to_string())
                            .and_then(|bytes| {
                                if p.extension().is_some_and(|e| e == "zst") {
                                    // The frame's size, as the readers know it from
                                    // frames.json.
                                    let size = zstd::zstd_safe::get_frame_content_size(&bytes)
                                        .ok()
                                        .flatten()
                                        .unwrap_or(0);
                                    zstd::bulk::decompress(&bytes, size as usize)
                                        .map(|v| v.len())
                                        .map_err(|e| e.to_string())
                                } else {
                                    dragflow_nodes::image::decode_gray(&bytes).map(|g| g.data.len())
                                }
                            })
                            .unwrap_or(0)
                    };
                    let (x, y) = rayon::join(|| dec(a), || dec(b));
                    x + y
                })
                .sum::<usize>()
        })
        .sum();
    println!(
        "{} {:.6} {pixels}",
        pairs.len(),
        start.elapsed().as_secs_f64()
    );
}
