#!/usr/bin/env python3
"""Map building side by side with KISS-ICP (PyPI `kiss-icp`) on a simulated walk, in the same
rounds: priormap's whole build (odometry, loop closures, pose graph, refinement, merge and tile
writing; scans read from disk) and KISS-ICP's odometry with its defaults (deskewing on) and
with deskewing off (scans read into memory first), one after the other in each round, so each ratio compares runs of the same
minute. Prints scans per second, ATE against the true poses (positions after a rigid
alignment) and the ratios (median over rounds, and from the fastest runs).

    priormap simulate scene --out S && priormap simulate lidar-walk --scene S --out W --keep-every 1 --max-scans 130
    python3 benches/compare_kiss.py W [ROUNDS]
"""
import glob, json, os, statistics, subprocess, sys, tempfile, time

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP

walk = sys.argv[1]
rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 3
PRIORMAP = os.environ.get("PRIORMAP_BIN") or os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "target", "release", "priormap")


def read_pcd(p):
    b = open(p, 'rb').read()
    i = b.index(b'DATA binary\n') + len('DATA binary\n')
    dt = np.dtype([('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('i', '<f4'), ('l', '<u4'),
                   ('t', '<i8'), ('r', '<u2')])
    a = np.frombuffer(b[i:], dtype=dt)
    return np.stack([a['x'], a['y'], a['z']], 1).astype(np.float64), a['t']


def ate(P, Q):
    mp, mq = P.mean(0), Q.mean(0)
    U, S, Vt = np.linalg.svd((P - mp).T @ (Q - mq))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ D @ U.T
    e = np.linalg.norm((R @ P.T).T + (mq - R @ mp) - Q, axis=1)
    return np.sqrt((e ** 2).mean()), e.max()


truth = np.loadtxt(walk + '/poses.tum')
data = [read_pcd(f) for f in sorted(glob.glob(walk + '/scans/*.pcd'))]
n = len(data)


def priormap():
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([PRIORMAP, "build", walk + "/scans", "--out", tmp + "/map",
                              "--poses-out", tmp + "/est.tum", "--json"],
                             check=True, capture_output=True, text=True).stdout
        est = np.loadtxt(tmp + "/est.tum")
    summary = json.loads(out)
    odometry_s.append(summary["odometry_s"])
    seconds = sum(s["seconds"] for s in summary["stages"])
    return seconds, ate(est[:, 1:4], truth[:len(est), 1:4])


def kiss(deskew):
    cfg = load_config(None)
    cfg.data.max_range = 100.0
    cfg.data.deskew = deskew
    odo, poses = KissICP(cfg), []
    t = time.perf_counter()
    for pts, ts in data:
        odo.register_frame(pts, ((ts - ts[0]) / 1e8).astype(np.float64))
        poses.append(odo.last_pose.copy())
    seconds = time.perf_counter() - t
    return seconds, ate(np.array([p[:3, 3] for p in poses]), truth[:n, 1:4])


runs = {"priormap build": [], "kiss-icp deskew off": [], "kiss-icp defaults (deskew)": []}
odometry_s = []
errors = {}
for r in range(rounds):
    for name, run in (("priormap build", priormap), ("kiss-icp deskew off", lambda: kiss(False)),
                      ("kiss-icp defaults (deskew)", lambda: kiss(True))):
        seconds, errors[name] = run()
        runs[name].append(seconds)
    print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in runs.items()),
          flush=True)
for name, t in runs.items():
    print(f"{name}: {n / statistics.median(t):.1f} scans/s median ({n / min(t):.1f} fastest); "
          f"ATE rmse {errors[name][0]:.4f} m, max {errors[name][1]:.4f} m")
ours = runs["priormap build"]
for name in ("kiss-icp defaults (deskew)", "kiss-icp deskew off"):
    per_round = statistics.median(k / o for k, o in zip(runs[name], ours))
    odometry = statistics.median(k / o for k, o in zip(runs[name], odometry_s))
    print(f"priormap whole build / {name} scans/s: {per_round:.2f} (median of rounds), "
          f"{min(runs[name]) / min(ours):.2f} (fastest runs); priormap's odometry alone "
          f"(loop closures and reading included): {odometry:.2f}")
