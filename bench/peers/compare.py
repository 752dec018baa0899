#!/usr/bin/env python3
"""Ratios of derma's figures of merit to the peers', from the JSON files of one run.

usage: compare.py DERMA_SLABS.json MCX_SLABS.json  (prints a Markdown table)

MCML is not installed here; its figures are the ones measured on a machine of this kind
(shared/peers/README.md): 3.6e6, 1.3e6, 7.7e5 photons/s on one core, and Rd = 0.09743 ± 0.00009 on
the classic case, taken as the standard error of 1e6 weighted photons (so its per-photon variance
is 8.1e-3 there; no σ is known for the other two cases).
"""
import json
import sys

MCML_RATE = [3.6e6, 1.3e6, 7.7e5]
MCML_CLASSIC_SE, MCML_CLASSIC_N = 9e-5, 1e6

d = json.load(open(sys.argv[1]))["rows"]
m = json.load(open(sys.argv[2]))
print("| slab (μa, μs, g, n, d) | derma photons/s (1 thread) | MCML photons/s | derma FOM(Rd), 1 thread | MCML FOM(Rd) | ratio | derma FOM(A), 2 threads | MCX-CL FOM(A), 2 threads | ratio |")
print("|---|---|---|---|---|---|---|---|---|")
for i, (r, x) in enumerate(zip(d, m["rows"])):
    case = f'{r["mua_per_mm"]:g}, {r["mus_per_mm"]:g}, {r["g"]:g}, {r["n"]:g}, {r["thickness_mm"]:g}'
    if i == 0:
        t = MCML_CLASSIC_N / MCML_RATE[0]
        mcml_fom = 1.0 / (MCML_CLASSIC_SE ** 2 * t)
        mcml = f"{mcml_fom:.2e}"
        ratio = f'{r["fom_rd_1_thread"] / mcml_fom:.3f}×'
    else:
        mcml, ratio = "σ not known", "–"
    print(f'| {case} | {r["photons_per_s_1_thread"]:.2e} | {MCML_RATE[i]:.1e} | {r["fom_rd_1_thread"]:.2e} | {mcml} | {ratio} | '
          f'{r["fom_absorbed_all_threads"]:.2e} | {x["fom_per_s"]:.2e} | {r["fom_absorbed_all_threads"] / x["fom_per_s"]:.2f}× |')
print(f'\nderma: {json.load(open(sys.argv[1]))["version"]}, {json.load(open(sys.argv[1]))["repeat"]} runs of '
      f'{d[0]["photons"]} photons; MCX-CL: {m["peer"]}, {m["repeat"]} runs of {m["photons"]} photons (σ from their spread)')
