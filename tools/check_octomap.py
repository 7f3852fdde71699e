#!/usr/bin/env python3
"""Cross-checks of the world crate against OctoMap's own library (octomap-python binding).

Setup (once):  python3 -m venv .venv && .venv/bin/pip install octomap-python numpy

  check_octomap.py read MAP.bt [--ply OCCUPIED.ply]
      Reads our .bt with OctoMap, prints resolution, node count, occupied/free leaf voxel
      counts and the bounding box; with --ply (an ASCII PLY of occupied voxel centres, as
      written by `world::write_ply` / `walkvision map build --ply`), checks that OctoMap's
      occupied voxel set equals the PLY's exactly. Exit status 1 on any mismatch.

  check_octomap.py rate [--out DIR] [--repeats N]
      Runs `cargo run --release -p walkvision-world --example insert_rate` (our insertion of a
      640x480 room frame at 2.5 cm, max range 4 m), then inserts the same cloud with OctoMap's
      insertPointCloud at the same resolution and range in the same run, and prints both rates,
      their ratio, and how far the two maps agree (occupied and free voxel sets).
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import octomap


def leaf_voxels(tree):
    """Occupied and free voxel key sets (pruned leaves expanded), keys as OctoMap's uint16."""
    res = tree.getResolution()
    occ, free = set(), set()
    for it in tree.begin_leafs():
        size = it.getSize()
        n = int(round(size / res))
        c = np.asarray(it.getCoordinate(), dtype=float)
        lo = c - size / 2.0
        k0 = [int(np.floor(v / res + 0.5)) + 32768 for v in lo]
        target = occ if tree.isNodeOccupied(it) else free
        for dz in range(n):
            for dy in range(n):
                for dx in range(n):
                    target.add((k0[0] + dx, k0[1] + dy, k0[2] + dz))
    return occ, free


def read_ply_keys(path, res):
    keys = set()
    with open(path, "rb") as f:
        header = []
        while True:
            line = f.readline().decode("ascii").strip()
            header.append(line)
            if line == "end_header":
                break
        if "format ascii 1.0" not in header:
            sys.exit(f"{path}: only ASCII PLY is compared")
        for line in f:
            x, y, z = (float(v) for v in line.split()[:3])
            keys.add(tuple(int(np.floor(v / res)) + 32768 for v in (x, y, z)))
    return keys


def cmd_read(args):
    tree = octomap.OcTree(0.1)
    if not tree.readBinary(args.map.encode()):
        sys.exit(f"OctoMap could not read {args.map}")
    occ, free = leaf_voxels(tree)
    res = tree.getResolution()
    print(f"OctoMap read {args.map}: tree type {tree.getTreeType()}, resolution {res} m, "
          f"{tree.size()} nodes, {tree.getNumLeafNodes()} leaves")
    print(f"occupied voxels {len(occ)}, free voxels {len(free)}")
    if occ:
        a = np.array(sorted(occ), dtype=float)
        lo = (a.min(axis=0) - 32768) * res
        hi = (a.max(axis=0) - 32768 + 1) * res
        print(f"occupied bounding box [{lo[0]:.3f}, {lo[1]:.3f}, {lo[2]:.3f}] - "
              f"[{hi[0]:.3f}, {hi[1]:.3f}, {hi[2]:.3f}] m")
    if args.ply:
        ours = read_ply_keys(args.ply, res)
        only_octomap = len(occ - ours)
        only_ply = len(ours - occ)
        print(f"PLY {args.ply}: {len(ours)} occupied voxels; only in OctoMap's reading "
              f"{only_octomap}, only in the PLY {only_ply}")
        if only_octomap or only_ply:
            print("MISMATCH")
            return 1
        print("occupied voxel sets identical")
    return 0


def cmd_rate(args):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = os.path.abspath(args.out)
    cmd = ["cargo", "run", "--quiet", "--release", "-p", "walkvision-world", "--example",
           "insert_rate", "--", out, str(args.repeats)]
    ours = json.loads(subprocess.run(cmd, cwd=root, check=True, capture_output=True,
                                     text=True).stdout.strip().splitlines()[-1])
    raw = np.fromfile(os.path.join(out, "cloud.bin"), dtype="<f8").reshape(-1, 3)
    origin, cloud = raw[0].copy(), np.ascontiguousarray(raw[1:])
    times = []
    tree = None
    for _ in range(max(3, args.repeats // 4)):
        tree = octomap.OcTree(0.025)
        t = time.perf_counter()
        tree.insertPointCloud(cloud, origin, maxrange=4.0)
        times.append(time.perf_counter() - t)
    times.sort()
    t_oct = times[len(times) // 2]
    oct_rate = len(cloud) / t_oct
    print(f"cloud: {len(cloud)} points (640x480 room frame, rays <= 4 m), resolution 0.025 m")
    print(f"ours   (rayon threads {ours['threads']}): point cloud {ours['cloud_s'] * 1e3:.1f} ms "
          f"= {ours['cloud_points_per_s'] / 1e6:.2f} Mpoints/s; depth image "
          f"{ours['depth_frame_s'] * 1e3:.1f} ms = {ours['depth_points_per_s'] / 1e6:.2f} Mpoints/s")
    print(f"OctoMap {octomap.__name__} insertPointCloud: {t_oct * 1e3:.1f} ms = "
          f"{oct_rate / 1e6:.3f} Mpoints/s (median of {len(times)})")
    print(f"ratio ours / OctoMap (point cloud): {ours['cloud_points_per_s'] / oct_rate:.1f}x")
    # Agreement of the two maps of the same cloud.
    o_occ, o_free = leaf_voxels(tree)
    ref = octomap.OcTree(0.1)
    ref.readBinary(os.path.join(out, "ours.bt").encode())
    w_occ, w_free = leaf_voxels(ref)
    def jac(a, b):
        return len(a & b) / max(1, len(a | b))
    print(f"occupied: OctoMap {len(o_occ)}, ours {len(w_occ)}, common {len(o_occ & w_occ)} "
          f"(Jaccard {jac(o_occ, w_occ):.4f}); free: OctoMap {len(o_free)}, ours {len(w_free)} "
          f"(Jaccard {jac(o_free, w_free):.4f})")
    return 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("read")
    r.add_argument("map")
    r.add_argument("--ply")
    q = sub.add_parser("rate")
    q.add_argument("--out", default="out/octomap_rate")
    q.add_argument("--repeats", type=int, default=20)
    args = p.parse_args()
    return cmd_read(args) if args.cmd == "read" else cmd_rate(args)


if __name__ == "__main__":
    sys.exit(main())
