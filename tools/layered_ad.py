#!/usr/bin/env python3
"""Adding-doubling reference for a flat layered stack (iadpython 0.5.3).

Reads the stack `derma slab --site SITE --spectrum --stack-json STACK.json` traced, gives every
layer the common refractive index N (adding-doubling adds layers on one angular quadrature, so
it needs matched indices between layers; the ambient index above stays the stack's, usually 1),
and computes for normal collimated incidence, at the chosen wavelength bins:

  UR1  total reflectance (specular included)      UT1  total transmittance

by building each homogeneous layer's R/T matrices (`simple_layer_matrices`), adding them top to
bottom (`add_layers`), then adding the top and bottom boundaries (`add_slide_above/below`), and
integrating with `UX1_and_UXU`. The stack sits in air on both sides: iadpython integrates the
exitant flux only over the angles that escape into air (`nu_c` is taken against n = 1 whatever
n_below is), so a matched bottom would have its transmission under-counted (seen: 0.0083 against
Monte Carlo's 0.0118 for 6 mm of fat over n 1.4). Each value at 16 and 24 quadrature points (iadpython is unstable
at >= 32); their difference is the method's own error.

usage: layered_ad.py STACK.json OUT.json --n 1.4 --bins 4,14,24,...
"""
import argparse
import copy
import json
import sys

import iadpython as iad
import numpy as np


def stack_rt(layers, b, n, n_above, n_below, quad):
    """UR1, UT1 of `layers` at bin `b` with every layer's index set to `n`."""
    samples = []
    for l in layers:
        mua, mus, g, d = l["mua_per_mm"][b], l["mus_per_mm"][b], l["g"][b], l["thickness_mm"]
        s = iad.Sample(a=mus / (mua + mus), b=(mua + mus) * d, g=g, d=d, n=n,
                       n_above=n_above, n_below=n_below, quad_pts=quad)
        samples.append(s)
    s0 = samples[0]
    R, T = iad.simple_layer_matrices(s0)
    R02, R20, T02, T20 = R, R, T, T
    for s in samples[1:]:
        Rb, Tb = iad.simple_layer_matrices(s)
        R02, R20, T02, T20 = iad.add_layers(s0, R02, R20, T02, T20, Rb, Rb, Tb, Tb)
    R01, R10, T01, T10 = iad.start.boundary_layer(s0, top=True)
    R23, R32, T23, T32 = iad.start.boundary_layer(s0, top=False)
    Ra, Rb_, Ta, Tb_ = iad.add_slide_above(s0, R01, R10, T01, T10, R02, R20, T02, T20)
    R03, _, T03, _ = iad.add_slide_below(s0, Ra, Rb_, Ta, Tb_, R23, R32, T23, T32)
    ur1, ut1, _, _ = s0.UX1_and_UXU(R03, T03)
    return float(ur1), float(ut1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stack")
    ap.add_argument("out")
    ap.add_argument("--n", type=float, required=True, help="common refractive index of every layer")
    ap.add_argument("--bins", required=True, help="comma-separated wavelength bins (0 = 380 nm)")
    a = ap.parse_args()
    st = json.load(open(a.stack))
    bins = [int(x) for x in a.bins.split(",")]
    cases = []
    for b in bins:
        r16, t16 = stack_rt(st["layers"], b, a.n, st["n_above"], 1.0, 16)
        r24, t24 = stack_rt(st["layers"], b, a.n, st["n_above"], 1.0, 24)
        layers = [{"name": l["name"], "thickness_mm": l["thickness_mm"], "mua": l["mua_per_mm"][b],
                   "mus": l["mus_per_mm"][b], "g": l["g"][b]} for l in st["layers"]]
        cases.append({"bin": b, "lambda_nm": st["lambda_nm"][b], "layers": layers,
                      "ur1_q16": r16, "ur1_q24": r24, "ut1_q16": t16, "ut1_q24": t24})
        print(f"{st['lambda_nm'][b]:5.0f} nm  UR1 {r16:.5f} / {r24:.5f}  UT1 {t16:.5f} / {t24:.5f}",
              file=sys.stderr)
    out = {
        "method": "adding-doubling, iadpython " + iad.__version__ + ": each layer's R/T matrices "
                  "(simple_layer_matrices) added top to bottom (add_layers), then the top and bottom "
                  "boundaries (add_slide_above/below), UX1_and_UXU; normal collimated incidence; "
                  "16 and 24 quadrature points",
        "made_by": "tools/layered_ad.py " + " ".join(sys.argv[1:]),
        "site": st["site"], "n": a.n, "n_above": st["n_above"], "n_below": 1.0,
        "cases": cases,
    }
    json.dump(out, open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
