#!/usr/bin/env python3
"""How flat the normals of flat surfaces are, in real and in simulated scans (a diagnostic aid,
not part of the tool; needs numpy and open3d: `pip install open3d`).

    python3 learner/examples/flat_patches.py fixtures/uos_3dtk_kurt3d/scan00?.3d
    target/release/tiltscan-learn segment demo-out/corpus --out /tmp/sim
    python3 learner/examples/flat_patches.py /tmp/sim/0000{00,05,10,15,20,25,30}.ply

Per file, the three largest RANSAC planes (2 cm, at least 3,000 points), 15 cm PCA normals on
each plane's points, and for up to 3,000 sampled points: the angle between the point's normal
and the plane's, and the mean angle between its normal and those within 10 cm (what the middle
row of a type 2 word at s 0.1 m averages). Printed by density (neighbours within 15 cm), so
that scanners of different resolution compare at equal density. Inputs: 3DTK `.3d` files
(centimetres, sensor at the origin) or the binary PLY that `tiltscan-learn segment --out`
writes (metres, sensor taken at 0.62 m above the origin for the range column).
"""
import sys

import numpy as np
import open3d as o3d


def load(path):
    if path.endswith(".3d"):
        a = np.loadtxt(path) / 100.0
        r = np.linalg.norm(a, axis=1)
        return a[(r > 0.2) & (r < 32.0)], np.zeros(3)
    data = open(path, "rb").read()
    h = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:h].decode().split("\n")
    n = int(next(l for l in header if l.startswith("element vertex")).split()[2])
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"),
                   ("nz", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1"), ("seg", "<i4"),
                   ("lab", "<i4")])
    v = np.frombuffer(data[h:h + n * dt.itemsize], dtype=dt)
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(float), np.array([0, 0, 0.62])


def main(paths):
    o3d.utility.random.seed(1)
    rows = []
    for path in paths:
        points, origin = load(path)
        rest = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        for _ in range(3):
            model, inliers = rest.segment_plane(0.02, 3, 2000)
            if len(inliers) < 3000:
                break
            q = np.asarray(rest.points)[inliers]
            rest = rest.select_by_index(inliers, invert=True)
            plane = np.array(model[:3]) / np.linalg.norm(model[:3])
            residual = np.std(q @ plane + model[3])
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(q))
            cloud.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(0.15))
            normals = np.asarray(cloud.normals)
            tree = o3d.geometry.KDTreeFlann(cloud)
            rng = np.random.default_rng(0)
            for i in rng.choice(len(q), min(3000, len(q)), replace=False):
                count, _, _ = tree.search_radius_vector_3d(q[i], 0.15)
                if count < 10:
                    continue
                off = np.degrees(np.arccos(min(1.0, abs(normals[i] @ plane))))
                _, near, _ = tree.search_radius_vector_3d(q[i], 0.10)
                mean = np.degrees(np.arccos(np.clip(np.abs(normals[near] @ normals[i]), 0, 1))).mean()
                rows.append((count, off, mean, np.linalg.norm(q[i] - origin), residual))
    rows = np.array(rows)
    print("plane residual std, median over points: %.4f m" % np.median(rows[:, 4]))
    for lo, hi in [(10, 40), (40, 80), (80, 160), (160, 320), (320, 640), (640, 100000)]:
        r = rows[(rows[:, 0] >= lo) & (rows[:, 0] < hi)]
        if len(r) < 30:
            continue
        print("neighbours %4d-%5d: %5d points, range %.1f m | normal off plane median %.2f deg, "
              "p90 %.2f | mean angle to 10 cm neighbours median %.2f deg, > 6.9 deg %.0f %%, "
              "> 13.8 deg %.1f %%" % (lo, hi, len(r), np.median(r[:, 3]), np.median(r[:, 1]),
                                       np.percentile(r[:, 1], 90), np.median(r[:, 2]),
                                       100 * (r[:, 2] > 6.92).mean(), 100 * (r[:, 2] > 13.85).mean()))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
