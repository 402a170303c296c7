"""The geometry benchmark's peer: the same cleanup and Poisson reconstruction in Open3D.

Reads fused.ply (COLMAP's dense cloud), then: colour threshold (luma < 40 removed),
largest cluster (DBSCAN with min_points = 1, eps = 4 × the median neighbour spacing,
i.e. connected components as dragflow's), statistical outlier removal (20 neighbours,
2 σ), voxel down-sampling (1.5 × the median spacing), normals from 20 neighbours
oriented by the cloud's own, screened Poisson at the given depth. Prints one JSON
object: seconds per step, point counts, and the mesh in metres (1 / scale).

    python open3d_geometry.py fused.ply SCALE DEPTH [--no-cluster]
"""

import json
import resource
import sys
import time

import numpy as np
import open3d as o3d


def main():
    path, scale, depth = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    do_cluster = "--no-cluster" not in sys.argv
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    t = {}
    n = {}
    t0 = time.perf_counter()
    pcd = o3d.io.read_point_cloud(path)
    t["read"] = time.perf_counter() - t0
    n["read"] = len(pcd.points)

    t0 = time.perf_counter()
    c = np.asarray(pcd.colors) * 255.0
    luma = c @ np.array([0.299, 0.587, 0.114])
    pcd = pcd.select_by_index(np.flatnonzero(luma >= 40.0))
    t["dark"] = time.perf_counter() - t0
    n["dark"] = len(pcd.points)

    t0 = time.perf_counter()
    spacing = float(np.median(np.asarray(pcd.compute_nearest_neighbor_distance())))
    t["spacing"] = time.perf_counter() - t0
    if do_cluster:
        t0 = time.perf_counter()
        labels = np.asarray(pcd.cluster_dbscan(eps=4.0 * spacing, min_points=1))
        biggest = np.bincount(labels[labels >= 0]).argmax()
        pcd = pcd.select_by_index(np.flatnonzero(labels == biggest))
        t["cluster"] = time.perf_counter() - t0
        n["cluster"] = len(pcd.points)

    t0 = time.perf_counter()
    pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=20, std_ratio=2.0)
    t["outliers"] = time.perf_counter() - t0
    n["outliers"] = len(pcd.points)

    t0 = time.perf_counter()
    spacing2 = float(np.median(np.asarray(pcd.compute_nearest_neighbor_distance())))
    pcd = pcd.voxel_down_sample(1.5 * spacing2)
    t["voxel"] = time.perf_counter() - t0
    n["voxel"] = len(pcd.points)

    t0 = time.perf_counter()
    # With normals present, Open3D orients the estimates to agree with them.
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=20))
    t["normals"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=depth, scale=1.2)
    t["poisson"] = time.perf_counter() - t0
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    m_per_unit = 1.0 / scale
    v = np.asarray(mesh.vertices) * m_per_unit
    f = np.asarray(mesh.triangles)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    # Area and divergence-theorem volume with numpy: Open3D's get_volume() first runs
    # is_watertight(), whose self-intersection test is quadratic (minutes here).
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    out = {
        "open3d": o3d.__version__,
        "seconds": t,
        "points": n,
        "cleanup_s": sum(v for k, v in t.items() if k not in ("poisson", "read")),
        "poisson_s": t["poisson"],
        "mesh_vertices": len(mesh.vertices),
        "mesh_faces": len(mesh.triangles),
        "edge_manifold_closed": bool(mesh.is_edge_manifold(allow_boundary_edges=False)),
        "area_m2": float(area),
        "volume_m3": float(volume),
        # Max RSS of the whole script (KB on Linux), and how much the Poisson step
        # raised it: a lower bound of the step's own peak.
        "peak_rss_mb": rss_after / 1024,
        "poisson_rss_growth_mb": (rss_after - rss_before) / 1024,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
