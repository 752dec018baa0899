#!/usr/bin/env python3
"""Fractions of normally (or obliquely) incident flux a GGX rough dielectric reflects and
transmits, by quadrature of the single-scattering BSDF of Walter et al. 2007 ("Microfacet models
for refraction through rough surfaces", eqs. 20-21) with separable Smith masking
G = G1(i)·G1(o) — the fixture of tests/rough_surface.rs. Independent of derma's code: numpy only.

usage: rough_dielectric_reference.py            (prints the fixture rows)
       rough_dielectric_reference.py --mitsuba  (also Mitsuba 3's roughdielectric, sampled)

∫ f_t |cos θo| dωo is the transmitted fraction of the flux (the n2² of f_t cancels the Jacobian
dωh/dωo), so no (n1/n2)² appears. Midpoint rule in (1 − cos θo)^(1/2) and φo: fine near the
normal, where the lobes are.
"""
import sys
import numpy as np


def fresnel(c, n1, n2):
    c = np.clip(c, 0, 1)
    eta = n1 / n2
    s2 = eta * eta * (1 - c * c)
    ct = np.sqrt(np.clip(1 - s2, 0, None))
    rs = (n1 * c - n2 * ct) / (n1 * c + n2 * ct)
    rp = (n2 * c - n1 * ct) / (n2 * c + n1 * ct)
    return np.where(s2 >= 1, 1.0, 0.5 * (rs * rs + rp * rp))


def ggx_d(ch, a):
    a2 = a * a
    d = ch * ch * (a2 - 1) + 1
    return np.where(ch > 0, a2 / (np.pi * d * d), 0)


def ggx_g1(c, a):
    c2 = c * c
    t2 = (1 - c2) / np.maximum(c2, 1e-300)
    return 2 / (1 + np.sqrt(1 + a * a * t2))


def albedos(a, n1, n2, theta, nt=6000, nphi=1440):
    wi = np.array([np.sin(theta), 0, np.cos(theta)])
    x = (np.arange(nt) + 0.5) / nt
    c = 1 - x * x
    dc = 2 * x / nt
    phi = (np.arange(nphi) + 0.5) * 2 * np.pi / nphi
    C, P = np.meshgrid(c, phi, indexing="ij")
    S = np.sqrt(1 - C * C)
    ox, oy = S * np.cos(P), S * np.sin(P)
    dw = dc[:, None] * (2 * np.pi / nphi)
    ci = wi[2]
    g = ggx_g1(ci, a) * ggx_g1(C, a)
    # Reflection into (ox, oy, C).
    h = np.stack([ox + wi[0], oy + wi[1], C + wi[2]])
    h /= np.linalg.norm(h, axis=0)
    ih = wi[0] * h[0] + wi[1] * h[1] + wi[2] * h[2]
    fr = fresnel(ih, n1, n2) * ggx_d(h[2], a) * g / (4 * ci * C)
    r = (fr * C * dw).sum()
    # Transmission into (ox, oy, −C), generalised half vector.
    h = -(n1 * wi[:, None, None] + n2 * np.stack([ox, oy, -C]))
    h /= np.linalg.norm(h, axis=0)
    h = np.where(h[2] < 0, -h, h)
    ih = wi[0] * h[0] + wi[1] * h[1] + wi[2] * h[2]
    oh = ox * h[0] + oy * h[1] - C * h[2]
    den = n1 * ih + n2 * oh
    ok = (ih > 0) & (oh < 0)
    ft = np.where(ok, ih * np.abs(oh) / (ci * C) * n2 * n2 * (1 - fresnel(ih, n1, n2))
                  * ggx_d(h[2], a) * g / (den * den), 0)
    t = (ft * C * dw).sum()
    return r, t


CASES = [(0.1, 1.0, 1.5, 0.0), (0.3, 1.0, 1.4, 0.0)]

if __name__ == "__main__":
    print("# alpha, n1, n2, theta [rad], reflected, transmitted")
    for case in CASES:
        r, t = albedos(*case)
        print(", ".join(f"{v:g}" for v in case) + f", {r:.9f}, {t:.9f}")
    if "--mitsuba" in sys.argv:
        import mitsuba as mi
        mi.set_variant("scalar_rgb")
        rng = np.random.default_rng(1)
        for a, n1, n2, theta in CASES:
            bsdf = mi.load_dict({"type": "roughdielectric", "distribution": "ggx", "alpha": a,
                                 "int_ior": n2, "ext_ior": n1, "sample_visible": True})
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(np.sin(theta), 0, np.cos(theta))
            si.n = mi.Vector3f(0, 0, 1)
            si.sh_frame = mi.Frame3f(si.n)
            ctx = mi.BSDFContext(mi.TransportMode.Importance)
            r = t = 0.0
            n = 200_000
            for _ in range(n):
                bs, w = bsdf.sample(ctx, si, float(rng.random()),
                                    mi.Point2f(float(rng.random()), float(rng.random())))
                if bs.wo[2] > 0:
                    r += w[0]
                else:
                    t += w[0]
            print(f"mitsuba {a} {n1}->{n2} theta {theta}: {r / n:.5f}, {t / n:.5f}")
