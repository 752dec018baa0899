#!/usr/bin/env python3
"""The forearm scene in Mitsuba 3 (scalar_spectral, volpath), built from derma's own exports.

usage: mitsuba_forearm.py --model DIR --stack STACK.json --scene scenes/forearm.toml
                          [--boundary smooth|rough] [--alpha 0.1] [--spp N] [--out F.exr] [--json F]
                          [--phase hg|delta-eddington] [--no-walls] [--white]

Inputs, all written by derma from the same scene: `derma model --site forearm --out DIR` (the
interface meshes as OBJ, normals up, out of the skin) and `derma slab --site forearm --spectrum
--stack-json STACK.json` (per layer: thickness, n and the 81-bin μa, μs, g of the exact phase
function). Each layer is a homogeneous Mitsuba medium with tabulated σt(λ) and albedo(λ); each
interface mesh is a dielectric between the layers above (exterior) and below (interior); the
basal melanin band is its own medium under the junction raised by its thickness (derma's
definition), behind a `null` boundary; a flat `null` bottom lets light leave as derma's does.
The surface is `dielectric` (smooth, the original set-up) or `roughdielectric` GGX with --alpha.

`--phase delta-eddington` gives Mitsuba the optics derma renders with `render.phase =
"delta_eddington"`: μs* = μs(1 − g²), g* = g/(1 + g) for g > 0 (Joseph et al. 1976), so both
render the same media. Black side walls (`diffuse`, reflectance 0) around the patch absorb light
that reaches its sides, as derma loses it there (`--no-walls` lets the media extend past them).
`--white` renders a white Lambertian plane at z = 0 under the same light and camera instead of
the skin: derma scales its images so such a plane has Y = 1 at the patch centre, and the
comparison divides Mitsuba's image by that plane's centre value.

What it cannot carry over (said in the output): Mitsuba's HG g is one number per medium, so g at
550 nm is used (derma's g varies by < 0.03 over 380–780 nm in these layers).

Prints and writes (--json) the wall time, mean of the image, and the fraction of pixels that are
exactly zero.
"""
import argparse
import json
import os
import time
import tomllib

import numpy as np
import mitsuba as mi

INTERFACES = [
    "surface",
    "living_epidermis_top",
    "junction",
    "upper_blood_net_dermis_top",
    "reticular_dermis_top",
    "deep_blood_net_dermis_top",
    "subcutaneous_fat_top",
]


def spectrum(lams, vals, outside=None):
    """A tabulated spectrum over Mitsuba's 360–830 nm sampling range: extended flat beyond the
    table (`outside` None; an irregular spectrum is 0 there, and a medium with σt = 0 gives NaN
    paths), or set to `outside` (0 for the light: derma's light has no power outside 380–780)."""
    pts = [(float(l), float(max(v, 0.0))) for l, v in zip(lams, vals)]
    lo = pts[0][1] if outside is None else outside
    hi = pts[-1][1] if outside is None else outside
    return {"type": "spectrum", "value": [(360.0, lo), (pts[0][0] - 1e-3, lo)] + pts
            + [(pts[-1][0] + 1e-3, hi), (830.0, hi)]}


def read_obj(path):
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                f.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return np.array(v, dtype=np.float32), np.array(f, dtype=np.uint32)


def write_ply(path, v, f):
    """Binary little-endian PLY (float32 vertices, uint8 count + int32 indices per face)."""
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
    faces["n"] = 3
    faces["i"] = f.astype("<i4")
    with open(path, "wb") as fh:
        fh.write(head.encode())
        fh.write(v.astype("<f4").tobytes())
        fh.write(faces.tobytes())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--stack", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--boundary", choices=["smooth", "rough"], default="rough")
    ap.add_argument("--alpha", type=float, default=0.1)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    ap.add_argument("--json")
    ap.add_argument("--no-band", action="store_true", help="merge the basal band into its layer")
    ap.add_argument("--no-bottom", action="store_true", help="leave out the flat bottom")
    ap.add_argument("--phase", choices=["hg", "delta-eddington"], default="hg")
    ap.add_argument("--no-walls", action="store_true", help="no absorbing side walls")
    ap.add_argument("--white", action="store_true", help="a white Lambertian plane instead")
    a = ap.parse_args()
    mi.set_variant("scalar_spectral")

    scene_cfg = tomllib.load(open(a.scene, "rb"))
    stack = json.load(open(a.stack))
    lams = stack["lambda_nm"]
    layers = stack["layers"]
    i550 = min(range(len(lams)), key=lambda i: abs(lams[i] - 550))

    media = {}
    for k, l in enumerate(layers):
        mua, mus = np.array(l["mua_per_mm"]), np.array(l["mus_per_mm"])
        g = np.array(l["g"], dtype=float)
        if a.phase == "delta-eddington":
            pos = g > 0
            mus = np.where(pos, mus * (1 - g * g), mus)
            g = np.where(pos, g / (1 + g), g)
        st = mua + mus
        media[f"m{k}"] = {
            "type": "homogeneous",
            "sigma_t": spectrum(lams, st),
            "albedo": spectrum(lams, np.where(st > 0, mus / np.maximum(st, 1e-30), 0.0)),
            "scale": 1.0,
            "phase": {"type": "hg", "g": float(g[i550])},
        }
    names = [l["name"] for l in layers]
    band = next((i for i, n in enumerate(names) if n.endswith(":basal")), None)
    if a.no_band:
        band = None
    # Bulk layer index of each interface's lower side (the band sits inside the epidermis).
    bulk = [i for i, n in enumerate(names) if not n.endswith(":basal")]

    prefix = os.path.join(a.model, stack.get("site", "forearm") + "_")
    meshes = {}
    for name in INTERFACES:
        meshes[name] = read_obj(prefix + name + ".obj")

    scene = {"type": "scene"}
    scene.update({k: v for k, v in media.items()})
    ref = lambda k: {"type": "ref", "id": k}
    n_of = lambda k: float(layers[k]["n"])

    def add_mesh(key, v, f, bsdf, interior, exterior):
        path = os.path.join(os.path.dirname(os.path.abspath(a.out or "x")), f".mi_{key}.ply")
        write_ply(path, v, f)
        s = {"type": "ply", "filename": path, "bsdf": bsdf, "face_normals": False}
        if interior is not None:
            s["interior"] = ref(interior)
        if exterior is not None:
            s["exterior"] = ref(exterior)
        scene[key] = s

    # Interface k: exterior = bulk layer k-1 (air for 0), interior = bulk layer k.
    for k, name in enumerate(INTERFACES):
        v, f = meshes[name]
        below = f"m{bulk[k]}"
        above = None if k == 0 else f"m{bulk[k - 1]}"
        if k == 2 and band is not None:
            above = f"m{band}"  # the junction's upper side is the basal band
        n_in = n_of(bulk[k])
        n_out = 1.0 if k == 0 else n_of(bulk[k - 1])
        if k == 0 and a.boundary == "rough":
            bsdf = {"type": "roughdielectric", "distribution": "ggx", "alpha": a.alpha,
                    "int_ior": n_in, "ext_ior": n_out}
        elif abs(n_in - n_out) < 1e-9:
            bsdf = {"type": "null"}
        else:
            bsdf = {"type": "dielectric", "int_ior": n_in, "ext_ior": n_out}
        add_mesh(f"i{k}", v, f, bsdf, below, above)
    if band is not None:
        vj, fj = meshes["junction"]
        vt, _ = meshes["living_epidermis_top"]
        vb = vj.copy()
        vb[:, 2] = np.minimum(vj[:, 2] + layers[band]["thickness_mm"], vt[:, 2] - 1e-4)
        add_mesh("band", vb, fj, {"type": "null"}, f"m{band}", f"m{bulk[1]}")
    # The flat bottom: light leaves, as through derma's index-matched bottom.
    vs, _ = meshes["surface"]
    zb = float(vs[:, 2].min()) - float(scene_cfg["model"].get("depth_mm", 8.0))
    x0, x1 = float(vs[:, 0].min()), float(vs[:, 0].max())
    vbot = np.array([[x0, x0, zb], [x1, x0, zb], [x1, x1, zb], [x0, x1, zb]], dtype=np.float32)
    fbot = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    if not a.no_bottom:
        add_mesh("bottom", vbot, fbot, {"type": "null"}, None, f"m{bulk[-1]}")
    if not a.no_walls:
        # Four vertical walls from above the highest surface point down to the bottom.
        zt = float(vs[:, 2].max()) + 1e-3
        c = [(x0, x0), (x1, x0), (x1, x1), (x0, x1)]
        vw, fw = [], []
        for i in range(4):
            (xa, ya), (xb, yb) = c[i], c[(i + 1) % 4]
            k = len(vw)
            vw += [[xa, ya, zb], [xb, yb, zb], [xb, yb, zt], [xa, ya, zt]]
            fw += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
        black = {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.0}}
        add_mesh("walls", np.array(vw, dtype=np.float32), np.array(fw, dtype=np.uint32), black,
                 None, None)
    if a.white:
        scene = {"type": "scene"}
        s_ = 2.0 * max(abs(x0), abs(x1))
        scene["plane"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([s_, s_, 1]),
                          "bsdf": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 1.0}}}

    cam = scene_cfg["camera"]
    light = scene_cfg["light"]
    d65 = np.loadtxt(os.path.join(os.path.dirname(__file__), "../../data/cie_d65.csv"),
                     delimiter=",", comments=("#", "lambda"))
    d65 = {float(l): float(v) for l, v in d65}
    scene["sensor"] = {
        "type": "perspective",
        "fov": float(cam["vfov_deg"]),
        "fov_axis": "y",
        "to_world": mi.ScalarTransform4f().look_at(
            origin=cam["position_mm"], target=cam["look_at_mm"], up=cam.get("up", [0, 1, 0])),
        "film": {"type": "hdrfilm", "width": int(cam["width"]), "height": int(cam["height"]),
                 "rfilter": {"type": "box"}},
        "sampler": {"type": "independent", "sample_count": a.spp, "seed": a.seed},
    }
    scene["light"] = {"type": "point", "position": light["position_mm"],
                      "intensity": spectrum(lams, [d65.get(float(l), 0.0) / 100.0 for l in lams], 0.0)}
    scene["integrator"] = {"type": "volpath", "max_depth": -1}
    if a.white:
        scene["integrator"] = {"type": "path", "max_depth": 2}

    t = time.time()
    s = mi.load_dict(scene)
    t_load = time.time() - t
    t = time.time()
    img = np.array(mi.render(s))
    secs = time.time() - t
    lum = img[..., :3].mean(axis=2)
    res = {
        "peer": f"mitsuba {mi.__version__} scalar_spectral volpath",
        "boundary": "white Lambertian plane" if a.white else (
            a.boundary if a.boundary == "smooth" else f"roughdielectric ggx alpha {a.alpha}"),
        "phase": a.phase, "walls": not a.no_walls,
        "spp": a.spp, "seed": a.seed, "render_seconds": secs, "load_seconds": t_load,
        "seconds_per_spp": secs / a.spp,
        "mean": float(lum.mean()), "max": float(lum.max()),
        "zero_pixel_fraction": float((lum == 0).mean()),
        "approximations": ["HG g at 550 nm per medium"]
        + ([] if not a.no_walls else ["media extend past the patch's sides"]),
    }
    if a.out:
        mi.Bitmap(img).write(a.out)
    print(json.dumps(res, indent=1))
    if a.json:
        json.dump(res, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
