"""derma: a spectral renderer of human skin.

Light is simulated inside a seven-layer skin model (stratum corneum to fat, with melanin and
blood on 81 wavelength bins from 380 to 780 nm) by photon mapping (PM) and progressive photon
mapping (PPM). This package drives the Rust library directly, with the same settings, seeds and
bit-exact results as the ``derma`` command line:

>>> import derma
>>> scene = derma.load_scene("scenes/forearm.toml", overrides={"ppm.passes": 8})
>>> image = derma.render(scene, progress=lambda p: print(p["pass"], p["mean_y"]))
>>> image.rgb.shape                                  # (240, 320, 3), linear sRGB, float32
>>> image.save(png="forearm.png", exr="forearm.exr")

Units everywhere: lengths in mm, coefficients in 1/mm, wavelengths in nm. Bad input raises
``ValueError``, unreadable or unwritable files ``OSError``, each with one line saying what is
wrong. Long calls release the GIL; Ctrl-C stops a render within a pass (the pass in progress
is abandoned, the passes before it are kept).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _derma

__version__: str = _derma.VERSION

#: Centres of the 81 wavelength bins [nm] (380, 385, …, 780).
WAVELENGTHS_NM: np.ndarray = np.asarray(_derma.WAVELENGTHS_NM, dtype=np.float64)
WAVELENGTHS_NM.setflags(write=False)

PathLike = Union[str, "os.PathLike[str]"]
Progress = Callable[[Dict[str, Any]], Any]

__all__ = [
    "WAVELENGTHS_NM",
    "Scene",
    "Session",
    "RenderResult",
    "load_scene",
    "render",
    "slab",
    "slab_spectrum",
    "optics",
    "model",
    "compare",
    "read_exr",
]


def _toml_value(v: Any) -> str:
    """A Python value as the TOML literal a ``--set KEY=VALUE`` override takes."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(
        f"override value {v!r} has no TOML form (give a bool, int, float, str, list or dict)"
    )


def _sets(overrides: Optional[Mapping[str, Any]], strip: str = "") -> List[str]:
    if overrides is None:
        return []
    if not isinstance(overrides, Mapping):
        raise TypeError(
            "overrides must be a dict of dotted keys to values, e.g. {'ppm.passes': 32}"
        )
    out = []
    for k, v in overrides.items():
        if not isinstance(k, str):
            raise TypeError(f"override key {k!r} must be a string")
        if strip and k.startswith(strip):
            k = k[len(strip):]
        out.append(f"{k}={_toml_value(v)}")
    return out


def _arrays(v: Any) -> Any:
    """JSON from the library with its numeric lists as float64 arrays."""
    if isinstance(v, dict):
        return {k: _arrays(x) for k, x in v.items()}
    if isinstance(v, list):
        if v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return np.asarray(v, dtype=np.float64)
        return [_arrays(x) for x in v]
    return v


class Scene:
    """A scene: the settings of a TOML scene file (see docs/SCENE.md) with overrides applied,
    parsed and checked. Cheap to make; the skin is built when a render starts."""

    def __init__(self, native: "_derma.SceneFile") -> None:
        self._native = native

    @classmethod
    def load(cls, path: PathLike, overrides: Optional[Mapping[str, Any]] = None) -> "Scene":
        """Reads a scene file. ``overrides`` maps dotted keys to values, as ``--set`` does:
        ``{"ppm.passes": 32, "model.layer.living_epidermis.melanin": 0.1}``."""
        return cls(_derma.SceneFile.load(os.fspath(path), _sets(overrides)))

    @classmethod
    def from_toml(
        cls,
        text: str,
        base_dir: PathLike = ".",
        overrides: Optional[Mapping[str, Any]] = None,
        name: str = "<scene>",
    ) -> "Scene":
        """Parses scene text; relative paths in it (height maps, meshes) are read from
        ``base_dir``."""
        return cls(_derma.SceneFile.parse(name, text, os.fspath(base_dir), _sets(overrides)))

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scene":
        """This scene with more overrides, applied after the earlier ones."""
        return Scene(self._native.with_overrides(_sets(overrides)))

    @property
    def config(self) -> Dict[str, Any]:
        """Every setting, defaults filled in (as the sidecar's ``settings``)."""
        return json.loads(self._native.config_json())

    @property
    def name(self) -> str:
        """The file the scene came from (or the name given to ``from_toml``)."""
        return self._native.name

    @property
    def text(self) -> str:
        """The scene's TOML text, before overrides."""
        return self._native.text

    @property
    def overrides(self) -> List[str]:
        """The overrides applied, as ``KEY=VALUE`` strings."""
        return list(self._native.overrides)

    @property
    def size(self) -> "tuple[int, int]":
        """Image size (width, height) [pixels]."""
        c = self.config["camera"]
        return int(c["width"]), int(c["height"])

    def __repr__(self) -> str:
        w, h = self.size
        return f"<derma.Scene {self.name} {w}×{h}, {len(self.overrides)} overrides>"


def load_scene(path: PathLike, overrides: Optional[Mapping[str, Any]] = None) -> Scene:
    """Reads a scene file (see :meth:`Scene.load`)."""
    return Scene.load(path, overrides)


def _scene(scene: Union[Scene, PathLike]) -> Scene:
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (str, os.PathLike)):
        return Scene.load(scene)
    raise TypeError(f"scene must be a derma.Scene or a path, not {type(scene).__name__}")


class RenderResult:
    """A rendered image with its sidecar fields."""

    def __init__(self, native: "_derma.Image") -> None:
        self._native = native
        self._stats: Optional[Dict[str, Any]] = None

    @property
    def width(self) -> int:
        return self._native.width

    @property
    def height(self) -> int:
        return self._native.height

    @property
    def rgb(self) -> np.ndarray:
        """Linear sRGB, H×W×3 float32 (as the EXR's R, G, B; a white Lambertian reflector under
        the scene's light would read 1)."""
        return self._native.rgb()

    @property
    def xyz(self) -> np.ndarray:
        """CIE 1931 XYZ, H×W×3 float32."""
        return self._native.xyz()

    @property
    def spectrum(self) -> Optional[np.ndarray]:
        """Per-pixel spectrum on :data:`WAVELENGTHS_NM`, H×W×81 float32, when rendered with
        ``spectral=True``; else ``None``."""
        return self._native.spectrum()

    @property
    def mean_y(self) -> float:
        """The image's mean luminance Y."""
        return self._native.mean_y

    @property
    def stats(self) -> Dict[str, Any]:
        """The fields the CLI writes to its JSON sidecar: settings, seed, photons, times [s],
        memory [bytes], mean colour, PPM's per-pass log."""
        if self._stats is None:
            self._stats = json.loads(self._native.stats_json())
        return self._stats

    def save(
        self,
        png: Optional[PathLike] = None,
        exr: Optional[PathLike] = None,
        spectral_exr: Optional[PathLike] = None,
        stats: Optional[PathLike] = None,
    ) -> List[str]:
        """Writes an sRGB PNG (with the scene's exposure), a linear EXR (R, G, B, X, Y, Z), a
        spectral EXR (needs ``spectral=True``) and the sidecar fields as JSON, each where a path is
        given. Returns the paths written."""
        for path, ext in ((png, ".png"), (exr, ".exr"), (spectral_exr, ".exr"), (stats, ".json")):
            if path is not None and Path(path).suffix.lower() != ext:
                raise ValueError(f"{os.fspath(path)}: expected a {ext} file name")
        f = lambda p: None if p is None else os.fspath(p)  # noqa: E731
        wrote = list(self._native.save(f(png), f(exr), f(spectral_exr)))
        if stats is not None:
            try:
                Path(stats).write_text(json.dumps(self.stats, indent=2))
            except OSError as e:
                raise OSError(f"{os.fspath(stats)}: {e.strerror or e}") from None
            wrote.append(os.fspath(stats))
        return wrote

    def __repr__(self) -> str:
        return f"<derma.RenderResult {self.width}×{self.height}, mean Y {self.mean_y:.4f}>"


class Session:
    """A render in progress. Iterating runs one pass per step and yields its log row; the
    image can be read at any pass. Cancel, checkpoint and resume give the image an
    uninterrupted render gives, bit for bit.

    >>> s = derma.Session(scene, passes=32)
    >>> for row in s:
    ...     if row["pass"] == 8:
    ...         s.checkpoint("forearm.ckpt"); break
    >>> s2 = derma.Session.resume(scene, "forearm.ckpt", passes=32)
    >>> image = s2.run()
    """

    def __init__(
        self,
        scene: Union[Scene, PathLike],
        method: Optional[str] = None,
        passes: Optional[int] = None,
        seed: Optional[int] = None,
        spectral: bool = False,
        threads: Optional[int] = None,
        geometry: Optional[str] = None,
    ) -> None:
        """Builds the scene's skin and starts the render (PPM: runs the eye pass).
        ``method`` ("pm" or "ppm"), ``passes`` (PPM), ``seed`` and ``geometry`` ("mesh" or
        "voxel") replace the scene's when given; ``spectral`` keeps each pixel's spectrum;
        ``threads`` sets the thread pool's size (default: all cores; the image does not
        depend on it)."""
        self._native = _derma.RenderSession(
            _scene(scene)._native, method, passes, seed, geometry, spectral, threads
        )

    @classmethod
    def resume(
        cls, scene: Union[Scene, PathLike], checkpoint: PathLike, **kwargs: Any
    ) -> "Session":
        """A session continuing from ``checkpoint`` (written by :meth:`checkpoint` or by
        ``derma render`` on interruption) of the same scene and settings."""
        s = cls(scene, **kwargs)
        s._native.resume(os.fspath(checkpoint))
        return s

    def step(self) -> Optional[Dict[str, Any]]:
        """Runs the next pass; returns its log row (``pass``, ``passes``, ``emitted``,
        ``stored``, ``seconds``, ``mean_radius_mm``, ``mean_y``), or ``None`` when every pass
        is done or the session was cancelled. Ctrl-C, or :meth:`cancel` from another thread, abandons
        a PPM pass in progress (the passes before it are kept); Ctrl-C then raises
        KeyboardInterrupt."""
        row = self._native.step()
        if row is None:
            return None
        r = json.loads(row)
        if r.get("mean_radius_mm") is None:
            r["mean_radius_mm"] = float("nan")
        return r

    def __iter__(self) -> Iterator[Dict[str, Any]]:
        while True:
            row = self.step()
            if row is None:
                return
            yield row

    def run(self, progress: Optional[Progress] = None) -> RenderResult:
        """Runs the passes left, calling ``progress(row)`` after each; an exception from
        ``progress`` stops the render (the passes done are kept) and is raised."""
        for row in self:
            if progress is not None:
                progress(row)
        return self.image()

    def image(self) -> RenderResult:
        """The image after the passes so far."""
        return RenderResult(self._native.image())

    def cancel(self) -> None:
        """Stops the session: a PPM pass in progress is abandoned, the passes done are kept (safe
        from any thread or callback)."""
        self._native.cancel()

    def checkpoint(self, path: PathLike) -> None:
        """Writes what is needed to resume this render (PPM), atomically."""
        self._native.checkpoint(os.fspath(path))

    @property
    def passes_done(self) -> int:
        return self._native.passes_done

    @property
    def total_passes(self) -> int:
        return self._native.total_passes

    @property
    def finished(self) -> bool:
        return self._native.finished

    @property
    def cancelled(self) -> bool:
        return self._native.cancelled

    def __repr__(self) -> str:
        return f"<derma.Session pass {self.passes_done}/{self.total_passes}>"


def render(
    scene: Union[Scene, PathLike],
    method: Optional[str] = None,
    passes: Optional[int] = None,
    seed: Optional[int] = None,
    spectral: bool = False,
    progress: Optional[Progress] = None,
    threads: Optional[int] = None,
    geometry: Optional[str] = None,
) -> RenderResult:
    """Renders a scene (a :class:`Scene` or a scene file's path) to the end; the arguments are
    those of :class:`Session` and :meth:`Session.run`."""
    return Session(scene, method, passes, seed, spectral, threads, geometry).run(progress)


_LAYER_KEYS = ("mua", "mus", "g", "n", "thickness")


def slab(
    layers: Sequence[Mapping[str, float]],
    photons: int = 100_000,
    weighted: bool = True,
    seed: int = 1,
    n_above: float = 1.0,
    n_below: float = 1.0,
    geometry: str = "mesh",
    voxel_um: float = 10.0,
    radial_bins: int = 0,
    dr_mm: float = 0.05,
    angular_bins: int = 0,
    phase: str = "hg",
    mcml_exits: bool = False,
    surface_roughness: float = 0.0,
    threads: Optional[int] = None,
) -> Dict[str, Any]:
    """A laterally infinite slab of layers under a normally incident collimated beam, as
    ``derma slab --json``. Each layer is ``{"mua": 1/mm, "mus": 1/mm, "g": …, "n": …,
    "thickness": mm}``. ``weighted`` uses implicit capture with roulette (as MCML) instead of
    analog photons. Returns each outcome (``diffuse_reflectance``, ``specular_reflectance``,
    ``diffuse_transmittance``, ``unscattered_transmittance``, ``absorbed``, …) as
    ``{"value", "se"}``, with arrays for the radial and angular bins."""
    rows = []
    for i, l in enumerate(layers):
        if not isinstance(l, Mapping):
            raise TypeError(f"layer {i} must be a dict with keys {', '.join(_LAYER_KEYS)}")
        extra = sorted(set(l) - set(_LAYER_KEYS))
        if extra:
            raise ValueError(f"layer {i}: unknown key {extra[0]!r} (keys: {', '.join(_LAYER_KEYS)})")
        missing = [k for k in _LAYER_KEYS if k not in l and k not in ("g", "n")]
        if missing:
            raise ValueError(f"layer {i}: {missing[0]!r} is required")
        rows.append(
            (float(l["mua"]), float(l["mus"]), float(l.get("g", 0.0)), float(l.get("n", 1.0)),
             float(l["thickness"]))
        )
    j = _derma.slab(
        rows, int(photons), int(seed), bool(weighted), bool(mcml_exits), geometry,
        float(voxel_um), float(n_above), float(n_below), int(radial_bins), float(dr_mm),
        int(angular_bins), phase, float(surface_roughness), threads,
    )
    return _arrays(json.loads(j))


def _model_args(
    site: str, scene: Optional[Union[Scene, PathLike]], overrides: Optional[Mapping[str, Any]]
) -> "tuple[str, List[str], Optional[_derma.SceneFile]]":
    native = None if scene is None else _scene(scene)._native
    return site, _sets(overrides, strip="model."), native


def slab_spectrum(
    site: str = "forearm",
    scene: Optional[Union[Scene, PathLike]] = None,
    overrides: Optional[Mapping[str, Any]] = None,
    photons: int = 20_000,
    seed: int = 1,
    phase: str = "hg",
    weighted: bool = True,
    geometry: str = "mesh",
    voxel_um: float = 10.0,
    depth_mm: float = 20.0,
    angular_bins: int = 0,
    n_above: Optional[float] = None,
    threads: Optional[int] = None,
) -> Dict[str, Any]:
    """The reflectance spectrum of a site's layer stack (or a scene's ``[model]``) made
    laterally uniform, at every wavelength bin, as ``derma slab --spectrum --json``.
    ``overrides`` are keys of ``[model]``, e.g. ``{"layer.living_epidermis.melanin": 0.1}``.
    Returns arrays over :data:`WAVELENGTHS_NM`: ``total_reflectance``, ``diffuse_reflectance``
    (each with ``…_se``), ``normal_reflectance_factor``, and the bins outside the NIST forearm
    envelope."""
    s, sets, native = _model_args(site, scene, overrides)
    j = _derma.slab_spectrum(
        s, sets, native, int(photons), int(seed), phase, bool(weighted), geometry,
        float(voxel_um), float(depth_mm), int(angular_bins), n_above, threads,
    )
    return _arrays(json.loads(j))


def optics(
    site: str = "forearm",
    scene: Optional[Union[Scene, PathLike]] = None,
    overrides: Optional[Mapping[str, Any]] = None,
) -> Dict[str, Dict[str, Any]]:
    """Each layer's optics, top to bottom: ``{name: {"thickness_mm", "n", "mua_per_mm",
    "mus_per_mm", "g"}}`` with arrays over :data:`WAVELENGTHS_NM` (the basal melanin band
    is the layer ``living_epidermis:basal``)."""
    j = json.loads(_derma.optics(*_model_args(site, scene, overrides)))
    out = {}
    for layer in j["layers"]:
        name = layer.pop("name")
        out[name] = _arrays(layer)
    return out


def model(
    site: str = "forearm",
    scene: Optional[Union[Scene, PathLike]] = None,
    overrides: Optional[Mapping[str, Any]] = None,
) -> Dict[str, Any]:
    """The skin model's geometry: ``interfaces`` (top to bottom) each with ``name``,
    ``vertices`` (N×3 float32, mm) and ``faces`` (M×3 uint32), and ``layers``,
    ``extent_mm`` ([x0, x1, y0, y1]) and ``bottom_z_mm``. ``overrides`` are keys of
    ``[model]``, e.g. ``{"size_mm": 2.0, "mesh_resolution_mm": 0.02}``."""
    meshes, summary = _derma.model(*_model_args(site, scene, overrides))
    j = json.loads(summary)
    j["interfaces"] = [{"name": n, "vertices": v, "faces": f} for n, v, f in meshes]
    return j


def read_exr(path: PathLike) -> Dict[str, np.ndarray]:
    """The channels of an EXR file (e.g. ``R``, ``G``, ``B``, ``X``, ``Y``, ``Z``, or the
    spectral EXR's bins) as H×W float32 arrays."""
    w, h, channels = _derma.read_exr(os.fspath(path))
    return {name: np.asarray(v).reshape(h, w) for name, v in channels}


def _rgb(x: Union[RenderResult, np.ndarray, PathLike], what: str) -> np.ndarray:
    if isinstance(x, RenderResult):
        return x.rgb
    if isinstance(x, (str, os.PathLike)):
        c = read_exr(x)
        missing = [k for k in "RGB" if k not in c]
        if missing:
            raise ValueError(f"{os.fspath(x)}: no channel {missing[0]} (not a linear RGB EXR)")
        return np.stack([c["R"], c["G"], c["B"]], axis=-1)
    a = np.asarray(x, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{what} must be H×W×3 linear sRGB, not shape {a.shape}")
    return a


def compare(
    a: Union[RenderResult, np.ndarray, PathLike], b: Union[RenderResult, np.ndarray, PathLike]
) -> Dict[str, Dict[str, float]]:
    """Error metrics of image ``a`` against the reference ``b`` (render results, H×W×3 linear
    sRGB arrays or EXR paths), as ``derma compare``: per channel ``R``, ``G``, ``B`` and
    luminance ``Y``, the ``rmse``, ``relative_l2``, ``mean_relative``, ``max_abs``, ``mean_a``
    and ``mean_b``."""
    ra = np.ascontiguousarray(_rgb(a, "a"), dtype=np.float32)
    rb = np.ascontiguousarray(_rgb(b, "b"), dtype=np.float32)
    j = json.loads(_derma.compare(ra, rb))
    out: Dict[str, Any] = {name: m for name, m in j["channels"]}
    out["pixels"] = j["pixels"]
    return out
