#!/usr/bin/env python3
"""Time to equal error, derma against Mitsuba 3, on the forearm patch with a rough surface.

usage: mitsuba_compare.py DIR   (the directory bench/peers/run_mitsuba fills)

Reads DIR/ref.exr (derma's converged reference: many PPM passes, its own seed), DIR/derma-P.exr
with DIR/derma-P.json (derma renders of P passes, another seed, and their wall times),
DIR/white.exr (Mitsuba's white Lambertian plane under the same light and camera) and
DIR/mitsuba-S.exr with DIR/mitsuba-S.json (Mitsuba at S samples per pixel).

Luminance Y = 0.2126 R + 0.7152 G + 0.0722 B of the linear sRGB images. derma scales its images
so a white Lambertian plane at the patch centre has Y = 1; Mitsuba's are divided by its white
plane's Y at the centre (mean of the 4 × 4 central pixels), which puts both in the same units
whatever each renderer's spectral-to-RGB convention. RMSE over all pixels against the
reference, relative to the reference's mean Y.

Mitsuba's time to reach each derma RMSE is extrapolated from its longest run two ways: as an
unbiased estimator whose variance falls as 1/t (RMSE ∝ t^-1/2: the least time it could need,
ignoring any difference between the two scenes), and with the exponent fitted through its runs
(its fireflies make the error fall more slowly than t^-1/2 over the measured range). The ratio
reported is the smaller, 1/t one. Writes DIR/compare.json and prints a Markdown table.
"""
import glob
import json
import os
import re
import sys

import numpy as np
import mitsuba as mi

mi.set_variant("scalar_rgb")


def lum(path):
    a = np.array(mi.Bitmap(path), dtype=np.float64)
    return 0.2126 * a[..., 0] + 0.7152 * a[..., 1] + 0.0722 * a[..., 2]


def runs(d, prefix):
    out = []
    for p in glob.glob(os.path.join(d, f"{prefix}-*.exr")):
        k = int(re.search(rf"{prefix}-(\d+)\.exr$", p).group(1))
        meta = json.load(open(p[:-4] + ".json"))
        out.append((k, p, meta))
    return sorted(out)


def main():
    d = sys.argv[1]
    ref = lum(os.path.join(d, "ref.exr"))
    mean_ref = float(ref.mean())
    white = lum(os.path.join(d, "white.exr"))
    h, w = white.shape
    y_white = float(white[h // 2 - 2:h // 2 + 2, w // 2 - 2:w // 2 + 2].mean())
    rmse = lambda img: float(np.sqrt(((img - ref) ** 2).mean()))

    derma_rows = []
    for passes, p, meta in runs(d, "derma"):
        img = lum(p)
        derma_rows.append({"passes": passes, "seconds": meta["seconds"], "mean_y": float(img.mean()),
                           "rmse": rmse(img), "relative_rmse": rmse(img) / mean_ref})
    mits_rows = []
    for spp, p, meta in runs(d, "mitsuba"):
        img = lum(p) / y_white
        bad = int((~np.isfinite(img)).sum())
        img = np.where(np.isfinite(img), img, 0.0)
        mits_rows.append({"spp": spp, "seconds": meta["render_seconds"], "mean_y": float(img.mean()),
                          "rmse": rmse(img), "relative_rmse": rmse(img) / mean_ref,
                          "non_finite_pixels": bad,
                          "zero_pixel_fraction": float((img == 0).mean())})
    # Power law RMSE = A t^-k through Mitsuba's runs, and the 1/√t law from its longest run.
    t = np.array([r["seconds"] for r in mits_rows])
    e = np.array([r["rmse"] for r in mits_rows])
    k = float(-np.polyfit(np.log(t), np.log(e), 1)[0]) if len(t) > 1 else 0.5
    last = max(mits_rows, key=lambda r: r["seconds"])
    for r in derma_rows:
        f = last["rmse"] / r["rmse"]
        r["mitsuba_seconds_sqrt_law"] = float(last["seconds"] * f ** 2)
        r["mitsuba_seconds_fitted_law"] = float(last["seconds"] * f ** (1 / k)) if k > 0 else None
        r["time_ratio"] = r["mitsuba_seconds_sqrt_law"] / r["seconds"]
    res = {"reference_mean_y": mean_ref, "mitsuba_white_centre_y": y_white,
           "mitsuba_fitted_exponent": k,
           "derma": derma_rows, "mitsuba": mits_rows}
    json.dump(res, open(os.path.join(d, "compare.json"), "w"), indent=1)

    print(f"reference: derma, mean Y {mean_ref:.4f}; Mitsuba's white plane centre {y_white:.4g}; "
          f"Mitsuba's RMSE falls as t^-{k:.2f} over its runs")
    print()
    print("| renderer | passes / spp | wall [s] | mean Y | RMSE vs reference | relative | "
          "Mitsuba's time to this RMSE [s], 1/t law / fitted | ratio (1/t law) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in derma_rows:
        fit = r["mitsuba_seconds_fitted_law"]
        print(f'| derma PPM | {r["passes"]} | {r["seconds"]:.1f} | {r["mean_y"]:.4f} | '
              f'{r["rmse"]:.4f} | {r["relative_rmse"]:.3f} | {r["mitsuba_seconds_sqrt_law"]:.3g} / '
              f'{fit:.3g} | {r["time_ratio"]:.3g}× |')
    for r in mits_rows:
        print(f'| Mitsuba volpath | {r["spp"]} spp | {r["seconds"]:.1f} | {r["mean_y"]:.4f} | '
              f'{r["rmse"]:.4f} | {r["relative_rmse"]:.3f} | – | – |')
    print(f'\nMitsuba pixels not finite (set to 0): '
          f'{", ".join(str(r["non_finite_pixels"]) for r in mits_rows)}')


if __name__ == "__main__":
    main()
