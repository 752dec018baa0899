#!/usr/bin/env python3
"""Ratios of derma's figures of merit to the peers', from the JSON files of one run.

usage: compare.py DERMA_SLABS.json MCX_SLABS.json  (prints a Markdown table)

MCML is not installed here; its photon rates are the ones measured on a machine of this kind
(shared/peers/README.md: 3.6e6, 1.3e6, 7.7e5 photons/s on one core). Its σ per photon is that of
MCML's estimator run in derma's walk with independent photons (`mcml_estimator`,
`rd_se_independent` from the photons' Σx and Σx²): implicit capture, roulette below 1e-4 with 1
in 10 surviving, the launch weight less the specular reflection, and at a mismatched boundary a
statistical choice between reflection and transmission (MCML's default, `PARTIALREFLECTION 0` in
mcmlgo.c), driven by independent random numbers. derma's own estimator differs in two ways: it
tallies the transmitted share of each exit by its expected value, and its σ (`rd_se`) is the
spread of its block means (each block of 4096 photons shares a randomised Sobol net for its
first 12 random numbers: first free paths, angles); so the FOM ratio is the photon-rate ratio
times the variance ratio.
(The ±0.00009 quoted with MCML's classic-case Rd would mean a per-photon variance of 8.1e-3 if it
were for 1e6 photons, below what independent photons can give when ~7 % of photons leave after
one or two collisions with weight ~0.8; it must be for more photons.)
"""
import json
import sys

MCML_RATE = [3.6e6, 1.3e6, 7.7e5]

derma = json.load(open(sys.argv[1]))
mcx = json.load(open(sys.argv[2]))
rows = derma["rows"]
by_case = {}
for r in rows:
    key = (r["mua_per_mm"], r["mus_per_mm"], r["g"], r["n"], r["thickness_mm"])
    by_case.setdefault(key, {})[r.get("photons_kind", "analog")] = r

print("| slab (μa, μs, g, n, d) | derma photons/s, 1 thread (analog / weighted) | MCML photons/s | "
      "derma FOM(Rd), 1 thread, weighted | MCML FOM(Rd) (its estimator, independent photons) | ratio | "
      "derma FOM(A), 2 threads (analog / weighted) | MCX-CL FOM(A), 2 threads | ratio (best) |")
print("|---|---|---|---|---|---|---|---|---|")
for i, ((case, k), x) in enumerate(zip(by_case.items(), mcx["rows"])):
    an, w = k["analog"], k["weighted"]
    var_photon = w["mcml_estimator"]["rd_se_independent"] ** 2 * w["photons"]
    mcml_fom = MCML_RATE[i] / var_photon
    best_a = max(an["fom_absorbed_all_threads"], w["fom_absorbed_all_threads"])
    name = ", ".join(f"{v:g}" for v in case)
    print(f'| {name} | {an["photons_per_s_1_thread"]:.2e} / {w["photons_per_s_1_thread"]:.2e} | '
          f'{MCML_RATE[i]:.1e} | {w["fom_rd_1_thread"]:.2e} | {mcml_fom:.2e} | '
          f'{w["fom_rd_1_thread"] / mcml_fom:.2f}× | '
          f'{an["fom_absorbed_all_threads"]:.2e} / {w["fom_absorbed_all_threads"]:.2e} | '
          f'{x["fom_per_s"]:.2e} | {best_a / x["fom_per_s"]:.2f}× |')
print(f'\nderma {derma["version"]}: {derma["repeat"]} runs of {rows[0]["photons"]} photons per '
      f'setting (median time); MCX-CL: {mcx["peer"]}, {mcx["repeat"]} runs of {mcx["rows"][0]["photons"]} '
      f'photons (σ from their spread)')
