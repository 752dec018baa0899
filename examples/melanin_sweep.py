"""Sweeps the epidermal melanin fraction of the volar-forearm model and plots the total
reflectance spectra (adding-doubling-checked slab transport, every 5 nm from 380 to 780 nm).

    python examples/melanin_sweep.py [--photons N] [--out melanin_sweep.png]

Needs the derma package (python/README.md) and matplotlib.
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import derma  # noqa: E402

MELANIN = [0.01, 0.03, 0.06, 0.12]  # volume fraction in the living epidermis (preset: 0.03)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=1000, help="photons per wavelength bin")
    ap.add_argument("--out", default="melanin_sweep.png", help="PNG to write")
    a = ap.parse_args()

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    previous = None
    for m in MELANIN:
        r = derma.slab_spectrum(
            "forearm",
            overrides={"layer.living_epidermis.melanin": m},
            photons=a.photons,
            seed=1,
        )
        nm, R, se = r["lambda_nm"], r["total_reflectance"], r["total_reflectance_se"]
        ax.plot(nm, R, label=f"melanin {m:.2f}")
        ax.fill_between(nm, R - 2 * se, R + 2 * se, alpha=0.25, linewidth=0)
        at = lambda x: float(np.interp(x, nm, R))  # noqa: E731
        print(f"melanin {m:.2f}: R(450 nm) = {at(450):.3f}, R(650 nm) = {at(650):.3f}")
        if previous is not None and not at(450) < previous:
            raise SystemExit("more melanin should darken the blue")
        previous = at(450)
    ax.set_xlabel("wavelength [nm]")
    ax.set_ylabel("total reflectance")
    ax.set_title(f"Volar forearm, epidermal melanin sweep ({a.photons} photons per bin, ±2σ)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
