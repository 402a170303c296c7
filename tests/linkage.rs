//! The binary every invocation loads links only what start-up can afford: OpenCV's core,
//! imgproc and calib3d and the C/C++ runtime. imgcodecs (GDAL, GDCM, OpenEXR, libcurl, …)
//! and videoio (FFmpeg, GStreamer, …) once made `dragflow --version` resolve 248 shared
//! libraries; images are now decoded by Rust crates and videos by an `ffmpeg` child.
//! Not a timing test: it reads the ELF's NEEDED entries and the loader's full list.

use crate::common;

use std::process::Command;

/// Libraries the binary may name directly (prefixes of the soname).
const DIRECT: [&str; 8] = [
    "libopencv_core.",
    "libopencv_imgproc.",
    "libopencv_calib3d.",
    "libstdc++.",
    "libgcc_s.",
    "libm.",
    "libc.",
    "ld-linux",
];

/// Libraries that must not be loaded at all, directly or through another.
const NEVER: [&str; 10] = [
    "libopencv_imgcodecs",
    "libopencv_videoio",
    "libavcodec",
    "libavformat",
    "libgst",
    "libgdal",
    "libgdcm",
    "libOpenEXR",
    "libcurl",
    "libtiff",
];

/// What the loader resolves for calib3d on Debian 12 is 25 libraries; leave room for a
/// distribution that splits them further, not for a second codec stack.
const MAX_LOADED: usize = 40;

fn tool_output(program: &str, args: &[&str]) -> String {
    let out = Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("`{program}` (binutils / libc-bin) is needed here: {e}"));
    assert!(
        out.status.success(),
        "{program} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn the_binary_links_only_core_imgproc_and_calib3d() {
    let bin = common::bin();
    let path = bin.to_string_lossy();
    let dynamic = tool_output("readelf", &["-d", "-W", &path]);
    let needed: Vec<&str> = dynamic
        .lines()
        .filter(|l| l.contains("(NEEDED)"))
        .filter_map(|l| l.split('[').nth(1)?.split(']').next())
        .collect();
    assert!(
        needed.iter().any(|n| n.starts_with("libopencv_calib3d.")),
        "readelf found no NEEDED entries as expected: {needed:?}"
    );
    let unexpected: Vec<&&str> = needed
        .iter()
        .filter(|n| !DIRECT.iter().any(|d| n.starts_with(d)))
        .collect();
    assert!(
        unexpected.is_empty(),
        "the binary links {unexpected:?} beyond the allow-list {DIRECT:?}"
    );

    let loaded: Vec<String> = tool_output("ldd", &[&path])
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    let forbidden: Vec<&String> = loaded
        .iter()
        .filter(|l| NEVER.iter().any(|n| l.starts_with(n)))
        .collect();
    assert!(
        forbidden.is_empty(),
        "start-up loads {forbidden:?} (all {} libraries: {loaded:?})",
        loaded.len()
    );
    assert!(
        loaded.len() <= MAX_LOADED,
        "start-up loads {} libraries (at most {MAX_LOADED}): {loaded:?}",
        loaded.len()
    );
}
