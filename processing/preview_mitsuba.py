"""The preview's sphere rendered by Mitsuba 3 from an exported ``brdf.bsdf``: the file as a
renderer shows it, beside :mod:`processing.preview`'s own renders of the products.

Mitsuba is optional (``pip install mitsuba``, in the ``test`` extra): it is imported inside
:func:`render_sphere_mitsuba`, which returns ``None`` (and logs a line) without it.

The scene is :func:`processing.preview.render_sphere`'s
----------------------------------------------------------
- **Camera**: the same rays — one per pixel centre, from (x, y, 3) along −z (the camera frame
  is Mitsuba's world frame: x right, y up, z towards the camera) — as a ``batch`` of
  ``radiancemeter`` sensors, one per pixel of :func:`processing.preview.sphere_mask`, on one
  film row. Mitsuba's ``orthographic`` camera would jitter each sample over its pixel's area:
  the image would be box-filtered where ours is point-sampled, and at the limb a pixel would
  mix the sphere with the background.
- **Sphere**: ``sphere`` (unit, at the origin) turned so that its pole is the image's vertical
  (+y). Mitsuba's shading frame is (s, t, n) with s = ∂p/∂u Gram–Schmidt-orthogonalized, u
  the longitude about the pole: s = up × n / |up × n| — :func:`processing.preview.shading_frames`'
  tangent (``rotation_deg`` 0), and t = n × s its bitangent. So the local frames agree, and an
  anisotropic file renders with its x axis along the circles of latitude as ours
  (``tests/processing/test_preview_mitsuba.py`` checks it on an anisotropic lobe). Turning the
  tangents (``render_sphere``'s ``rotation_deg``) has no counterpart here.
- **BSDF**: ``measured`` reading the file. Mitsuba evaluates it with the file's slice
  direction ωi = the direction *towards the camera* (its ``si.wi``) and ωo towards the light;
  ``render_sphere`` of :class:`processing.rgl_bsdf.RGLBSDF` passes the light as ωi. A
  reciprocal source gives the same f_r either way, but the file interpolates between its
  slices differently in the two roles: this render equals ``render_sphere`` of the RGLBSDF
  with its arguments swapped (to 0.01 % of the peak at 1,024 samples a pixel; at the default
  36, to their noise: 0.13 % relative L2), and
  differs from the unswapped one where the file's error does — at a grazing view, the limb
  (a Lambert at the default resolution: one limb pixel 11 % of the peak below the truth).
- **Point light**: ``directional``, irradiance E normal to it, from ``light_direction``.
- **Environment**: the studio's gradient as an ``envmap`` from a latitude–longitude bitmap
  of :data:`SKY_ROWS` rows at θ = 180°·j/(rows − 1) from +y (Mitsuba's rows; it interpolates
  linearly between them: within b (Δθ)²/8 of a + b cos θ, 1.4·10⁻⁴ W/(m² sr) for
  :data:`processing.preview.STUDIO`), plus the sun as a ``directional`` emitter; rendered as
  two images and summed, so that the sun — a delta light, met only by Mitsuba's emitter
  sampling — is not chosen at random between two emitters (which would add the noise of a coin
  flip to it).

Light, colour and units
-----------------------
A spectral variant (the ``measured`` plugin reads the file's spectra). Mitsuba's lights are
white as D65 normalized to luminance 1 (a float irradiance becomes D65 × it; an envmap reads
its RGB bitmap as a colour under D65), and the film turns each sample's spectrum into linear
sRGB and luminance Y. For a one-channel file (a flat spectrum: photocell data) Y is f_r · E ·
cos θ exactly as our radiance, so the image returned is Y [W/(m² sr)] on our scale; a
spectral file (an RGB export) returns linear sRGB (size, size, 3) as Mitsuba's film makes it
(under D65, not the equal-energy white :class:`processing.spectral.RGBUpsampling` balances to:
a colour shifts by a few per cent). The same tonemap and error images as ours apply.

Variant, samples, cost
----------------------
``scalar_spectral``: Mitsuba's C++ renderer on every core. ``llvm_ad_spectral`` exists but
is not used: with this machine's libLLVM 15 its JIT aborts the process ("Cannot select
fminimum", an LLVM x86 back-end gap) and libLLVM 14 is too old for Dr.Jit 1.5 — and an abort
cannot be caught. The ``direct`` integrator (one emitter and one BSDF sample per pass,
combined by MIS) with the ``multijitter`` sampler and a fixed ``seed``:
:data:`POINT_SPP` passes for a directional light (only the wavelengths are random — D65 is
ragged, and each pass takes four: relative L2 noise 0.41 % at 16, 0.13 % at 36, 0.06 % at 64),
:data:`SKY_SPP` for the sky (a Lambert: 0.4–0.7 % at 64, 0.16 % at 256). Measured on 2 busy
cores, both lights (:func:`preview_images_mitsuba`): 1.5 s at 96 px (7,232 pixels), 0.7 s at
64 px; of it 0.15 s builds the sensors, shared by the three scenes (point, sun, sky).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .preview import STUDIO, Environment, preview_scene, sphere_mask
from .tensor_file import read_tensor_file

__all__ = ["render_sphere_mitsuba", "preview_images_mitsuba", "mitsuba_version", "VARIANT", "POINT_SPP", "SKY_SPP",
           "SKY_ROWS"]

log = logging.getLogger(__name__)

#: The Mitsuba variant (module notes: why not llvm_ad_spectral).
VARIANT = "scalar_spectral"
#: Samples per pixel under a directional light (the point light, the sun) and under the sky.
POINT_SPP, SKY_SPP = 36, 64
#: The sky bitmap's rows (θ from 0 to 180°) and columns (the gradient does not vary with φ;
#: Mitsuba wants >= 2).
SKY_ROWS, SKY_COLUMNS = 65, 4
#: The sampler: stratified in every dimension (the wavelengths included) — 2.5× less noise
#: than ``independent`` at 64 samples under the sky.
SAMPLER = "multijitter"
#: Where the radiancemeters sit on the view axis: outside the unit sphere.
EYE_Z = 3.0


def _mitsuba() -> tuple[Any, str | None]:
    """The ``mitsuba`` module set to :data:`VARIANT` and the variant it had, or (None, reason)."""
    try:
        import mitsuba as mi
    except ImportError as exc:
        return None, f"Mitsuba 3 is not installed (pip install mitsuba): {exc}"
    if VARIANT not in mi.variants():
        return None, f"Mitsuba {mi.__version__} has no {VARIANT} variant (it has {', '.join(mi.variants())})"
    previous = mi.variant()
    try:
        mi.set_variant(VARIANT)
    except (ImportError, RuntimeError) as exc:
        return None, f"Mitsuba {mi.__version__}: variant {VARIANT} cannot be set: {exc}"
    return mi, previous


def mitsuba_version() -> str | None:
    """Mitsuba's version, or None when it is not installed (for the report's notes)."""
    try:
        import mitsuba as mi
    except ImportError:
        return None
    return str(mi.__version__)


def _pixel_sensor(mi: Any, size: int, pixel_format: str) -> tuple[np.ndarray, Any]:
    """(mask, a ``batch`` of radiancemeters through the pixel centres of :func:`sphere_mask`, in
    row-major order, on one film row) — loaded once, shared by the scenes of one call."""
    mask = sphere_mask(size)
    rows, cols = np.nonzero(mask)
    x = (cols + 0.5) / size * 2.0 - 1.0
    y = 1.0 - (rows + 0.5) / size * 2.0
    box = {"type": "box"}  # a radiancemeter wants a filter of radius <= 0.5
    meters = {f"pixel{k}": {"type": "radiancemeter", "origin": [float(x[k]), float(y[k]), EYE_Z],
                            "direction": [0.0, 0.0, -1.0], "film": {"type": "hdrfilm", "width": 1, "height": 1,
                                                                    "rfilter": box}}
              for k in range(x.size)}
    sensor = mi.load_dict({"type": "batch", **meters,
                           "film": {"type": "hdrfilm", "width": x.size, "height": 1, "pixel_format": pixel_format,
                                    "rfilter": box},
                           "sampler": {"type": SAMPLER, "sample_count": POINT_SPP}})
    return mask, sensor


def _render(mi: Any, sensor: Any, bsdf: Any, emitter: dict, spp: int, seed: int) -> np.ndarray:
    """(P, C) radiance of the pixels under one emitter."""
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "direct", "hide_emitters": True},
        "sensor": sensor,
        # the sphere's pole (its local z) turned onto +y: its tangents run along the circles of latitude about up
        "sphere": {"type": "sphere", "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90), "bsdf": bsdf},
        "light": emitter,
    })
    image = np.array(mi.render(scene, seed=seed, spp=spp), dtype=np.float64)  # (1, P, C)
    return image.reshape(image.shape[1], -1)


def _directional(direction: npt.ArrayLike, irradiance: float) -> dict:
    return {"type": "directional", "direction": [float(v) for v in -np.asarray(direction, dtype=np.float64)],
            "irradiance": float(irradiance)}


def _sky(mi: Any, environment: Environment) -> Any:
    """The studio gradient as a latitude–longitude bitmap (module notes)."""
    a, b = environment.gradient
    theta = np.pi * np.arange(SKY_ROWS) / (SKY_ROWS - 1)
    row = (a + b * np.cos(theta)).astype(np.float32)
    return mi.Bitmap(np.ascontiguousarray(np.broadcast_to(row[:, None, None], (SKY_ROWS, SKY_COLUMNS, 3))))


def _check_file(what: str, bsdf_path: str | os.PathLike[str]) -> tuple[Path, bool]:
    """(path, whether its spectra are flat) of an RGL file, or a one-line ValueError naming it."""
    path = Path(bsdf_path)
    if not path.is_file():
        raise ValueError(f"{what}: {path}: no such file (an RGL .bsdf tensor file was expected)")
    try:
        fields = read_tensor_file(path)  # its own errors name the file; before Mitsuba sees it
    except OSError as exc:
        raise ValueError(f"{what}: {path}: cannot be read: {exc.strerror or exc}") from None
    spectra = fields.get("spectra")
    if spectra is None or spectra.ndim != 5:
        raise ValueError(f"{what}: {path}: no 'spectra' field of 5 dimensions: not an RGL .bsdf file")
    return path, bool(np.all(spectra == spectra[:, :, :1]))


def _check_sampling(what: str, spp: object, seed: object) -> None:
    if spp is not None and (isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or spp < 1):
        raise ValueError(f"{what}: spp must be an integer >= 1 (samples per pixel), got {spp!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise ValueError(f"{what}: seed must be an integer in [0, 2^32), got {seed!r}")


def _render_lights(what: str, path: Path, flat: bool, size: int, lights: dict, environment: Environment,
                   spp: int | None, seed: int) -> dict[str, np.ndarray] | None:
    """name -> image for ``lights`` (name -> ("point", unit direction, E) or ("environment",)),
    one sensor and one BSDF for all; None without Mitsuba."""
    mi, previous = _mitsuba()
    if mi is None:
        log.info("%s: no Mitsuba render of %s: %s", what, path, previous)
        return None
    pixel_format = "luminance" if flat else "rgb"
    flat_spp, sky_spp = (POINT_SPP, SKY_SPP) if spp is None else (int(spp), int(spp))
    out = {}
    try:
        mask, sensor = _pixel_sensor(mi, size, pixel_format)
        bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
        for name, (light, *args) in lights.items():
            values = np.zeros((int(mask.sum()), 1 if flat else 3))
            if light == "point":
                values += _render(mi, sensor, bsdf, _directional(*args), flat_spp, seed)
                out[name] = values
                continue
            if environment.sun_irradiance > 0:  # a render of its own: the module notes
                values += _render(mi, sensor, bsdf, _directional(environment.sun_direction,
                                                                 environment.sun_irradiance), flat_spp, seed)
            if max(environment.gradient) > 0:  # an all-black bitmap has no distribution to sample
                values += _render(mi, sensor, bsdf, {"type": "envmap", "bitmap": _sky(mi, environment)}, sky_spp, seed)
            out[name] = values
    finally:
        if previous is not None and previous != VARIANT:
            mi.set_variant(previous)
    images = {}
    for name, values in out.items():
        image = np.full(mask.shape + (values.shape[1],), np.nan)
        image[mask] = values
        images[name] = image[..., 0] if flat else image
    return images


def render_sphere_mitsuba(bsdf_path: str | os.PathLike[str], *, size: int = 128, light: str = "point",
                          light_direction: npt.ArrayLike | None = None, irradiance: float = 1.0,
                          environment: Environment = STUDIO, spp: int | None = None,
                          seed: int = 0) -> np.ndarray | None:
    """Radiance image [W/(m² sr)] of :func:`processing.preview.render_sphere`'s sphere with
    Mitsuba 3's ``measured`` BSDF reading ``bsdf_path`` (module notes), or None without Mitsuba.

    Parameters
    ----------
    bsdf_path : path-like
        An RGL tensor file (:func:`processing.rgl_bsdf.write_rgl_bsdf`).
    size, light, light_direction, irradiance, environment
        As :func:`processing.preview.render_sphere`.
    spp : int, optional
        Samples per pixel; default :data:`POINT_SPP` for the point light and the sun,
        :data:`SKY_SPP` for the sky.
    seed : int
        Mitsuba's sampler seed: the same seed, the same image.

    Returns
    -------
    ndarray (size, size) or (size, size, 3), or None
        Luminance for a one-channel (flat-spectrum) file, linear sRGB for a spectral one;
        NaN off the sphere. None (and a log line) when Mitsuba or its variant is missing.
    """
    what = "render_sphere_mitsuba"
    size, lvec = preview_scene(what, size, light, light_direction, irradiance, environment)
    _check_sampling(what, spp, seed)
    path, flat = _check_file(what, bsdf_path)
    request = ("point", lvec, irradiance) if light == "point" else ("environment",)
    images = _render_lights(what, path, flat, size, {light: request}, environment, spp, int(seed))
    return None if images is None else images[light]


def preview_images_mitsuba(bsdf_path: str | os.PathLike[str], *, size: int, environment: Environment = STUDIO,
                           seed: int = 0) -> dict[str, np.ndarray] | None:
    """{"point": image, "environment": image} as :func:`render_sphere_mitsuba` renders them
    with the preview's default lights — both from one set of sensors (for
    :func:`processing.preview.preview_figure`'s ``rendered``); None without Mitsuba."""
    what = "preview_images_mitsuba"
    size, lvec = preview_scene(what, size, "point", None, 1.0, environment)
    _check_sampling(what, None, seed)
    path, flat = _check_file(what, bsdf_path)
    return _render_lights(what, path, flat, size, {"point": ("point", lvec, 1.0), "environment": ("environment",)},
                          environment, None, int(seed))
