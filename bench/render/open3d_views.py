"""The view rendering benchmark's peer: dragflow's view bank rendered with Open3D.

For each of the N directions of the Fibonacci sphere (view i of N: z = 1 − (2i+1)/N,
r = √(1 − z²), φ = i·π(3 − √5), d = (r cos φ, r sin φ, z)) it casts one orthographic
ray per pixel centre of a RES × RES image through o3d.t.geometry.RaycastingScene and
keeps the pixels whose ray hits the mesh: the binary silhouette. The image frame is
render.views' own: look = −d, up = z (x when |look.z| ≥ 0.99), x = normalize(−up × look),
y = look × x; the centre is the mesh's centre of volume, R the largest vertex distance
from it, the pixel edge s = 2 · 1.04 · R / RES for every view, and pixel (i, j) (column,
row) has its centre at centre + (i + ½ − RES/2)·s·x + (j + ½ − RES/2)·s·y. The rays start
on the plane at 2R from the centre on the camera's side and run along −d.

Timed: building the scene (RaycastingScene, add_triangles, and Embree's BVH, which it
builds on the first query) and the whole loop over the N views (ray generation, the ray
query, the threshold into masks), both also reported apart; not reading the mesh. Rays
go to Open3D BATCH views at a time. Then the masks are compared with dragflow's
(BANK/masks/NNNNNN.png from `dragflow show PIPELINE views --out BANK`, 255 = inside),
and for the pixels that differ, the distance of their centre from the nearest projected
mesh edge. Prints one JSON object.

    python open3d_views.py MESH.ply BANK VIEWS RES [--reps R] [--threads T ...]
        [--batch B] [--cast-rays-check]

--threads: Open3D's nthreads for the ray queries, one timing per value (0 = automatic,
all cores); the first value's masks are the ones compared. The query is
test_occlusions (any hit on [0, ∞): the silhouette needs nothing more); with
--cast-rays-check, cast_rays (first hit, t_hit finite → inside) is timed once as well
on the first thread count and its masks checked against test_occlusions'.
"""

import argparse
import json
import os
import statistics
import time

import numpy as np
import open3d as o3d


def fibonacci(n):
    i = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def image_axes(look):
    up = np.array([0.0, 0.0, 1.0]) if abs(look[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(-up, look)
    x /= np.linalg.norm(x)
    y = np.cross(look, x)
    return x, y


def centre_of_volume(v, f):
    """Centre of volume of a closed mesh (divergence theorem over signed tetrahedra)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    total = vol6.sum()
    return ((a + b + c) * vol6[:, None]).sum(axis=0) / (4.0 * total), total / 6.0


def render(scene, dirs, res, s, dist, batch, nthreads, query):
    """Masks (N, res, res) of bool, row j = image y, column i = image x."""
    n = len(dirs)
    k = (np.arange(res, dtype=np.float64) + 0.5 - res / 2.0) * s
    # Pixel offsets, row-major: (j, i) → u = k[i] along x, w = k[j] along y.
    u = np.tile(k, res).astype(np.float32)
    w = np.repeat(k, res).astype(np.float32)
    masks = np.empty((n, res, res), dtype=bool)
    rays = np.empty((batch, res * res, 6), dtype=np.float32)
    axes = [image_axes(-d) for d in dirs]
    for start in range(0, n, batch):
        m = min(batch, n - start)
        for b in range(m):
            d = dirs[start + b]
            x, y = axes[start + b]
            r = rays[b]
            for c in range(3):
                np.multiply(u, np.float32(x[c]), out=r[:, c])
                r[:, c] += w * np.float32(y[c])
                r[:, c] += np.float32(dist * d[c])
                r[:, 3 + c] = -d[c]
        t = o3d.core.Tensor.from_numpy(rays[:m])
        if query == "occlusions":
            hit = scene.test_occlusions(t, nthreads=nthreads).numpy()
        else:
            hit = np.isfinite(scene.cast_rays(t, nthreads=nthreads)["t_hit"].numpy())
        masks[start:start + m] = hit.reshape(m, res, res)
    return masks


def read_png_mask(path):
    img = np.asarray(o3d.io.read_image(path))
    if img.ndim == 3:
        img = img[..., 0]
    return img > 127


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mesh")
    ap.add_argument("bank")
    ap.add_argument("views", type=int)
    ap.add_argument("res", type=int)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--cast-rays-check", action="store_true")
    a = ap.parse_args()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)

    t0 = time.perf_counter()
    legacy = o3d.io.read_triangle_mesh(a.mesh)
    v = np.asarray(legacy.vertices, dtype=np.float64)
    f = np.asarray(legacy.triangles, dtype=np.int64)
    read_s = time.perf_counter() - t0
    if len(f) == 0:
        raise SystemExit(f"{a.mesh}: no triangles read")
    centre, volume = centre_of_volume(v, f)
    radius = float(np.linalg.norm(v - centre, axis=1).max())
    s = 2.0 * 1.04 * radius / a.res
    bank = json.load(open(os.path.join(a.bank, "bank.json")))

    dirs = fibonacci(a.views)
    dist = 2.0 * radius
    vc = o3d.core.Tensor((v - centre).astype(np.float32))
    fc = o3d.core.Tensor(f.astype(np.uint32))
    one_ray = o3d.core.Tensor(np.array([[0, 0, dist, 0, 0, -1]], dtype=np.float32))

    def scene_of(nthreads):
        # The mesh is centred in float64 first, then handed to Embree in float32. Embree
        # builds its BVH on the first query: the one-ray query makes that part of the
        # scene's time, not of the loop's.
        scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
        scene.add_triangles(vc, fc)
        scene.test_occlusions(one_ray, nthreads=nthreads)
        return scene

    timings, scene_times, loop_times = {}, {}, {}
    masks = None
    for th in a.threads:
        ts, ss, ls = [], [], []
        for _ in range(a.reps if th == a.threads[0] else 1):
            t0 = time.perf_counter()
            scene = scene_of(th)
            t1 = time.perf_counter()
            m = render(scene, dirs, a.res, s, dist, a.batch, th, "occlusions")
            t2 = time.perf_counter()
            ts.append(t2 - t0)
            ss.append(t1 - t0)
            ls.append(t2 - t1)
        timings[str(th)], scene_times[str(th)], loop_times[str(th)] = ts, ss, ls
        if masks is None:
            masks = m
    out = {
        "open3d": o3d.__version__,
        "cpu_count": os.cpu_count(),
        "mesh_vertices": len(v),
        "mesh_faces": len(f),
        "views": a.views,
        "resolution_px": a.res,
        "batch_views": a.batch,
        "query": "test_occlusions",
        "read_s": read_s,
        "seconds": timings,
        "scene_s": scene_times,
        "loop_s": loop_times,
        "median_s": {k: statistics.median(t) for k, t in timings.items()},
        "views_per_s": {k: a.views / statistics.median(t) for k, t in timings.items()},
        "centre_m": centre.tolist(),
        "radius_m": radius,
        "volume_m3": float(volume),
        "centre_vs_dragflow_m": float(np.linalg.norm(centre - np.array(bank["centre_m"]))),
        "radius_vs_dragflow_rel": radius / bank["radius_m"] - 1.0,
    }
    if a.cast_rays_check:
        t0 = time.perf_counter()
        scene = scene_of(a.threads[0])
        mc = render(scene, dirs, a.res, s, dist, a.batch, a.threads[0], "cast")
        out["cast_rays_s"] = time.perf_counter() - t0
        out["cast_rays_views_per_s"] = a.views / out["cast_rays_s"]
        out["cast_rays_vs_occlusions_pixels"] = int((mc != masks).sum())

    # dragflow's masks.
    t0 = time.perf_counter()
    ours = np.empty_like(masks)
    for i in range(a.views):
        ours[i] = read_png_mask(os.path.join(a.bank, "masks", f"{i:06d}.png"))
    out["png_read_s"] = time.perf_counter() - t0
    n_df = ours.reshape(a.views, -1).sum(axis=1).astype(np.int64)
    n_o3 = masks.reshape(a.views, -1).sum(axis=1).astype(np.int64)
    xor = (ours != masks).reshape(a.views, -1).sum(axis=1).astype(np.int64)
    nz = n_df > 0
    rel = np.abs(n_df - n_o3)[nz] / n_df[nz]
    # How far the centre of each differing pixel is from the nearest projected mesh edge
    # (pixels; at most 200 pixels checked): ~1e-5 px is float32's reach at 128 px from the
    # centre, i.e. a centre on an edge up to Embree's precision.
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    vcen = v - centre
    diff_at = np.argwhere(ours != masks)[:200]
    edge_px = []
    for k, j, i in diff_at:
        x, y = image_axes(-dirs[k])
        p = np.stack([vcen @ x / s + a.res / 2.0, vcen @ y / s + a.res / 2.0], axis=1)
        pa, pb = p[edges[:, 0]], p[edges[:, 1]]
        q = np.array([i + 0.5, j + 0.5])
        ab = pb - pa
        t = np.clip(((q - pa) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-300), 0.0, 1.0)
        edge_px.append(float(np.linalg.norm(pa + t[:, None] * ab - q, axis=1).min()))
    out["masks"] = {
        "differing_checked": len(edge_px),
        "differing_max_edge_distance_px": max(edge_px) if edge_px else None,
        "differing_median_edge_distance_px": float(np.median(edge_px)) if edge_px else None,
        "differing_inside_dragflow": int(sum(ours[k, j, i] for k, j, i in diff_at)),
        "pixels_dragflow": int(n_df.sum()),
        "pixels_open3d": int(n_o3.sum()),
        "mean_abs_count_diff_rel": float(rel.mean()) if nz.any() else 0.0,
        "max_abs_count_diff_rel": float(rel.max()) if nz.any() else 0.0,
        "differing_pixels": int(xor.sum()),
        "differing_fraction_of_all": float(xor.sum() / masks.size),
        "differing_fraction_of_silhouette": float(xor.sum() / max(1, n_df.sum())),
        "views_identical": int((xor == 0).sum()),
        "max_differing_in_one_view": int(xor.max()),
        "worst_view": int(xor.argmax()),
        "empty_views_dragflow": int((~nz).sum()),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
