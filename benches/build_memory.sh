#!/usr/bin/env bash
# Peak memory of `priormap build` against the number of scans over the same streets: the
# simulated mapping walk once round the junction and ten times round it (every 5th sweep,
# 2 Hz), each built with the defaults. A build's memory should grow with the map's area, not
# with the scans: the ratio printed last should stay near 1, far from 10.
#
#     cargo build --release && benches/build_memory.sh [LAPS]
#
# PRIORMAP_BIN names another build to measure (an older commit's, say).
set -euo pipefail
cd "$(dirname "$0")/.."
PRIORMAP=${PRIORMAP_BIN:-target/release/priormap}
LAPS=${1:-10}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$PRIORMAP" simulate scene --out "$work/scene" 2>/dev/null
for laps in 1 "$LAPS"; do
    "$PRIORMAP" simulate lidar-walk --scene "$work/scene" --out "$work/walk$laps" \
        --keep-every 5 --laps "$laps" 2>/dev/null
    "$PRIORMAP" build "$work/walk$laps/scans" --out "$work/map$laps" --json \
        --poses-out "$work/est$laps.tum" > "$work/summary$laps.json" 2>/dev/null
    # A memory figure counts only from a build that is right: its ATE against the truth.
    "$PRIORMAP" eval --gt "$work/walk$laps/poses.tum" --est "$work/est$laps.tum" --align \
        --json > "$work/ate$laps.json"
    rm -rf "$work/walk$laps/scans" "$work/map$laps"
done
python3 - "$work" "$LAPS" <<'PY'
import json, sys
work, laps = sys.argv[1], sys.argv[2]
one = json.load(open(f"{work}/summary1.json"))
many = json.load(open(f"{work}/summary{laps}.json"))
for name, s, n in (("1 lap", one, 1), (f"{laps} laps", many, laps)):
    ate = json.load(open(f"{work}/ate{n}.json"))["ate"]
    print(f"{name}: {s['scans']} scans, {s['points']} map points, {s['keyframes']} keyframes, "
          f"{s['loop_closures']} loop closures, peak RSS {s['peak_rss_mb']:.0f} MB, "
          f"odometry {s['scans_per_s']:.1f} scans/s, ATE rmse {ate['rmse_m'] * 100:.1f} cm")
print(f"scans x{many['scans'] / one['scans']:.1f}, map points x{many['points'] / one['points']:.2f}, "
      f"peak RSS x{many['peak_rss_mb'] / one['peak_rss_mb']:.2f}")
PY
