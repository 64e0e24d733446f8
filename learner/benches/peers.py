#!/usr/bin/env python3
"""Run tiltscan-learn's feature benchmark and its peers (PCL's Debian `pcl-tools`, Open3D) on
the same points in one run, and print one Markdown table.

Needs: `apt-get install pcl-tools`, `pip install open3d-cpu` (which needs Debian's
`libusb-1.0-0`). Run from the workspace root:

    python3 learner/benches/peers.py [--workdir /tmp/tiltscan-peers] [--runs 3]

The points are 3DTK `scan000` (77,987 valid readings), which our benchmark converts to the
robot frame and writes as `scan000.pcd` (x y z, binary) together with our normals.
PCL times are the compute times the tools print themselves (file loading and saving
excluded); Open3D and our times exclude I/O too. The machine is shared, so each table also has
CPU times: ours measured per stage (all threads), PCL's estimated from its process's share of a
CPU. The whole comparison runs `--runs` times; the last table holds the medians.
"""

import argparse
import math
import resource
import statistics
import re
import subprocess
import sys
import time
from pathlib import Path


def children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(cmd, timeout=None):
    """Runs a command: (stdout+stderr, wall seconds, CPU seconds, timed_out)."""
    t, c = time.perf_counter(), children_cpu()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        return p.stdout + p.stderr, time.perf_counter() - t, children_cpu() - c, False
    except subprocess.TimeoutExpired as e:
        out = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        return out, time.perf_counter() - t, children_cpu() - c, True


def ours(workdir):
    """Our bench's rows: stage -> (wall ms, CPU ms)."""
    out, _, _, _ = run(["cargo", "bench", "-p", "tiltscan-learner", "--bench", "features",
                        "--", "--export", str(workdir)])
    rows = {}
    for line in out.splitlines():
        m = re.match(r"\|\s*(.+?)\s*\|\s*(\d+)\s*\|\s*([\d.]+)\s*\|\s*\d+\s*\|\s*([\d.]+)\s*\|",
                     line)
        if m:
            rows[m.group(1)] = (float(m.group(3)), float(m.group(4)))
    return out, rows


def pcl_tool(cmd, pattern, timeout=None):
    """(compute wall ms as the tool prints it, estimated compute CPU ms, output, timed out).

    The tool runs on one thread; its compute CPU time is estimated as the printed compute time
    times the share of a CPU the process got over its whole run (CPU time / wall time), since
    only the process's total CPU time can be read."""
    out, wall, cpu, timed_out = run(cmd, timeout)
    ms = None if timed_out else pcl_ms(out, pattern)
    share = cpu / wall if wall > 0 else 0.0
    return ms, (ms * share if ms is not None else None), out, timed_out


def load():
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def pcl_ms(out, pattern):
    """The first match of `pattern` on a line that is not the tool's file loading or saving."""
    for line in out.splitlines():
        if "Loading" in line or "Saving" in line:
            continue
        m = re.search(pattern, line)
        if m:
            return float(m.group(1))
    return None


def one_run(wd, spin_timeout):
    """One side-by-side run; returns stage -> {ours, ours_cpu, pcl, pcl_cpu, o3d}, notes."""
    bench_out, mine = ours(wd)
    print(bench_out)
    pcd = str(wd / "scan000.pcd")

    pcl, pcl_cpu = {}, {}
    pcl["normals"], pcl_cpu["normals"], _, _ = pcl_tool(
        ["pcl_normal_estimation", pcd, str(wd / "pcl_normals.pcd"), "-radius", "0.15"],
        r"Computed normals in ([\d.]+) ms")
    pcl["ransac"], pcl_cpu["ransac"], out, _ = pcl_tool(
        ["pcl_sac_segmentation_plane", pcd, str(wd / "pcl_plane.pcd"),
         "-thresh", "0.04", "-max_it", "1000"], r"\[done, ([\d.]+) ms, plane has")
    pcl_plane = re.search(r"plane has : (\d+) points", out)
    # The tool saves every cluster as its own file; run it in a scratch directory.
    cdir = wd / "clusters"
    cdir.mkdir(exist_ok=True)
    pcl["cluster"], pcl_cpu["cluster"], out, _ = pcl_tool(
        ["pcl_cluster_extraction", pcd, str(cdir / "c.pcd"),
         "-tolerance", "0.10", "-min", "1", "-max", "100000000"],
        r"\[done, ([\d.]+) ms : \d+ clusters\]")
    pcl_clusters = re.search(r"ms : (\d+) clusters", out)
    for f in cdir.glob("*.pcd"):
        f.unlink()
    # Support angle off (PCL skips a neighbour when |cos| < the value; 0 skips none): every
    # neighbour in the ball counts, as in ours.
    pcl["spin"], pcl_cpu["spin"], _, timed_out = pcl_tool(
        ["pcl_spin_estimation", str(wd / "pcl_normals.pcd"), str(wd / "pcl_spin.pcd"),
         "-radius", "0.2", "-width", "8", "-suppangle", "0"],
        r"\[done, ([\d.]+) ms : \d+ points\]", timeout=spin_timeout)
    pcl_spin_note = "timed out" if timed_out else ""

    import numpy as np
    import open3d as o3d

    o3 = {}
    cloud = o3d.io.read_point_cloud(pcd)
    t = time.perf_counter()
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(0.15))
    cloud.orient_normals_towards_camera_location(np.zeros(3))
    o3["normals"] = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    plane, inl = cloud.segment_plane(distance_threshold=0.04, ransac_n=3, num_iterations=1000,
                                     probability=1.0)
    o3["ransac"] = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    labels = np.asarray(cloud.cluster_dbscan(eps=0.10, min_points=1))
    o3["cluster"] = (time.perf_counter() - t) * 1e3

    # Our normals against Open3D's on the same points.
    theirs = np.asarray(cloud.normals)
    mine_n = np.loadtxt(wd / "normals.txt")
    ok = np.isfinite(mine_n).all(axis=1) & np.isfinite(theirs).all(axis=1) & (
        np.linalg.norm(theirs, axis=1) > 0.5)
    cos = np.clip(np.abs((mine_n[ok] * theirs[ok]).sum(axis=1)), 0.0, 1.0)
    ang = np.degrees(np.arccos(cos))
    cos_signed = np.clip((mine_n[ok] * theirs[ok]).sum(axis=1), -1.0, 1.0)
    flipped = float((cos_signed < 0).mean() * 100)

    stages = [
        ("RANSAC plane, 1000 iterations", "RANSAC plane, 1000 iterations", "ransac",
         f"PCL plane {pcl_plane.group(1) if pcl_plane else '?'} inliers, Open3D {len(inl)}"),
        ("single-linkage clustering, gap 0.10", "single-linkage clustering, gap 0.10", "cluster",
         f"PCL {pcl_clusters.group(1) if pcl_clusters else '?'} clusters, "
         f"Open3D {labels.max() + 1}"),
        ("normals, r = 0.15 m, all neighbours", "normals, r = 0.15 m, all neighbours", "normals",
         f"vs Open3D: median {np.median(ang):.3f}°, 95th pct {np.percentile(ang, 95):.2f}°, "
         f"{flipped:.1f} % oriented oppositely"),
        ("spin images, s = 0.2 m", "spin images type 1, s = 0.2 m, 8 x 8", "spin",
         "PCL: ball 0.2 m, 9 x 17 bins (width 8), bilinear, no support-angle filter; "
         "ours: cylinder s = 0.2 m, 8 x 8 " + pcl_spin_note),
    ]
    result = {}
    for label, key, peer, note in stages:
        m = mine.get(key, (None, None))
        result[label] = dict(ours=m[0], ours_cpu=m[1], pcl=pcl.get(peer),
                             pcl_cpu=pcl_cpu.get(peer), o3d=o3.get(peer), note=note)
    t2 = mine.get("spin images type 2, s = 0.2 m, 8 x 8", (None, None))
    result["spin images type 2 (ours only)"] = dict(ours=t2[0], ours_cpu=t2[1], pcl=None,
                                                    pcl_cpu=None, o3d=None, note="")
    pipe = [line for line in bench_out.splitlines() if "synthetic 1M" in line]
    return result, pipe


def fmt(v):
    return f"{v:.1f}" if v is not None else "n/a"


def ratio(a, b):
    return f"{b / a:.1f}×" if (a and b) else "n/a"


def table(results):
    """One Markdown table of the medians over the runs."""
    print("| stage (3DTK scan000, 77,987 points) | ours ms | PCL ms | Open3D ms | vs PCL | "
          "ours CPU ms | PCL CPU ms (est.) | vs PCL per CPU-s | notes |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for label in results[0]:
        def med(key):
            vals = [r[label][key] for r in results if r[label][key] is not None]
            return statistics.median(vals) if vals else None
        o, oc, p, pc, o3 = (med(k) for k in ("ours", "ours_cpu", "pcl", "pcl_cpu", "o3d"))
        print(f"| {label} | {fmt(o)} | {fmt(p)} | {fmt(o3)} | {ratio(o, p)} | {fmt(oc)} | "
              f"{fmt(pc)} | {ratio(oc, pc)} | {results[-1][label]['note']} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workdir", default="/tmp/tiltscan-peers")
    ap.add_argument("--spin-timeout", type=float, default=1200.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    wd = Path(args.workdir)
    wd.mkdir(parents=True, exist_ok=True)
    results, pipes, loads = [], [], []
    for k in range(args.runs):
        before = load()
        r, pipe = one_run(wd, args.spin_timeout)
        loads.append((before, load()))
        results.append(r)
        pipes += pipe
        print(f"run {k + 1}: load average {before} at the start, {loads[-1][1]} at the end")
        table([r])
        print()
    print(f"Medians of {args.runs} runs; load averages (1, 5, 15 min) at start / end of each: "
          + "; ".join(f"{a} / {b}" for a, b in loads))
    print()
    table(results)
    print()
    for line in pipes:
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
