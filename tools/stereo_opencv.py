#!/usr/bin/env python3
"""Cross-check `walkvision vision disparity` against OpenCV's StereoSGBM.

For every pair directory (Middlebury 2014 layout: im0.png, im1.png, disp0GT.pfm,
mask0nocc.png optional, calib.txt optional) it runs OpenCV StereoSGBM and our command with
the same number of disparities, computes bad-2px (|d - d_gt| > 2, invalid counted as bad)
on the non-occluded pixels with valid ground truth with the same code for both, and times
the two alternately in one run: SGBM single-threaded (cv2.setNumThreads(1)) against our
SGM's own timing (`sgm_ms` in disparity.json, image I/O excluded) with --bands 1 (one
thread) and --bands 2 (two threads).

  pip install opencv-python-headless numpy
  cargo run --release -p walkvision-vision --example synth_pairs -- out/synth 4
  python3 tools/stereo_opencv.py --bin target/release/walkvision out/synth/pair*
  python3 tools/stereo_opencv.py --bin target/release/examples/disparity --calls 5 out/synth/pair*

SGBM settings (documented choice): blockSize 5, P1 = 8*3*5^2, P2 = 32*3*5^2 (OpenCV's
recommended values for 3-channel input), disp12MaxDiff 1, uniquenessRatio 10,
speckleWindowSize 100, speckleRange 2, mode SGBM (5 paths) or --mode hh (8 paths).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np


def read_pfm(path):
    with open(path, "rb") as f:
        magic = f.readline().strip()
        channels = 3 if magic == b"PF" else 1
        dims = f.readline().split()
        while len(dims) < 2:
            dims += f.readline().split()
        w, h = int(dims[0]), int(dims[1])
        scale = float(f.readline().strip())
        data = np.frombuffer(f.read(w * h * channels * 4), dtype="<f4" if scale < 0 else ">f4")
    data = data.reshape(h, w, channels)[:, :, 0]
    return np.flipud(data).astype(np.float32)


def bad2(disp, gt, mask):
    valid_gt = np.isfinite(gt) & (gt < 1e9)
    if mask is not None:
        valid_gt &= mask == 255
    d = disp[valid_gt]
    g = gt[valid_gt]
    bad = ~np.isfinite(d) | (np.abs(d - g) > 2.0)
    return 100.0 * bad.mean(), 100.0 * (~np.isfinite(d)).mean(), int(valid_gt.sum())


def sgbm(im0, im1, ndisp, block, mode):
    nd = ((ndisp + 15) // 16) * 16
    m = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=nd, blockSize=block,
        P1=8 * 3 * block * block, P2=32 * 3 * block * block,
        disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_HH if mode == "hh" else cv2.STEREO_SGBM_MODE_SGBM)
    t0 = time.perf_counter()
    raw = m.compute(im0, im1)
    ms = 1e3 * (time.perf_counter() - t0)
    d = raw.astype(np.float32) / 16.0
    d[raw < 0] = np.inf
    return d, ms


def ours(binary, pair, ndisp, bands, out, calls):
    # The walkvision binary takes `vision disparity ...`; the crate's `disparity` example the
    # same arguments without the subcommand.
    prefix = [] if os.path.basename(binary).startswith("disparity") else ["vision", "disparity"]
    cmd = [binary] + prefix + [ os.path.join(pair, "im0.png"), os.path.join(pair, "im1.png"),
           "--max-disp", str(ndisp), "--out", out, "--bands", str(bands)]
    if calls > 1:
        cmd += ["--repeat", str(calls)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = 1e3 * (time.perf_counter() - t0)
    rep = json.load(open(os.path.join(out, "disparity.json")))
    return read_pfm(os.path.join(out, "disparity.pfm")), rep["sgm_ms"], rep.get("min_ms", rep["sgm_ms"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pairs", nargs="+")
    ap.add_argument("--bin", default="target/release/walkvision")
    ap.add_argument("--max-disp", type=int, default=None, help="default: calib.txt ndisp, else 128")
    ap.add_argument("--block", type=int, default=5)
    ap.add_argument("--mode", choices=["sgbm", "hh"], default="sgbm")
    ap.add_argument("--rounds", type=int, default=5, help="alternating timing rounds per pair")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--calls", type=int, default=1,
                    help="calls per round of each side: ours in one process (the disparity "
                         "example's --repeat; sgm_ms is then its median call, the steady state "
                         "of a matcher reused frame after frame), SGBM's in this one; the "
                         "medians of the rounds' medians and the fastest calls are reported")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    results = []
    for pair in a.pairs:
        im0 = cv2.imread(os.path.join(pair, "im0.png"), cv2.IMREAD_COLOR)
        im1 = cv2.imread(os.path.join(pair, "im1.png"), cv2.IMREAD_COLOR)
        if im0 is None or im1 is None:
            sys.exit(f"{pair}: cannot read im0.png/im1.png")
        gt = read_pfm(os.path.join(pair, "disp0GT.pfm"))
        mp = os.path.join(pair, "mask0nocc.png")
        mask = cv2.imread(mp, cv2.IMREAD_GRAYSCALE) if os.path.exists(mp) else None
        nd = a.max_disp
        cp = os.path.join(pair, "calib.txt")
        if nd is None and os.path.exists(cp):
            for line in open(cp):
                if line.startswith("ndisp="):
                    nd = int(float(line.split("=")[1]))
        nd = nd or 128
        t_cv, t_1, t_2, m_1, mn_cv = [], [], [], [], []
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(a.rounds):
                # As many SGBM calls per round as ours (--calls): the median and the
                # fastest call of each side from the same number of calls.
                calls = [sgbm(im0, im1, nd, a.block, a.mode) for _ in range(a.calls)]
                d_cv = calls[0][0]
                t_cv.append(float(np.median([c[1] for c in calls])))
                mn_cv.append(min(c[1] for c in calls))
                d_us, ms1, min1 = ours(a.bin, pair, nd, 1, tmp, a.calls)
                t_1.append(ms1)
                m_1.append(min1)
                _, ms2, _ = ours(a.bin, pair, nd, 2, os.path.join(tmp, "b2"), a.calls)
                t_2.append(ms2)
        b_cv, i_cv, n = bad2(d_cv, gt, mask)
        b_us, i_us, _ = bad2(d_us, gt, mask)
        # SGBM leaves the left max-disp columns invalid by design; the same figure without them.
        cut = np.zeros_like(gt, dtype=bool)
        cut[:, :nd] = True
        gt_c = gt.copy()
        gt_c[cut] = np.inf
        b_cv_c, _, _ = bad2(d_cv, gt_c, mask)
        b_us_c, _, _ = bad2(d_us, gt_c, mask)
        r = dict(pair=pair, size=f"{im0.shape[1]}x{im0.shape[0]}", ndisp=nd, n_pixels=n,
                 bad2_ours=b_us, invalid_ours=i_us, bad2_sgbm=b_cv, invalid_sgbm=i_cv,
                 bad2_ours_without_left_band=b_us_c, bad2_sgbm_without_left_band=b_cv_c,
                 sgbm_ms_1thread=float(np.median(t_cv)), ours_ms_1thread=float(np.median(t_1)),
                 ours_ms_2threads=float(np.median(t_2)),
                 sgbm_ms_1thread_min=float(np.min(mn_cv)), ours_ms_1thread_min=float(np.min(m_1)))
        results.append(r)
        print(f"{pair} {r['size']} ndisp {nd}: bad-2px ours {b_us:.2f} % (invalid {i_us:.2f} %), "
              f"SGBM({a.mode}, block {a.block}) {b_cv:.2f} % (invalid {i_cv:.2f} %); "
              f"without the left {nd} columns: ours {b_us_c:.2f} %, SGBM {b_cv_c:.2f} %; "
              f"median ms: SGBM 1 thread {r['sgbm_ms_1thread']:.1f}, ours 1 thread {r['ours_ms_1thread']:.1f} "
              f"({r['ours_ms_1thread'] / r['sgbm_ms_1thread']:.2f}x), ours 2 threads {r['ours_ms_2threads']:.1f}; "
              f"fastest calls: SGBM {r['sgbm_ms_1thread_min']:.1f}, ours {r['ours_ms_1thread_min']:.1f} "
              f"({r['ours_ms_1thread_min'] / r['sgbm_ms_1thread_min']:.2f}x)")
    if a.json:
        json.dump(results, open(a.json, "w"), indent=2)


if __name__ == "__main__":
    main()
