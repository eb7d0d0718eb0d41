#!/usr/bin/env python3
"""Side-by-side registration timing: priormap against small_gicp (and Open3D when it imports)
on the real Velodyne pair, same machine, same minute, same thread count, preprocessing
included and file reading excluded on both sides. Prints medians and ratios.

    pip install small_gicp open3d-cpu   # open3d-cpu needs Debian's libusb-1.0-0
    cargo build --release && python3 benches/compare.py [--threads 2] [--runs 5]
"""
import argparse, json, os, subprocess, statistics, sys, time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared/data/small_gicp/data"
# PRIORMAP_BIN names another build to compare (an older commit's, say).
PRIORMAP = Path(os.environ.get("PRIORMAP_BIN", ROOT / "target/release/priormap"))


def angle_deg(m):
    return float(np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1))))


def error(m, ref):
    d = np.linalg.inv(ref) @ m
    return float(np.linalg.norm(d[:3, 3])), angle_deg(d)


def ours(method, voxel, threads, runs):
    times, result = [], None
    for _ in range(runs):
        out = subprocess.run(
            [str(PRIORMAP), "register", str(DATA / "source.ply"), str(DATA / "target.ply"),
             "--method", method, "--voxel-size-m", str(voxel), "--json"],
            env={**os.environ, "RAYON_NUM_THREADS": str(threads)},
            check=True, capture_output=True, text=True).stdout
        result = json.loads(out)
        times.append(result["elapsed_s"])
    return statistics.median(times), np.array(result["target_from_source"])


def small_gicp_run(kind, voxel, threads, runs):
    import small_gicp
    src = np.asarray(small_gicp.read_ply(str(DATA / "source.ply")).points())[:, :3]
    tgt = np.asarray(small_gicp.read_ply(str(DATA / "target.ply")).points())[:, :3]
    times, r = [], None
    for _ in range(runs):
        t = time.perf_counter()
        r = small_gicp.align(tgt, src, registration_type=kind, downsampling_resolution=voxel,
                             max_correspondence_distance=1.0, num_threads=threads)
        times.append(time.perf_counter() - t)
    return statistics.median(times), r.T_target_source


def open3d_run(voxel, runs):
    import open3d as o3d
    src = o3d.io.read_point_cloud(str(DATA / "source.ply"))
    tgt = o3d.io.read_point_cloud(str(DATA / "target.ply"))
    times, r = [], None
    for _ in range(runs):
        t = time.perf_counter()
        s, d = src.voxel_down_sample(voxel), tgt.voxel_down_sample(voxel)
        for c in (s, d):
            c.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
        r = o3d.pipelines.registration.registration_icp(
            s, d, 1.0, np.eye(4),
            o3d.pipelines.registration.TransformationEstimationPointToPlane())
        times.append(time.perf_counter() - t)
    return statistics.median(times), np.asarray(r.transformation)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    if not DATA.exists():
        sys.exit(f"skipped: {DATA} is absent")
    ref = np.loadtxt(DATA / "T_target_source.txt")
    rows = []
    for voxel in (0.1, 0.25):
        t_ours, m_ours = ours("gicp", voxel, a.threads, a.runs)
        t_sg, m_sg = small_gicp_run("GICP", voxel, a.threads, a.runs)
        rows.append((f"GICP {voxel} m", t_ours, t_sg, "small_gicp", error(m_ours, ref), error(m_sg, ref)))
        try:
            t_o3, m_o3 = open3d_run(voxel, a.runs)
            t_pl, m_pl = ours("plane", voxel, a.threads, a.runs)
            rows.append((f"point-to-plane {voxel} m", t_pl, t_o3, "open3d", error(m_pl, ref), error(m_o3, ref)))
        except ImportError as e:
            print(f"open3d skipped: {e}")
    for name, t, tb, base, e, eb in rows:
        print(f"{name:24s} priormap {t*1e3:7.1f} ms ({e[0]*100:.1f} cm {e[1]:.3f}°)  "
              f"{base} {tb*1e3:7.1f} ms ({eb[0]*100:.1f} cm {eb[1]:.3f}°)  ratio {t/tb:.2f}")


if __name__ == "__main__":
    main()
