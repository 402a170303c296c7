#!/usr/bin/env python3
"""Writes the binary files of the bad-input corpus (tests/bad-inputs/, docs/reliability.md).

The files are committed; this script is how they were made, so that a case can be read
and remade. It uses only the standard library, and `ffmpeg` (5.1 or later) for the few
real videos and the JPEG frames. Run it from anywhere: `python3 tests/bad-inputs/make-binary.py`. It writes
only the files listed below and leaves everything else alone.
"""

import os
import struct
import subprocess
import sys
import tempfile
import zlib

ROOT = os.path.dirname(os.path.abspath(__file__))


def write(rel, data):
    path = os.path.join(ROOT, rel)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(data)


# --- images -------------------------------------------------------------------------

def png_chunk(kind, data):
    body = kind + data
    return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)


def png(width, height, pixels=None):
    """An 8-bit grey PNG; `pixels` row by row (default black)."""
    if pixels is None:
        pixels = bytes(width * height)
    raw = b"".join(b"\0" + pixels[y * width:(y + 1) * width] for y in range(height))
    return (b"\x89PNG\r\n\x1a\n"
            + png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + png_chunk(b"IDAT", zlib.compress(raw, 9))
            + png_chunk(b"IEND", b""))


def png_header_only(width, height):
    """A PNG whose IHDR (with a correct CRC) declares the size, and no pixel data."""
    return (b"\x89PNG\r\n\x1a\n"
            + png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + png_chunk(b"IEND", b""))


def bmp_header(width, height):
    """An 8-bit BMP header declaring the size, with a palette and no pixels."""
    palette = b"".join(bytes([i, i, i, 0]) for i in range(256))
    offset = 14 + 40 + len(palette)
    info = struct.pack("<IiiHHIIiiII", 40, width, height, 1, 8, 0, 0, 2835, 2835, 256, 0)
    return b"BM" + struct.pack("<IHHI", offset + 16, 0, 0, offset) + info + palette + bytes(16)


def tiff_float_rgb(width, height):
    """A little-endian TIFF of 32-bit float RGB pixels (SampleFormat 3)."""
    pixels = struct.pack("<%df" % (width * height * 3), *([0.5] * (width * height * 3)))
    entries = []
    # Tag, type, count, value (types: 3 SHORT, 4 LONG).
    bits_offset = 8
    data = struct.pack("<HHH", 32, 32, 32)  # BitsPerSample at offset 8
    fmt_offset = bits_offset + len(data)
    data += struct.pack("<HHH", 3, 3, 3)  # SampleFormat
    strip_offset = bits_offset + len(data)
    data += pixels
    ifd_offset = bits_offset + len(data)
    entries = [
        (256, 4, 1, width),
        (257, 4, 1, height),
        (258, 3, 3, bits_offset),
        (259, 3, 1, 1),
        (262, 3, 1, 2),
        (273, 4, 1, strip_offset),
        (277, 3, 1, 3),
        (278, 4, 1, height),
        (279, 4, 1, len(pixels)),
        (284, 3, 1, 1),
        (339, 3, 3, fmt_offset),
    ]
    ifd = struct.pack("<H", len(entries))
    for tag, kind, count, value in entries:
        if kind == 3 and count == 1:
            ifd += struct.pack("<HHIHH", tag, kind, count, value, 0)
        else:
            ifd += struct.pack("<HHII", tag, kind, count, value)
    ifd += struct.pack("<I", 0)
    return b"II*\0" + struct.pack("<I", ifd_offset) + data + ifd


def images():
    board = png(16, 16)
    write("image/02-png-truncated/in/board.png", board[: len(board) * 2 // 3])
    # A valid 1 × 1 PNG whose IHDR (CRC recomputed) says 60000 × 60000: 3.6 GB decoded.
    huge = bytearray(png(1, 1))
    huge[16:24] = struct.pack(">II", 60000, 60000)
    huge[29:33] = struct.pack(">I", zlib.crc32(bytes(huge[12:29])) & 0xFFFFFFFF)
    write("image/04-png-huge-dimensions/in/board.png", bytes(huge))
    bad_crc = bytearray(board)
    bad_crc[-20] ^= 0xFF  # inside IDAT's data or CRC
    write("image/05-png-bad-checksum/in/board.png", bytes(bad_crc))
    write("image/06-png-zero-width/in/board.png", png_header_only(0, 16))
    # SOI, a JFIF APP0 segment, then a quantisation table cut short.
    jpeg = (b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
            b"\xff\xdb\x00\x43\x00" + bytes(range(10)))
    write("image/07-jpeg-truncated/in/board.jpg", jpeg)
    # The TIFF magic and an IFD offset far beyond the end of the file.
    write("image/08-tiff-bad-offset/in/board.tif", b"II*\0" + struct.pack("<I", 0x7FFFFFF0) + bytes(8))
    write("image/09-tiff-float-pixels/in/board.tif", tiff_float_rgb(2, 2))
    write("image/10-bmp-huge-dimensions/in/board.bmp", bmp_header(100000, 100000))
    write("image/11-pgm-huge-dimensions/in/board.pgm", b"P5\n100000 100000\n255\n" + bytes(16))
    write("image/12-pgm-truncated/in/board.pgm", b"P5\n4 4\n255\n" + bytes(3))
    for side in ("left", "right"):
        for k in range(2):
            if side == "right" and k == 1:
                continue
            write("image/15-stereo-unpaired/%s/%04d.png" % (side, k), png(64, 48))


# --- videos -------------------------------------------------------------------------

def ffmpeg_video(width, height, frames):
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "v.avi")
        subprocess.run(
            ["ffmpeg", "-v", "error", "-y", "-f", "lavfi",
             "-i", "color=c=black:s=%dx%d:r=25" % (width, height),
             "-frames:v", str(frames), "-c:v", "ffv1", "-pix_fmt", "gray",
             "-fflags", "+bitexact", "-flags", "+bitexact", out],
            check=True)
        with open(out, "rb") as f:
            return f.read()


def ffmpeg_audio():
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "a.wav")
        subprocess.run(
            ["ffmpeg", "-v", "error", "-y", "-f", "lavfi", "-i", "sine=d=0.05:sample_rate=8000",
             "-c:a", "pcm_u8", "-fflags", "+bitexact", "-flags", "+bitexact", out],
            check=True)
        with open(out, "rb") as f:
            return f.read()


def videos():
    three = ffmpeg_video(16, 16, 3)
    two = ffmpeg_video(16, 16, 2)
    small = ffmpeg_video(8, 8, 3)
    write("video/03-truncated/left/left.avi", three[:600])
    write("video/03-truncated/right/right.avi", three)
    write("video/04-no-video-stream/left/left.wav", ffmpeg_audio())
    write("video/04-no-video-stream/right/right.avi", three)
    write("video/05-frame-counts-differ/left/left.avi", three)
    write("video/05-frame-counts-differ/right/right.avi", two)
    write("video/06-frame-sizes-differ/left/left.avi", three)
    write("video/06-frame-sizes-differ/right/right.avi", small)
    # A YUV4MPEG2 header declaring 100000 × 100000 grey frames, and 16 bytes of one.
    y4m = b"YUV4MPEG2 W100000 H100000 F25:1 Ip A1:1 Cmono\nFRAME\n" + bytes(16)
    write("video/07-huge-frame-size/left/left.y4m", y4m)
    write("video/07-huge-frame-size/right/right.y4m", y4m)
    write("video/08-two-files-in-left/left/a.avi", three)
    write("video/08-two-files-in-left/left/b.avi", three)
    write("video/08-two-files-in-left/right/right.avi", three)
    # frames.json cases that store videos.
    frames = ffmpeg_video(64, 48, 3)
    for case in ("13-video-count-huge", "14-video-size-differs"):
        write("frames-json/%s/rec/left.avi" % case, frames)
        write("frames-json/%s/rec/right.avi" % case, frames)


def frame_images():
    """The PNG frames of the frames.json cases (64 × 48, black)."""
    frame = png(64, 48)
    for case, n in (("01-empty", 2), ("02-not-json", 2), ("03-missing-count", 2),
                    ("04-count-differs", 2), ("05-image-missing", 1), ("06-fps-zero", 2),
                    ("07-fps-negative", 2), ("08-width-zero", 2), ("09-nan", 2),
                    ("10-unknown-format", 2), ("11-count-zero", 2), ("12-huge-size", 2),
                    ("15-not-a-png", 1)):
        for side in ("left", "right"):
            for k in range(n):
                write("frames-json/%s/rec/%s/%04d.png" % (case, side, k), frame)
    write("frames-json/15-not-a-png/rec/left/0001.png", b"not a PNG at all\n")
    write("frames-json/15-not-a-png/rec/right/0001.png", frame)


# --- image sequences (`frames`) -------------------------------------------------------

def png16(width, height, samples):
    """A 16-bit grey PNG; `samples` row by row."""
    raw = b"".join(b"\0" + struct.pack(">%dH" % width, *samples[y * width:(y + 1) * width])
                   for y in range(height))
    return (b"\x89PNG\r\n\x1a\n"
            + png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0))
            + png_chunk(b"IDAT", zlib.compress(raw, 9))
            + png_chunk(b"IEND", b""))


def ffmpeg_jpeg(width, height):
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "f.jpg")
        subprocess.run(
            ["ffmpeg", "-v", "error", "-y", "-f", "lavfi",
             "-i", "color=c=gray:s=%dx%d" % (width, height), "-frames:v", "1",
             "-pix_fmt", "gray", "-fflags", "+bitexact", "-flags", "+bitexact", out],
            check=True)
        with open(out, "rb") as f:
            return f.read()


def sequences():
    """The image sequences of the `frames` cases: 8 × 6 px, five frames a camera."""
    frame = png(8, 6, bytes(range(48)))

    def both(case, n=5, left=None, right=None):
        for side, files in (("left", left), ("right", right)):
            if files is None:
                files = {"f%d.png" % k: frame for k in range(1, n + 1)}
            for name, data in files.items():
                write("frames/%s/in/%s/%s" % (case, side, name), data)

    five = {"f%d.png" % k: frame for k in range(1, 6)}
    write("frames/01-no-images/in/left/readme.txt", b"the frames are on the other disk\n")
    both("01-no-images", left={})
    both("02-frame-missing", right={k: v for k, v in five.items() if k != "f3.png"})
    both("03-unpaired-end", right={k: v for k, v in five.items() if k != "f5.png"})
    both("04-duplicate-number", left=dict(five, **{"f01.png": frame}))
    both("05-no-number", left=dict(five, **{"left.png": frame}))
    # 12-bit samples (at most 4095) stored in 16 bits; the brightest in left f2.
    twelve = {"f%d.png" % k: png16(8, 6, [40 * i + (900 if k == 2 else 0) for i in range(48)])
              for k in range(1, 6)}
    both("06-twelve-bits-unstated", left=twelve, right=twelve)
    jpeg = ffmpeg_jpeg(8, 6)
    jpegs = {"f%d.jpg" % k: jpeg for k in range(1, 6)}
    both("07-jpeg", left=jpegs, right=jpegs)
    both("08-sizes-differ", right=dict(five, **{"f2.png": png(10, 6)}))
    both("09-depths-differ", right=dict(five, **{"f2.png": png16(8, 6, [0] * 48)}))
    both("10-timestamps-uneven")
    both("11-timestamps-bad-cell")
    over = dict(twelve, **{"f2.png": png16(8, 6, [5000] + [0] * 47)})
    both("12-sample-over-bits", left=over, right=twelve)
    both("13-corrupt-frame", left=dict(five, **{"f2.png": frame[:40]}))
    both("14-right-folder-empty-of-images", right={"notes.txt": b"x\n"})


# --- COLMAP binary ------------------------------------------------------------------

def cameras_bin(cameras):
    out = struct.pack("<Q", len(cameras))
    for cid, model, w, h, params in cameras:
        out += struct.pack("<IiQQ", cid, model, w, h) + struct.pack("<%dd" % len(params), *params)
    return out


def images_bin(images):
    out = struct.pack("<Q", len(images))
    for iid, q, t, cam, name, pts in images:
        out += struct.pack("<I7dI", iid, *q, *t, cam) + name + b"\0"
        out += struct.pack("<Q", len(pts))
        for x, y, pid in pts:
            out += struct.pack("<ddQ", x, y, pid)
    return out


def points_bin(points):
    out = struct.pack("<Q", len(points))
    for pid, xyz, rgb, err, track in points:
        out += struct.pack("<Q3d3Bd", pid, *xyz, *rgb, err) + struct.pack("<Q", len(track))
        for img, idx in track:
            out += struct.pack("<II", img, idx)
    return out


CAMERAS = [(1, 0, 100, 100, [100.0, 50.0, 50.0])]  # SIMPLE_PINHOLE f cx cy
IMAGES = [(1, (1, 0, 0, 0), (0, 0, 0), 1, b"a.png", [(10.0, 20.0, 1), (30.0, 40.0, 2)])]
POINTS = [(1, (0.0, 0.0, 1.0), (255, 0, 0), 0.5, [(1, 0)]),
          (2, (0.1, 0.0, 1.0), (0, 255, 0), 0.5, [(1, 1)])]


def colmap_binary():
    def model(case, cameras=None, images=None, points=None):
        d = "colmap-binary/%s/sparse/" % case
        write(d + "cameras.bin", cameras if cameras is not None else cameras_bin(CAMERAS))
        write(d + "images.bin", images if images is not None else images_bin(IMAGES))
        write(d + "points3D.bin", points if points is not None else points_bin(POINTS))

    model("01-cameras-empty", cameras=b"")
    model("02-cameras-count-huge", cameras=struct.pack("<Q", 1 << 60) + cameras_bin(CAMERAS)[8:])
    model("03-points-count-huge", points=struct.pack("<Q", 10 ** 12) + points_bin(POINTS)[8:])
    model("04-images-truncated", images=images_bin(IMAGES)[:70])
    model("05-unknown-camera-model", cameras=cameras_bin([(1, 99, 100, 100, [100.0, 50.0, 50.0])]))
    huge_track = bytearray(points_bin(POINTS))
    # The first point's track length sits after count 8, id 8, xyz 24, rgb 3, error 8.
    struct.pack_into("<Q", huge_track, 8 + 8 + 24 + 3 + 8, 1 << 62)
    model("06-track-length-huge", points=bytes(huge_track))
    huge_points2d = bytearray(images_bin(IMAGES))
    struct.pack_into("<Q", huge_points2d, 8 + 4 + 56 + 4 + len(b"a.png") + 1, 10 ** 12)
    model("07-points2d-count-huge", images=bytes(huge_points2d))
    model("08-trailing-bytes", cameras=cameras_bin(CAMERAS) + b"\0\0\0")
    nan = [(1, (float("nan"), 0.0, 1.0), (255, 0, 0), 0.5, [(1, 0)]), POINTS[1]]
    model("09-point-nan", points=points_bin(nan))
    # The image's name runs to the end of the file: no terminating NUL.
    model("10-name-without-nul", images=images_bin(IMAGES)[: 8 + 4 + 56 + 4] + b"a" * 80)
    inf = [(1, (1, 0, 0, 0), (0, float("inf"), 0), 1, b"a.png", IMAGES[0][5])]
    model("11-pose-inf", images=images_bin(inf))


# --- PLY, STL -------------------------------------------------------------------------

def ply_binary(header_lines, body):
    return ("ply\nformat binary_little_endian 1.0\n" + "".join(l + "\n" for l in header_lines)
            + "end_header\n").encode() + body


XYZ = ["property float x", "property float y", "property float z"]


def plys():
    three = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
    write("fused-ply/03-vertex-count-huge/fused.ply",
          ply_binary(["element vertex 1000000000000"] + XYZ, three))
    write("fused-ply/04-binary-truncated/fused.ply",
          ply_binary(["element vertex 3"] + XYZ, three[:30]))
    write("fused-ply/05-binary-nan/fused.ply",
          ply_binary(["element vertex 3"] + XYZ, struct.pack("<9f", 0, 0, 0, float("nan"), 0, 0, 0, 1, 0)))
    write("fused-ply/13-list-count-huge/fused.ply",
          ply_binary(["element vertex 1"] + XYZ + ["property list uint uchar extra"],
                     struct.pack("<3fI", 0, 0, 0, 0xFFFFFFFF)))

    face = struct.pack("<B3i", 3, 0, 1, 2)
    tri = ["element vertex 3"] + XYZ + ["element face 1", "property list uchar int vertex_indices"]
    write("mesh-ply/03-vertex-count-huge/in/mesh.ply",
          ply_binary(["element vertex 1000000000000"] + XYZ + tri[4:], three + face))
    write("mesh-ply/04-empty-element-count-huge/in/mesh.ply",
          ply_binary(["element note 1000000000000"] + tri, three + face))
    write("mesh-ply/05-binary-truncated/in/mesh.ply", ply_binary(tri, (three + face)[:40]))
    write("mesh-ply/06-binary-nan/in/mesh.ply",
          ply_binary(tri, struct.pack("<9f", 0, 0, 0, 1, float("nan"), 0, 0, 1, 0) + face))
    write("mesh-ply/09-list-length-huge/in/mesh.ply",
          ply_binary(tri[:4] + ["element face 1", "property list int int vertex_indices"],
                     three + struct.pack("<i3i", 1 << 30, 0, 1, 2)))
    # A big-endian header on a little-endian body: read as big endian, the indices are huge.
    write("mesh-ply/10-big-endian/in/mesh.ply",
          ply_binary(tri, three + face).replace(b"binary_little_endian", b"binary_big_endian"))

    def big(body, eol="\n"):
        header = "ply\nformat binary_big_endian 1.0\n" + "".join(l + "\n" for l in tri) + "end_header\n"
        return header.replace("\n", eol).encode() + body

    big_three = struct.pack(">9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
    big_face = struct.pack(">B3i", 3, 0, 1, 2)
    write("mesh-ply/18-big-endian-nan/in/mesh.ply",
          big(struct.pack(">9f", 0, 0, 0, 1, float("nan"), 0, 0, 1, 0) + big_face))
    write("mesh-ply/19-crlf-header-truncated/in/mesh.ply",
          big((big_three + big_face)[:40], eol="\r\n"))

    def stl(triangles, count=None, header=b"binary stl"):
        out = header.ljust(80, b"\0") + struct.pack("<I", len(triangles) if count is None else count)
        for t in triangles:
            out += struct.pack("<12fH", 0, 0, 1, *t, 0)
        return out

    t = (0, 0, 0, 1, 0, 0, 0, 1, 0)
    write("mesh-stl/02-binary-count-huge/in/mesh.stl", stl([t], count=1000000000))
    write("mesh-stl/03-binary-nan/in/mesh.stl", stl([(0, 0, 0, float("nan"), 0, 0, 0, 1, 0)]))
    write("mesh-stl/04-binary-truncated/in/mesh.stl", stl([t, t])[:150])
    write("mesh-stl/05-binary-solid-header-wrong-count/in/mesh.stl",
          stl([t], count=7, header=b"solid made by a CAD tool"))
    write("mesh-stl/06-binary-inf/in/mesh.stl", stl([(0, 0, 0, 1, 0, 0, 0, float("inf"), 0)]))


def point_clouds():
    header = ("ply\nformat binary_little_endian 1.0\ncomment dragflow point cloud\n"
              "element vertex %d\nproperty double x\nproperty double y\nproperty double z\n"
              "end_header\n")
    write("pointcloud/01-count-huge/cloud/points.ply", (header % (1 << 60)).encode())
    body = struct.pack("<6d", 0, 0, 0, 1, 0, 0)
    write("pointcloud/02-truncated/cloud/points.ply", (header % 2).encode() + body[:40])
    write("pointcloud/03-nan/cloud/points.ply",
          (header % 2).encode() + struct.pack("<6d", 0, 0, 0, float("nan"), 0, 0))
    write("pointcloud/05-count-differs/cloud/points.ply", (header % 2).encode() + body)
    write("pointcloud/06-cloud-json-missing/cloud/points.ply", (header % 2).encode() + body)
    write("pointcloud/07-cloud-json-invalid/cloud/points.ply", (header % 2).encode() + body)
    write("pointcloud/08-header-not-text/cloud/points.ply",
          b"ply\nformat binary_little_endian 1.0\n\xff\xfe\nend_header\n" + body)


def main():
    images()
    videos()
    frame_images()
    sequences()
    colmap_binary()
    plys()
    point_clouds()
    print("wrote the binary files under", ROOT, file=sys.stderr)


if __name__ == "__main__":
    main()
