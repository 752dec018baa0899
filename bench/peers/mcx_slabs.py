#!/usr/bin/env python3
"""MCX-CL (pmcxcl 0.7.5 on PoCL, all cores) on the three peer slabs, for the figure of merit.

Each slab is a laterally cyclic voxel column (bc "cc_cc_": cyclic x and y, Fresnel at the z faces
with isreflect=1), one air voxel row above, a pencil beam along +z, the specular reflection taken
out of the launch weight (isspecular=1). The quantity is the absorbed fraction A = energyabs /
energytot (MCX's own energy tally; its diffuse-reflectance output `dref` came out empty for the
index-matched slabs in this set-up, so Rd is not compared). Runs `--repeat` times with different
seeds; σ is the spread of A over the runs, t the median wall time of one run (kernel build
included: what a user waits for), FOM = 1/(σ²·t). Writes JSON to --out (MCX prints to stdout).

usage: LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libstdc++.so.6 mcx_slabs.py --out F [--photons 1e6] [--repeat 5]
"""
import argparse
import json
import os
import sys
import time

import numpy as np

CASES = [(1.0, 9.0, 0.75, 1.0, 0.2), (1.0, 9.0, 0.75, 1.5, 0.2), (0.1, 10.0, 0.9, 1.0, 1.0)]


def run_case(pmcx, mua, mus, g, n, d, photons, seed):
    dz = 0.01  # mm per voxel
    nz = int(round(d / dz))
    nxy = 4
    vol = np.ones((nxy, nxy, nz + 1), dtype=np.uint8)
    vol[:, :, 0] = 0  # the air row above the slab: dref is saved there
    cfg = {
        "nphoton": int(photons), "vol": vol, "unitinmm": dz,
        "prop": [[0, 0, 1, 1], [mua, mus, g, n]],
        "tstart": 0, "tend": 1e-8, "tstep": 1e-8,
        "srcpos": [nxy / 2, nxy / 2, 0.999], "srcdir": [0, 0, 1], "issrcfrom0": 1,
        "isreflect": 1, "isspecular": 1, "issaveref": 1, "bc": "cc_cc_",
        "seed": seed, "autopilot": 1,
    }
    t = time.time()
    res = pmcx.run(cfg)
    wall = time.time() - t
    st = res["stat"]
    return float(st["energyabs"] / st["energytot"]), wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--photons", type=float, default=1e6)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    import pmcxcl as pmcx
    rows = []
    for (mua, mus, g, n, d) in CASES:
        rds, walls = [], []
        for r in range(a.repeat):
            rd, w = run_case(pmcx, mua, mus, g, n, d, a.photons, 1000 + r)
            rds.append(rd)
            walls.append(w)
        sd = float(np.std(rds, ddof=1))
        t = float(np.median(walls))
        rows.append({"mua_per_mm": mua, "mus_per_mm": mus, "g": g, "n": n, "thickness_mm": d,
                     "photons": int(a.photons), "absorbed": float(np.mean(rds)), "absorbed_sd_per_run": sd,
                     "seconds_per_run": t, "photons_per_s": a.photons / t,
                     "fom_per_s": 1.0 / (sd * sd * t) if sd > 0 else None, "absorbed_runs": rds})
        print(f"{mua} {mus} {g} {n} {d}: A {np.mean(rds):.5f} sd {sd:.2e} t {t:.2f} s", file=sys.stderr)
    with open(a.out, "w") as f:
        json.dump({"peer": "pmcxcl " + getattr(pmcx, "__version__", "?"), "threads": os.cpu_count(),
                   "photons": int(a.photons), "repeat": a.repeat, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
