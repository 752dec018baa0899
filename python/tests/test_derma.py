"""Tests of the Python package against the command line (same library, same seed: the same bits),
and of what the bindings add: arrays, progress, cancel and resume, errors, Ctrl-C, packaging.

Run by scripts/test-python from an installed wheel; the CLI is taken from $DERMA_BIN, else from
the repository's target/ directory."""
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import derma

REPO = Path(__file__).resolve().parents[2]

SCENE = """
[model]
site = "forearm"
size_mm = 2.0
depth_mm = 1.0
mesh_resolution_mm = 0.04
[light]
type = "point"
position_mm = [0.0, 0.0, 10.0]
[camera]
position_mm = [0.0, -2.0, 6.0]
look_at_mm = [0.0, 0.0, 0.0]
vfov_deg = 25.0
width = 40
height = 30
[render]
method = "ppm"
phase = "delta_eddington"
seed = 3
[pm]
photons = 20000
nearest = 30
step_mm = 0.04
[ppm]
passes = 5
photons_per_pass = 8000
initial_nearest = 30
step_mm = 0.04
"""


def cli():
    b = os.environ.get("DERMA_BIN")
    if b:
        return b
    for p in ("target/release/derma", "target/debug/derma"):
        if (REPO / p).exists():
            return str(REPO / p)
    pytest.skip("no derma binary: set DERMA_BIN")


@pytest.fixture
def scene():
    return derma.Scene.from_toml(SCENE)


@pytest.fixture
def scene_file(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text(SCENE)
    return p


def test_wavelengths():
    w = derma.WAVELENGTHS_NM
    assert w.shape == (81,) and w[0] == 380.0 and w[-1] == 780.0
    assert np.all(np.diff(w) == 5.0)


@pytest.mark.parametrize("method", ["ppm", "pm"])
def test_image_is_the_clis_bit_for_bit(scene_file, tmp_path, method):
    exr = tmp_path / "cli.exr"
    out = tmp_path / "cli.png"
    subprocess.run(
        [cli(), "render", str(scene_file), "--method", method, "--out", str(out), "--exr", str(exr)],
        check=True,
        capture_output=True,
    )
    c = derma.read_exr(exr)
    img = derma.render(derma.load_scene(scene_file), method=method)
    for k, ch in enumerate("RGB"):
        assert np.array_equal(img.rgb[..., k], c[ch]), ch
    for k, ch in enumerate("XYZ"):
        assert np.array_equal(img.xyz[..., k], c[ch]), ch
    side = json.loads(out.with_suffix(".json").read_text())
    assert img.stats["mean_y"] == side["mean_y"]
    assert img.stats["photons_emitted"] == side["photons_emitted"]
    assert img.stats["settings"] == side["settings"]


def test_arrays_shapes_and_dtypes(scene):
    img = derma.render(scene, spectral=True)
    assert img.rgb.shape == (30, 40, 3) and img.rgb.dtype == np.float32
    assert img.xyz.shape == (30, 40, 3) and img.xyz.dtype == np.float32
    s = img.spectrum
    assert s.shape == (30, 40, 81) and s.dtype == np.float32
    assert np.all(np.isfinite(s)) and s.sum() > 0
    assert abs(float(img.xyz[..., 1].mean()) - img.mean_y) < 1e-6 * max(img.mean_y, 1e-9)
    assert derma.render(scene).spectrum is None


def test_overrides_change_the_render(scene, tmp_path):
    dark = derma.render(scene.with_overrides({"model.layer.living_epidermis.melanin": 0.15}))
    light = derma.render(scene)
    assert dark.mean_y < light.mean_y
    assert dark.stats["overrides"] == ["model.layer.living_epidermis.melanin=0.15"]
    p = tmp_path / "s.toml"
    p.write_text(SCENE)
    a = derma.load_scene(p, overrides={"ppm.passes": 2, "render.seed": 9})
    assert a.config["ppm"]["passes"] == 2 and a.config["render"]["seed"] == 9


def test_progress_is_called_once_per_pass(scene):
    rows = []
    img = derma.render(scene, passes=4, progress=rows.append)
    assert [r["pass"] for r in rows] == [1, 2, 3, 4]
    assert all(r["passes"] == 4 for r in rows)
    assert rows[-1]["mean_y"] == pytest.approx(img.mean_y, rel=1e-12)
    assert img.stats["ppm"]["passes"][-1]["pass"] == 4


def test_same_image_for_any_thread_count(scene):
    a = derma.render(scene, threads=1)
    b = derma.render(scene, threads=2)
    assert np.array_equal(a.xyz, b.xyz)
    assert a.stats["threads"] == 1 and b.stats["threads"] == 2


def test_cancel_checkpoint_resume_is_bit_exact(scene, tmp_path):
    whole = derma.render(scene)
    s = derma.Session(scene)
    for row in s:
        if row["pass"] == 2:
            s.cancel()
    assert s.cancelled and s.passes_done == 2 and not s.finished
    partial = s.image()
    assert partial.stats["ppm"]["passes"][-1]["pass"] == 2
    ck = tmp_path / "r.ckpt"
    s.checkpoint(ck)
    r = derma.Session.resume(scene, ck)
    assert r.passes_done == 2
    rows = []
    img = r.run(progress=rows.append)
    assert [x["pass"] for x in rows] == [3, 4, 5]
    assert np.array_equal(img.xyz, whole.xyz)
    assert not np.array_equal(partial.xyz, whole.xyz)


def test_a_raising_callback_stops_the_render_and_reraises(scene):
    s = derma.Session(scene)

    def cb(row):
        if row["pass"] == 2:
            raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        s.run(progress=cb)
    assert s.passes_done == 2
    assert s.image().mean_y > 0


LONG = {"ppm.photons_per_pass": 10**9}  # a pass of hours: only abandoning it ends it soon
# Its photon map would need about 120 GiB; the pass is abandoned long before it holds a few MiB.
NO_MEMORY_LIMIT = {"DERMA_MEMORY_LIMIT": "1T"}


def test_ctrl_c_abandons_the_pass_in_progress(tmp_path):
    script = textwrap.dedent(
        f"""
        import os, signal, threading, derma
        # Python's own handler, even where SIGINT is inherited ignored (background jobs).
        signal.signal(signal.SIGINT, signal.default_int_handler)
        scene = derma.Scene.from_toml({SCENE!r}, overrides={LONG!r})
        s = derma.Session(scene)
        threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        try:
            s.run()
        except KeyboardInterrupt:
            s.checkpoint({str(tmp_path / 'k.ckpt')!r})
            print("interrupted", s.passes_done, s.total_passes)
        """
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                       env={**os.environ, **NO_MEMORY_LIMIT})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["interrupted", "0", "5"], r.stdout
    assert (tmp_path / "k.ckpt").exists()


def test_cancel_from_another_thread_abandons_the_pass(scene, monkeypatch):
    import threading

    monkeypatch.setenv(*next(iter(NO_MEMORY_LIMIT.items())))
    s = derma.Session(scene.with_overrides(LONG))
    threading.Timer(1.0, s.cancel).start()
    img = s.run()
    assert s.cancelled and s.passes_done == 0
    assert img.stats["ppm"]["passes"] == []


def test_bad_input_raises_the_right_exception(scene, tmp_path):
    with pytest.raises(OSError, match="nope.toml"):
        derma.load_scene(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match="colour"):
        derma.Scene.from_toml(SCENE + "\n[colour]\nx = 1\n")
    with pytest.raises(ValueError):
        scene.with_overrides({"ppm.no_such_key": 1})
    with pytest.raises(ValueError, match="method"):
        derma.render(scene, method="mc")
    with pytest.raises(ValueError, match="threads"):
        derma.render(scene, threads=0)
    with pytest.raises(ValueError):
        derma.slab([{"mua": 1, "mus": 9, "g": 0.75, "n": 1, "thickness": -0.2}], photons=10)
    with pytest.raises(ValueError, match="unknown key"):
        derma.slab([{"mua": 1, "mus": 9, "thick": 0.2}], photons=10)
    with pytest.raises(TypeError):
        derma.load_scene(tmp_path / "x.toml", overrides=["ppm.passes=2"])
    img = derma.render(scene, passes=1)
    (tmp_path / "file").write_text("")
    with pytest.raises(OSError):
        img.save(png=tmp_path / "file" / "a.png")
    with pytest.raises(ValueError, match="png"):
        img.save(png=tmp_path / "a.jpg")
    with pytest.raises(ValueError, match="spectral"):
        img.save(spectral_exr=tmp_path / "s.exr")
    with pytest.raises(ValueError, match="PM"):
        s = derma.Session(scene, method="pm")
        s.checkpoint(tmp_path / "pm.ckpt")


def test_save_writes_what_the_cli_writes(scene, tmp_path):
    img = derma.render(scene, spectral=True)
    wrote = img.save(
        png=tmp_path / "a.png", exr=tmp_path / "a.exr", spectral_exr=tmp_path / "s.exr",
        stats=tmp_path / "a.json",
    )
    assert len(wrote) == 4
    c = derma.read_exr(tmp_path / "a.exr")
    assert np.array_equal(c["G"], img.rgb[..., 1])
    sp = derma.read_exr(tmp_path / "s.exr")
    assert sum(1 for k in sp if k.startswith("S0.")) == 81
    assert json.loads((tmp_path / "a.json").read_text())["mean_y"] == img.mean_y
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_slab_is_the_clis(tmp_path):
    layer = {"mua": 1.0, "mus": 9.0, "g": 0.75, "n": 1.0, "thickness": 0.2}
    r = derma.slab([layer], photons=20000, weighted=True, seed=5)
    out = subprocess.run(
        [cli(), "slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--thickness", "0.2",
         "--photons", "20000", "--weighted", "--seed", "5", "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    c = json.loads(out)
    for k in ("diffuse_reflectance", "diffuse_transmittance", "absorbed", "specular_reflectance"):
        assert r[k]["value"] == c[k]["value"], k
        assert r[k]["se"] == c[k]["se"], k
    # Wang et al. (1995), MCML's classic case: Rd 0.0975, Tt 0.6609 (weighted, 10^7 photons).
    assert abs(r["diffuse_reflectance"]["value"] - 0.0975) < 4 * r["diffuse_reflectance"]["se"] + 1e-3


def test_slab_spectrum_is_the_clis():
    r = derma.slab_spectrum("forearm", photons=400, seed=2, depth_mm=3.0)
    out = subprocess.run(
        [cli(), "slab", "--site", "forearm", "--spectrum", "--photons", "400", "--seed", "2",
         "--depth-mm", "3", "--weighted", "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    c = json.loads(out)
    assert r["total_reflectance"].shape == (81,)
    assert np.array_equal(r["lambda_nm"], derma.WAVELENGTHS_NM)
    assert np.array_equal(r["total_reflectance"], np.asarray(c["total_reflectance"]))
    assert np.array_equal(r["diffuse_reflectance_se"], np.asarray(c["diffuse_reflectance_se"]))
    more = derma.slab_spectrum(
        "forearm", overrides={"layer.living_epidermis.melanin": 0.15}, photons=400, seed=2,
        depth_mm=3.0,
    )
    assert more["total_reflectance"][5] < r["total_reflectance"][5]


def test_optics_is_the_clis():
    o = derma.optics("cheek")
    c = json.loads(
        subprocess.run([cli(), "optics", "--site", "cheek", "--json"], check=True,
                       capture_output=True, text=True).stdout
    )
    assert list(o) == [l["name"] for l in c["layers"]]
    for l in c["layers"]:
        got = o[l["name"]]
        assert got["n"] == l["n"] and got["thickness_mm"] == l["thickness_mm"]
        for k in ("mua_per_mm", "mus_per_mm", "g"):
            assert got[k].shape == (81,)
            assert np.array_equal(got[k], np.asarray(l[k]))


def test_model_meshes(scene):
    m = derma.model("forearm", overrides={"size_mm": 1.0, "mesh_resolution_mm": 0.05})
    assert m["interfaces"][0]["name"] == "surface"
    x0, x1, y0, y1 = m["extent_mm"]
    for i in m["interfaces"]:
        v, f = i["vertices"], i["faces"]
        assert v.dtype == np.float32 and v.shape[1] == 3
        assert f.dtype == np.uint32 and f.shape[1] == 3 and int(f.max()) < len(v)
        assert v[:, 0].min() >= x0 - 1e-6 and v[:, 0].max() <= x1 + 1e-6
    zs = [float(i["vertices"][:, 2].mean()) for i in m["interfaces"]]
    assert zs == sorted(zs, reverse=True)
    # The scene's model is cut at 1 mm: fewer interfaces, its own extent.
    s = derma.model(scene=scene)
    assert 2 <= len(s["interfaces"]) < len(m["interfaces"])
    assert s["extent_mm"] == [-1.0, 1.0, -1.0, 1.0]


def test_compare(scene):
    a = derma.render(scene)
    b = a.rgb * np.float32(1.1)
    c = derma.compare(a, b)
    assert c["pixels"] == 40 * 30
    assert c["R"]["relative_l2"] == pytest.approx(0.1 / 1.1, rel=1e-3)
    assert derma.compare(a, a)["Y"]["rmse"] == 0.0
    with pytest.raises(ValueError, match="sizes differ"):
        derma.compare(a, b[:-1])


def test_wheel_carries_embree():
    """Installed from the wheel, the extension finds Embree and TBB inside the package, not on
    the build machine."""
    if os.environ.get("DERMA_WHEEL_TEST") != "1":
        pytest.skip("not run from an installed wheel (scripts/test-python sets DERMA_WHEEL_TEST)")
    so = Path(derma._derma.__file__)
    assert REPO not in so.parents, so
    ldd = subprocess.run(["ldd", str(so)], check=True, capture_output=True, text=True).stdout
    libs = [l for l in ldd.splitlines() if "embree" in l or "tbb" in l]
    assert len(libs) == 2, ldd
    site = so.parent.parent
    rpath = subprocess.run(["readelf", "-d", str(so)], check=True, capture_output=True, text=True)
    paths = [l for l in rpath.stdout.splitlines() if "RPATH" in l or "RUNPATH" in l]
    assert paths and all("[$ORIGIN/../derma.libs]" in l for l in paths), paths
    for l in libs:
        target = Path(l.split("=>")[1].split("(")[0].strip())
        assert site in target.parents, l
